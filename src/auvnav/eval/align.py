"""Closed-form alignment of an estimated trajectory onto a reference.

All alignments minimise ``sum_i |q_i - (s R p_i + t)|^2`` over the allowed transform, in closed form:

* ``sim3``: rotation, translation and scale (Umeyama 1991, *Least-squares estimation of transformation parameters
  between two point patterns*, IEEE PAMI 13(4), eqs. 40-42);
* ``se3``: the same with ``s = 1`` (Umeyama's rotation, which equals Arun/Horn's solution with the reflection
  guard of eq. 43);
* ``posyaw``: rotation about the down axis plus a 3-D translation, the 4-DoF alignment used for inertial odometry
  because roll and pitch are observable from gravity (Zhang & Scaramuzza 2018, *A tutorial on quantitative
  trajectory evaluation for visual(-inertial) odometry*, IROS, Sec. IV-B). Rotation about ``z`` leaves the
  down components untouched, so the yaw is Umeyama's 2-D solution on north/east and ``t_z`` is the mean
  down offset;
* ``se2``: yaw plus a north/east translation, ``t_z = 0`` (the planar alignment for a vehicle whose depth is
  measured directly);
* ``none``: identity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DataError
from .config import ALIGNMENTS

__all__ = ["AlignmentResult", "align_points", "umeyama"]

F64 = NDArray[np.float64]

_MIN_POINTS = {"none": 1, "se2": 2, "posyaw": 2, "se3": 3, "sim3": 3}


@dataclass(frozen=True)
class AlignmentResult:
    """A similarity transform ``q = scale * R @ p + t`` that maps estimate positions onto the reference.

    Attributes
    ----------
    mode : str
        ``none``, ``se2``, ``posyaw``, ``se3`` or ``sim3``.
    R : ndarray, shape (3, 3)
        Rotation of the estimate's ``n`` frame into the reference's ``n`` frame.
    t : ndarray, shape (3,)
        Translation, m (in the reference ``n`` frame).
    scale : float
        Scale factor (1 except for ``sim3``).
    """

    mode: str
    R: F64
    t: F64
    scale: float = 1.0

    @property
    def yaw(self) -> float:
        """Rotation about the down axis, rad (exact for ``se2``/``posyaw``)."""
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    def apply(self, pos_n: ArrayLike) -> F64:
        """Transform positions (N, 3) or (3,), m."""
        p = np.asarray(pos_n, dtype=np.float64)
        return self.scale * p @ self.R.T + self.t

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly form."""
        return {"mode": self.mode, "R": self.R.tolist(), "t": self.t.tolist(), "scale": self.scale}


def umeyama(src: ArrayLike, dst: ArrayLike, *, with_scale: bool = False) -> tuple[F64, F64, float]:
    """Least-squares similarity ``dst ~ s R src + t`` in any dimension (Umeyama 1991, eqs. 40-42).

    Parameters
    ----------
    src, dst : array_like, shape (N, D)
        Corresponding points.
    with_scale : bool
        Estimate the scale (otherwise ``s = 1``).

    Returns
    -------
    R : ndarray, shape (D, D)
        Proper rotation (``det R = +1``).
    t : ndarray, shape (D,)
    s : float
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2:
        raise DataError(f"umeyama: src {x.shape} and dst {y.shape} must be equal (N, D) arrays")
    n, d = x.shape
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sigma = yc.T @ xc / n
    U, D, Vt = np.linalg.svd(sigma)
    S = np.eye(d)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1, -1] = -1.0
    R = U @ S @ Vt
    s = 1.0
    if with_scale:
        var_x = float((xc**2).sum() / n)
        if var_x <= 0.0:
            raise DataError("umeyama: the source points are all equal; the scale is undetermined")
        s = float(np.trace(np.diag(D) @ S) / var_x)
    t = my - s * R @ mx
    return R, t, s


def align_points(est_n: ArrayLike, ref_n: ArrayLike, *, mode: str = "se2") -> AlignmentResult:
    """Best transform of ``mode`` mapping estimated positions onto reference positions.

    Parameters
    ----------
    est_n, ref_n : array_like, shape (N, 3)
        Associated positions (north, east, down) of the estimate and the reference, m.
    mode : {"none", "se2", "posyaw", "se3", "sim3"}
        Degrees of freedom allowed (see the module docstring).

    Returns
    -------
    AlignmentResult
    """
    if mode not in ALIGNMENTS:
        raise DataError(f"align: unknown alignment {mode!r}; expected one of {', '.join(ALIGNMENTS)}")
    p = np.asarray(est_n, dtype=np.float64)
    q = np.asarray(ref_n, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"align: positions {p.shape} and {q.shape} must be equal (N, 3) arrays")
    if p.shape[0] < _MIN_POINTS[mode]:
        raise DataError(f"align: {mode} alignment needs at least {_MIN_POINTS[mode]} matched poses, got {p.shape[0]}")
    if mode == "none":
        return AlignmentResult("none", np.eye(3), np.zeros(3), 1.0)
    if mode in ("se3", "sim3"):
        R, t, s = umeyama(p, q, with_scale=mode == "sim3")
        return AlignmentResult(mode, R, t, s)
    R2, t2, _ = umeyama(p[:, :2], q[:, :2])
    R = np.eye(3)
    R[:2, :2] = R2
    tz = float((q[:, 2] - p[:, 2]).mean()) if mode == "posyaw" else 0.0
    return AlignmentResult(mode, R, np.array([t2[0], t2[1], tz]), 1.0)
