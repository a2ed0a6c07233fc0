"""The filter's epoch loop, compiled with numba (propagation, updates, gating, cloning).

:func:`auvnav.fusion.run_filter` prepares every input as flat arrays (preintegrated IMU segments and one
time-ordered event table) and calls :func:`filter_loop` once; the maths is the one documented in
:mod:`auvnav.fusion.filter`; each sensor's measurement model and Jacobian is the compiled one of its module in
:mod:`auvnav.sensors` (``dvl``, ``depth``, ``heading``, ``attitude``, ``position``, ``relative``), called here, so
that every model exists once (tested against central differences there). Compiled once and cached on disk
(``cache=True``).

The arithmetic is written as loops (and the small-matrix products of :mod:`auvnav.sensors._so3`), not with ``@``,
``np.linalg`` or array expressions: numba generates a BLAS call with its checks, a LAPACK wrapper or a broadcasting
loop for each of those in every function, and that was most of a first run's compile time. The sums run in
another order than BLAS's, so results differ from the ``@`` version in the last bits (1e-11 of each array's
largest value on filtered and smoothed 60 s missions).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..sensors._so3 import exp_so3 as _exp
from ..sensors._so3 import mat_mul as _mm
from ..sensors._so3 import mat_mul_t as _mmt
from ..sensors._so3 import mat_t_vec as _mtv
from ..sensors._so3 import mat_vec as _mv
from ..sensors._so3 import skew as _skew
from ..sensors._so3 import wrap_angle as _wrap
from ..sensors.attitude import roll_pitch_model
from ..sensors.depth import depth_model
from ..sensors.dvl import dvl_model
from ..sensors.heading import compass_model
from ..sensors.position import position_model
from ..sensors.relative import relative_motion_model

# event types, in the order they are applied within one epoch
EV_DVL, EV_DEPTH, EV_HEADING, EV_ATT, EV_ATT_YAW, EV_ZUPT, EV_POS, EV_REL, EV_CLONE = range(9)
N_EV = 9  # gate counters: one per event type, then one per relative-motion source
# event status
ST_OK, ST_GATE, ST_SINGULAR, ST_NO_CLONE, ST_SKIPPED, ST_FORCED, ST_RECOVERED = range(7)
# gate lock-out of a trusted aid (DVL, depth, heading, attitude): what the filter did about it
LK_LOST, LK_VELOCITY, LK_DROP, LK_DEPTH, LK_TILT, LK_BACK = range(6)
# the DVL says something about the yaw only when the vehicle moves faster than this, m/s
LK_MIN_SPEED = 0.05

# the compiled pieces of the loops, called from compiled code only: numba builds no Python (nor C) entry point for
# them, code that was generated, optimised and compiled to machine code once per piece for nothing
_piece = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)


# Copies into part of an array go through these loops rather than slice assignment (``a[i, 0:3] = b``): the
# same values, without the broadcasting, overlap and shape-check code numba generates for every slice
# assignment, whose error message is formatted at run time (numba's string machinery compiled into every piece).
# Their integer arguments are passed as ``np.int64(3)``, not the literal ``3``: numba compiles a callee once per
# literal value it is called with.
@_piece
def _copy_block(dst, i0, j0, src):
    """``dst[i0:i0 + m, j0:j0 + n] = src``, ``src`` (m, n)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i0 + i, j0 + j] = src[i, j]


@_piece
def _copy_mat(dst, k, src, m, n):
    """``dst[k, :m, :n] = src[:m, :n]``."""
    for i in range(m):
        for j in range(n):
            dst[k, i, j] = src[i, j]


@_piece
def _copy_row(dst, i, j0, src):
    """``dst[i, j0:j0 + src.size] = src``."""
    for j in range(src.shape[0]):
        dst[i, j0 + j] = src[j]


@_piece
def _eye_scaled(m, var):
    """``np.eye(m) * var`` (a measurement block's noise)."""
    Rm = np.zeros((m, m))
    for i in range(m):
        Rm[i, i] = var
    return Rm


@_piece
def _chol_small(S):
    m = S.shape[0]
    L = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0 or not np.isfinite(s):
                    return L, False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return L, True


