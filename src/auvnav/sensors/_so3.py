"""Compiled rotation helpers shared by the sensor models and the filter kernel (numba, ``cache=True``).

``skew(v)`` is ``[v]_x``; ``exp_so3(phi)`` the Rodrigues exponential; ``yaw_jacobian(R)`` the derivative of the
ZYX yaw with respect to the attitude error in ``n`` (``(tan(pitch) cos(yaw), tan(pitch) sin(yaw), 1)``, Fossen
2011, eq. 2.41 written for a perturbation in ``n``); ``wrap_angle(a)`` wraps to ``[-pi, pi)``. One copy each: the
kernel of :mod:`auvnav.fusion` and the models of this package call these.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["exp_so3", "skew", "wrap_angle", "yaw_jacobian"]


@njit(cache=True)
def skew(v):
    """``[v]_x`` (3, 3) of a 3-vector."""
    K = np.zeros((3, 3))
    K[0, 1] = -v[2]
    K[0, 2] = v[1]
    K[1, 0] = v[2]
    K[1, 2] = -v[0]
    K[2, 0] = -v[1]
    K[2, 1] = v[0]
    return K


@njit(cache=True)
def exp_so3(phi):
    """Rotation matrix (3, 3) of the rotation vector ``phi`` (Rodrigues; series below 1e-6 rad)."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if th2 < 1e-12:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    K = skew(phi)
    return np.eye(3) + a * K + b * (K @ K)


@njit(cache=True)
def yaw_jacobian(R_nb):
    """Derivative (3,) of the ZYX yaw of ``R_nb`` with respect to the attitude error in ``n``."""
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    s = -R_nb[2, 0]
    if s > 1.0:
        s = 1.0
    if s < -1.0:
        s = -1.0
    t = math.tan(math.asin(s))
    out = np.empty(3)
    out[0] = t * math.cos(psi)
    out[1] = t * math.sin(psi)
    out[2] = 1.0
    return out


@njit(cache=True)
def wrap_angle(a):
    """``a`` wrapped to ``[-pi, pi)``, rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
