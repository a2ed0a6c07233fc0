"""Interpolation of time series (vectors linearly, rotations by slerp)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from ..errors import DataError

__all__ = ["interp_rotations", "interp_vectors"]


def _check_query(t: NDArray[np.float64], tq: NDArray[np.float64], extrapolate: bool) -> None:
    if t.size < 2:
        raise DataError(f"interpolation needs at least 2 samples, got {t.size}")
    if not extrapolate and (tq.min(initial=t[0]) < t[0] - 1e-9 or tq.max(initial=t[-1]) > t[-1] + 1e-9):
        raise DataError(
            f"query times [{tq.min():.3f}, {tq.max():.3f}] s fall outside the data [{t[0]:.3f}, {t[-1]:.3f}] s"
        )


def interp_vectors(
    t: ArrayLike, values: ArrayLike, t_query: ArrayLike, *, extrapolate: bool = False
) -> NDArray[np.float64]:
    """Linearly interpolate ``values`` (N,) or (N, K) sampled at ``t`` (N,) to ``t_query`` (M,).

    Outside the data the end values are held when ``extrapolate`` is true; otherwise a DataError is raised.
    """
    t = np.asarray(t, dtype=np.float64)
    tq = np.atleast_1d(np.asarray(t_query, dtype=np.float64))
    v = np.asarray(values, dtype=np.float64)
    _check_query(t, tq, extrapolate)
    if v.ndim == 1:
        return np.interp(tq, t, v)
    idx = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    w = np.clip((tq - t[idx]) / (t[idx + 1] - t[idx]), 0.0, 1.0)
    return v[idx] * (1.0 - w)[:, None] + v[idx + 1] * w[:, None]


def interp_rotations(t: ArrayLike, rot: Rotation, t_query: ArrayLike, *, extrapolate: bool = False) -> Rotation:
    """Spherical-linear interpolation of a stacked rotation sampled at ``t`` to ``t_query``."""
    t = np.asarray(t, dtype=np.float64)
    tq = np.atleast_1d(np.asarray(t_query, dtype=np.float64))
    _check_query(t, tq, extrapolate)
    return Slerp(t, rot)(np.clip(tq, t[0], t[-1]))
