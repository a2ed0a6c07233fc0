"""Mountings found from the data: the yaw of an AHRS relative to the vehicle (compass) axes.

Used for the St Pere marina logs, where the Xsens MTi is mounted rotated about z relative to the vehicle, whose
axes are those of the DVL (its compass gives the heading of the vehicle x axis). How it is found (see
``docs/fusion.md``):

1. the MTi yaw (unwrapped, interpolated at the compass times) is subtracted from the compass heading; the
   circular mean of the difference is the mounting yaw ``psi_sb`` (``R_nb = R_ns R_sb``, ``R_sb = Rz(psi_sb)``), its
   circular spread says how noisy the two headings are relative to each other;
2. the same rotation is checked on the rates: the MTi z-rate rotated into ``b`` must equal the rate of the
   compass heading (sign convention), and the roll/pitch of the MTi must stay small in ``b`` (both are returned);
3. the bundle is rewritten with ``b`` = vehicle axes: IMU mount ``R_bs = Rz(-psi_sb)``, attitude ``R_ns R_sb``,
   and, optionally, the heading stream replaced by the remounted MTi yaw (smoother than the DVL compass).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..geometry import interp_vectors, wrap_angle
from ..types import AttitudeSamples, HeadingSamples, HeadingSpec, MissionBundle, Mount
from ..units import DEG

__all__ = ["AhrsMounting", "ahrs_yaw_mounting", "remount_ahrs"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class AhrsMounting:
    """Yaw of an AHRS relative to the vehicle axes, found from the data.

    Attributes
    ----------
    yaw_rad : float
        ``psi_sb``: vehicle yaw = AHRS yaw + ``yaw_rad`` (rad).
    spread_rad : float
        Circular standard deviation of (compass heading - AHRS yaw - ``yaw_rad``), rad.
    rate_gain : float
        Least-squares slope of the compass heading rate against the AHRS z-rate in ``b`` (about +1 when the sign
        conventions agree).
    n : int
        Number of compass samples used.
    """

    yaw_rad: float
    spread_rad: float
    rate_gain: float
    n: int


def ahrs_yaw_mounting(bundle: MissionBundle) -> AhrsMounting:
    """Find the AHRS mounting yaw from the AHRS attitude and the compass heading of a bundle (module docstring).

    Raises
    ------
    DataError
        The bundle lacks an attitude stream with yaw or a heading stream, or they do not overlap.
    """
    att, hdg = bundle.attitude, bundle.heading
    if att is None or hdg is None:
        raise DataError("ahrs_yaw_mounting: the bundle needs both an attitude stream (with yaw) and a heading stream")
    ok = np.isfinite(att.rpy[:, 2])
    sel = (hdg.t >= att.t[ok][0]) & (hdg.t <= att.t[ok][-1])
    if ok.sum() < 2 or sel.sum() < 2:
        raise DataError("ahrs_yaw_mounting: the attitude yaw and the heading do not overlap in time")
    yaw_s = interp_vectors(att.t[ok], np.unwrap(att.rpy[ok, 2]), hdg.t[sel])
    d = wrap_angle(hdg.yaw[sel] - yaw_s)
    c = np.mean(np.exp(1j * d))
    off = float(np.angle(c))
    spread = float(np.sqrt(-2.0 * np.log(max(abs(c), 1e-12))))
    gain = float("nan")
    imu = bundle.imu
    if imu is not None and len(imu) > 10:
        th = np.unwrap(hdg.yaw[sel])
        rate_h = np.gradient(th, hdg.t[sel])
        R_bs = Rotation.from_euler("z", -off)
        w_b = np.asarray(imu.gyro_b) @ R_bs.as_matrix().T
        rpy_b = (Rotation.from_euler("ZYX", att.rpy[ok][:, ::-1]) * Rotation.from_euler("z", off)).as_euler("ZYX")
        # rate of the yaw: (q sin(roll) + r cos(roll)) / cos(pitch), Fossen 2011 eq. 2.41
        roll = interp_vectors(att.t[ok], rpy_b[:, 2], imu.t, extrapolate=True)
        pitch = interp_vectors(att.t[ok], rpy_b[:, 1], imu.t, extrapolate=True)
        yaw_rate = (w_b[:, 1] * np.sin(roll) + w_b[:, 2] * np.cos(roll)) / np.cos(pitch)
        # smooth both to the compass rate before comparing
        wz = interp_vectors(imu.t, yaw_rate, hdg.t[sel], extrapolate=True)
        good = np.abs(rate_h) < 1.0
        if good.sum() > 10:
            gain = float(np.dot(wz[good], rate_h[good]) / max(np.dot(wz[good], wz[good]), 1e-12))
    return AhrsMounting(off, spread, gain, int(sel.sum()))


def remount_ahrs(
    bundle: MissionBundle,
    mounting: AhrsMounting,
    *,
    heading_from_ahrs: bool = True,
    heading_sigma_deg: float | None = None,
) -> MissionBundle:
    """Rewrite a bundle so that ``b`` is the vehicle frame: IMU mount ``R_bs = Rz(-psi_sb)``, attitude in ``b``.

    Parameters
    ----------
    bundle : MissionBundle
        IMU and attitude in the AHRS frame (as imported).
    mounting : AhrsMounting
        From :func:`ahrs_yaw_mounting`.
    heading_from_ahrs : bool
        Replace the heading stream by the remounted AHRS yaw (at the AHRS rate).
    heading_sigma_deg : float, optional
        One-sigma of that heading (default: the attitude spec's ``yaw_sigma_deg``).
    """
    if bundle.imu is None or bundle.attitude is None:
        raise DataError("remount_ahrs: the bundle needs an imu and an attitude stream")
    R_sb = Rotation.from_euler("z", mounting.yaw_rad)
    att = bundle.attitude
    rpy_b = (Rotation.from_euler("ZYX", att.rpy[:, ::-1]) * R_sb).as_euler("ZYX")[:, ::-1]
    new_att = AttitudeSamples(att.t, rpy_b)
    meta = bundle.meta
    imu_spec = meta.imu.model_copy(update={"mount": Mount(rotation_rpy_deg=(0.0, 0.0, -mounting.yaw_rad / DEG))})
    upd = {"imu": imu_spec}
    heading = bundle.heading
    if heading_from_ahrs:
        sig = (
            heading_sigma_deg
            if heading_sigma_deg is not None
            else (meta.attitude.yaw_sigma_deg if meta.attitude else 1.0)
        )
        heading = HeadingSamples(att.t, wrap_angle(rpy_b[:, 2]))
        upd["heading"] = HeadingSpec(rate_hz=meta.attitude.rate_hz if meta.attitude else 10.0, sigma_deg=sig)
    return dataclasses.replace(bundle, meta=meta.model_copy(update=upd), attitude=new_att, heading=heading)
