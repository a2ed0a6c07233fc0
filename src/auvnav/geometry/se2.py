"""Planar poses ``(x, y, yaw)``: composition, inverse, relative motion.

A pose ``T_ab = (x, y, yaw)`` places frame ``b`` in frame ``a``. Arrays are (3,) or (N, 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rotations import wrap_angle

__all__ = ["se2_between", "se2_compose", "se2_compose_cov", "se2_inverse"]


def se2_compose(T_ab: ArrayLike, T_bc: ArrayLike) -> NDArray[np.float64]:
    """Return ``T_ac = T_ab * T_bc``."""
    a = np.asarray(T_ab, dtype=np.float64)
    b = np.asarray(T_bc, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def se2_compose_cov(
    T_ab: ArrayLike, P_ab: ArrayLike, T_bc: ArrayLike, P_bc: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return ``T_ac = T_ab * T_bc`` and its covariance to first order, the two inputs independent.

    ``P_ac = J1 P_ab J1^T + J2 P_bc J2^T`` with ``J1 = d T_ac / d T_ab`` and ``J2 = d T_ac / d T_bc`` (one pose (3,)
    and its (3, 3) covariance each; e.g. Smith, Self and Cheeseman 1990, the compounding operator).
    """
    a = np.asarray(T_ab, dtype=np.float64)
    d = np.asarray(T_bc, dtype=np.float64)
    c, s = np.cos(a[2]), np.sin(a[2])
    J1 = np.array([[1, 0, -s * d[0] - c * d[1]], [0, 1, c * d[0] - s * d[1]], [0, 0, 1]])
    J2 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    P1, P2 = np.asarray(P_ab, dtype=np.float64), np.asarray(P_bc, dtype=np.float64)
    return se2_compose(a, d), J1 @ P1 @ J1.T + J2 @ P2 @ J2.T


def se2_inverse(T_ab: ArrayLike) -> NDArray[np.float64]:
    """Return ``T_ba = T_ab^-1``."""
    a = np.asarray(T_ab, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def se2_between(T_na: ArrayLike, T_nb: ArrayLike) -> NDArray[np.float64]:
    """Relative pose ``T_ab = T_na^-1 * T_nb`` (the motion from a to b expressed in a)."""
    return se2_compose(se2_inverse(T_na), T_nb)