@njit(cache=True, no_cfunc_wrapper=True)
def _update(P, H, r, Rm, thr, gate):
    """Joseph-form update; returns (status, nis, dx, P_new).

    Written as loops over the (n, m) factors (no ``@``, no LAPACK solve: numba's lowering of those was most of
    this function's compile time); the gain comes from the Cholesky factor of ``S`` that the gate uses.
    """
    n = P.shape[0]
    m = r.shape[0]
    PHt = _mmt(P, H)
    S = _mm(H, PHt)
    for i in range(m):
        for j in range(m):
            S[i, j] += Rm[i, j]
    L, ok = _chol_small(S)
    if not ok:
        return ST_SINGULAR, np.nan, np.zeros(n), P
    # nis = |L^-1 r|^2
    y = np.empty(m)
    for i in range(m):
        s = r[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    nis = 0.0
    for i in range(m):
        nis += y[i] * y[i]
    if gate and nis > thr:
        return ST_GATE, nis, np.zeros(n), P
    # K = PHt S^-1: each row solves L L^T k = PHt[i] (forward, then back substitution)
    K = np.empty((n, m))
    for a in range(n):
        for i in range(m):
            s = PHt[a, i]
            for k in range(i):
                s -= L[i, k] * K[a, k]
            K[a, i] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = K[a, i]
            for k in range(i + 1, m):
                s -= L[k, i] * K[a, k]
            K[a, i] = s / L[i, i]
    # Joseph form (I - KH) P (I - KH)^T + K R K^T, evaluated in factors of n x m so that it costs O(n^2 m), not
    # O(n^3) (the state grows with the clones that loop closures keep alive):
    #   (I - KH) P = P - K PHt^T;  (I - KH) P H^T = PHt - K (S - R);  then subtract that times K^T
    SR = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            SR[i, j] = S[i, j] - Rm[i, j]
    APHt = _mm(K, SR)
    KR = _mm(K, Rm)
    for a in range(n):
        for i in range(m):
            APHt[a, i] = PHt[a, i] - APHt[a, i]
    Pn = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            s = P[a, b]
            for i in range(m):
                s += -K[a, i] * PHt[b, i] - APHt[a, i] * K[b, i] + KR[a, i] * K[b, i]
            Pn[a, b] = s
    for a in range(n):
        for b in range(a + 1, n):
            h = 0.5 * (Pn[a, b] + Pn[b, a])
            Pn[a, b] = h
            Pn[b, a] = h
    dx = np.zeros(n)
    for a in range(n):
        s = 0.0
        for i in range(m):
            s += K[a, i] * r[i]
        dx[a] = s
    return ST_OK, nis, dx, Pn


@_piece
def _reinit(P, i, var):
    """Forget state ``i``: variance ``max(P_ii, var)``, no correlation with any other state (stays PD)."""
    v = max(P[i, i], var)
    P[i, :] = 0.0
    P[:, i] = 0.0
    P[i, i] = v


@_piece
def _lockout_inflate(P, act, dpsi, dvel, dur, e0, e1):
    """Forget the states a locked-out aid observes (``LK_*``), sized by its refused residuals (rad, m/s, m)."""
    if act == LK_LOST or act == LK_VELOCITY:
        if act == LK_LOST:
            # a gyro fault turns the attitude about any axis: all three, sized by the refused heading residual
            for a in range(3):
                _reinit(P, 6 + a, dpsi * dpsi)
        elif dur > 0.0:
            # a velocity that ran away over the run: the tilt that makes that error through gravity
            th = dvel / (9.81 * dur)
            for a in range(2):
                _reinit(P, 6 + a, th * th)
        for a in range(3):
            _reinit(P, 3 + a, dvel * dvel)
        for a in range(2):
            P[a, a] += (dvel * dur) ** 2
    elif act == LK_DEPTH:
        _reinit(P, np.int64(2), e0 * e0)
    else:
        _reinit(P, np.int64(6), e0 * e0)
        _reinit(P, np.int64(7), e1 * e1)


@_piece
def _lockout_action(typ, consec, dropped, has_dvl, dvl_recent, speed):
    """What a run of gate refusals of the trusted aid ``typ`` means (see :mod:`auvnav.fusion.filter`)."""
    if typ == EV_HEADING or typ == EV_ATT_YAW:
        # a moving vehicle whose DVL still agrees with the filter: the filter's yaw is right, the compass is not
        if has_dvl and dvl_recent and consec[EV_DVL] == 0 and speed > LK_MIN_SPEED:
            return LK_DROP
        return LK_LOST
    if typ == EV_DVL:
        # the heading refused (or dropped) as well: the yaw is lost; else only the velocity is
        if consec[EV_HEADING] > 0 or consec[EV_ATT_YAW] > 0 or dropped[EV_HEADING] or dropped[EV_ATT_YAW]:
            return LK_LOST
        return LK_VELOCITY
    if typ == EV_DEPTH:
        return LK_DEPTH
    return LK_TILT


@_piece
def _propagate(
    k,
    P,
    Phi,
    p,
    v,
    R,
    ba,
    bg,
    gs,
    i_gs,
    wbar,
    dt,
    dR,
    dv,
    dp,
    JRg,
    Jva,
    Jvg,
    Jpa,
    Jpg,
    gapseg,
    g_n,
    om,
    use_om,
    tau,
    Q1,
    Q2,
    Q3,
    Qb,
    Qg1,
    Qg2,
    Qg3,
):
    """Propagate the nominal state and the covariance over IMU segment ``k``; ``Phi`` is updated in place.

    Returns ``(P, p, v, R, ba, bg)``.
    """
    NB = Phi.shape[0]
    d = dt[k]
    # (every product as loops or the helpers of auvnav.sensors._so3: numba's ``@`` and array expressions were most
    # of this function's compile time)
    # a scale error acts as the extra bias gs * omega over the segment (omega: its mean measured rate)
    bge = bg.copy()
    if i_gs >= 0:
        for i in range(3):
            bge[i] += gs[i] * wbar[k, i]
    dRb = _mm(dR[k], _exp(_mv(JRg[k], bge)))
    tv = np.empty(3)
    tp = np.empty(3)
    for i in range(3):
        sv = dv[k, i]
        sp = dp[k, i]
        for j in range(3):
            sv += Jva[k, i, j] * ba[j] + Jvg[k, i, j] * bge[j]
            sp += Jpa[k, i, j] * ba[j] + Jpg[k, i, j] * bge[j]
        tv[i] = sv
        tp[i] = sp
    R0 = R
    dvn = _mv(R0, tv)
    dpn = _mv(R0, tp)
    R = _mm(R0, dRb)
    v1 = np.empty(3)
    p1 = np.empty(3)
    for i in range(3):
        v1[i] = v[i] + g_n[i] * d + dvn[i]
        p1[i] = p[i] + v[i] * d + (0.5 * d * d) * g_n[i] + dpn[i]
    if use_om:
        w = np.empty(3)
        for i in range(3):
            w[i] = -om[i] * d
        R = _mm(_exp(w), R)
        vm = np.empty(3)
        for i in range(3):
            vm[i] = v[i] + 0.5 * (g_n[i] * d + dvn[i])
        for i in range(3):
            i1 = (i + 1) % 3
            i2 = (i + 2) % 3
            c_vm = om[i1] * vm[i2] - om[i2] * vm[i1]
            c_dv = om[i1] * dvn[i2] - om[i2] * dvn[i1]
            c_v = om[i1] * v[i2] - om[i2] * v[i1]
            v1[i] = v1[i] - 2.0 * c_vm * d - 0.5 * c_dv * d
            p1[i] = p1[i] - c_v * d * d
    p = p1
    v = v1
    e = math.exp(-d / tau)
    ba1 = np.empty(3)
    bg1 = np.empty(3)
    for i in range(3):
        ba1[i] = ba[i] * e
        bg1[i] = bg[i] * e
    ba = ba1
    bg = bg1
    for i in range(3):
        Phi[i, 3 + i] = d
        Phi[9 + i, 9 + i] = e
        Phi[12 + i, 12 + i] = e
    _copy_block(Phi, np.int64(0), np.int64(6), _skew(dpn))
    _copy_block(Phi, np.int64(0), np.int64(9), _mm(R0, Jpa[k]))
    _copy_block(Phi, np.int64(0), np.int64(12), _mm(R0, Jpg[k]))
    _copy_block(Phi, np.int64(3), np.int64(6), _skew(dvn))
    _copy_block(Phi, np.int64(3), np.int64(9), _mm(R0, Jva[k]))
    _copy_block(Phi, np.int64(3), np.int64(12), _mm(R0, Jvg[k]))
    _copy_block(Phi, np.int64(6), np.int64(12), _mm(R, JRg[k]))
    for i in range(3):
        for j in range(3):
            # -[dpn]_x, -[dvn]_x
            Phi[i, 6 + j] = -Phi[i, 6 + j]
            Phi[3 + i, 6 + j] = -Phi[3 + i, 6 + j]
    if i_gs >= 0:
        for a in range(3):
            for i in range(9):
                Phi[i, i_gs + a] = Phi[i, 12 + a] * wbar[k, a]
    if use_om:
        Ox = _skew(om)
        for i in range(3):
            for j in range(3):
                dij = 1.0 if i == j else 0.0
                Phi[3 + i, 3 + j] = dij - 2.0 * Ox[i, j] * d
                Phi[6 + i, 6 + j] = dij - Ox[i, j] * d
    # P = Phi P Phi^T + Q on the base block, Phi P on the base-clone block (and its transpose)
    n = P.shape[0]
    d2 = d * d
    d3 = d2 * d
    eb = 1.0 - e * e
    gap = gapseg[k]
    T = np.zeros((NB, n))
    for i in range(NB):
        for q in range(NB):
            f = Phi[i, q]
            if f != 0.0:
                for j in range(n):
                    T[i, j] += f * P[q, j]
    Pn = P if n > NB else np.empty((n, n))
    for i in range(NB):
        for j in range(NB):
            s = 0.0
            for q in range(NB):
                s += T[i, q] * Phi[j, q]
            Qij = Q1[i, j] * d + Q2[i, j] * d2 + Q3[i, j] * d3 + Qb[i, j] * eb
            if gap:
                Qij = Qij + Qg1[i, j] * d + Qg2[i, j] * d2 + Qg3[i, j] * d3
            Pn[i, j] = s + Qij
        for j in range(NB, n):
            Pn[i, j] = T[i, j]
            Pn[j, i] = T[i, j]
    P = Pn
    return P, p, v, R, ba, bg


@_piece
def _ev_dvl(P, z, valid, w_b, gyro_k, v, R, r_bd, R_bd, dvl_s, sig0, sigk, i_s, i_mu, i_gs):
    """DVL measurement block (the valid beams of ``z``): ``(H, r, Rm, m)``, ``m`` the number of rows."""
    n = P.shape[0]
    h, Hv, Ha, Hbg, u, Hmu = dvl_model(v, R, w_b, r_bd, R_bd, dvl_s)
    speed = math.sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2])
    sig = sig0 + sigk * speed
    # (np.int64(0), not the literal 0: numba would type the callees taking m and row for Literal[int](0) first and
    # compile them twice)
    m = np.int64(0)
    for a in range(3):
        if valid[a]:
            m += 1
    H = np.zeros((m, n))
    rr = np.empty(m)
    row = np.int64(0)
    for a in range(3):
        if valid[a]:
            _copy_row(H, row, np.int64(3), Hv[a])
            _copy_row(H, row, np.int64(6), Ha[a])
            _copy_row(H, row, np.int64(12), Hbg[a])
            if i_gs >= 0:
                for q in range(3):
                    H[row, i_gs + q] = Hbg[a, q] * gyro_k[q]
            if i_s >= 0:
                H[row, i_s] = u[a]
            if i_mu >= 0:
                _copy_row(H, row, i_mu, Hmu[a])
            rr[row] = z[a] - h[a]
            row += 1
    return H, rr, _eye_scaled(m, sig * sig), m


@_piece
def _ev_depth(P, z, p, R, r_dep, dbias, i_db, sig):
    """Depth measurement block: ``(H, r, Rm, 1)``."""
    n = P.shape[0]
    hd, Hp, Ha = depth_model(p, R, r_dep)
    H = np.zeros((1, n))
    _copy_row(H, np.int64(0), np.int64(0), Hp)
    _copy_row(H, np.int64(0), np.int64(6), Ha)
    if i_db >= 0:
        H[0, i_db] = 1.0
    rr = np.empty(1)
    rr[0] = z - (hd + dbias)
    return H, rr, _eye_scaled(np.int64(1), sig * sig), 1


@_piece
def _ev_yaw(P, z, R, hoff, dev, i_dev, i_c, sg):
    """Compass heading (or AHRS yaw) measurement block: ``(H, r, Rm, 1)``."""
    n = P.shape[0]
    H = np.zeros((1, n))
    hpred, Hya, Hdev = compass_model(R, hoff, dev)
    _copy_row(H, np.int64(0), np.int64(6), Hya)
    if i_dev >= 0:
        _copy_row(H, np.int64(0), i_dev, Hdev)
    if i_c >= 0:
        H[0, i_c] = 1.0
    rr = np.empty(1)
    rr[0] = _wrap(z - hpred)
    return H, rr, _eye_scaled(np.int64(1), sg * sg), 1


