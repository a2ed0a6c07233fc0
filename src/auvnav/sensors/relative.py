"""Planar relative motion (sonar scan registration, camera homographies): its model and Jacobians, written once.

A front end measures the motion between two past times in the level heading frame at ``t0`` (see
:class:`auvnav.types.RelativeMotions`): ``h = (Rz(yaw0)^T (p1 - p0)[:2], yaw1 - yaw0)``. With the filter's error
conventions (:mod:`auvnav.sensors`) the Jacobians are on the position and attitude errors at both times (the
filter's clone and current state). Compiled with numba; called by the filter kernel and from plain Python (tested
against central differences).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._so3 import yaw_jacobian

__all__ = ["relative_motion_model"]


@njit(cache=True, no_cfunc_wrapper=True)
def relative_motion_model(pos0_n, R0_nb, pos1_n, R1_nb):
    """Predicted relative motion and its Jacobians: ``(h (3,), H0_p, H0_att, H1_p, H1_att (3, 3))``.

    ``h`` is ``(dx, dy)`` m and ``dyaw`` rad (not wrapped); ``H0_*`` are with respect to the position and attitude
    errors at ``t0``, ``H1_*`` at ``t1``.
    """
    psi0 = math.atan2(R0_nb[1, 0], R0_nb[0, 0])
    psi1 = math.atan2(R1_nb[1, 0], R1_nb[0, 0])
    c, sn = math.cos(psi0), math.sin(psi0)
    dn0 = pos1_n[0] - pos0_n[0]
    dn1 = pos1_n[1] - pos0_n[1]
    dxl = c * dn0 + sn * dn1
    dyl = -sn * dn0 + c * dn1
    j0 = yaw_jacobian(R0_nb)
    j1 = yaw_jacobian(R1_nb)
    h = np.empty(3)
    h[0] = dxl
    h[1] = dyl
    h[2] = psi1 - psi0
    H1p = np.zeros((3, 3))
    H1p[0, 0] = c
    H1p[0, 1] = sn
    H1p[1, 0] = -sn
    H1p[1, 1] = c
    H0p = np.zeros((3, 3))
    H0a = np.empty((3, 3))
    H1a = np.zeros((3, 3))
    for q in range(2):
        for a in range(2):
            H0p[q, a] = -H1p[q, a]
    for a in range(3):
        # (element by element: numba compiles array expressions and row assignment into much more code)
        H0a[0, a] = dyl * j0[a]
        H0a[1, a] = -dxl * j0[a]
        H0a[2, a] = -j0[a]
        H1a[2, a] = j1[a]
    return h, H0p, H0a, H1p, H1a
