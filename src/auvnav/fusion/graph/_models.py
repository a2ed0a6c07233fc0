"""Compiled residuals and analytic Jacobians of the graph's custom factors (numba, ``cache=True``).

Every residual is written on the GTSAM variables of a keyframe: the pose ``X = (R_nb, p_n)`` perturbed on the
right (``R Exp(dtheta)``, ``p + R dt``: the tangent ``[dtheta, dt]`` in body axes, GTSAM's Pose3 chart), the
velocity ``v_n`` (additive) and the IMU bias ``[b_a, b_g]`` (additive, subtracted from the outputs). A measurement
at time ``t`` inside the keyframe interval is predicted from the keyframe with the IMU increments from the keyframe
to ``t`` (``dR``, ``dv``, ``dp`` in the keyframe body axes, ``tau = t - t_k``)::

    R_t = R_k dR,   v_t = v_k + g tau + R_k (dv + J_va b_a),   p_t = p_k + v_k tau + g tau^2 / 2 + R_k (dp + J_pa b_a)

The measurement and its Jacobians at the predicted state come from the compiled models of
:mod:`auvnav.sensors` (``dvl_model``, ``depth_model``, ``compass_model``, ``roll_pitch_model``,
``position_model``, ``relative_motion_model``: one copy each, shared with the filter kernel), on the filter's
error state there (``p + dp``, ``v + dv``, ``Exp(phi) R``, gyro bias subtracted). The chain rule to the keyframe
variables, with
``phi = R_k dtheta`` (``R_k Exp(dtheta) = Exp(R_k dtheta) R_k``) and the increments held fixed::

    d p_t = R_k dt - R_k [dp + J_pa b_a]x dtheta + tau dv_k + R_k J_pa db_a
    d v_t = -R_k [dv + J_va b_a]x dtheta + dv_k + R_k J_va db_a,      phi_t = R_k dtheta

(:func:`_row` for one scalar row, :func:`_chain` for a block); the rate the DVL lever arm sees is the gyro at the
sample less the keyframe's gyro bias, so the model's ``H_bg`` is the bias column. The DVL scale ``s`` is additive
and the misalignment variable ``mu`` enters as ``R_bd Exp(mu)``, so the model's ``H_mu`` (a right perturbation of
the mounting) is multiplied by the right Jacobian ``J_r(mu)``.
Residuals are ``(h(x) - z) / sigma`` (whitened); a per-sample robust kernel
replaces a block ``e`` of norm ``s`` by ``e / s sqrt(2 rho(s))`` with the exact Jacobian of that map, so the
squared norm of the returned residual is twice the robust cost and Gauss-Newton minimises it directly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...sensors._so3 import exp_so3
from ...sensors.attitude import roll_pitch_model
from ...sensors.depth import depth_model
from ...sensors.dvl import dvl_model
from ...sensors.heading import compass_model
from ...sensors.position import position_model
from ...sensors.relative import relative_motion_model
from .._kernel import _skew, _wrap  # the filter's own compiled helpers (one copy of each)

__all__ = [
    "KERNEL_CAUCHY",
    "KERNEL_HUBER",
    "KERNEL_NONE",
    "aiding_eval",
    "altimeter_eval",
    "kernel_weight",
    "point_depth_eval",
    "position_eval",
    "relative_eval",
]

KERNEL_NONE, KERNEL_HUBER, KERNEL_CAUCHY = 0, 1, 2
BLOCK_DVL, BLOCK_DEPTH, BLOCK_HEADING, BLOCK_ATT = 0, 1, 2, 3


@njit(cache=True)
def _rho(s, kind, k):
    """Robust cost rho(s) and its derivative at the whitened norm s."""
    if kind == KERNEL_HUBER and s > k:
        return k * s - 0.5 * k * k, k
    if kind == KERNEL_CAUCHY:
        q = 1.0 + (s / k) ** 2
        return 0.5 * k * k * math.log(q), s / q
    return 0.5 * s * s, s


@njit(cache=True)
def kernel_weight(s, kind, k):
    """Iteratively-reweighted-least-squares weight ``rho'(s) / s`` (1 for a quadratic cost)."""
    if s <= 0.0:
        return 1.0
    _, d = _rho(s, kind, k)
    return d / s