@_piece
def _ev_att(P, rp, R, sig):
    """AHRS roll/pitch measurement block: ``(H, r, Rm, 2)``."""
    n = P.shape[0]
    hrp, Hrp = roll_pitch_model(R)
    H = np.zeros((2, n))
    _copy_block(H, np.int64(0), np.int64(6), Hrp)
    rr = np.empty(2)
    rr[0] = _wrap(rp[0] - hrp[0])
    rr[1] = _wrap(rp[1] - hrp[1])
    return H, rr, _eye_scaled(np.int64(2), sig * sig), 2


@_piece
def _ev_zupt(P, v, sig):
    """Zero-velocity measurement block: ``(H, r, Rm, 3)``."""
    n = P.shape[0]
    H = np.zeros((3, n))
    rr = np.empty(3)
    for a in range(3):
        H[a, 3 + a] = 1.0
        rr[a] = -v[a]
    return H, rr, _eye_scaled(np.int64(3), sig * sig), 3


@_piece
def _ev_pos(P, z, cov, m, p, R, r_pos):
    """Position-fix measurement block (the first ``m`` axes): ``(H, r, Rm, m)``."""
    n = P.shape[0]
    # absolute fix of the transponder/antenna: z = p + R r (sensors.position.position_model)
    hp, Hp, Hpa = position_model(p, R, r_pos)
    H = np.zeros((m, n))
    rr = np.empty(m)
    for a in range(m):
        _copy_row(H, a, np.int64(0), Hp[a])
        _copy_row(H, a, np.int64(6), Hpa[a])
        rr[a] = z[a] - hp[a]
    Rm = np.empty((m, m))
    for a in range(m):
        for b in range(m):
            Rm[a, b] = cov[a, b]
    return H, rr, Rm, m


@_piece
def _ev_rel(P, NB, slot, cl_p, cl_R, p, R, si, xr, delta, cov):
    """Relative-motion measurement block against the clone in ``slot``: ``(H, r, Rm, 3)``."""
    n = P.shape[0]
    hr, H0p, H0a, H1p, H1a = relative_motion_model(cl_p[slot], cl_R[slot], p, R)
    o = NB + 6 * slot
    H = np.zeros((3, n))
    _copy_block(H, np.int64(0), np.int64(0), H1p)
    _copy_block(H, np.int64(0), np.int64(6), H1a)
    _copy_block(H, np.int64(0), o, H0p)
    _copy_block(H, np.int64(0), o + 3, H0a)
    if si >= 0:
        # the source reads (1 + s) times the planar displacement
        ks = 1.0 + xr[si]
        H[0, si] = hr[0]
        H[1, si] = hr[1]
        for a in range(2):
            for b in range(n):
                if b != si:
                    H[a, b] *= ks
            hr[a] *= ks
    rr = np.empty(3)
    for a in range(3):
        rr[a] = delta[a] - hr[a]
    rr[2] = _wrap(rr[2])
    return H, rr, cov.copy(), 3


@_piece
def _clone(P, nc, j, p, R, cl_id, cl_p, cl_R):
    """Clone the (position, attitude) errors into slot ``nc`` with their cross-covariance; returns the new P."""
    n0 = P.shape[0]
    Pn = np.empty((n0 + 6, n0 + 6))
    _copy_block(Pn, np.int64(0), np.int64(0), P)
    for a in range(6):
        src = a if a < 3 else a + 3
        for b in range(n0):
            Pn[n0 + a, b] = P[src, b]
            Pn[b, n0 + a] = P[b, src]
    for a in range(6):
        sa = a if a < 3 else a + 3
        for b in range(6):
            sb = b if b < 3 else b + 3
            Pn[n0 + a, n0 + b] = P[sa, sb]
    cl_id[nc] = j
    _copy_row(cl_p, nc, np.int64(0), p)
    _copy_mat(cl_R, nc, R, np.int64(3), np.int64(3))
    return Pn


@_piece
def _drop_clones(P, NB, nc, cl_left, cl_id, cl_p, cl_R):
    """Drop the clones that no pending measurement needs; returns ``(P, nc)``."""
    q = nc - 1
    while q >= 0:
        if cl_left[cl_id[q]] <= 0:
            o = NB + 6 * q
            n0 = P.shape[0]
            keep = np.empty(n0 - 6, np.int64)
            c2 = 0
            for a in range(n0):
                if a < o or a >= o + 6:
                    keep[c2] = a
                    c2 += 1
            Pn = np.empty((n0 - 6, n0 - 6))
            for a in range(n0 - 6):
                for b in range(n0 - 6):
                    Pn[a, b] = P[keep[a], keep[b]]
            P = Pn
            for r2 in range(q, nc - 1):
                cl_id[r2] = cl_id[r2 + 1]
                _copy_row(cl_p, r2, np.int64(0), cl_p[r2 + 1])
                _copy_mat(cl_R, r2, cl_R[r2 + 1], np.int64(3), np.int64(3))
            nc -= 1
        q -= 1
    return P, nc


@_piece
def _feedback(
    dx, p, v, R, ba, bg, opt, R_bd, dev, gs, mis, xr, rs0, rs1, cl_p, cl_R, nc, NB, i_s, i_mu, i_c, i_db, i_dev, i_gs
):
    """Feed the error ``dx`` back into the nominal state (the optional scalars ``opt`` = (DVL scale, compass
    offset, depth bias), ``dev``, ``gs``, ``xr`` and the clones in place); returns ``(p, v, R, ba, bg, R_bd, mis)``.
    """
    # (element by element, no slices or array expressions: those were most of this function's compile time)
    p1 = np.empty(3)
    v1 = np.empty(3)
    ba1 = np.empty(3)
    bg1 = np.empty(3)
    phi = np.empty(3)
    for a in range(3):
        p1[a] = p[a] + dx[a]
        v1[a] = v[a] + dx[3 + a]
        phi[a] = dx[6 + a]
        ba1[a] = ba[a] + dx[9 + a]
        bg1[a] = bg[a] + dx[12 + a]
    R = _mm(_exp(phi), R)
    if i_s >= 0:
        opt[0] += dx[i_s]
    if i_mu >= 0:
        mis1 = np.empty(3)
        for a in range(3):
            phi[a] = dx[i_mu + a]
            mis1[a] = mis[a] + dx[i_mu + a]
        R_bd = _mm(R_bd, _exp(phi))
        mis = mis1
    if i_c >= 0:
        opt[1] += dx[i_c]
    if i_db >= 0:
        opt[2] += dx[i_db]
    if i_dev >= 0:
        for a in range(4):
            dev[a] += dx[i_dev + a]
    if i_gs >= 0:
        for a in range(3):
            gs[a] += dx[i_gs + a]
    for q in range(rs0, rs1):
        xr[q] += dx[q]
    for q in range(nc):
        o = NB + 6 * q
        for a in range(3):
            cl_p[q, a] = cl_p[q, a] + dx[o + a]
            phi[a] = dx[o + 3 + a]
        _copy_mat(cl_R, q, _mm(_exp(phi), cl_R[q]), np.int64(3), np.int64(3))
    p = p1
    v = v1
    ba = ba1
    bg = bg1
    return p, v, R, ba, bg, R_bd, mis


@_piece
def _cov_bad(P, NB):
    """Whether the covariance stopped being positive definite (base block) or semi-definite (with clones)."""
    for a in range(P.shape[0]):
        if not (P[a, a] > 0.0) or not np.isfinite(P[a, a]):
            return True
    # the base block must be positive definite (its Cholesky factorisation exists); with clones the whole matrix
    # is only semi-definite right after a clone is taken (an exact copy), so it is tested for eigenvalues below
    # -1e-9 times its infinity norm (an upper bound of the largest eigenvalue): the Cholesky factorisation of
    # P + 1e-9 |P|_inf I must exist (factorisations as loops: numba's LAPACK eigvalsh wrapper was a large part
    # of this function's compile time)
    n = P.shape[0]
    B = np.empty((NB, NB))
    for a in range(NB):
        for b in range(NB):
            B[a, b] = P[a, b]
    if not _chol_small(B)[1]:
        return True
    if n > NB:
        norm = 0.0
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += abs(P[a, b])
            norm = max(norm, s)
        A = P.copy()
        for a in range(n):
            A[a, a] += 1e-9 * norm
        if not _chol_small(A)[1]:
            return True
    return False


