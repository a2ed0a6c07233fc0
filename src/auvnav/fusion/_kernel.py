"""The filter's epoch loop, compiled with numba (propagation, updates, gating, cloning).

:func:`auvnav.fusion.run_filter` prepares every input as flat arrays (preintegrated IMU segments and one
time-ordered event table) and calls :func:`filter_loop` once; the maths is the one documented in
:mod:`auvnav.fusion.filter`; each sensor's measurement model and Jacobian is the compiled one of its module in
:mod:`auvnav.sensors` (``dvl``, ``depth``, ``heading``, ``attitude``, ``position``, ``relative``), called here, so
that every model exists once (tested against central differences there). Compiled once and cached on disk
(``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..sensors._so3 import exp_so3 as _exp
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
    """Joseph-form update; returns (status, nis, dx, P_new)."""
    n = P.shape[0]
    m = r.shape[0]
    PHt = P @ H.T
    S = H @ PHt + Rm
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
    # a C-contiguous right-hand side: the same solve specialisation as the smoother's (one compile, same values)
    K = np.linalg.solve(S, np.ascontiguousarray(PHt.T)).T.copy()
    # Joseph form (I - KH) P (I - KH)^T + K R K^T, evaluated in factors of n x m so that it costs O(n^2 m), not
    # O(n^3) (the state grows with the clones that loop closures keep alive):
    #   (I - KH) P = P - K PHt^T;  (I - KH) P H^T = PHt - K (S - R);  then subtract that times K^T
    AP = P - K @ PHt.T
    APHt = PHt - K @ (S - Rm)
    Pn = AP - APHt @ K.T + K @ Rm @ K.T
    Pn = 0.5 * (Pn + Pn.T)
    return ST_OK, nis, K @ r, Pn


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
    I3 = np.eye(3)
    d = dt[k]
    R0 = R.copy()
    # a scale error acts as the extra bias gs * omega over the segment (omega: its mean measured rate)
    bge = bg + gs * wbar[k] if i_gs >= 0 else bg
    dRb = dR[k] @ _exp(JRg[k] @ bge)
    dvn = R0 @ (dv[k] + Jva[k] @ ba + Jvg[k] @ bge)
    dpn = R0 @ (dp[k] + Jpa[k] @ ba + Jpg[k] @ bge)
    R = R0 @ dRb
    v1 = v + g_n * d + dvn
    p = p + v * d + (0.5 * d * d) * g_n + dpn
    if use_om:
        R = _exp(-om * d) @ R
        vm = v + 0.5 * (g_n * d + dvn)
        v1 = v1 - 2.0 * np.cross(om, vm) * d - 0.5 * np.cross(om, dvn) * d
        p = p - np.cross(om, v) * d * d
    v = v1
    e = math.exp(-d / tau)
    ba = ba * e
    bg = bg * e
    for i in range(3):
        Phi[i, 3 + i] = d
        Phi[9 + i, 9 + i] = e
        Phi[12 + i, 12 + i] = e
    _copy_block(Phi, np.int64(0), np.int64(6), -_skew(dpn))
    _copy_block(Phi, np.int64(0), np.int64(9), R0 @ Jpa[k])
    _copy_block(Phi, np.int64(0), np.int64(12), R0 @ Jpg[k])
    _copy_block(Phi, np.int64(3), np.int64(6), -_skew(dvn))
    _copy_block(Phi, np.int64(3), np.int64(9), R0 @ Jva[k])
    _copy_block(Phi, np.int64(3), np.int64(12), R0 @ Jvg[k])
    _copy_block(Phi, np.int64(6), np.int64(12), R @ JRg[k])
    if i_gs >= 0:
        for a in range(3):
            for i in range(9):
                Phi[i, i_gs + a] = Phi[i, 12 + a] * wbar[k, a]
    if use_om:
        Ox = _skew(om)
        _copy_block(Phi, np.int64(3), np.int64(3), I3 - 2.0 * Ox * d)
        _copy_block(Phi, np.int64(6), np.int64(6), I3 - Ox * d)
    Q = Q1 * d + Q2 * (d * d) + Q3 * (d * d * d) + Qb * (1.0 - e * e)
    if gapseg[k]:
        Q = Q + Qg1 * d + Qg2 * (d * d) + Qg3 * (d * d * d)
    n = P.shape[0]
    if n == NB:
        P = Phi @ P @ Phi.T + Q
    else:
        Pxx = Phi @ np.ascontiguousarray(P[:NB, :NB]) @ Phi.T + Q
        Pxc = Phi @ np.ascontiguousarray(P[:NB, NB:])
        _copy_block(P, np.int64(0), np.int64(0), Pxx)
        _copy_block(P, np.int64(0), NB, Pxc)
        for i in range(NB):
            for j in range(n - NB):
                P[NB + j, i] = Pxc[i, j]
    return P, p, v, R, ba, bg


@_piece
def _ev_dvl(P, z, valid, w_b, gyro_k, v, R, r_bd, R_bd, dvl_s, sig0, sigk, i_s, i_mu, i_gs):
    """DVL measurement block (the valid beams of ``z``): ``(H, r, Rm, m)``, ``m`` the number of rows."""
    n = P.shape[0]
    h, Hv, Ha, Hbg, u, Hmu = dvl_model(v, R, w_b, r_bd, R_bd, dvl_s)
    speed = math.sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2])
    sig = sig0 + sigk * speed
    m = 0
    for a in range(3):
        if valid[a]:
            m += 1
    H = np.zeros((m, n))
    rr = np.empty(m)
    row = 0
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
    return H, rr, np.eye(m) * (sig * sig), m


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
    return H, rr, np.eye(1) * (sig * sig), 1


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
    return H, rr, np.eye(1) * (sg * sg), 1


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
    return H, rr, np.eye(2) * (sig * sig), 2


@_piece
def _ev_zupt(P, v, sig):
    """Zero-velocity measurement block: ``(H, r, Rm, 3)``."""
    n = P.shape[0]
    H = np.zeros((3, n))
    for a in range(3):
        H[a, 3 + a] = 1.0
    return H, -v, np.eye(3) * (sig * sig), 3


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
    return H, rr, np.ascontiguousarray(cov[:m, :m]), m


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
    rr = delta - hr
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
    p = p + dx[0:3]
    v = v + dx[3:6]
    R = _exp(dx[6:9].copy()) @ R
    ba = ba + dx[9:12]
    bg = bg + dx[12:15]
    if i_s >= 0:
        opt[0] += dx[i_s]
    if i_mu >= 0:
        R_bd = R_bd @ _exp(dx[i_mu : i_mu + 3].copy())
        mis = mis + dx[i_mu : i_mu + 3]
    if i_c >= 0:
        opt[1] += dx[i_c]
    if i_db >= 0:
        opt[2] += dx[i_db]
    if i_dev >= 0:
        dev += dx[i_dev : i_dev + 4]
    if i_gs >= 0:
        gs += dx[i_gs : i_gs + 3]
    for q in range(rs0, rs1):
        xr[q] += dx[q]
    for q in range(nc):
        o = NB + 6 * q
        for a in range(3):
            cl_p[q, a] = cl_p[q, a] + dx[o + a]
        _copy_mat(cl_R, q, _exp(dx[o + 3 : o + 6].copy()) @ cl_R[q], np.int64(3), np.int64(3))
    return p, v, R, ba, bg, R_bd, mis


@_piece
def _cov_bad(P, NB):
    """Whether the covariance stopped being positive definite (base block) or semi-definite (with clones)."""
    for a in range(P.shape[0]):
        if not (P[a, a] > 0.0) or not np.isfinite(P[a, a]):
            return True
    # the base block must be positive definite; with clones the whole matrix is only semi-definite
    # right after a clone is taken (an exact copy), so it is checked for negative eigenvalues only
    w = np.linalg.eigvalsh(np.ascontiguousarray(P[:NB, :NB]))
    if w[0] <= 0.0:
        return True
    if P.shape[0] > NB:
        w = np.linalg.eigvalsh(P)
        if w[0] < -1e-9 * w[-1]:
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
    consec = np.zeros(N_EV + rel_src.max() + 1, np.int64)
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
                w_b = gyro[k1] - bg
                if i_gs >= 0:
                    w_b = w_b - gs * gyro[k1]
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
                        last_rd = math.sqrt(np.sum(rr * rr))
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
def _log(M):
    """Rotation vector of a rotation matrix (small and moderate angles; the smoother's corrections are small)."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    th = math.acos(c)
    out = np.empty(3)
    out[0] = M[2, 1] - M[1, 2]
    out[1] = M[0, 2] - M[2, 0]
    out[2] = M[1, 0] - M[0, 1]
    if th < 1e-6:
        return 0.5 * out
    return out * (th / (2.0 * math.sin(th)))


@njit(cache=True, no_cfunc_wrapper=True)
def rts_loop(xs, Rs, es, extra, P_post, P_prior, Phi, x_prior, R_prior, Ps):
    """Backward RTS pass in place over ``xs`` (S+1, 12), ``Rs``, ``es`` and ``Ps`` (see auvnav.fusion.smoother)."""
    S = Phi.shape[0]
    n = P_post.shape[1]
    diff = np.zeros(n)
    for k in range(S - 1, -1, -1):
        Pm = np.ascontiguousarray(P_prior[k + 1])
        C = np.linalg.solve(Pm, Phi[k] @ P_post[k]).T.copy()
        for i in range(6):
            diff[i] = xs[k + 1, i] - x_prior[k + 1, i]
        lg = _log(Rs[k + 1] @ R_prior[k + 1].T)
        for i in range(3):
            diff[6 + i] = lg[i]
        for i in range(6):
            diff[9 + i] = xs[k + 1, 6 + i] - x_prior[k + 1, 6 + i]
        for i in range(n - 15):
            diff[15 + i] = es[k + 1, i] - extra[k, i]
        dx = C @ diff
        for i in range(6):
            xs[k, i] += dx[i]
        _copy_mat(Rs, k, _exp(dx[6:9].copy()) @ Rs[k], np.int64(3), np.int64(3))
        for i in range(6):
            xs[k, 6 + i] += dx[9 + i]
        for i in range(n - 15):
            es[k, i] += dx[15 + i]
        Pk = P_post[k] + C @ (Ps[k + 1] - Pm) @ C.T
        _copy_mat(Ps, k, 0.5 * (Pk + Pk.T), n, n)
