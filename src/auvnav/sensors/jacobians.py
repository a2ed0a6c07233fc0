"""Measurement models with analytic Jacobians for the error-state filter.

Error conventions (used by :mod:`auvnav.fusion`; every Jacobian here is with respect to these errors):

* position and velocity: additive in ``n``, ``p_true = p + dp``, ``v_true = v + dv``;
* attitude: a small rotation in ``n`` on the left, ``R_nb,true = Exp(phi) R_nb`` (so ``phi`` is the attitude error
  of :class:`auvnav.types.Trajectory` ``att_cov``);
* gyro bias: additive, the bias is *subtracted* from the gyro output, ``omega_true = omega_meas - (bg + dbg)``;
* DVL scale factor ``s`` (the DVL reads ``(1 + s)`` times the true velocity) and misalignment ``mu`` (a small
  rotation on the right of the nominal mounting, ``R_bd,true = R_bd Exp(mu)``);
* compass heading offset ``c`` (the compass reads ``yaw + c``) and deviation coefficients ``(B, C, D, E)`` (the
  compass reads ``yaw + c + B sin(yaw) + C cos(yaw) + D sin(2 yaw) + E cos(2 yaw)``; rad).

Each model returns the predicted measurement and the Jacobian blocks; the finite-difference tests in
``tests/test_fusion_models.py`` check every block. Euler-rate relations: Fossen, *Handbook of Marine Craft
Hydrodynamics and Motion Control*, 2011, eq. 2.41, written for a perturbation expressed in ``n``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..geometry import skew

__all__ = [
    "depth_model",
    "dvl_model",
    "compass_deviation_model",
    "heading_model",
    "relative_motion_model",
    "roll_pitch_model",
    "yaw_jacobian",
]

F64 = NDArray[np.float64]


def dvl_model(
    vel_n: F64,
    R_nb: F64,
    omega_b: F64,
    r_bd_b: F64,
    R_bd: F64,
    scale: float = 0.0,
) -> tuple[F64, F64, F64, F64, F64, F64]:
    """DVL bottom velocity in its own frame, ``v_d = (1 + s) R_db (R_bn v_n + omega_b x r_bd_b)``.

    Parameters
    ----------
    vel_n : ndarray, shape (3,)
        Body velocity in ``n``, m/s.
    R_nb : ndarray, shape (3, 3)
        Attitude.
    omega_b : ndarray, shape (3,)
        Bias-corrected body rate, rad/s.
    r_bd_b : ndarray, shape (3,)
        DVL lever arm in ``b``, m.
    R_bd : ndarray, shape (3, 3)
        DVL mounting (DVL axes into body axes), including any estimated misalignment.
    scale : float
        DVL scale-factor error ``s``.

    Returns
    -------
    h : ndarray, shape (3,)
        Predicted ``v_d``, m/s.
    H_v, H_att, H_bg : ndarray, shape (3, 3)
        Jacobians with respect to the velocity, attitude and gyro-bias errors.
    H_s : ndarray, shape (3,)
        Jacobian with respect to the scale factor.
    H_mu : ndarray, shape (3, 3)
        Jacobian with respect to the mounting misalignment.
    """
    R_db = R_bd.T
    k = 1.0 + scale
    v_b = R_nb.T @ vel_n + np.cross(omega_b, r_bd_b)
    u = R_db @ v_b
    h = k * u
    A = k * (R_db @ R_nb.T)
    H_v = A
    H_att = A @ skew(vel_n)
    H_bg = k * (R_db @ skew(r_bd_b))
    H_s = u
    H_mu = skew(h)
    return h, H_v, H_att, H_bg, H_s, H_mu


def depth_model(pos_n: F64, R_nb: F64, r_bs_b: F64) -> tuple[float, F64, F64]:
    """Depth of a sensor at lever arm ``r_bs_b``: ``h = down + (R_nb r_bs_b)_z``.

    Returns ``(h, H_p (3,), H_att (3,))``, m and m/rad.
    """
    a = R_nb @ r_bs_b
    h = float(pos_n[2] + a[2])
    H_p = np.array([0.0, 0.0, 1.0])
    H_att = np.array([a[1], -a[0], 0.0])
    return h, H_p, H_att


def yaw_jacobian(R_nb: F64) -> F64:
    """Derivative (3,) of the ZYX yaw with respect to the attitude error in ``n``.

    ``d yaw / d phi = (tan(pitch) cos(yaw), tan(pitch) sin(yaw), 1)``.
    """
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    th = math.asin(max(-1.0, min(1.0, -R_nb[2, 0])))
    t = math.tan(th)
    return np.array([t * math.cos(psi), t * math.sin(psi), 1.0])


def heading_model(R_nb: F64, offset: float = 0.0) -> tuple[float, F64]:
    """Compass heading ``yaw(R_nb) + offset`` (rad) and its Jacobian (3,) with respect to the attitude error."""
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    return psi + offset, yaw_jacobian(R_nb)


def compass_deviation_model(R_nb: F64, coeffs: F64, offset: float = 0.0) -> tuple[float, F64, F64]:
    """Magnetic compass heading with the classical heading-dependent deviation, and its Jacobians.

    ``h = yaw + offset + B sin(yaw) + C cos(yaw) + D sin(2 yaw) + E cos(2 yaw)``: the semicircular (B, C) and
    quadrantal (D, E) deviation of a compass among hard and soft iron (Bowditch, *The American Practical
    Navigator*, 2002, ch. 6; the constant A is ``offset``).

    Parameters
    ----------
    R_nb : ndarray, shape (3, 3)
        Attitude.
    coeffs : ndarray, shape (4,)
        ``(B, C, D, E)``, rad.
    offset : float
        Constant offset ``A``, rad.

    Returns
    -------
    h : float
        Predicted heading, rad (not wrapped).
    H_att : ndarray, shape (3,)
        Jacobian with respect to the attitude error (``(1 + d dev / d yaw)`` times :func:`yaw_jacobian`).
    H_dev : ndarray, shape (4,)
        Jacobian with respect to ``(B, C, D, E)``: ``(sin, cos, sin 2, cos 2)`` of the yaw.
    """
    b, c, d, e = (float(x) for x in np.asarray(coeffs, dtype=np.float64).reshape(4))
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    s1, c1, s2, c2 = math.sin(psi), math.cos(psi), math.sin(2.0 * psi), math.cos(2.0 * psi)
    h = psi + offset + b * s1 + c * c1 + d * s2 + e * c2
    gain = 1.0 + b * c1 - c * s1 + 2.0 * d * c2 - 2.0 * e * s2
    return h, gain * yaw_jacobian(R_nb), np.array([s1, c1, s2, c2])


def roll_pitch_model(R_nb: F64) -> tuple[F64, F64]:
    """AHRS roll and pitch (2,) of ``R_nb`` and their Jacobian (2, 3) with respect to the attitude error in ``n``."""
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    th = math.asin(max(-1.0, min(1.0, -R_nb[2, 0])))
    roll = math.atan2(R_nb[2, 1], R_nb[2, 2])
    c, s, ct = math.cos(psi), math.sin(psi), math.cos(th)
    H = np.array([[c / ct, s / ct, 0.0], [-s, c, 0.0]])
    return np.array([roll, th]), H


def relative_motion_model(pos0_n: F64, R0_nb: F64, pos1_n: F64, R1_nb: F64) -> tuple[F64, F64, F64, F64, F64]:
    """Planar relative motion in the level heading frame at ``t0`` (see :class:`auvnav.types.RelativeMotions`).

    ``h = (Rz(yaw0)^T (p1 - p0)[:2], yaw1 - yaw0)``.

    Returns
    -------
    h : ndarray, shape (3,)
        ``(dx, dy)`` m and ``dyaw`` rad (not wrapped).
    H0_p, H0_att, H1_p, H1_att : ndarray, shape (3, 3)
        Jacobians with respect to the position and attitude errors at ``t0`` and at ``t1``.
    """
    psi0 = math.atan2(R0_nb[1, 0], R0_nb[0, 0])
    psi1 = math.atan2(R1_nb[1, 0], R1_nb[0, 0])
    c, s = math.cos(psi0), math.sin(psi0)
    d = pos1_n - pos0_n
    dx = c * d[0] + s * d[1]
    dy = -s * d[0] + c * d[1]
    h = np.array([dx, dy, psi1 - psi0])
    Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 0.0]])
    j0 = yaw_jacobian(R0_nb)
    j1 = yaw_jacobian(R1_nb)
    H0_att = np.zeros((3, 3))
    H0_att[0] = dy * j0
    H0_att[1] = -dx * j0
    H0_att[2] = -j0
    H1_att = np.zeros((3, 3))
    H1_att[2] = j1
    return h, -Rt, H0_att, Rt.copy(), H1_att
