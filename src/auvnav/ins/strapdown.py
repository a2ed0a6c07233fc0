"""Strapdown mechanisation in a local NED frame, vectorised between filter epochs.

The IMU stream is cut into *segments* between epoch times (the times at which a filter wants a state: measurement
times, output times). Inside every segment the body-frame increments are *preintegrated* once, for all segments at
the same time (numpy over segments, a loop over the sample position inside a segment):

* per IMU interval the rate and specific force are taken as linear in time between the two samples, which gives
  the coning-corrected rotation vector ``phi = (w_a + w_b) T / 2 + (w_a x w_b) T^2 / 12`` and the sculling-
  corrected velocity increment (rotation of the specific force during the interval to second order); these are
  the two-sample algorithms of Savage, "Strapdown inertial navigation integration algorithm design",
  J. Guidance, Control and Dynamics 21(1-2), 1998, eqs. (Part 1) 39 and (Part 2) 23, for a linear input;
* the increments are composed into the segment's rotation ``dR = R_b0b1``, velocity increment ``dv_b0`` and
  double-integrated position increment ``dp_b0``, with their first-order bias Jacobians (Forster, Carlone,
  Dellaert, Scaramuzza, "On-manifold preintegration for real-time visual-inertial odometry", IEEE T-RO 33(1),
  2017, eqs. 44 and appendix B), so a later bias estimate corrects a segment without integrating it again.

A segment then moves the navigation state by (flat earth, Groves 2013 eqs. 5.46-5.54 in discrete form)::

    R1 = R0 dR(b)          v1 = v0 + g dt + R0 dv(b)          p1 = p0 + v0 dt + g dt^2 / 2 + R0 dp(b)

optionally with the Earth rate: ``R1 = Exp(-omega_ie dt) R0 dR`` and the Coriolis terms ``-2 omega_ie x v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..geometry import skew
from ..types import ImuSamples, Trajectory

__all__ = [
    "Preintegrated",
    "exp_so3",
    "imu_in_body",
    "mechanise",
    "preintegrate",
    "propagate_segment",
    "strapdown",
]

F64 = NDArray[np.float64]
_I3 = np.eye(3)


def exp_so3(phi: ArrayLike) -> F64:
    """Rotation matrix ``Exp(phi)`` of rotation vectors (Rodrigues), (3,) -> (3, 3) or (N, 3) -> (N, 3, 3)."""
    phi = np.asarray(phi, dtype=np.float64)
    th2 = np.einsum("...i,...i->...", phi, phi)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    K = skew(phi)
    return _I3 + a[..., None, None] * K + b[..., None, None] * (K @ K)


def imu_in_body(imu: ImuSamples, R_bs: Rotation | None = None, r_b: ArrayLike | None = None) -> tuple[F64, F64]:
    """Gyro and accelerometer samples in ``b`` at the body origin ((N, 3) each, rad/s and m/s^2).

    The samples are rotated from the IMU case frame into ``b`` by ``R_bs``; with a lever arm ``r_b`` (3,), m, of
    the IMU from the body origin, the specific force is moved to the origin by rigid-body kinematics,
    ``f_o = f_imu - dw/dt x r - w x (w x r)`` (Groves 2013, Section 2.5.5, specific force at two points of one
    rigid body), with ``dw/dt`` the central difference of the rates (second order in time; its noise integrates to
    the rate noise times ``r``, so it does not accumulate). The angular rate is the same everywhere on the body.
    """
    gyro, accel = np.asarray(imu.gyro_b), np.asarray(imu.accel_b)
    if R_bs is not None:
        M = R_bs.as_matrix()
        if not np.allclose(M, _I3):
            gyro, accel = gyro @ M.T, accel @ M.T
    if r_b is not None:
        r = np.asarray(r_b, dtype=np.float64).reshape(3)
        if np.any(r != 0.0) and gyro.shape[0] >= 2:
            wdot = np.gradient(gyro, np.asarray(imu.t, dtype=np.float64), axis=0)
            accel = accel - np.cross(wdot, r) - np.cross(gyro, np.cross(gyro, r))
    return gyro, accel


@dataclass(frozen=True, eq=False)
class Preintegrated:
    """IMU increments of every segment between consecutive epoch times, at zero bias, with bias Jacobians.

    Attributes
    ----------
    t : ndarray, shape (S + 1,)
        Epoch times, s (segment ``k`` runs from ``t[k]`` to ``t[k + 1]``).
    dt : ndarray, shape (S,)
        Segment durations, s.
    dR : ndarray, shape (S, 3, 3)
        Body rotation over the segment, ``R_b0b1``.
    dv : ndarray, shape (S, 3)
        Integral of the specific force, in the body frame at the segment start ``b0``, m/s.
    dp : ndarray, shape (S, 3)
        Double integral of the specific force in ``b0``, m.
    J_Rg : ndarray, shape (S, 3, 3)
        ``dR(b_g) ~= dR Exp(J_Rg b_g)`` (gyro bias ``b_g`` subtracted from the rates), s.
    J_va, J_vg, J_pa, J_pg : ndarray, shape (S, 3, 3)
        ``dv(b) ~= dv + J_va b_a + J_vg b_g``, ``dp(b) ~= dp + J_pa b_a + J_pg b_g``.
    gyro : ndarray, shape (S + 1, 3)
        Gyro output interpolated at the epoch times, rad/s (for lever-arm terms).
    max_interval : ndarray, shape (S,)
        Longest IMU sample interval overlapping each segment, s (a long one is a time gap, even when epochs
        split it).
    """

    t: F64
    dt: F64
    dR: F64
    dv: F64
    dp: F64
    J_Rg: F64
    J_va: F64
    J_vg: F64
    J_pa: F64
    J_pg: F64
    gyro: F64
    max_interval: F64

    def __len__(self) -> int:
        return int(self.dt.shape[0])


def _interval_increments(t: F64, w: F64, f: F64) -> tuple[F64, F64, F64, F64]:
    """Per-interval (phi, dv, dp, T) for rates and specific forces linear in time between samples."""
    T = np.diff(t)
    wa, wb, fa, fb = w[:-1], w[1:], f[:-1], f[1:]
    T1 = T[:, None]
    T2 = T1 * T1
    dw, df = wb - wa, fb - fa
    wm, fm = 0.5 * (wa + wb), 0.5 * (fa + fb)
    phi = wm * T1 + np.cross(wa, wb) * (T2 / 12.0)
    wf = np.cross(wa, fa) / 2.0 + np.cross(wa, df) / 3.0 + np.cross(dw, fa) / 6.0 + np.cross(dw, df) / 8.0
    dv = fm * T1 + wf * T2 + np.cross(wm, np.cross(wm, fm)) * (T2 * T1 / 6.0)
    dp = (fa / 3.0 + fb / 6.0) * T2 + np.cross(wm, fm) * (T2 * T1 / 6.0)
    return phi, dv, dp, T


def preintegrate(
    imu: ImuSamples,
    t_epochs: ArrayLike,
    *,
    gyro_b: F64 | None = None,
    accel_b: F64 | None = None,
    snap_s: float = 1e-7,
) -> Preintegrated:
    """Preintegrate the IMU between consecutive epoch times (all segments at once).

    Parameters
    ----------
    imu : ImuSamples
        The IMU stream (``N >= 2``).
    t_epochs : array_like, shape (S + 1,)
        Strictly increasing epoch times inside ``[imu.t[0], imu.t[-1]]``, s. Times that are not IMU sample times
        get a virtual sample, linearly interpolated (so a segment ends exactly at its epoch).
    gyro_b, accel_b : ndarray, shape (N, 3), optional
        Body-frame samples to use instead of ``imu.gyro_b`` / ``imu.accel_b`` (e.g. after a mounting rotation).
    snap_s : float
        Epoch times closer than this to an IMU sample use that sample, s.

    Returns
    -------
    Preintegrated
    """
    ti = np.asarray(imu.t)
    w = np.asarray(imu.gyro_b if gyro_b is None else gyro_b, dtype=np.float64)
    f = np.asarray(imu.accel_b if accel_b is None else accel_b, dtype=np.float64)
    te = np.asarray(t_epochs, dtype=np.float64)
    if ti.size < 2:
        raise DataError("imu: at least 2 samples are needed to integrate")
    if te.ndim != 1 or te.size < 2 or np.any(np.diff(te) <= 0):
        raise DataError("preintegrate: t_epochs must be at least 2 strictly increasing times")
    if te[0] < ti[0] - snap_s or te[-1] > ti[-1] + snap_s:
        raise DataError(
            f"preintegrate: epochs [{te[0]:.3f}, {te[-1]:.3f}] s fall outside the IMU data "
            f"[{ti[0]:.3f}, {ti[-1]:.3f}] s"
        )
    te = np.clip(te, ti[0], ti[-1])
    j = np.clip(np.searchsorted(ti, te), 1, ti.size - 1)
    near = np.where(te - ti[j - 1] < ti[j] - te, j - 1, j)
    snapped = np.abs(ti[near] - te) <= snap_s
    te_new = te[~snapped]
    if te_new.size:
        tall = np.concatenate([ti, te_new])
        order = np.argsort(tall, kind="stable")
        wn = np.stack([np.interp(te_new, ti, w[:, k]) for k in range(3)], axis=1)
        fn = np.stack([np.interp(te_new, ti, f[:, k]) for k in range(3)], axis=1)
        tall = tall[order]
        wall = np.concatenate([w, wn])[order]
        fall = np.concatenate([f, fn])[order]
    else:
        tall, wall, fall = ti, w, f
    te_eff = np.where(snapped, ti[near], te)
    ep = np.searchsorted(tall, te_eff)
    if np.any(np.diff(ep) <= 0):
        raise DataError("preintegrate: two epoch times fall on the same IMU sample; merge epochs closer than snap_s")
    a0, a1 = int(ep[0]), int(ep[-1])
    phi, dv_i, dp_i, T_i = _interval_increments(tall[a0 : a1 + 1], wall[a0 : a1 + 1], fall[a0 : a1 + 1])
    # length of the real IMU interval each (possibly split) interval lies in: a time gap stays a gap when
    # epochs fall inside it
    jo = np.clip(np.searchsorted(ti, tall[a0:a1], side="right") - 1, 0, ti.size - 2)
    L_i = ti[jo + 1] - ti[jo]
    starts = ep[:-1] - a0
    counts = np.diff(ep)
    S = counts.size
    order = np.argsort(-counts, kind="stable")
    st_sorted = starts[order]
    cnt_sorted = counts[order]
    # number of segments active at inner position j (segments sorted by length, so a prefix)
    K = int(cnt_sorted[0])
    active = np.searchsorted(-cnt_sorted, -np.arange(1, K + 1), side="right")

    dR = np.broadcast_to(_I3, (S, 3, 3)).copy()
    dv = np.zeros((S, 3))
    dp = np.zeros((S, 3))
    JR = np.zeros((S, 3, 3))
    Jva = np.zeros((S, 3, 3))
    Jvg = np.zeros((S, 3, 3))
    Jpa = np.zeros((S, 3, 3))
    Jpg = np.zeros((S, 3, 3))
    tseg = np.zeros(S)
    tmax = np.zeros(S)
    for jj in range(K):
        c = int(active[jj])
        ii = st_sorted[:c] + jj
        R = dR[:c]
        T = T_i[ii]
        T1 = T[:, None]
        T3 = T[:, None, None]
        dvi = dv_i[ii]
        Rdv = np.einsum("nij,nj->ni", R, dvi)
        Rdp = np.einsum("nij,nj->ni", R, dp_i[ii])
        abar = dvi / T1
        Ra = R @ skew(abar)
        RaJ = Ra @ JR[:c]
        # the first terms are Forster et al. (2017) appendix B; the last ones are the bias dependence of the
        # rotation inside the interval (sculling), d(dv_j)/d(b_g) = [f]x T^2 / 2 and d(dp_j)/d(b_g) = [f]x T^3 / 6
        Jpa[:c] += Jva[:c] * T3 - 0.5 * R * (T3 * T3)
        Jpg[:c] += Jvg[:c] * T3 - 0.5 * RaJ * (T3 * T3) + Ra * (T3 * T3 * T3 / 6.0)
        Jva[:c] -= R * T3
        Jvg[:c] += -RaJ * T3 + Ra * (0.5 * T3 * T3)
        ph = phi[ii]
        E = exp_so3(ph)
        Kp = skew(ph)
        Jr = _I3 - 0.5 * Kp + (Kp @ Kp) / 6.0
        JR[:c] = np.swapaxes(E, 1, 2) @ JR[:c] - Jr * T3
        dp[:c] += dv[:c] * T1 + Rdp
        dv[:c] += Rdv
        dR[:c] = R @ E
        tseg[:c] += T
        tmax[:c] = np.maximum(tmax[:c], L_i[ii])
    inv = np.empty(S, dtype=np.int64)
    inv[order] = np.arange(S)
    gyro_e = wall[ep]
    return Preintegrated(
        t=te,
        dt=tseg[inv],
        dR=dR[inv],
        dv=dv[inv],
        dp=dp[inv],
        J_Rg=JR[inv],
        J_va=Jva[inv],
        J_vg=Jvg[inv],
        J_pa=Jpa[inv],
        J_pg=Jpg[inv],
        gyro=gyro_e,
        max_interval=tmax[inv],
    )


def propagate_segment(
    pre: Preintegrated,
    k: int,
    pos_n: F64,
    vel_n: F64,
    R_nb: F64,
    ba: F64,
    bg: F64,
    g_n: F64,
    omega_ie_n: F64 | None = None,
) -> tuple[F64, F64, F64, F64, F64]:
    """Move a navigation state over segment ``k`` with bias estimates ``ba``, ``bg`` (m/s^2, rad/s).

    Returns ``(pos_n, vel_n, R_nb, R0 dv(b), R0 dp(b))``: the new state and the bias-corrected increments rotated
    into ``n`` (the filter's transition matrix uses them).
    """
    dt = pre.dt[k]
    dRb = pre.dR[k] @ exp_so3(pre.J_Rg[k] @ bg)
    dvn = R_nb @ (pre.dv[k] + pre.J_va[k] @ ba + pre.J_vg[k] @ bg)
    dpn = R_nb @ (pre.dp[k] + pre.J_pa[k] @ ba + pre.J_pg[k] @ bg)
    R1 = R_nb @ dRb
    v1 = vel_n + g_n * dt + dvn
    p1 = pos_n + vel_n * dt + 0.5 * dt * dt * g_n + dpn
    if omega_ie_n is not None:
        R1 = exp_so3(-omega_ie_n * dt) @ R1
        v_mid = vel_n + 0.5 * (g_n * dt + dvn)
        v1 = v1 - 2.0 * np.cross(omega_ie_n, v_mid) * dt - 0.5 * np.cross(omega_ie_n, dvn) * dt
        p1 = p1 - np.cross(omega_ie_n, vel_n) * dt * dt
    return p1, v1, R1, dvn, dpn


def mechanise(
    pre: Preintegrated,
    pos0_n: ArrayLike,
    vel0_n: ArrayLike,
    R0_nb: Rotation,
    *,
    g_n: ArrayLike = (0.0, 0.0, 9.80665),
    omega_ie_n: ArrayLike | None = None,
    accel_bias_b: ArrayLike = (0.0, 0.0, 0.0),
    gyro_bias_b: ArrayLike = (0.0, 0.0, 0.0),
    name: str = "ins",
) -> Trajectory:
    """Free-inertial navigation (no aiding) through every segment of ``pre``; a Trajectory at ``pre.t``.

    Parameters
    ----------
    pre : Preintegrated
        Increments from :func:`preintegrate`.
    pos0_n, vel0_n : array_like, shape (3,)
        Initial position (m) and velocity (m/s) in ``n`` at ``pre.t[0]``.
    R0_nb : Rotation
        Initial attitude.
    g_n : array_like, shape (3,)
        Gravity in ``n``, m/s^2.
    omega_ie_n : array_like, shape (3,), optional
        Earth rate in ``n`` (rad/s); None for a non-rotating flat earth.
    accel_bias_b, gyro_bias_b : array_like, shape (3,)
        Constant biases removed from the IMU output (m/s^2, rad/s).
    """
    S = len(pre)
    g = np.asarray(g_n, dtype=np.float64)
    om = None if omega_ie_n is None else np.asarray(omega_ie_n, dtype=np.float64)
    ba = np.asarray(accel_bias_b, dtype=np.float64)
    bg = np.asarray(gyro_bias_b, dtype=np.float64)
    P = np.empty((S + 1, 3))
    V = np.empty((S + 1, 3))
    Rs = np.empty((S + 1, 3, 3))
    p = np.asarray(pos0_n, dtype=np.float64).copy()
    v = np.asarray(vel0_n, dtype=np.float64).copy()
    R = R0_nb.as_matrix()
    P[0], V[0], Rs[0] = p, v, R
    for k in range(S):
        p, v, R, _, _ = propagate_segment(pre, k, p, v, R, ba, bg, g, om)
        P[k + 1], V[k + 1], Rs[k + 1] = p, v, R
    return Trajectory(pre.t, P, Rotation.from_matrix(Rs), vel_n=V, name=name)


def strapdown(
    imu: ImuSamples,
    pos0_n: ArrayLike,
    vel0_n: ArrayLike,
    R0_nb: Rotation,
    *,
    t_out: ArrayLike | None = None,
    g_n: ArrayLike = (0.0, 0.0, 9.80665),
    omega_ie_n: ArrayLike | None = None,
    name: str = "ins",
) -> Trajectory:
    """Free-inertial strapdown navigation from an initial state at ``imu.t[0]``.

    Parameters
    ----------
    imu : ImuSamples
        Rates and specific forces in ``b``.
    pos0_n, vel0_n : array_like, shape (3,)
        Initial position (m) and velocity (m/s) in ``n``.
    R0_nb : Rotation
        Initial attitude.
    t_out : array_like, shape (M,), optional
        Output times (default: every IMU sample time); the first must be ``imu.t[0]``.
    g_n : array_like, shape (3,)
        Gravity in ``n``, m/s^2 (see :func:`auvnav.ins.gravity_n`).
    omega_ie_n : array_like, shape (3,), optional
        Earth rate in ``n``, rad/s (see :func:`auvnav.ins.earth_rate_n`).

    Returns
    -------
    Trajectory
        Position, velocity and attitude at the output times.
    """
    te = np.asarray(imu.t if t_out is None else t_out, dtype=np.float64)
    if abs(te[0] - imu.t[0]) > 1e-9:
        te = np.concatenate([[imu.t[0]], te])
    pre = preintegrate(imu, te)
    return mechanise(pre, pos0_n, vel0_n, R0_nb, g_n=g_n, omega_ie_n=omega_ie_n, name=name)
