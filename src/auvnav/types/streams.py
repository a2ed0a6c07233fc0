"""Frozen, self-checking dataclasses for every sensor stream and for trajectories.

Each class converts its arrays to read-only float64 (booleans for validity flags) and checks itself when built:
strictly increasing finite time, finite values, matching shapes and plausible units. A violation raises
:class:`~auvnav.errors.DataError` whose ``index`` is the offending sample, so a reader can name the file line.
Times are float64 seconds on the vehicle clock (sensor time offsets already applied).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ._checks import as_bool, as_f64, check_abs_max, check_finite, check_len, check_time

__all__ = [
    "AltimeterSamples",
    "AttitudeSamples",
    "CameraFrames",
    "DepthSamples",
    "DvlSamples",
    "HeadingSamples",
    "ImuSamples",
    "PositionFixes",
    "RelativeMotions",
    "SonarPings",
    "Trajectory",
]

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


class _Stream:
    """Mixin: common properties of a time-stamped stream."""

    t: F64

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Time span in seconds (0 for fewer than two samples)."""
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0

    def _time(self, name: str) -> None:
        _set(self, "t", as_f64(f"{name}.t", self.t, (None,)))
        check_time(f"{name}.t", self.t)


@dataclass(frozen=True, eq=False)
class ImuSamples(_Stream):
    """Strapdown IMU output in the body frame.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    gyro_b : ndarray, shape (N, 3)
        Angular rate of the body relative to inertial space, in ``b``, rad/s.
    accel_b : ndarray, shape (N, 3)
        Specific force (acceleration minus gravity) in ``b``, m/s^2; a level vehicle at rest reads (0, 0, -g).
    """

    t: F64
    gyro_b: F64
    accel_b: F64

    def __post_init__(self) -> None:
        self._time("imu")
        for name in ("gyro_b", "accel_b"):
            a = as_f64(f"imu.{name}", getattr(self, name), (None, 3))
            check_len(f"imu.{name}", a, len(self))
            check_finite(f"imu.{name}", a)
            _set(self, name, a)
        check_abs_max("imu.gyro_b", self.gyro_b, 35.0, "angular rate must be in rad/s (is it deg/s?)")
        check_abs_max("imu.accel_b", self.accel_b, 200.0, "specific force must be in m/s^2")
        if len(self) >= 10:
            g = float(np.median(np.linalg.norm(self.accel_b, axis=1)))
            if g < 3.0:
                raise DataError(
                    f"imu.accel_b: median |specific force| is {g:.3f}, expected about 9.8 m/s^2 "
                    "(is it in g, or has gravity been removed?)",
                    field="imu.accel_b",
                )


@dataclass(frozen=True, eq=False)
class DvlSamples(_Stream):
    """Doppler velocity log bottom-track velocity in the DVL frame.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    vel_d : ndarray, shape (N, 3)
        Velocity of the instrument over the sea floor in ``d``, m/s. NaN where not valid.
    valid : ndarray of bool, shape (N, 3)
        Per-axis validity. Lost bottom lock is ``False``, never a zero velocity.
    """

    t: F64
    vel_d: F64
    valid: BOOL

    def __post_init__(self) -> None:
        self._time("dvl")
        v = as_f64("dvl.vel_d", self.vel_d, (None, 3))
        check_len("dvl.vel_d", v, len(self))
        valid = np.array(self.valid)
        if valid.ndim == 1:
            valid = np.repeat(valid[:, None], 3, axis=1)
        valid = as_bool("dvl.valid", valid, (None, 3))
        check_len("dvl.valid", valid, len(self))
        check_finite("dvl.vel_d", v, mask=valid)
        check_abs_max("dvl.vel_d", np.where(valid, v, 0.0), 15.0, "velocity must be in m/s (is it cm/s or mm/s?)")
        _set(self, "vel_d", v)
        _set(self, "valid", valid)

    @property
    def invalid_fraction(self) -> float:
        """Fraction of samples with at least one invalid axis."""
        return float((~self.valid.all(axis=1)).mean()) if len(self) else 0.0


@dataclass(frozen=True, eq=False)
class DepthSamples(_Stream):
    """Pressure depth of the depth sensor, m, positive down (``down_n`` of the sensor)."""

    t: F64
    depth: F64

    def __post_init__(self) -> None:
        self._time("depth")
        d = as_f64("depth.depth", self.depth, (None,))
        check_len("depth.depth", d, len(self))
        check_finite("depth.depth", d)
        check_abs_max("depth.depth", d, 11000.0, "depth must be in metres")
        _set(self, "depth", d)