@_piece
def _store(
    k1,
    P,
    p,
    v,
    R,
    ba,
    bg,
    opt,
    mis,
    dev,
    gs,
    xr,
    rs0,
    rs1,
    i_s,
    i_mu,
    i_c,
    i_db,
    i_dev,
    i_gs,
    out_p,
    out_v,
    out_R,
    out_ba,
    out_bg,
    out_P9,
    out_opt,
    out_rs,
):
    """Write the posterior of epoch ``k1`` to the outputs."""
    _copy_row(out_p, k1, np.int64(0), p)
    _copy_row(out_v, k1, np.int64(0), v)
    _copy_mat(out_R, k1, R, np.int64(3), np.int64(3))
    _copy_row(out_ba, k1, np.int64(0), ba)
    _copy_row(out_bg, k1, np.int64(0), bg)
    _copy_mat(out_P9, k1, P, np.int64(9), np.int64(9))
    if i_s >= 0:
        out_opt[k1, 0] = opt[0]
    if i_mu >= 0:
        _copy_row(out_opt, k1, np.int64(1), mis)
    if i_c >= 0:
        out_opt[k1, 4] = opt[1]
    if i_db >= 0:
        out_opt[k1, 5] = opt[2]
    if i_dev >= 0:
        _copy_row(out_opt, k1, np.int64(6), dev)
    if i_gs >= 0:
        _copy_row(out_opt, k1, np.int64(10), gs)
    for q in range(rs0, rs1):
        out_rs[k1, q - rs0] = xr[q]


@_piece
def _store_history(k1, P, opt, mis, dev, gs, xr, rs0, rs1, i_s, i_mu, i_c, i_db, i_dev, i_gs, h_Pp, h_xo):
    """Write the posterior covariance and optional states of epoch ``k1`` to the smoother's history."""
    NB = h_Pp.shape[1]
    _copy_mat(h_Pp, k1, P, NB, NB)
    c3 = 0
    if i_s >= 0:
        h_xo[k1, c3] = opt[0]
        c3 += 1
    if i_mu >= 0:
        _copy_row(h_xo, k1, c3, mis)
        c3 += 3
    if i_c >= 0:
        h_xo[k1, c3] = opt[1]
        c3 += 1
    if i_db >= 0:
        h_xo[k1, c3] = opt[2]
        c3 += 1
    if i_dev >= 0:
        _copy_row(h_xo, k1, c3, dev)
        c3 += 4
    if i_gs >= 0:
        _copy_row(h_xo, k1, c3, gs)
        c3 += 3
    for q in range(rs0, rs1):
        h_xo[k1, c3] = xr[q]
        c3 += 1


@_piece
def _store_prior(k, P, Phi, p, v, R, ba, bg, h_Phi, h_Pm, h_Rm, h_xm):
    """Write the transition of segment ``k`` and the prediction of epoch ``k + 1`` to the smoother's history."""
    NB = Phi.shape[0]
    _copy_mat(h_Phi, k, Phi, NB, NB)
    _copy_mat(h_Pm, k + 1, P, NB, NB)
    _copy_mat(h_Rm, k + 1, R, np.int64(3), np.int64(3))
    _copy_row(h_xm, k + 1, np.int64(0), p)
    _copy_row(h_xm, k + 1, np.int64(3), v)
    _copy_row(h_xm, k + 1, np.int64(6), ba)
    _copy_row(h_xm, k + 1, np.int64(9), bg)


@_piece
def _lockout(
    P,
    rr,
    mth,
    typ,
    ci,
    k1,
    consec,
    dropped,
    run_k0,
    has_dvl,
    dvl_recent,
    v,
    T,
    last_rh,
    last_rd,
    hdg_sig,
    dvl_sig0,
    dep_sig,
    att_sig,
    lock_n,
    smooth,
    h_Pm,
    lock_k,
    lock_ty,
    lock_act,
    lock_cnt,
):
    """Gate lock-out of a trusted aid after a refusal (see :mod:`auvnav.fusion.filter`).

    Detects a run of ``lock_n`` refusals, decides what it means (``LK_*``) and logs it; unless the aid is dropped,
    re-initialises (in ``P``) the states it observes and returns True: the caller then re-gates the measurement.
    """
    if consec[ci] == 0:
        run_k0[ci] = k1
    if consec[ci] + 1 >= lock_n and not dropped[ci]:
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        act = _lockout_action(typ, consec, dropped, has_dvl, dvl_recent, speed)
        if lock_cnt[0] < lock_k.shape[0]:
            lock_k[lock_cnt[0]] = k1
            lock_ty[lock_cnt[0]] = typ
            lock_act[lock_cnt[0]] = act
        lock_cnt[0] += 1
        if act == LK_DROP:
            dropped[ci] = True
        else:
            # re-initialise the states the aid observes from the aids: forget them (variance at least
            # the size of the refused residual), grow the position by what such an error did over
            # the run, then re-gate this measurement
            dur = T[k1] - T[run_k0[ci]]
            dpsi = last_rh + 3.0 * hdg_sig
            dvel = last_rd + 3.0 * dvl_sig0
            if act == LK_LOST:
                dvel += speed * dpsi
            e0 = abs(rr[0]) + 3.0 * (dep_sig if act == LK_DEPTH else att_sig)
            e1 = abs(rr[mth - 1]) + 3.0 * att_sig
            _lockout_inflate(P, act, dpsi, dvel, dur, e0, e1)
            if smooth:
                # the fault happened before the run began: the smoother does not carry what the filter
                # learnt after it back across that epoch (the inflation is process noise there)
                k0 = run_k0[ci]
                Pm0 = h_Pm[k0].copy()
                _lockout_inflate(Pm0, act, dpsi, dvel, 0.0, e0, e1)
                _copy_mat(h_Pm, k0, Pm0, Pm0.shape[0], Pm0.shape[1])
            return True
    return False


