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

from ._so3 import skew

__all__ = ["dvl_model"]


@njit(cache=True)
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
    R_db = R_bd.T.copy()
    Rt = R_nb.T.copy()
    v_b = Rt @ vel_n + np.cross(omega_b, r_bd_b)
    u = R_db @ v_b
    h = k * u
    A = k * (R_db @ Rt)
    return h, A, A @ skew(vel_n), k * (R_db @ skew(r_bd_b)), u, skew(h)