@dataclass(frozen=True, eq=False)
class HeadingSamples(_Stream):
    """Compass heading (yaw of ``R_nb``), radians clockwise from north, any 2*pi branch."""

    t: F64
    yaw: F64

    def __post_init__(self) -> None:
        self._time("heading")
        y = as_f64("heading.yaw", self.yaw, (None,))
        check_len("heading.yaw", y, len(self))
        check_finite("heading.yaw", y)
        check_abs_max(
            "heading.yaw",
            y,
            2.0 * math.pi + 1e-6,
            "heading must be in radians (a heading of 200 is degrees: convert at the boundary)",
        )
        _set(self, "yaw", y)


@dataclass(frozen=True, eq=False)
class AttitudeSamples(_Stream):
    """AHRS/MRU attitude of the body: roll, pitch, yaw of ``R_nb`` in radians.

    Attributes
    ----------
    rpy : ndarray, shape (N, 3)
        Roll in [-pi, pi], pitch in [-pi/2, pi/2], yaw in [-2 pi, 2 pi]; NaN yaw allowed (roll/pitch-only MRU).
    """

    t: F64
    rpy: F64

    def __post_init__(self) -> None:
        self._time("attitude")
        a = as_f64("attitude.rpy", self.rpy, (None, 3))
        check_len("attitude.rpy", a, len(self))
        check_finite("attitude.rpy[:, :2]", a[:, :2])
        check_abs_max("attitude.roll", a[:, 0], math.pi + 1e-6, "roll must be in radians")
        check_abs_max("attitude.pitch", a[:, 1], math.pi / 2 + 1e-6, "pitch must be in radians")
        check_abs_max("attitude.yaw", a[:, 2], 2 * math.pi + 1e-6, "yaw must be in radians")
        _set(self, "rpy", a)


@dataclass(frozen=True, eq=False)
class AltimeterSamples(_Stream):
    """Altimeter range from the sensor to the sea floor, m; ``valid`` false where no bottom was found."""

    t: F64
    altitude: F64
    valid: BOOL = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self._time("altimeter")
        a = as_f64("altimeter.altitude", self.altitude, (None,))
        check_len("altimeter.altitude", a, len(self))
        valid = as_bool("altimeter.valid", np.isfinite(a) if self.valid is None else self.valid, (None,))
        check_len("altimeter.valid", valid, len(self))
        check_finite("altimeter.altitude", a, mask=valid)
        check_abs_max("altimeter.altitude", np.where(valid, a, 0.0), 11000.0, "altitude must be in metres")
        if np.any(valid & (a < 0)):
            i = int(np.flatnonzero(valid & (a < 0))[0])
            raise DataError(f"altimeter.altitude: negative range {a[i]} at sample {i}", index=i)
        _set(self, "altitude", a)
        _set(self, "valid", valid)


@dataclass(frozen=True, eq=False)
class PositionFixes(_Stream):
    """Absolute position fixes of a sensor (USBL transponder, GPS antenna at the surface, a NavSatFix), in ``n``.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Fix times on the vehicle clock, s (the mission's ``[position] mount.time_offset_s`` already added: a USBL
        fix stamped on reception with latency ``L`` has ``time_offset_s = -L``).
    pos_n : ndarray, shape (N, 3)
        Position of the sensor (not the body origin: the lever arm is ``[position] mount.lever_arm_m``) in ``n``
        (north, east, down), m; a NaN down marks a horizontal-only fix (GPS: the depth sensor gives the depth).
    cov_n : ndarray, shape (N, 3, 3)
        Covariance of each fix, m^2, symmetric positive definite on the axes the fix has (the down row and column
        of a horizontal-only fix are ignored and stored as 0).
    """

    t: F64
    pos_n: F64
    cov_n: F64

    def __post_init__(self) -> None:
        self._time("position")
        n = len(self)
        p = as_f64("position.pos_n", self.pos_n, (n, 3))
        check_finite("position.pos_n[:, :2]", p[:, :2])
        c = np.array(as_f64("position.cov_n", self.cov_n, (n, 3, 3)))
        h = ~np.isfinite(p[:, 2])
        c[h, 2, :] = 0.0
        c[h, :, 2] = 0.0
        check_finite("position.cov_n", c)
        asym = np.any(np.abs(c - np.swapaxes(c, 1, 2)) > 1e-9 * (1.0 + np.abs(c)), axis=(1, 2))
        if asym.any():
            i = int(np.flatnonzero(asym)[0])
            raise DataError(f"position.cov_n: not symmetric at fix {i}", index=i)
        for rows, m in ((~h, 3), (h, 2)):
            if rows.any():
                w = np.linalg.eigvalsh(c[rows][:, :m, :m])[:, 0]
                if np.any(w <= 0):
                    i = int(np.flatnonzero(rows)[np.flatnonzero(w <= 0)[0]])
                    raise DataError(f"position.cov_n: not positive definite at fix {i}", index=i)
        c.setflags(write=False)
        _set(self, "pos_n", p)
        _set(self, "cov_n", c)

    @property
    def horizontal_only(self) -> BOOL:
        """True for the fixes without a down coordinate (N,)."""
        return ~np.isfinite(self.pos_n[:, 2])