@njit(cache=True, no_cfunc_wrapper=True)
def filter_loop(
    dt,
    dR,
    dv,
    dp,
    JRg,
    Jva,
    Jvg,
    Jpa,
    Jpg,
    gyro,
    gapseg,
    g_n,
    om,
    use_om,
    tau,
    Q1,
    Q2,
    Q3,
    Qb,
    Qg1,
    Qg2,
    Qg3,
    p,
    v,
    R,
    P0,
    i_s,
    i_mu,
    i_c,
    i_db,
    i_dev,
    i_gs,
    wbar,
    ev_epoch,
    ev_type,
    ev_idx,
    dvl_z,
    dvl_valid,
    dvl_sig0,
    dvl_sigk,
    r_bd,
    R_bd0,
    dep_z,
    dep_sig,
    r_dep,
    hdg_z,
    hdg_sig,
    att_rp,
    att_yaw,
    att_sig,
    att_ysig,
    zupt_sig,
    pos_z,
    pos_cov,
    pos_m,
    r_pos,
    rel_delta,
    rel_cov,
    rel_clone,
    clone_uses,
    rel_sidx,
    rel_src,
    rs0,
    rs1,
    thr,
    gate,
    max_consec,
    lock_n,
    T,
    check_every,
    smooth,
    out_p,
    out_v,
    out_R,
    out_ba,
    out_bg,
    out_P9,
    out_opt,
    out_rs,
    ev_nis,
    ev_status,
    h_Pp,
    h_Pm,
    h_Phi,
    h_xm,
    h_Rm,
    h_xo,
    lock_k,
    lock_ty,
    lock_act,
    lock_cnt,
):
    """Run the filter over all segments; returns 0, or -(k + 1) when the covariance stopped being PD at epoch k.

    Lock-outs are written to ``lock_k`` (epoch), ``lock_ty`` (event type), ``lock_act`` (``LK_*``), their number
    to ``lock_cnt[0]`` (at most ``lock_k.size`` are kept).

    The loop itself only dispatches: propagation, each sensor's update, cloning, the lock-out and the feedback are
    separate compiled functions, so that LLVM optimises several medium functions instead of one huge one (the
    first-run compile time; the arithmetic is the same).
    """
    S = dt.shape[0]
    NB = P0.shape[0]
    P = P0.copy()
    p = p.copy()
    v = v.copy()
    R = R.copy()
    ba = np.zeros(3)
    bg = np.zeros(3)
    opt = np.zeros(3)  # nominal DVL scale factor, compass offset, depth-sensor bias
    R_bd = R_bd0.copy()
    dev = np.zeros(4)  # compass deviation coefficients B, C, D, E, rad
    gs = np.zeros(3)  # gyro scale-factor errors (the gyro reads (1 + gs) times the rate)
    mis = np.zeros(3)
    xr = np.zeros(NB)  # nominal relative-motion scale factors at their state indices rs0..rs1-1
    nclone_max = clone_uses.shape[0]
    cl_id = np.full(nclone_max, -1)  # clone id held by each slot
    cl_p = np.zeros((nclone_max, 3))
    cl_R = np.zeros((nclone_max, 3, 3))
    cl_left = clone_uses.copy()
    nc = np.int64(0)  # not the literal 0: numba would compile the callees taking nc for that type too
    Phi = np.eye(NB)
    E = ev_epoch.shape[0]
    ie = 0
    # gate refusals in a row, per sensor: one counter per event type, and one per relative-motion source
    n_src = 0
    for q in range(rel_src.shape[0]):
        n_src = max(n_src, rel_src[q] + 1)
    consec = np.zeros(N_EV + n_src, np.int64)
    # lock-out of the trusted aids: epoch at which the current refusal run began, aids found inconsistent,
    # last residual sizes (heading, DVL) and when the DVL was last accepted
    run_k0 = np.zeros(N_EV, np.int64)
    dropped = np.zeros(N_EV, np.bool_)
    last_rh = 0.0
    last_rd = 0.0
    t_dvl_ok = -np.inf
    has_dvl = False
    for q in range(E):
        if ev_type[q] == EV_DVL:
            has_dvl = True
            break

    # ---- epoch 0 output (inline: _store with literal arguments would be compiled a second time) ----
    k0 = np.int64(0)
    _copy_row(out_p, k0, np.int64(0), p)
    _copy_row(out_v, k0, np.int64(0), v)
    _copy_mat(out_R, k0, R, np.int64(3), np.int64(3))
    _copy_row(out_ba, k0, np.int64(0), ba)
    _copy_row(out_bg, k0, np.int64(0), bg)
    _copy_mat(out_P9, k0, P, np.int64(9), np.int64(9))
    if smooth:
        _copy_mat(h_Pp, k0, P, NB, NB)
        _copy_mat(h_Pm, k0, P, NB, NB)
        _copy_mat(h_Rm, k0, R, np.int64(3), np.int64(3))
        _copy_row(h_xm, k0, np.int64(0), p)
        _copy_row(h_xm, k0, np.int64(3), v)

    for k in range(-1, S):
        if k >= 0:
            # ---------------- propagate over segment k ----------------
            P, p, v, R, ba, bg = _propagate(
                k,
                P,
                Phi,
                p,
                v,
                R,
                ba,
                bg,
                gs,
                i_gs,
                wbar,
                dt,
                dR,
                dv,
                dp,
                JRg,
                Jva,
                Jvg,
                Jpa,
                Jpg,
                gapseg,
                g_n,
                om,
                use_om,
                tau,
                Q1,
                Q2,
                Q3,
                Qb,
                Qg1,
                Qg2,
                Qg3,
            )
            if smooth:
                _store_prior(k, P, Phi, p, v, R, ba, bg, h_Phi, h_Pm, h_Rm, h_xm)
        k1 = k + 1
        # ---------------- events at epoch k1 ----------------
        while ie < E and ev_epoch[ie] == k1:
            typ = ev_type[ie]
            j = ev_idx[ie]
            n = P.shape[0]
            status = ST_SKIPPED
            nis = np.nan
            dx = np.zeros(n)
            ci = N_EV + rel_src[j] if typ == EV_REL else typ
            trusted = typ <= EV_ATT_YAW
            g_on = gate and (trusted or consec[ci] < max_consec)
            # the sensor's measurement block (H, r, Rm, m: its rows, also the chi-square threshold index); one
            # update call site below, so that numba links the update into this loop only
            Rm = np.eye(1)
            mth = 1
            H = np.zeros((1, n))
            rr = np.zeros(1)
            upd = True
            if typ == EV_DVL:
                w_b = np.empty(3)
                for a in range(3):
                    w_b[a] = gyro[k1, a] - bg[a]
                    if i_gs >= 0:
                        w_b[a] = w_b[a] - gs[a] * gyro[k1, a]
                H, rr, Rm, mth = _ev_dvl(
                    P,
                    dvl_z[j],
                    dvl_valid[j],
                    w_b,
                    gyro[k1],
                    v,
                    R,
                    r_bd,
                    R_bd,
                    opt[0],
                    dvl_sig0,
                    dvl_sigk,
                    i_s,
                    i_mu,
                    i_gs,
                )
            elif typ == EV_DEPTH:
                H, rr, Rm, mth = _ev_depth(P, dep_z[j], p, R, r_dep, opt[2], i_db, dep_sig)
            elif typ == EV_HEADING:
                H, rr, Rm, mth = _ev_yaw(P, hdg_z[j], R, opt[1], dev, i_dev, i_c, hdg_sig)
            elif typ == EV_ATT_YAW:
                H, rr, Rm, mth = _ev_yaw(P, att_yaw[j], R, opt[1], dev, i_dev, i_c, att_ysig)
            elif typ == EV_ATT:
                H, rr, Rm, mth = _ev_att(P, att_rp[j], R, att_sig)
            elif typ == EV_ZUPT:
                H, rr, Rm, mth = _ev_zupt(P, v, zupt_sig)
            elif typ == EV_POS:
                H, rr, Rm, mth = _ev_pos(P, pos_z[j], pos_cov[j], pos_m[j], p, R, r_pos)
            elif typ == EV_REL:
                cid = rel_clone[j]
                slot = np.int64(-1)  # (not a literal, as nc)
                for q in range(nc):
                    if cl_id[q] == cid:
                        slot = q
                if slot < 0:
                    status = ST_NO_CLONE
                    upd = False
                else:
                    H, rr, Rm, mth = _ev_rel(P, NB, slot, cl_p, cl_R, p, R, rel_sidx[j], xr, rel_delta[j], rel_cov[j])
                    cl_left[cid] -= 1
            elif typ == EV_CLONE:
                # j is the clone id; copy (position, attitude) errors with their cross-covariance
                P = _clone(P, nc, j, p, R, cl_id, cl_p, cl_R)
                nc += 1
                status = ST_OK
                upd = False
            else:
                upd = False
            if upd:
                status, nis, dx, P = _update(P, H, rr, Rm, thr[mth], g_on)
                if status == ST_GATE:
                    if typ == EV_DVL:
                        s2 = 0.0
                        for a in range(rr.shape[0]):
                            s2 += rr[a] * rr[a]
                        last_rd = math.sqrt(s2)
                    elif typ == EV_HEADING or typ == EV_ATT_YAW:
                        last_rh = abs(rr[0])
                    # ---- gate lock-out of a trusted aid: a run of lock_n refusals ----
                    if trusted and _lockout(
                        P,
                        rr,
                        mth,
                        typ,
                        ci,
                        k1,
                        consec,
                        dropped,
                        run_k0,
                        has_dvl,
                        T[k1] - t_dvl_ok < 3.0,
                        v,
                        T,
                        last_rh,
                        last_rd,
                        hdg_sig,
                        dvl_sig0,
                        dep_sig,
                        att_sig,
                        lock_n,
                        smooth,
                        h_Pm,
                        lock_k,
                        lock_ty,
                        lock_act,
                        lock_cnt,
                    ):
                        # re-gate (gate is True here, since this refusal was gated; the variable rather than the
                        # literal True, so that numba compiles one _update)
                        status, nis, dx, P = _update(P, H, rr, Rm, thr[mth], gate)
                        if status == ST_OK:
                            status = ST_RECOVERED
            if status == ST_GATE:
                consec[ci] += 1
            elif (status == ST_OK or status == ST_RECOVERED) and typ != EV_CLONE:
                if gate and not g_on:
                    status = ST_FORCED
                consec[ci] = 0
                if trusted and dropped[ci]:
                    dropped[ci] = False
                    if lock_cnt[0] < lock_k.shape[0]:
                        lock_k[lock_cnt[0]] = k1
                        lock_ty[lock_cnt[0]] = typ
                        lock_act[lock_cnt[0]] = LK_BACK
                    lock_cnt[0] += 1
                if typ == EV_DVL:
                    t_dvl_ok = T[k1]
            if (status == ST_OK or status == ST_FORCED or status == ST_RECOVERED) and typ != EV_CLONE:
                # feed the error back into the nominal state and reset it
                p, v, R, ba, bg, R_bd, mis = _feedback(
                    dx,
                    p,
                    v,
                    R,
                    ba,
                    bg,
                    opt,
                    R_bd,
                    dev,
                    gs,
                    mis,
                    xr,
                    rs0,
                    rs1,
                    cl_p,
                    cl_R,
                    nc,
                    NB,
                    i_s,
                    i_mu,
                    i_c,
                    i_db,
                    i_dev,
                    i_gs,
                )
            ev_nis[ie] = nis
            ev_status[ie] = status
            if typ == EV_REL:
                P, nc = _drop_clones(P, NB, nc, cl_left, cl_id, cl_p, cl_R)
            ie += 1
        # ---------------- store epoch k1 ----------------
        if k1 % check_every == 0 or k1 == S:
            if _cov_bad(P, NB):
                return -(k1 + 1)
        _store(
            k1,
            P,
            p,
            v,
            R,
            ba,
            bg,
            opt,
            mis,
            dev,
            gs,
            xr,
            rs0,
            rs1,
            i_s,
            i_mu,
            i_c,
            i_db,
            i_dev,
            i_gs,
            out_p,
            out_v,
            out_R,
            out_ba,
            out_bg,
            out_P9,
            out_opt,
            out_rs,
        )
        if smooth:
            _store_history(k1, P, opt, mis, dev, gs, xr, rs0, rs1, i_s, i_mu, i_c, i_db, i_dev, i_gs, h_Pp, h_xo)
    return 0


