"""Ideal measurement functions ``h(x)`` of the dead-reckoning sensors."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = ["depth_of_sensor", "dvl_velocity", "heading_of"]


def dvl_velocity(
    vel_n: ArrayLike, R_nb: Rotation, omega_b: ArrayLike, r_bd_b: ArrayLike, R_bd: Rotation
) -> NDArray[np.float64]:
    """Velocity over ground seen by a DVL, in its own frame.

    ``v_d = R_db (R_bn v_n + omega_b x r_bd_b)``: the body velocity plus the lever-arm term.

    Parameters
    ----------
    vel_n : array_like, shape (3,) or (N, 3)
        Body-origin velocity in ``n``, m/s.
    R_nb : Rotation
        Attitude (single or N stacked).
    omega_b : array_like, shape (3,) or (N, 3)
        Angular rate of ``b`` relative to ``n`` in ``b``, rad/s.
    r_bd_b : array_like, shape (3,)
        DVL lever arm in ``b``, m.
    R_bd : Rotation
        DVL mounting (DVL axes into body axes).

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        ``vel_d``, m/s.
    """
    v_b = R_nb.inv().apply(np.asarray(vel_n, dtype=np.float64))
    v_b = v_b + np.cross(np.asarray(omega_b, dtype=np.float64), np.asarray(r_bd_b, dtype=np.float64))
    return R_bd.inv().apply(v_b)


def depth_of_sensor(pos_n: ArrayLike, R_nb: Rotation, r_bs_b: ArrayLike) -> NDArray[np.float64]:
    """Depth (m, positive down) of a sensor at lever arm ``r_bs_b``: ``down + (R_nb r_bs_b)_z``."""
    p = np.asarray(pos_n, dtype=np.float64)
    return p[..., 2] + R_nb.apply(np.asarray(r_bs_b, dtype=np.float64))[..., 2]


def heading_of(R_nb: Rotation) -> NDArray[np.float64] | float:
    """Compass heading: the yaw of ``R_nb`` (radians, (-pi, pi])."""
    return R_nb.as_euler("ZYX")[..., 0]