@dataclass(frozen=True, eq=False)
class SonarPings(_Stream):
    """Mechanically scanned imaging sonar pings, one row per ping (paper Section III).

    Settings may change ping to ping (range, number of bins), so geometry is per ping.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Ping times, s (the time of transmission, on the vehicle clock).
    angle : ndarray, shape (N,)
        Head angle in the sonar frame ``s``, radians, about +z (clockwise seen from above), any branch.
    bins : ndarray, shape (N, B)
        Echo intensity per range bin (float32, linear units of the instrument); entries past ``n_bins`` are 0.
    n_bins : ndarray of int, shape (N,)
        Number of valid bins of each ping (<= B).
    range0 : ndarray, shape (N,)
        Range of bin 0, m.
    bin_size : ndarray, shape (N,)
        Range step between bins, m: bin ``k`` lies at ``range0 + k * bin_size``.
    """

    t: F64
    angle: F64
    bins: NDArray[np.float32]
    n_bins: NDArray[np.int64] = field(default=None)  # type: ignore[assignment]
    range0: F64 = field(default=None)  # type: ignore[assignment]
    bin_size: F64 = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self._time("sonar")
        n = len(self)
        ang = as_f64("sonar.angle", self.angle, (None,))
        check_len("sonar.angle", ang, n)
        check_finite("sonar.angle", ang)
        check_abs_max("sonar.angle", ang, 4 * math.pi, "head angle must be in radians")
        try:
            b = np.array(self.bins, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise DataError(f"sonar.bins: not numeric ({exc})", field="sonar.bins") from None
        if b.ndim != 2 or b.shape[0] != n:
            raise DataError(f"sonar.bins: shape {b.shape}, expected ({n}, B) for {n} ping times", field="sonar.bins")
        check_finite("sonar.bins", b)
        nb = np.full(n, b.shape[1], dtype=np.int64) if self.n_bins is None else np.array(self.n_bins)
        if nb.shape != (n,) or not np.issubdtype(nb.dtype, np.integer) or np.any((nb < 1) | (nb > b.shape[1])):
            raise DataError(f"sonar.n_bins: expected {n} integers in [1, {b.shape[1]}]", field="sonar.n_bins")
        nb = nb.astype(np.int64)
        r0 = np.zeros(n) if self.range0 is None else self.range0
        r0 = as_f64("sonar.range0", np.broadcast_to(r0, (n,)), (n,))
        bs = as_f64(
            "sonar.bin_size",
            np.broadcast_to(self.bin_size if self.bin_size is not None else np.nan, (n,)),
            (n,),
        )
        check_finite("sonar.range0", r0)
        if not np.all(np.isfinite(bs) & (bs > 0) & (bs < 10.0)):
            raise DataError(
                "sonar.bin_size: expected a positive bin size in metres (< 10 m) for every ping",
                field="sonar.bin_size",
            )
        b.setflags(write=False)
        nb.setflags(write=False)
        for k, v in (("angle", ang), ("bins", b), ("n_bins", nb), ("range0", r0), ("bin_size", bs)):
            _set(self, k, v)

    @property
    def max_range(self) -> F64:
        """Range of the last valid bin of each ping, m."""
        return self.range0 + (self.n_bins - 1) * self.bin_size

    def select(self, mask: NDArray[np.bool_] | slice) -> SonarPings:
        """A new SonarPings with the pings picked by a boolean mask or slice."""
        return SonarPings(
            self.t[mask],
            self.angle[mask],
            self.bins[mask],
            self.n_bins[mask],
            self.range0[mask],
            self.bin_size[mask],
        )


@dataclass(frozen=True, eq=False)
class CameraFrames(_Stream):
    """Camera frame times and where their images are.

    Images stay on disk (``root / files[i]``) or, for small in-memory uses, in ``images``.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Exposure mid-times, s.
    files : tuple of str
        Image file names relative to ``root`` (empty when ``images`` is given).
    root : Path or None
        Folder the file names are relative to.
    images : ndarray, shape (N, H, W) or (N, H, W, 3), optional
        uint8 images held in memory; colour ones in RGB order (image files on disk are ordinary PNG/JPEG, which
        ``cv2.imread`` returns in BGR order).
    """

    t: F64
    files: tuple[str, ...] = ()
    root: Path | None = None
    images: NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        self._time("camera")
        _set(self, "files", tuple(str(f) for f in self.files))
        if self.images is not None:
            im = np.asarray(self.images)
            if im.ndim not in (3, 4) or im.shape[0] != len(self):
                raise DataError(
                    f"camera.images: shape {im.shape}, expected ({len(self)}, H, W[, 3])",
                    field="camera.images",
                )
            _set(self, "images", im)
        elif len(self.files) != len(self):
            raise DataError(
                f"camera.files: {len(self.files)} file names for {len(self)} frame times",
                field="camera.files",
            )
        if self.root is not None:
            _set(self, "root", Path(self.root))

    def path(self, i: int) -> Path:
        """Path of frame ``i``'s image file."""
        if not self.files:
            raise DataError("camera: frames are held in memory, not in files")
        return (self.root or Path(".")) / self.files[i]


@dataclass(frozen=True, eq=False)
class Trajectory(_Stream):
    """A vehicle trajectory: truth, reference (e.g. GPS) or an estimate with its uncertainty.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Times, s.
    pos_n : ndarray, shape (N, 3)
        Position of the body origin in ``n`` (north, east, down), m.
    att : Rotation or None
        Attitude ``R_nb`` (N stacked), or None when unknown (a GPS track).
    vel_n : ndarray, shape (N, 3), optional
        Velocity in ``n``, m/s.
    pos_cov_n : ndarray, shape (N, 3, 3), optional
        Position covariance, m^2.
    vel_cov_n : ndarray, shape (N, 3, 3), optional
        Velocity covariance, (m/s)^2.
    att_cov : ndarray, shape (N, 3, 3), optional
        Covariance of the attitude error (small rotation in ``n``), rad^2.
    name : str
        Label for tables and plots.
    """

    t: F64
    pos_n: F64
    att: Rotation | None = None
    vel_n: F64 | None = None
    pos_cov_n: F64 | None = None
    vel_cov_n: F64 | None = None
    att_cov: F64 | None = None
    name: str = "trajectory"

    def __post_init__(self) -> None:
        self._time(self.name)
        n = len(self)
        p = as_f64(f"{self.name}.pos_n", self.pos_n, (n, 3))
        check_finite(f"{self.name}.pos_n", p)
        _set(self, "pos_n", p)
        if self.att is not None:
            if not isinstance(self.att, Rotation) or self.att.single or len(self.att) != n:
                raise DataError(f"{self.name}.att: expected a stacked Rotation of {n} attitudes")
        for k, shape in (
            ("vel_n", (n, 3)),
            ("pos_cov_n", (n, 3, 3)),
            ("vel_cov_n", (n, 3, 3)),
            ("att_cov", (n, 3, 3)),
        ):
            v = getattr(self, k)
            if v is not None:
                a = as_f64(f"{self.name}.{k}", v, shape)
                check_finite(f"{self.name}.{k}", a)
                _set(self, k, a)

    @property
    def rpy(self) -> F64 | None:
        """Roll, pitch, yaw (N, 3) in radians, or None."""
        if self.att is None:
            return None
        return self.att.as_euler("ZYX")[:, ::-1].copy()

    @property
    def distance(self) -> float:
        """Horizontal path length, m."""
        return float(np.linalg.norm(np.diff(self.pos_n[:, :2], axis=0), axis=1).sum()) if len(self) > 1 else 0.0


def _check_pd(name: str, cov: F64) -> None:
    """Refuse a stack of covariances ``(M, k, k)`` of which one is not positive definite (of its symmetric part)."""
    if np.any(np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, 1, 2))) <= 0):
        raise DataError(f"{name}: not positive definite")