@_piece
def _solve_t(A, B):
    """``solve(A, B).T`` by Gaussian elimination with partial pivoting (LAPACK's ``gesv`` method, as loops)."""
    n = A.shape[0]
    q = B.shape[1]
    LU = A.copy()
    X = B.copy()
    for c in range(n):
        piv = c
        big = abs(LU[c, c])
        for i in range(c + 1, n):
            if abs(LU[i, c]) > big:
                big = abs(LU[i, c])
                piv = i
        if piv != c:
            for j in range(n):
                t = LU[c, j]
                LU[c, j] = LU[piv, j]
                LU[piv, j] = t
            for j in range(q):
                t = X[c, j]
                X[c, j] = X[piv, j]
                X[piv, j] = t
        for i in range(c + 1, n):
            f = LU[i, c] / LU[c, c]
            if f != 0.0:
                for j in range(c + 1, n):
                    LU[i, j] -= f * LU[c, j]
                for j in range(q):
                    X[i, j] -= f * X[c, j]
    out = np.empty((q, n))
    for i in range(n - 1, -1, -1):
        for j in range(q):
            s = X[i, j]
            for k in range(i + 1, n):
                s -= LU[i, k] * out[j, k]
            out[j, i] = s / LU[i, i]
    return out


@_piece
def _log(M):
    """Rotation vector of a rotation matrix (small and moderate angles; the smoother's corrections are small)."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    th = math.acos(c)
    out = np.empty(3)
    out[0] = M[2, 1] - M[1, 2]
    out[1] = M[0, 2] - M[2, 0]
    out[2] = M[1, 0] - M[0, 1]
    f = 0.5 if th < 1e-6 else th / (2.0 * math.sin(th))
    for i in range(3):
        out[i] *= f
    return out


@njit(cache=True, no_cfunc_wrapper=True)
def rts_loop(xs, Rs, es, extra, P_post, P_prior, Phi, x_prior, R_prior, Ps):
    """Backward RTS pass in place over ``xs`` (S+1, 12), ``Rs``, ``es`` and ``Ps`` (see auvnav.fusion.smoother)."""
    S = Phi.shape[0]
    n = P_post.shape[1]
    for k in range(S - 1, -1, -1):
        Pm = P_prior[k + 1]
        # C = P_post Phi^T Pm^-1 (Pm symmetric): C^T = solve(Pm, Phi P_post)
        C = _solve_t(Pm, _mm(Phi[k], P_post[k]))
        _apply_dx(xs, Rs, es, k, _mv(C, _prior_diff(xs, Rs, es, extra, x_prior, R_prior, k + 1, n)))
        D = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                D[i, j] = Ps[k + 1, i, j] - Pm[i, j]
        CDC = _mmt(_mm(C, D), C)
        for i in range(n):
            for j in range(n):
                Ps[k, i, j] = 0.5 * ((P_post[k, i, j] + CDC[i, j]) + (P_post[k, j, i] + CDC[j, i]))


# ---------------- the clone-aware backward pass (see auvnav.fusion.smoother) ----------------
# A clone is kept as three numbers, the errors of x, y and yaw at its epoch (``T x``: the relative-motion model
# reads nothing else of it; z, roll and pitch of a clone are in no measurement, so leaving them out is exact). The
# forward reconstruction holds, for the clones alive at the end of epoch k, the regression on the base state
#     c | x_k, Z_k  ~  N(ch_k + M_k (x_k [-] x+_k), Sig_k)
# (M_k: 3 m x n; Sig_k: 3 m x 3 m; ch_k: the filter's clone estimates, errors from the base state at creation).


@_piece
def _rts_gain(Pp, Phi, Pm):
    """Base RTS gain ``C = P+ Phi^T (P-)^-1`` and the covariance of ``x_k`` given ``x_k+1``, ``P+ - C Phi P+``."""
    PhiP = _mm(Phi, Pp)
    C = _solve_t(Pm, PhiP)
    CP = _mm(C, PhiP)
    n = Pp.shape[0]
    Lb = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Lb[i, j] = 0.5 * ((Pp[i, j] - CP[i, j]) + (Pp[j, i] - CP[j, i]))
    return C, Lb


@_piece
def _prior_diff(xs, Rs, es, extra, x_prior, R_prior, k1, n):
    """``x_k1 [-] x-_k1``: the state of epoch ``k1`` (``xs``, ``Rs``, ``es``) less its prediction (left error)."""
    diff = np.zeros(n)
    for i in range(6):
        diff[i] = xs[k1, i] - x_prior[k1, i]
    lg = _log(_mmt(Rs[k1], R_prior[k1]))
    for i in range(3):
        diff[6 + i] = lg[i]
    for i in range(6):
        diff[9 + i] = xs[k1, 6 + i] - x_prior[k1, 6 + i]
    for i in range(n - 15):
        diff[15 + i] = es[k1, i] - extra[k1 - 1, i]
    return diff


@_piece
def _apply_dx(xs, Rs, es, k, dx):
    """Add the error ``dx`` to the state of epoch ``k`` (attitude on the left)."""
    n = dx.shape[0]
    phi = np.empty(3)
    for i in range(6):
        xs[k, i] += dx[i]
    for i in range(3):
        phi[i] = dx[6 + i]
    _copy_mat(Rs, k, _mm(_exp(phi), Rs[k]), np.int64(3), np.int64(3))
    for i in range(6):
        xs[k, 6 + i] += dx[9 + i]
    for i in range(n - 15):
        es[k, i] += dx[15 + i]


@_piece
def _chol_psd(S):
    """Cholesky factor of a positive semi-definite ``S``; a pivot under 1e-12 of its diagonal entry (a direction that
    earlier ones determine exactly, e.g. a clone just taken) gets a zero column. Returns ``(L, rank-ok flags)``."""
    m = S.shape[0]
    L = np.zeros((m, m))
    ok = np.zeros(m, np.bool_)
    for i in range(m):
        for j in range(i + 1):
            if j < i and not ok[j]:
                continue
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s > 1e-12 * S[i, i] and s > 0.0:
                    L[i, i] = math.sqrt(s)
                    ok[i] = True
            else:
                L[i, j] = s / L[j, j]
    return L, ok


@_piece
def _chol_solve(L, ok, B):
    """``X`` with ``L L^T X = B`` (``B`` m x q); the components of zero pivots are 0 (see :func:`_chol_psd`)."""
    m = L.shape[0]
    q = B.shape[1]
    X = np.zeros((m, q))
    for c in range(q):
        for i in range(m):
            if ok[i]:
                s = B[i, c]
                for k in range(i):
                    s -= L[i, k] * X[k, c]
                X[i, c] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            if ok[i]:
                s = X[i, c]
                for k in range(i + 1, m):
                    s -= L[k, i] * X[k, c]
                X[i, c] = s / L[i, i]
    return X


@_piece
def _sym_add_abt(Sig, A, B, sign):
    """``Sig + sign A B^T``, symmetrised (``A``, ``B`` m x n)."""
    m = Sig.shape[0]
    ABt = _mmt(A, B)
    out = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            out[i, j] = Sig[i, j] + sign * 0.5 * (ABt[i, j] + ABt[j, i])
    return out


@_piece
def _rel_update(M, Sig, g, i0, Hx, Hc, rr, Rm):
    """Condition the clones on one relative motion given the base state, in place (``M``, ``Sig``, ``g``).

    ``Hx`` (3, NB) and ``Hc`` (3, 3) are its Jacobians on the base state and on the clone's x, y and yaw at rows
    ``i0``, ``rr`` its residual at the linearisation point (``auvnav.fusion.smoother.relative_blocks``). Given
    ``x``, ``z - Hx x = Hc c + v``: a 3-row Kalman update of the clones' conditional (``Sig``) and of its dependence
    on ``x`` (``M -= K (Hx + Hc M_i)``); ``g`` is the clones' conditional mean at the prediction.
    """
    n3 = M.shape[0]
    NB = M.shape[1]
    U = np.zeros((n3, 3))
    for r in range(n3):
        for a in range(3):
            s = 0.0
            for b in range(3):
                s += Sig[r, i0 + b] * Hc[a, b]
            U[r, a] = s
    Sm = np.empty((3, 3))
    for a in range(3):
        for c in range(3):
            s = Rm[a, c]
            for b in range(3):
                s += Hc[a, b] * U[i0 + b, c]
            Sm[a, c] = s
    for a in range(3):
        for c in range(a + 1, 3):
            h = 0.5 * (Sm[a, c] + Sm[c, a])
            Sm[a, c] = h
            Sm[c, a] = h
    L, ok = _chol_small(Sm)
    if not ok:
        return False
    # K = U Sm^-1, row by row from the Cholesky factor
    K = np.empty((n3, 3))
    for r in range(n3):
        for i in range(3):
            s = U[r, i]
            for k in range(i):
                s -= L[i, k] * K[r, k]
            K[r, i] = s / L[i, i]
        for i in range(2, -1, -1):
            s = K[r, i]
            for k in range(i + 1, 3):
                s -= L[k, i] * K[r, k]
            K[r, i] = s / L[i, i]
    r0 = np.empty(3)
    for a in range(3):
        s = rr[a]
        for b in range(3):
            s -= Hc[a, b] * g[i0 + b]
        r0[a] = s
    HM = np.empty((3, NB))
    for a in range(3):
        for col in range(NB):
            s = Hx[a, col]
            for b in range(3):
                s += Hc[a, b] * M[i0 + b, col]
            HM[a, col] = s
    for r in range(n3):
        for a in range(3):
            g[r] += K[r, a] * r0[a]
        for col in range(NB):
            s = 0.0
            for a in range(3):
                s += K[r, a] * HM[a, col]
            M[r, col] -= s
    for r in range(n3):
        for c in range(r, n3):
            s = 0.0
            for a in range(3):
                s += K[r, a] * U[c, a]
            s2 = 0.0
            for a in range(3):
                s2 += K[c, a] * U[r, a]
            v = 0.5 * ((Sig[r, c] - s) + (Sig[c, r] - s2))
            Sig[r, c] = v
            Sig[c, r] = v
    return True


# ---- the clone-aware passes' block helpers: each loop nest that the two passes repeat is one compiled call ----
# (numba types, lowers and optimises every loop nest written inline again, about 60 ms of compile each; a call to a
# compiled helper costs a few ms). The copies are exact; the arithmetic ones sum in the order the loops did.


@_piece
def _unflat(buf, o, n, m):
    """The (n, m) array stored row by row in ``buf`` from ``o``."""
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            out[i, j] = buf[o + i * m + j]
    return out


@_piece
def _flat(buf, o, A):
    """Store ``A`` row by row in ``buf`` from ``o``."""
    m = A.shape[1]
    for i in range(A.shape[0]):
        for j in range(m):
            buf[o + i * m + j] = A[i, j]


@_piece
def _put1(dst, o, src):
    """``dst[o:o + src.size] = src``."""
    for i in range(src.shape[0]):
        dst[o + i] = src[i]


@_piece
def _slice1(src, o, n):
    """``src[o:o + n]`` as a new array."""
    out = np.empty(n)
    for i in range(n):
        out[i] = src[o + i]
    return out


@_piece
def _head(A, n, m):
    """``A[:n, :m]`` as a new array."""
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            out[i, j] = A[i, j]
    return out


@_piece
def _take(A, ri, ci):
    """``A[ri][:, ci]`` as a new array."""
    out = np.empty((ri.shape[0], ci.shape[0]))
    for i in range(ri.shape[0]):
        for j in range(ci.shape[0]):
            out[i, j] = A[ri[i], ci[j]]
    return out


@_piece
def _take1(x, ix):
    """``x[ix]`` as a new array."""
    out = np.empty(ix.shape[0])
    for i in range(ix.shape[0]):
        out[i] = x[ix[i]]
    return out


@_piece
def _iota(n):
    """``np.arange(n)``."""
    out = np.empty(n, np.int64)
    for i in range(n):
        out[i] = i
    return out


@_piece
def _rows3(pos, a):
    """The rows ``3 p + b`` (b = 0, 1, 2) of the first ``a`` clone positions ``pos``."""
    ix = np.empty(3 * a, np.int64)
    for i in range(a):
        for b in range(3):
            ix[3 * i + b] = 3 * pos[i] + b
    return ix


@_piece
def _transpose(A):
    """``A.T`` as a new (C-contiguous) array."""
    out = np.empty((A.shape[1], A.shape[0]))
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j, i] = A[i, j]
    return out


@_piece
def _add_to(A, B):
    """``A += B`` in place."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] += B[i, j]