@njit(cache=True)
def _robustify(r, J, a, b, kind, k):
    """Apply the kernel to rows a:b of the whitened residual r and the Jacobian rows J[a:b] in place."""
    if kind == KERNEL_NONE:
        return
    s = 0.0
    for i in range(a, b):
        s += r[i] * r[i]
    s = math.sqrt(s)
    if s < 1e-12:
        return
    rho, d = _rho(s, kind, k)
    if kind == KERNEL_HUBER and s <= k:
        return
    q = math.sqrt(2.0 * rho)
    c1 = q / s
    c2 = d / q
    m = b - a
    u = r[a:b] / s
    M = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            M[i, j] = (c2 - c1) * u[i] * u[j]
        M[i, i] += c1
    J[a:b] = M @ np.ascontiguousarray(J[a:b])
    for i in range(a, b):
        r[i] = u[i - a] * q


@njit(cache=True)
def _chain(Rk, tau, dpp, dvp, Hp, Hv, Hphi, Jva, Jpa, out, row):
    """Chain n-frame Jacobians (H_p, H_v, H_phi; m x 3) of a sample predicted from keyframe k into
    out[row:row+m, 0:15] = [d/dtheta, d/dt, d/dv, d/db_a, (d/db_g added by the caller)]."""
    A = -Rk @ _skew(dpp)
    B = -Rk @ _skew(dvp)
    m = Hp.shape[0]
    Jth = Hp @ A + Hv @ B + Hphi @ Rk
    Jt = Hp @ Rk
    Jv = Hp * tau + Hv
    Jba = Hp @ (Rk @ Jpa) + Hv @ (Rk @ Jva)
    for i in range(m):
        for j in range(3):
            out[row + i, j] = Jth[i, j]
            out[row + i, 3 + j] = Jt[i, j]
            out[row + i, 6 + j] = Jv[i, j]
            out[row + i, 9 + j] = Jba[i, j]


@njit(cache=True, inline="always")
def _mv(A, x, out):
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(cache=True, inline="always")
def _mtv(A, x, out):
    for i in range(3):
        out[i] = A[0, i] * x[0] + A[1, i] * x[1] + A[2, i] * x[2]


