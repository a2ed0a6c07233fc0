"""Rotations and frames (scipy ``Rotation`` underneath).

Euler angles are (roll, pitch, yaw) with ``R_nb = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (ZYX intrinsic, the
aerospace and marine convention: Fossen, *Handbook of Marine Craft Hydrodynamics*, 2011, eq. 2.18).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "Rotation",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "skew",
    "wrap_angle",
]


def rotation_from_rpy(rpy: ArrayLike) -> Rotation:
    """Build ``R_nb`` from roll, pitch, yaw.

    Parameters
    ----------
    rpy : array_like, shape (3,) or (N, 3)
        Roll, pitch, yaw in radians.

    Returns
    -------
    Rotation
        Single or stacked rotation ``R_nb = Rz(yaw) Ry(pitch) Rx(roll)``.
    """
    a = np.asarray(rpy, dtype=np.float64)
    return Rotation.from_euler("ZYX", a[..., ::-1])


def rpy_from_rotation(rot: Rotation) -> NDArray[np.float64]:
    """Roll, pitch, yaw (radians) of ``R_nb``; shape (3,) or (N, 3), yaw in (-pi, pi]."""
    return rot.as_euler("ZYX")[..., ::-1].copy()


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Skew-symmetric matrix ``[v]x`` with ``skew(a) @ b == cross(a, b)``; (3,) -> (3, 3), (N, 3) -> (N, 3, 3)."""
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles (radians) into [-pi, pi)."""
    a = np.asarray(a, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi
