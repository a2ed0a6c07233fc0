"""Position-fix sensor (USBL transponder, GPS antenna, NavSatFix): its model and Jacobian, written once.

The fix reads the sensor's position in ``n``: ``z = p + R_nb r_bs_b`` (``r_bs_b`` the lever arm of
``[position] mount``). With the error conventions of :mod:`auvnav.sensors.jacobians` (``p_true = p + dp``,
``R_true = Exp(phi) R``) the Jacobians are ``dz/dp = I`` and ``dz/dphi = -[R r]_x``. :func:`position_model` is
compiled with numba and called both from the filter kernel (:mod:`auvnav.fusion._kernel`) and from plain Python
(the simulator, the tests), so the model exists once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["position_model"]


@njit(cache=True, no_cfunc_wrapper=True)
def position_model(pos_n, R_nb, r_bs_b):
    """Predicted fix and its Jacobians: ``(h (3,), H_p (3, 3), H_att (3, 3))``.

    Parameters
    ----------
    pos_n : ndarray, shape (3,)
        Body origin in ``n``, m.
    R_nb : ndarray, shape (3, 3)
        Attitude.
    r_bs_b : ndarray, shape (3,)
        Lever arm of the transponder/antenna in ``b``, m.
    """
    a = np.empty(3)
    h = np.empty(3)
    Hp = np.zeros((3, 3))
    for i in range(3):
        a[i] = R_nb[i, 0] * r_bs_b[0] + R_nb[i, 1] * r_bs_b[1] + R_nb[i, 2] * r_bs_b[2]
        h[i] = pos_n[i] + a[i]
        Hp[i, i] = 1.0
    Ha = np.zeros((3, 3))
    # -[a]_x
    Ha[0, 1] = a[2]
    Ha[0, 2] = -a[1]
    Ha[1, 0] = -a[2]
    Ha[1, 2] = a[0]
    Ha[2, 0] = a[1]
    Ha[2, 1] = -a[0]
    return h, Hp, Ha