@njit(cache=True, inline="always")
def _mm(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _row(J, row, Rk, tau, dpp, dvp, Jpa, Jva, hp, hv, hphi, w):
    """Row ``row`` of the keyframe Jacobian (columns 0:12) of a scalar with n-frame gradients hp, hv, hphi."""
    up = np.empty(3)
    uv = np.empty(3)
    uf = np.empty(3)
    _mtv(Rk, hp, up)
    _mtv(Rk, hv, uv)
    _mtv(Rk, hphi, uf)
    J[row, 0] = (dpp[1] * up[2] - dpp[2] * up[1] + dvp[1] * uv[2] - dvp[2] * uv[1] + uf[0]) * w
    J[row, 1] = (dpp[2] * up[0] - dpp[0] * up[2] + dvp[2] * uv[0] - dvp[0] * uv[2] + uf[1]) * w
    J[row, 2] = (dpp[0] * up[1] - dpp[1] * up[0] + dvp[0] * uv[1] - dvp[1] * uv[0] + uf[2]) * w
    for c in range(3):
        J[row, 3 + c] = up[c] * w
        J[row, 6 + c] = (tau * hp[c] + hv[c]) * w
        J[row, 9 + c] = (Jpa[0, c] * up[0] + Jpa[1, c] * up[1] + Jpa[2, c] * up[2]
                         + Jva[0, c] * uv[0] + Jva[1, c] * uv[1] + Jva[2, c] * uv[2]) * w  # fmt: skip


@njit(cache=True)
def _right_jacobian(phi):
    """Right Jacobian of SO(3) at ``phi``: ``Exp(phi + d) = Exp(phi) Exp(Jr(phi) d)`` to first order."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    K = _skew(phi)
    if th2 < 1e-12:
        return np.eye(3) - 0.5 * K + (K @ K) / 6.0
    th = math.sqrt(th2)
    return np.eye(3) - ((1.0 - math.cos(th)) / th2) * K + ((th - math.sin(th)) / (th2 * th)) * (K @ K)


@njit(cache=True)
def aiding_eval(
    Rk,
    pk,
    vk,
    ba,
    bg,
    dev,
    dbias,
    dvl_cal,
    g,
    kind,
    kk,
    # DVL samples a0:a1
    v_tau,
    v_dR,
    v_dv,
    v_Jva,
    v_w,
    v_z,
    v_valid,
    v_sig,
    r_bd,
    R_bd,
    a0,
    a1,
    # depth samples d0:d1
    d_tau,
    d_dR,
    d_dp,
    d_Jpa,
    d_z,
    d_sig,
    r_dep,
    d0,
    d1,
    # heading samples h0:h1
    h_dR,
    h_z,
    h_sig,
    h0,
    h1,
    # roll/pitch samples q0:q1
    q_dR,
    q_z,
    q_sig,
    q0,
    q1,
    m,
):
    """Stacked whitened residual (m,) of the aiding samples of one keyframe and its Jacobian (m, 26).

    Each sample's prediction and its Jacobians on the error state of :mod:`auvnav.sensors` come from the
    compiled models there (:func:`~auvnav.sensors.dvl_model`, :func:`~auvnav.sensors.depth_model`,
    :func:`~auvnav.sensors.compass_model`, :func:`~auvnav.sensors.roll_pitch_model`) at the state predicted
    from the keyframe; :func:`_row` chains them to the keyframe variables (module docstring). ``dvl_cal`` is
    ``(s, mu)``: the DVL scale-factor error and the mounting misalignment (``R_bd Exp(mu)``; zeros when not
    estimated).

    Jacobian columns: pose (6: dtheta, dt), velocity (3), bias (6: b_a, b_g), compass deviation (4: B, C, D, E),
    depth bias (1), DVL scale (1), DVL misalignment (3), then 2 unused. Also returns each sample's block (type,
    first row, rows) and its whitened norm before the kernel.
    """
    r = np.zeros(m)
    J = np.zeros((m, 26))
    nb = (a1 - a0) + (d1 - d0) + (h1 - h0) + (q1 - q0)
    blk = np.zeros((nb, 3), np.int64)
    bnorm = np.zeros(nb)
    row = 0
    ib = 0
    z3 = np.zeros(3)
    Z33 = np.zeros((3, 3))
    Rt = np.empty((3, 3))
    dvp = np.empty(3)
    dpp = np.empty(3)
    t3 = np.empty(3)
    vt = np.empty(3)
    pt = np.empty(3)
    om = np.empty(3)
    if a1 > a0:
        mu = np.ascontiguousarray(dvl_cal[1:4])
        R_bd_est = R_bd @ exp_so3(mu)  # the mounting with the estimated misalignment
        Jr = _right_jacobian(mu)  # the variable mu is additive: chain d/d(right perturbation) through Jr(mu)
        cal_mu = mu[0] != 0.0 or mu[1] != 0.0 or mu[2] != 0.0
    else:
        cal_mu = False
        R_bd_est = R_bd.copy()
        Jr = Z33
    for j in range(a0, a1):
        tau = v_tau[j]
        _mm(Rk, v_dR[j], Rt)
        _mv(v_Jva[j], ba, t3)
        for c in range(3):
            dvp[c] = v_dv[j, c] + t3[c]
        _mv(Rk, dvp, t3)
        for c in range(3):
            vt[c] = vk[c] + g[c] * tau + t3[c]
            om[c] = v_w[j, c] - bg[c]
        hd, Hv, Hva, Hbg, Hs, Hmu0 = dvl_model(vt, Rt, om, r_bd, R_bd_est, dvl_cal[0])
        Hmu = Hmu0 @ Jr if cal_mu else Hmu0
        # the sample's noise, a constant of the factor (so the Jacobian is exact): smoother.dvl_sample_sigma
        sig = v_sig[j]
        nv = 0
        for a in range(3):
            if not v_valid[j, a]:
                continue
            rr = row + nv
            _row(J, rr, Rk, tau, z3, dvp, Z33, v_Jva[j], z3, Hv[a], Hva[a], 1.0 / sig)
            for c in range(3):
                J[rr, 12 + c] = Hbg[a, c] / sig  # the rate at the sample is the keyframe's gyro bias removed
                J[rr, 21 + c] = Hmu[a, c] / sig
            J[rr, 20] = Hs[a] / sig
            r[rr] = (hd[a] - v_z[j, a]) / sig
            nv += 1
        s = 0.0
        for i in range(nv):
            s += r[row + i] ** 2
        blk[ib, 0] = BLOCK_DVL
        blk[ib, 1] = row
        blk[ib, 2] = nv
        bnorm[ib] = math.sqrt(s)
        _robustify(r, J, row, row + nv, kind, kk[0])
        row += nv
        ib += 1
    for j in range(d0, d1):
        tau = d_tau[j]
        _mm(Rk, d_dR[j], Rt)
        _mv(d_Jpa[j], ba, t3)
        for c in range(3):
            dpp[c] = d_dp[j, c] + t3[c]
        _mv(Rk, dpp, t3)
        for c in range(3):
            pt[c] = pk[c] + vk[c] * tau + 0.5 * g[c] * tau * tau + t3[c]
        hz, Hp, Hza = depth_model(pt, Rt, r_dep)
        _row(J, row, Rk, tau, dpp, z3, d_Jpa[j], Z33, Hp, z3, Hza, 1.0 / d_sig)
        J[row, 19] = 1.0 / d_sig
        r[row] = (hz + dbias[0] - d_z[j]) / d_sig
        blk[ib, 0] = BLOCK_DEPTH
        blk[ib, 1] = row
        blk[ib, 2] = 1
        bnorm[ib] = abs(r[row])
        _robustify(r, J, row, row + 1, kind, kk[1])
        row += 1
        ib += 1
    for j in range(h0, h1):
        _mm(Rk, h_dR[j], Rt)
        # no compass offset state in the graph (module docstring of .smoother): offset 0
        hh, Hha, Hd = compass_model(Rt, 0.0, dev)
        _row(J, row, Rk, 0.0, z3, z3, Z33, Z33, z3, z3, Hha, 1.0 / h_sig)
        for c in range(4):
            J[row, 15 + c] = Hd[c] / h_sig
        r[row] = _wrap(hh - h_z[j]) / h_sig
        blk[ib, 0] = BLOCK_HEADING
        blk[ib, 1] = row
        blk[ib, 2] = 1
        bnorm[ib] = abs(r[row])
        _robustify(r, J, row, row + 1, kind, kk[2])
        row += 1
        ib += 1
    for j in range(q0, q1):
        _mm(Rk, q_dR[j], Rt)
        zq, Hq = roll_pitch_model(Rt)
        for i in range(2):
            _row(J, row + i, Rk, 0.0, z3, z3, Z33, Z33, z3, z3, Hq[i], 1.0 / q_sig)
            r[row + i] = _wrap(zq[i] - q_z[j, i]) / q_sig
        blk[ib, 0] = BLOCK_ATT
        blk[ib, 1] = row
        blk[ib, 2] = 2
        bnorm[ib] = math.sqrt(r[row] ** 2 + r[row + 1] ** 2)
        _robustify(r, J, row, row + 2, kind, kk[3])
        row += 2
        ib += 1
    return r, J, blk, bnorm


@njit(cache=True)
def _predict(Rk, pk, vk, g, tau, dR, dpp):
    """State at ``t_k + tau`` from the keyframe (``dpp``: the position increment with the accelerometer bias)."""
    Rt = Rk @ dR
    pt = pk + vk * tau + 0.5 * g * tau * tau + Rk @ dpp
    return Rt, pt


@njit(cache=True)
def relative_eval(
    Ra, pa, va, ba_a, Rb, pb, vb, ba_b, scale, g, tau_a, dR_a, dp_a, Jpa_a, tau_b, dR_b, dp_b, Jpa_b, z, rp, G_rp
):
    """Planar relative motion between two predicted states (level heading frame at the start), not whitened.

    ``h = ((1 + s) Rz(yaw0)^T (p1 - p0)[:2], yaw1 - yaw0)`` from
    :func:`auvnav.sensors.relative.relative_motion_model` at the two states predicted from their keyframes,
    chained to the keyframe variables by :func:`_chain` (module docstring), the accelerometer bias of each
    keyframe included (``p_t = p_k + v_k tau + g tau^2 / 2 + R_k (dp + J_pa b_a)``). A row that carries its roll/pitch
    terms (``G_rp = d delta / d rp_assumed`` not all zero; :class:`~auvnav.types.RelativeMotions`) is
    conditioned on the graph's own roll and pitch ``q(R)`` at both times::

        r = h + G_rp (rp - [q(R0), q(R1)]) - z

    whose covariance is the row's ``cov_given_rp``: the assumed attitude's error ``rp - q`` is then a function
    of the states (and of the AHRS data the assumption came from), so two rows that share a frame no longer
    count that frame's AHRS error twice as independent (:mod:`.smoother`). ``q`` and its Jacobian on the
    attitude error are :func:`auvnav.sensors.attitude.roll_pitch_model`'s.

    Returns the residual ``r`` (3,) (yaw wrapped) and the Jacobians on (pose a (3, 6), velocity a (3, 3), bias a
    (3, 6: accelerometer, then gyro, zero), pose b, velocity b, bias b, scale (3, 1)).
    """
    dpp_a = dp_a + Jpa_a @ ba_a
    dpp_b = dp_b + Jpa_b @ ba_b
    R0, p0 = _predict(Ra, pa, va, g, tau_a, dR_a, dpp_a)
    R1, p1 = _predict(Rb, pb, vb, g, tau_b, dR_b, dpp_b)
    h, H0p, H0a, H1p, H1a = relative_motion_model(p0, R0, p1, R1)
    k = 1.0 + scale
    r = np.empty(3)
    r[0] = k * h[0] - z[0]
    r[1] = k * h[1] - z[1]
    r[2] = h[2] - z[2]
    for i in range(2):
        for c in range(3):
            H0p[i, c] *= k
            H0a[i, c] *= k
            H1p[i, c] *= k
            H1a[i, c] *= k
    conditioned = False
    for i in range(3):
        for c in range(4):
            if G_rp[i, c] != 0.0:
                conditioned = True
    if conditioned:
        q0, Q0 = roll_pitch_model(R0)
        q1, Q1 = roll_pitch_model(R1)
        e = np.empty(4)
        for c in range(2):
            e[c] = _wrap(rp[c] - q0[c])
            e[2 + c] = _wrap(rp[2 + c] - q1[c])
        for i in range(3):
            for c in range(4):
                r[i] += G_rp[i, c] * e[c]
            for c in range(3):
                H0a[i, c] -= G_rp[i, 0] * Q0[0, c] + G_rp[i, 1] * Q0[1, c]
                H1a[i, c] -= G_rp[i, 2] * Q1[0, c] + G_rp[i, 3] * Q1[1, c]
    r[2] = _wrap(r[2])
    z3 = np.zeros((3, 3))
    Ja = np.zeros((3, 15))
    Jb = np.zeros((3, 15))
    _chain(Ra, tau_a, dpp_a, np.zeros(3), H0p, z3, H0a, z3, Jpa_a, Ja, 0)
    _chain(Rb, tau_b, dpp_b, np.zeros(3), H1p, z3, H1a, z3, Jpa_b, Jb, 0)
    Js = np.zeros((3, 1))
    Js[0, 0] = h[0]
    Js[1, 0] = h[1]
    Jba = np.zeros((3, 6))
    Jbb = np.zeros((3, 6))
    Jba[:, 0:3] = Ja[:, 9:12]
    Jbb[:, 0:3] = Jb[:, 9:12]
    return (
        r,
        np.ascontiguousarray(Ja[:, 0:6]),
        np.ascontiguousarray(Ja[:, 6:9]),
        Jba,
        np.ascontiguousarray(Jb[:, 0:6]),
        np.ascontiguousarray(Jb[:, 6:9]),
        Jbb,
        Js,
    )


@njit(cache=True)
def position_eval(Rk, pk, vk, ba, g, tau, dR, dp, Jpa, z, r_lev, m):
    """Position fix at its own time, predicted from the keyframe through the IMU increments; not whitened.

    ``h = p_t + R_t r`` with ``R_t = R_k dR`` and ``p_t = p_k + v_k tau + g tau^2 / 2 + R_k (dp + J_pa b_a)``
    (:func:`auvnav.sensors.position.position_model` at the predicted state, ``r`` the transponder/antenna lever
    arm in ``b``); returns the residual ``h[:m] - z[:m]`` (``m`` = 3, or 2 for a horizontal-only fix) and its
    Jacobians on the keyframe pose (m, 6), velocity (m, 3) and bias (m, 6: accelerometer, then gyro, zero).
    """
    dpp = dp + Jpa @ ba
    Rt = Rk @ dR
    pt = pk + vk * tau + 0.5 * g * tau * tau + Rk @ dpp
    h, Hp, Ha = position_model(pt, Rt, r_lev)
    J = np.zeros((3, 15))
    _chain(Rk, tau, dpp, np.zeros(3), Hp, np.zeros((3, 3)), Ha, np.zeros((3, 3)), Jpa, J, 0)
    r = np.empty(m)
    for i in range(m):
        r[i] = h[i] - z[i]
    Jb = np.zeros((m, 6))
    Jb[:, 0:3] = J[:m, 9:12]
    return r, np.ascontiguousarray(J[:m, 0:6]), np.ascontiguousarray(J[:m, 6:9]), Jb


@njit(cache=True)
def point_depth_eval(Rk, pk, vk, ba, g, tau, dR, dp, Jpa, r_b):
    """Depth of the body point ``r_b`` at a time predicted from the keyframe, and its Jacobian; not whitened.

    ``z = (p_t + R_t r_b)_z`` with ``R_t = R_k dR``, ``p_t = p_k + v_k tau + g tau^2 / 2 + R_k (dp + J_pa b_a)``
    (module docstring). Its gradients on the filter's error state (``p + dp``, ``Exp(phi) R``) are ``e_z`` and
    ``(a_y, -a_x, 0)`` with ``a = R_t r_b``, chained by :func:`_row`. Returns ``z`` and the Jacobian (12,) on the
    keyframe pose (6: dtheta, dt), velocity (3) and accelerometer bias (3).
    """
    dpp = dp + Jpa @ ba
    Rt = Rk @ dR
    pt = pk + vk * tau + 0.5 * g * tau * tau + Rk @ dpp
    a = Rt @ r_b
    hp = np.zeros(3)
    hp[2] = 1.0
    hphi = np.zeros(3)
    hphi[0] = a[1]
    hphi[1] = -a[0]
    J = np.zeros((1, 15))
    z3 = np.zeros(3)
    _row(J, 0, Rk, tau, dpp, z3, Jpa, np.zeros((3, 3)), hp, z3, hphi, 1.0)
    return pt[2] + a[2], J[0, :12].copy()


@njit(cache=True)
def altimeter_eval(Rk, pk, vk, ba, g, kind, kk, tau, dR, dp, Jpa, wf, z, sig, r_ba, e_b, f0, f1, a0, a1):
    """Stacked whitened altimeter residuals of one keyframe's samples ``a0:a1`` and their Jacobian (m, 14).

    Each sample's range is predicted from the state at its time (predicted from the keyframe, module docstring)
    and the floor's depth there, ``f = (1 - wf) f0 + wf f1`` (the floor variables of this keyframe and the next):
    the beam leaves the transducer at ``q = p_t + R_t r_ba`` along ``u = R_t e_b`` (``e_b`` the beam's unit
    direction in ``b``), and meets a level floor at depth ``f`` after ``h = (f - q_z) / u_z``. On the error state
    (``p + dp``, ``Exp(phi) R``) its gradients are ``-e_z / u_z`` on ``p`` and ``-((a_y, -a_x, 0) + h (u_y,
    -u_x, 0)) / u_z`` on ``phi`` (``a = R_t r_ba``), chained by :func:`_row`; ``(1 - wf) / u_z`` and ``wf / u_z``
    on the two floors. Residual ``(h - z) / sig``, the robust kernel ``kind`` (width ``kk`` sigmas) per sample.

    Columns: pose (6: dtheta, dt), velocity (3), accelerometer bias (3), floor ``f0``, floor ``f1``. Also returns
    each sample's whitened norm before the kernel.
    """
    m = a1 - a0
    r = np.zeros(m)
    J = np.zeros((m, 15))
    Jf = np.zeros((m, 2))
    norm = np.zeros(m)
    z3 = np.zeros(3)
    Z33 = np.zeros((3, 3))
    hp = np.zeros(3)
    hphi = np.zeros(3)
    for i in range(m):
        j = a0 + i
        t = tau[j]
        dpp = dp[j] + Jpa[j] @ ba
        Rt = Rk @ dR[j]
        pt = pk + vk * t + 0.5 * g * t * t + Rk @ dpp
        a = Rt @ r_ba
        u = Rt @ e_b
        uz = max(u[2], 1e-3)
        f = (1.0 - wf[j]) * f0 + wf[j] * f1
        h = (f - pt[2] - a[2]) / uz
        hp[2] = -1.0 / uz
        hphi[0] = -(a[1] + h * u[1]) / uz
        hphi[1] = -(-a[0] - h * u[0]) / uz
        hphi[2] = 0.0
        _row(J, i, Rk, t, dpp, z3, Jpa[j], Z33, hp, z3, hphi, 1.0 / sig)
        Jf[i, 0] = (1.0 - wf[j]) / (uz * sig)
        Jf[i, 1] = wf[j] / (uz * sig)
        r[i] = (h - z[j]) / sig
        norm[i] = abs(r[i])
    out = np.zeros((m, 14))
    out[:, :12] = J[:, :12]
    out[:, 12:] = Jf
    for i in range(m):
        _robustify(r, out, i, i + 1, kind, kk)
    return r, out, norm
