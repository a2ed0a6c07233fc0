"""AHRS / MRU roll and pitch: their measurement model and Jacobian, written once (compiled with numba).

The ZYX roll and pitch of ``R_nb``; with the attitude error in ``n`` on the left (``R_true = Exp(phi) R``) the
Jacobian is ``[[cos(yaw)/cos(pitch), sin(yaw)/cos(pitch), 0], [-sin(yaw), cos(yaw), 0]]`` (Fossen 2011, eq. 2.41,
written for a perturbation in ``n``). An AHRS yaw is the heading model of :mod:`.heading`. Called by the filter
kernel and from plain Python (tested against central differences).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["roll_pitch_model"]


@njit(cache=True, no_cfunc_wrapper=True)
def roll_pitch_model(R_nb):
    """Predicted ``(roll, pitch)`` (2,) rad and its Jacobian (2, 3) with respect to the attitude error."""
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    s = min(1.0, max(-1.0, -R_nb[2, 0]))
    th = math.asin(s)
    roll = math.atan2(R_nb[2, 1], R_nb[2, 2])
    c, sn, ct = math.cos(psi), math.sin(psi), math.cos(th)
    H = np.zeros((2, 3))
    H[0, 0] = c / ct
    H[0, 1] = sn / ct
    H[1, 0] = -sn
    H[1, 1] = c
    z = np.empty(2)
    z[0] = roll
    z[1] = th
    return z, H
