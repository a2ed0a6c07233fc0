"""DVL bottom-track velocity: its measurement model and Jacobians, written once (compiled with numba).

``v_d = (1 + s) R_db (R_bn v_n + omega_b x r_bd_b)``: the body velocity plus the lever-arm term, in the DVL's
axes, read with the scale-factor error ``s``; ``R_bd`` is the mounting (DVL axes into body axes) including any
estimated misalignment ``mu`` (``R_bd,true = R_bd Exp(mu)``). Error conventions: :mod:`auvnav.sensors` (the
filter's error state). :func:`dvl_model` is called by the filter kernel (:mod:`auvnav.fusion._kernel`) and from
plain Python (the tests check it against central differences).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._so3 import mat_mul, mat_t_vec, skew

__all__ = ["dvl_model"]


@njit(cache=True, no_cfunc_wrapper=True)
def dvl_model(vel_n, R_nb, omega_b, r_bd_b, R_bd, scale):
    """Predicted DVL velocity and its Jacobians: ``(h, H_v, H_att, H_bg, H_s, H_mu)``.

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
        Jacobian with respect to the scale factor (the unscaled prediction).
    H_mu : ndarray, shape (3, 3)
        Jacobian with respect to the mounting misalignment.
    """
    k = 1.0 + scale
    # small products as loops (see auvnav.sensors._so3.mat_mul): v_b = R_nb^T v + omega x r, u = R_bd^T v_b
    v_b = mat_t_vec(R_nb, vel_n)
    w, r = omega_b, r_bd_b
    v_b[0] += w[1] * r[2] - w[2] * r[1]
    v_b[1] += w[2] * r[0] - w[0] * r[2]
    v_b[2] += w[0] * r[1] - w[1] * r[0]
    u = mat_t_vec(R_bd, v_b)
    h = np.empty(3)
    A = np.empty((3, 3))
    for i in range(3):
        h[i] = k * u[i]
        for j in range(3):
            # k (R_bd^T R_nb^T)[i, j]
            s = 0.0
            for q in range(3):
                s += R_bd[q, i] * R_nb[j, q]
            A[i, j] = k * s
    Hmu = mat_mul(A, skew(vel_n))
    Hbg = np.empty((3, 3))
    Sr = skew(r_bd_b)
    for i in range(3):
        for j in range(3):
            s = 0.0
            for q in range(3):
                s += R_bd[q, i] * Sr[q, j]
            Hbg[i, j] = k * s
    return h, A, Hmu, Hbg, u, skew(h)
