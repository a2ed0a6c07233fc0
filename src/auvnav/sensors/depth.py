"""Pressure depth: its measurement model and Jacobians, written once (compiled with numba).

The sensor at lever arm ``r_bs_b`` reads ``h = down + (R_nb r_bs_b)_z`` (m, positive down); with the filter's
error conventions (:mod:`auvnav.sensors`) ``dh/dp = (0, 0, 1)`` and ``dh/dphi = (a_y, -a_x, 0)``, ``a = R_nb r``.
Called by the filter kernel and from plain Python (tested against central differences).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["depth_model"]


@njit(cache=True, no_cfunc_wrapper=True)
def depth_model(pos_n, R_nb, r_bs_b):
    """Predicted depth and its Jacobians: ``(h, H_p (3,), H_att (3,))``, m and m/rad.

    Parameters
    ----------
    pos_n : ndarray, shape (3,)
        Body origin in ``n`` (north, east, down), m.
    R_nb : ndarray, shape (3, 3)
        Attitude.
    r_bs_b : ndarray, shape (3,)
        Lever arm of the pressure sensor in ``b``, m.
    """
    a0 = R_nb[0, 0] * r_bs_b[0] + R_nb[0, 1] * r_bs_b[1] + R_nb[0, 2] * r_bs_b[2]
    a1 = R_nb[1, 0] * r_bs_b[0] + R_nb[1, 1] * r_bs_b[1] + R_nb[1, 2] * r_bs_b[2]
    a2 = R_nb[2, 0] * r_bs_b[0] + R_nb[2, 1] * r_bs_b[1] + R_nb[2, 2] * r_bs_b[2]
    h = pos_n[2] + a2
    Hp = np.zeros(3)
    Hp[2] = 1.0
    Ha = np.zeros(3)
    Ha[0] = a1
    Ha[1] = -a0
    return h, Hp, Ha