@_piece
def _sub_atb(G, A, B):
    """``G -= A.T @ B`` in place, each entry's sum formed first (``A`` m x n, ``B`` m x q)."""
    m = A.shape[0]
    for a in range(G.shape[0]):
        for b in range(G.shape[1]):
            s = 0.0
            for i in range(m):
                s += A[i, a] * B[i, b]
            G[a, b] -= s


@njit(cache=True, no_cfunc_wrapper=True)
def clones_smooth(
    xs,
    Rs,
    es,
    extra,
    P_post,
    P_prior,
    Phi,
    x_prior,
    R_prior,
    Ps,
    cl_drop,
    j0,
    rel_ep,
    rel_cl,
    rel_r,
    rel_Hx,
    rel_Hc,
    rel_R,
    ep_new,
    nd,
    snap,
    off,
    bufM,
    bufc,
    bufS,
    bufF,
    bufJ,
    bufD,
    bufcD,
):
    """The clone-aware RTS pass in place over ``xs``, ``Rs``, ``es``, ``Ps`` (see auvnav.fusion.smoother).

    Forward, it reconstructs the clones' regression on the base state from the filter's stored base history.
    Between relative motions only the base state is measured, which leaves ``c | x`` as it is; propagation turns it
    onto the next epoch through the base state's backward conditional (``x_k = C (x_k+1 - x-_k+1) + w``,
    ``cov w = Lb``): ``M <- M C``, ``Sig <- Sig + M Lb M^T``; a relative motion conditions it (``_rel_update``);
    a clone taken at epoch j enters as ``M = T`` (its rows of x, y and yaw), ``Sig = 0``: the augmentation
    ``[x; T x]`` is exact, no covariance is inverted. It writes each epoch's ``M``, ``ch`` (and the snapshots of
    ``Sig`` before the events of an epoch with relative motions or drops, and at each drop the regression of the
    dropped clones on the base state and the others) to the flat records ``buf*`` (offsets ``off``).

    Backward, the RTS recursion over the base state and the clones alive at each epoch, from the last epoch's
    ``(Sig, alive clones, their number)``. One compiled function for both passes: the helpers they share are linked
    and compiled to machine code once, and there is one Python entry point.
    """
    S = Phi.shape[0]
    NB = P_post.shape[1]
    ncl = cl_drop.shape[0]
    nrel = rel_ep.shape[0]
    zero = np.int64(0)
    act = np.empty(ncl, np.int64)
    na = np.int64(0)
    M = np.zeros((0, NB))
    Sig = np.zeros((0, 0))
    ch = np.zeros(0)
    ir = 0
    for k1 in range(S + 1):
        n3 = 3 * na
        if k1 > 0 and na > 0:
            C, Lb = _rts_gain(P_post[k1 - 1], Phi[k1 - 1], P_prior[k1])
            Sig = _sym_add_abt(Sig, _mm(M, Lb), M, 1.0)
            M = _mm(M, C)
        if snap[k1]:
            _flat(bufS, off[k1, 2], Sig)
        # ---- the relative motions of epoch k1 ----
        while ir < nrel and rel_ep[ir] == k1:
            c = rel_cl[ir]
            slot = -1
            for i in range(na):
                if act[i] == c:
                    slot = i
            if slot >= 0:
                _rel_update(M, Sig, ch, 3 * slot, rel_Hx[ir], rel_Hc[ir], rel_r[ir], rel_R[ir])
            ir += 1
        # ---- the clones' estimates after the epoch's base-state corrections ----
        if k1 > 0 and na > 0:
            Md = _mv(M, _prior_diff(xs, Rs, extra, extra, x_prior, R_prior, k1, NB))
            for i in range(n3):
                ch[i] += Md[i]
        # ---- drops: the regression of the dropped clones on the base state and the others ----
        if nd[k1] > 0:
            dpos = np.empty(nd[k1], np.int64)
            rpos = np.empty(na - nd[k1], np.int64)
            a1 = zero
            a2 = zero
            for i in range(na):
                if cl_drop[act[i]] == k1:
                    dpos[a1] = i
                    a1 += 1
                else:
                    rpos[a2] = i
                    a2 += 1
            d3 = 3 * a1
            r3 = 3 * a2
            ix_d = _rows3(dpos, a1)
            ix_r = _rows3(rpos, a2)
            SRD = _take(Sig, ix_r, ix_d)
            SRR = _take(Sig, ix_r, ix_r)
            L, okv = _chol_psd(SRR)
            Ft = _chol_solve(L, okv, SRD)  # (r3, d3): F^T = SRR^-1 SRD
            _flat(bufF, off[k1, 3], _transpose(Ft))
            oJ = off[k1, 4]
            oD = off[k1, 5]
            for i in range(d3):
                for col in range(NB):
                    s = M[ix_d[i], col]
                    for j in range(r3):
                        s -= Ft[j, i] * M[ix_r[j], col]
                    bufJ[oJ + i * NB + col] = s
                for j in range(d3):
                    s = Sig[ix_d[i], ix_d[j]]
                    for q2 in range(r3):
                        s -= Ft[q2, i] * SRD[q2, j]
                    s2 = Sig[ix_d[j], ix_d[i]]
                    for q2 in range(r3):
                        s2 -= Ft[q2, j] * SRD[q2, i]
                    bufD[oD + i * d3 + j] = 0.5 * (s + s2)
            _put1(bufcD, off[k1, 6], _take1(ch, ix_d))
            for i in range(a2):
                act[i] = act[rpos[i]]
            na = a2
            n3 = r3
            M = _take(M, ix_r, _iota(NB))
            Sig = SRR
            ch = _take1(ch, ix_r)
        # ---- a clone taken at epoch k1: its rows of x, y and yaw of the base state, known exactly ----
        c = ep_new[k1]
        if c >= 0:
            M2 = np.zeros((n3 + 3, NB))
            Sig2 = np.zeros((n3 + 3, n3 + 3))
            ch2 = np.zeros(n3 + 3)
            _copy_block(M2, zero, zero, M)
            _copy_block(Sig2, zero, zero, Sig)
            _put1(ch2, zero, ch)
            M2[n3, 0] = 1.0
            M2[n3 + 1, 1] = 1.0
            for a in range(3):
                M2[n3 + 2, 6 + a] = j0[c, a]
            act[na] = c
            na += 1
            n3 += 3
            M = M2
            Sig = Sig2
            ch = ch2
        _put1(bufc, off[k1, 1], ch)
        _flat(bufM, off[k1, 0], M)
    # ================= backward =================
    n3 = 3 * na
    M = _unflat(bufM, off[S, 0], n3, NB)
    cs = _slice1(bufc, off[S, 1], n3)
    A = P_post[S].copy()
    Pxc = _mmt(A, M)  # cov(x_S, c) = P+ M^T
    Pcc = _sym_add_abt(Sig, M, _mmt(M, A), 1.0)  # M P+ M^T + Sig
    xi = np.zeros(NB)
    for k in range(S - 1, -1, -1):
        k1 = k + 1
        # ---- the clone taken at k1 is the base state's x, y, yaw there: leave it out (it is the last one) ----
        if ep_new[k1] >= 0:
            n3 -= 3
            na -= 1
            Pxc = _head(Pxc, NB, n3)
            Pcc = _head(Pcc, n3, n3)
            Sig = _head(Sig, n3, n3)
            cs = _slice1(cs, zero, n3)
        # ---- the clones dropped at k1 come back by their regression on the base state and the others ----
        if nd[k1] > 0:
            d3 = 3 * nd[k1]
            r3 = n3
            oF = off[k1, 3]
            oJ = off[k1, 4]
            oc = off[k1, 6]
            och = off[k1, 1]
            # the others' estimates at k1 (the first r3 of the epoch's record: a clone taken there is the last)
            cD = np.empty(d3)
            for i in range(d3):
                s = bufcD[oc + i]
                for col in range(NB):
                    s += bufJ[oJ + i * NB + col] * xi[col]
                for j in range(r3):
                    s += bufF[oF + i * r3 + j] * (cs[j] - bufc[och + j])
                cD[i] = s
            # Z = [J F]: cov(D, x) = J Ps + F Pxc^T, cov(D, R) = J Pxc + F Pcc, var D = Z P Z^T + Sig_D|R
            J = _unflat(bufJ, oJ, d3, NB)
            F = _unflat(bufF, oF, d3, r3)
            PsT = Ps[k1].copy()
            PDx = _mm(J, PsT)
            PDR = _mm(J, Pxc)
            if r3 > 0:
                _add_to(PDx, _mmt(F, Pxc))  # F Pxc^T (d3, NB)
                _add_to(PDR, _mm(F, Pcc))
            JPt = _mmt(PDx, J)
            FPt2 = _mmt(PDR, F) if r3 > 0 else np.zeros((d3, d3))
            PDD = _unflat(bufD, off[k1, 5], d3, d3)
            for i in range(d3):
                for j in range(d3):
                    PDD[i, j] += 0.5 * ((JPt[i, j] + FPt2[i, j]) + (JPt[j, i] + FPt2[j, i]))
            # the clones alive before k1's events, in their order: the others and the dropped ones merged
            na2 = na + nd[k1]
            n32 = 3 * na2
            src = np.empty(n32, np.int64)  # index into [others; dropped]
            act2 = np.empty(act.shape[0], np.int64)
            ir2 = 0
            id2 = 0
            q = 0
            for c in range(cl_drop.shape[0]):
                if ir2 < na and act[ir2] == c:
                    for b in range(3):
                        src[3 * q + b] = 3 * ir2 + b
                    act2[q] = c
                    q += 1
                    ir2 += 1
                elif cl_drop[c] == k1:
                    for b in range(3):
                        src[3 * q + b] = r3 + 3 * id2 + b
                    act2[q] = c
                    id2 += 1
                    q += 1
            ecs = np.empty(n32)
            _put1(ecs, zero, cs)
            _put1(ecs, r3, cD)
            ePxc = np.empty((NB, n32))
            _copy_block(ePxc, zero, zero, Pxc)
            _copy_block(ePxc, zero, r3, _transpose(PDx))
            ePcc = np.empty((n32, n32))
            _copy_block(ePcc, zero, zero, Pcc)
            _copy_block(ePcc, r3, zero, PDR)
            _copy_block(ePcc, zero, r3, _transpose(PDR))
            _copy_block(ePcc, r3, r3, PDD)
            cs = _take1(ecs, src)
            Pxc = _take(ePxc, _iota(NB), src)
            Pcc = _take(ePcc, src, src)
            act = act2
            na = na2
            n3 = n32
        # ---- Sig before k1's events: its snapshot where they changed it, else Sig_k1 as it is ----
        if snap[k1]:
            Sig = _unflat(bufS, off[k1, 2], n3, n3)
        # ---- the RTS step over (x_k, c) ----
        d = _prior_diff(xs, Rs, es, extra, x_prior, R_prior, k1, NB)
        C, Lb = _rts_gain(P_post[k], Phi[k], P_prior[k1])
        Psk = np.empty((NB, NB))
        if na == 0:
            dx = _mv(C, d)
            CPC = _mmt(_mm(C, Ps[k1]), C)
            for i in range(NB):
                for j in range(NB):
                    Psk[i, j] = 0.5 * ((Lb[i, j] + CPC[i, j]) + (Lb[j, i] + CPC[j, i]))
        else:
            M = _unflat(bufM, off[k, 0], n3, NB)
            ch = _slice1(bufc, off[k, 1], n3)
            # x_k given x_k+1 and the clones: the clones (c - ch_k = M xi_k + e, cov e = Sig_k) condition the
            # base state's backward conditional (mean C d, cov Lb); cov(c | x_k+1) = Sig_k + M Lb M^T = Sig here
            MLb = _mm(M, Lb)
            L, okv = _chol_psd(Sig)
            Kt = _chol_solve(L, okv, MLb)  # Kc^T (n3, NB)
            MG = _mm(M, C)
            MGd = _mv(MG, d)
            v = np.empty(n3)
            for i in range(n3):
                v[i] = cs[i] - ch[i] - MGd[i]
            dx = _mv(C, d)
            Kv = _mtv(Kt, v)
            for a in range(NB):
                dx[a] += Kv[a]
            # x_k = Gxx d + Kc (c - ch) + w: Gxx = C - Kc M C, cov w = Lb - Kc M Lb
            Gxx = C.copy()
            Lp = Lb.copy()
            _sub_atb(Gxx, Kt, MG)
            _sub_atb(Lp, Kt, MLb)
            Kc = _transpose(Kt)
            W = _mm(Gxx, Pxc)  # Gxx cov(x_k+1, c)
            Y = _mm(Kc, Pcc)
            _add_to(W, Y)
            # W is now cov(x_k, c); var x_k = Gxx Ps Gxx^T + cov(x_k, c) Kc^T + Kc (Gxx cov(x_k+1, c))^T + cov w
            GPG = _mmt(_mm(Gxx, Ps[k1]), Gxx)
            XK = _mm(W, Kt)
            KY = _mmt(Kc, Y)  # Kc Pcc Kc^T
            for a in range(NB):
                for b in range(NB):
                    # Kc (Gxx Pxc)^T = Kc (W - Y)^T = (XK)^T - Kc Y^T
                    Psk[a, b] = GPG[a, b] + XK[a, b] + (XK[b, a] - KY[a, b]) + Lp[a, b]
            for a in range(NB):
                for b in range(a + 1, NB):
                    h = 0.5 * (Psk[a, b] + Psk[b, a])
                    Psk[a, b] = h
                    Psk[b, a] = h
            Pxc = W
            if k >= 1 and not snap[k]:
                Sig = _sym_add_abt(Sig, MLb, M, -1.0)
        _apply_dx(xs, Rs, es, k, dx)
        _copy_mat(Ps, k, Psk, NB, NB)
        xi = dx
