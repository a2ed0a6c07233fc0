"""Compass heading: its measurement model and Jacobians, written once (compiled with numba).

The compass reads ``h = yaw + c + B sin(yaw) + C cos(yaw) + D sin(2 yaw) + E cos(2 yaw)``: the yaw of ``R_nb``
with a constant offset ``c`` and the classical semicircular (B, C) and quadrantal (D, E) deviation of a compass
among hard and soft iron (Bowditch, *The American Practical Navigator*, 2002, ch. 6). The attitude Jacobian is
``(1 + d dev / d yaw)`` times :func:`~auvnav.sensors._so3.yaw_jacobian`. An AHRS yaw uses the same model with no
deviation. Called by the filter kernel and from plain Python (tested against central differences).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._so3 import yaw_jacobian

__all__ = ["compass_model", "heading_model"]


@njit(cache=True, no_cfunc_wrapper=True)
def compass_model(R_nb, offset, coeffs):
    """Predicted compass heading and its Jacobians: ``(h, H_att (3,), H_dev (4,))``.

    Parameters
    ----------
    R_nb : ndarray, shape (3, 3)
        Attitude.
    offset : float
        Constant offset ``c``, rad.
    coeffs : ndarray, shape (4,)
        Deviation coefficients ``(B, C, D, E)``, rad.

    Returns
    -------
    h : float
        Predicted heading, rad (not wrapped).
    H_att : ndarray, shape (3,)
        Jacobian with respect to the attitude error.
    H_dev : ndarray, shape (4,)
        Jacobian with respect to ``(B, C, D, E)``: ``(sin, cos, sin 2, cos 2)`` of the yaw.
    """
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    s1, c1 = math.sin(psi), math.cos(psi)
    s2, c2 = 2.0 * s1 * c1, c1 * c1 - s1 * s1
    h = psi + offset + coeffs[0] * s1 + coeffs[1] * c1 + coeffs[2] * s2 + coeffs[3] * c2
    gain = 1.0 + coeffs[0] * c1 - coeffs[1] * s1 + 2.0 * coeffs[2] * c2 - 2.0 * coeffs[3] * s2
    Hd = np.empty(4)
    Hd[0] = s1
    Hd[1] = c1
    Hd[2] = s2
    Hd[3] = c2
    Ha = yaw_jacobian(R_nb)
    for i in range(3):
        Ha[i] *= gain
    return h, Ha, Hd


@njit(cache=True, no_cfunc_wrapper=True)
def heading_model(R_nb, offset):
    """Heading ``yaw(R_nb) + offset`` (rad) and its Jacobian (3,) with respect to the attitude error."""
    return math.atan2(R_nb[1, 0], R_nb[0, 0]) + offset, yaw_jacobian(R_nb)