def pad_height_terms(
    jac: Sequence[NDArray], t: Sequence[Sequence[NDArray]], w: Sequence[Sequence[NDArray]]
) -> tuple[F64, F64, F64]:
    """``(height_jacobian, height_t, height_w)`` of :class:`RelativeMotions` from per-row lists: row ``i``'s two
    ends' sample times ``t[i][e]`` and weights ``w[i][e]`` (any lengths), padded to the longest with weight 0."""
    m = len(jac)
    kk = max([len(x) for row in t for x in row], default=0)
    T = np.zeros((m, 2, kk))
    W = np.zeros((m, 2, kk))
    for i in range(m):
        for e in range(2):
            te = np.asarray(t[i][e], dtype=np.float64)
            T[i, e, : te.size] = te
            W[i, e, : te.size] = np.asarray(w[i][e], dtype=np.float64)
    return np.array(jac, dtype=np.float64).reshape(m, 3, 2), T, W


@dataclass(frozen=True, eq=False)
class RelativeMotions:
    """Relative-motion measurements between two past times (from sonar or camera registration).

    Each row is the planar motion of the body from ``t0`` to ``t1``, expressed in the *level heading frame* at
    ``t0`` (``n`` rotated by the yaw at ``t0`` only: x forward along the heading, y to starboard), plus the yaw
    change: ``delta = (dx, dy, dyaw)`` with ``(dx, dy) = Rz(yaw0)^T (p1 - p0)[:2]`` and ``dyaw = yaw1 - yaw0``
    (wrapped). The fusion filter uses them as delayed-state (stochastic cloning) updates.

    Attributes
    ----------
    t0, t1 : ndarray, shape (M,)
        Start and end times, s; ``t1 > t0``; rows sorted by ``t1``.
    delta : ndarray, shape (M, 3)
        ``(dx, dy)`` in m and ``dyaw`` in rad.
    cov : ndarray, shape (M, 3, 3)
        Covariance of ``delta`` (m^2, rad^2), symmetric positive definite.
    source : str
        ``"sonar"``, ``"camera"``, ...
    rp_assumed : ndarray, shape (M, 4), optional
        Roll and pitch of the body at ``t0`` and at ``t1`` (``roll0, pitch0, roll1, pitch1``, rad) that the
        registration assumed (the camera's AHRS values; zeros for a vehicle taken as level). With the next two it
        lets an estimator condition the row on its own attitude at the two times instead of treating the AHRS
        error, which two consecutive rows share through their common frame, as independent per row.
    rp_jacobian : ndarray, shape (M, 3, 4), optional
        ``d delta / d rp_assumed``: how an error of the assumed roll/pitch moves the row.
    cov_given_rp : ndarray, shape (M, 3, 3), optional
        Covariance of ``delta`` given the true roll/pitch at both times (``cov`` less the roll/pitch terms), so
        that ``delta - rp_jacobian @ (rp_assumed - rp_true)`` has this covariance. All three or none.
    height_jacobian : ndarray, shape (M, 3, 2), optional
        ``d delta / d (h0, h1)``: how an error of the floor height assumed at each end moves the row (a camera's
        scale). With the next two (they need the roll/pitch terms) the heights' errors are written as linear in the
        altimeter samples' noise, so that an estimator can correlate rows whose heights share samples.
    height_t : ndarray, shape (M, 2, K), optional
        Times of the altimeter samples each end's height was made from, s (padding: weight 0).
    height_w : ndarray, shape (M, 2, K), optional
        Their weights times each sample's one-sigma noise, m: the height error at end ``e`` is
        ``sum_k height_w[e, k] n(height_t[e, k])`` with ``n`` unit white noise per sample, and the height part
        of ``cov_given_rp`` is ``height_jacobian S height_jacobian^T`` with ``S`` the heights' covariance
        ``sum over the shared samples of the products of the weights``. All three or none.
    height : ndarray, shape (M, 2), optional
        The camera heights above the floor that the registration assumed at ``t0`` and ``t1`` (m; the front end's
        altimeter fits less the camera's lever arm): with ``height_jacobian`` an estimator that has its own heights
        ``h`` can move the row to them, ``delta + height_jacobian (h - height)``. Positive; needs
        ``height_jacobian``.
    """

    t0: F64
    t1: F64
    delta: F64
    cov: F64
    source: str = "relative"
    rp_assumed: F64 | None = None
    rp_jacobian: F64 | None = None
    cov_given_rp: F64 | None = None
    height_jacobian: F64 | None = None
    height_t: F64 | None = None
    height_w: F64 | None = None
    height: F64 | None = None

    def __post_init__(self) -> None:
        n = np.asarray(self.t1).shape[0] if np.ndim(self.t1) == 1 else -1
        for k, shape in (("t0", (n,)), ("t1", (n,)), ("delta", (n, 3)), ("cov", (n, 3, 3))):
            a = as_f64(f"{self.source}.{k}", getattr(self, k), shape)
            check_finite(f"{self.source}.{k}", a)
            _set(self, k, a)
        if np.any(self.t1 <= self.t0):
            i = int(np.flatnonzero(self.t1 <= self.t0)[0])
            raise DataError(f"{self.source}: t1 <= t0 at row {i}", index=i)
        if n > 1 and np.any(np.diff(self.t1) < 0):
            raise DataError(f"{self.source}: rows must be sorted by t1")
        if n:
            _check_pd(f"{self.source}.cov", self.cov)
        extra = ("rp_assumed", "rp_jacobian", "cov_given_rp")
        given = [getattr(self, k) is not None for k in extra]
        if any(given) and not all(given):
            raise DataError(f"{self.source}: rp_assumed, rp_jacobian and cov_given_rp go together (all or none)")
        if all(given):
            for k, shape in zip(extra, ((n, 4), (n, 3, 4), (n, 3, 3)), strict=True):
                a = as_f64(f"{self.source}.{k}", getattr(self, k), shape)
                check_finite(f"{self.source}.{k}", a)
                _set(self, k, a)
            if n:
                _check_pd(f"{self.source}.cov_given_rp", self.cov_given_rp)
        hkeys = ("height_jacobian", "height_t", "height_w")
        hgiven = [getattr(self, k) is not None for k in hkeys]
        if any(hgiven) and not (all(hgiven) and all(given)):
            raise DataError(
                f"{self.source}: height_jacobian, height_t and height_w go together (all or none) and need the "
                "roll/pitch terms"
            )
        if all(hgiven):
            ht = np.asarray(self.height_t)
            kk = ht.shape[2] if ht.ndim == 3 else None
            for k, shape in zip(hkeys, ((n, 3, 2), (n, 2, None), (n, 2, kk)), strict=True):
                a = as_f64(f"{self.source}.{k}", getattr(self, k), shape)
                check_finite(f"{self.source}.{k}", a)
                _set(self, k, a)
        if self.height is not None:
            if not all(hgiven):
                raise DataError(f"{self.source}: height needs height_jacobian, height_t and height_w")
            a = as_f64(f"{self.source}.height", self.height, (n, 2))
            check_finite(f"{self.source}.height", a)
            if np.any(a <= 0):
                i = int(np.flatnonzero((a <= 0).any(axis=1))[0])
                raise DataError(f"{self.source}.height: camera heights must be > 0 m (row {i})", index=i)
            _set(self, "height", a)

    @classmethod
    def from_rows(
        cls,
        t0: list[float],
        t1: list[float],
        delta: list[F64],
        cov: list[F64],
        source: str,
        rp_terms: tuple[list[F64], list[F64], list[F64]] | None = None,
        height_terms: tuple[list[F64], list[F64], list[F64]] | None = None,
        height: list[F64] | None = None,
    ) -> RelativeMotions:
        """Build from per-row lists (as a front end collects them); empty lists give an empty table.

        ``rp_terms`` is ``(rp_assumed, rp_jacobian, cov_given_rp)`` as per-row lists, or None; ``height_terms``
        ``(height_jacobian, height_t, height_w)`` with ``height_t[i], height_w[i]`` two sequences (one per end) of
        any lengths (padded here with weight 0), or None; ``height`` the two camera heights per row (with
        ``height_terms``), or None.
        """
        hj = ht = hw = None
        if height_terms is not None:
            hj, ht, hw = pad_height_terms(*height_terms)
        rp = (None, None, None)
        if rp_terms is not None:
            shapes = ((4,), (3, 4), (3, 3))
            rp = tuple(np.array(x, dtype=np.float64).reshape((-1, *s)) for x, s in zip(rp_terms, shapes, strict=True))
        return cls(
            t0=np.array(t0, dtype=np.float64),
            t1=np.array(t1, dtype=np.float64),
            delta=np.array(delta, dtype=np.float64).reshape(-1, 3),
            cov=np.array(cov, dtype=np.float64).reshape(-1, 3, 3),
            source=source,
            rp_assumed=rp[0],
            rp_jacobian=rp[1],
            cov_given_rp=rp[2],
            height_jacobian=hj,
            height_t=ht,
            height_w=hw,
            height=None if height is None else np.array(height, dtype=np.float64).reshape(-1, 2),
        )

    def __len__(self) -> int:
        return int(self.t1.shape[0])
