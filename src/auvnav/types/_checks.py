"""Validation helpers shared by the stream dataclasses (raise DataError with the offending index)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DataError


def as_f64(name: str, a: ArrayLike, shape: tuple[int | None, ...]) -> NDArray[np.float64]:
    """Convert to a read-only float64 array and check its shape (``None`` matches any length)."""
    try:
        arr = np.array(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name}: not numeric ({exc})", field=name) from None
    _check_shape(name, arr, shape)
    arr.setflags(write=False)
    return arr


def as_bool(name: str, a: ArrayLike, shape: tuple[int | None, ...]) -> NDArray[np.bool_]:
    arr = np.array(a)
    if arr.dtype != np.bool_:
        if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isin(arr, (0, 1))):
            raise DataError(f"{name}: expected booleans (0/1)", field=name)
        arr = arr.astype(np.bool_)
    _check_shape(name, arr, shape)
    arr.setflags(write=False)
    return arr


def _check_shape(name: str, arr: np.ndarray, shape: tuple[int | None, ...]) -> None:
    ok = arr.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, arr.shape, strict=False))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise DataError(f"{name}: shape {arr.shape}, expected {want}", field=name)


MAX_TIME_S = 1e10
"""Largest time stamp magnitude, s: beyond any Unix time of this era, so a larger one is a unit or parsing error."""


def check_time(name: str, t: NDArray[np.float64]) -> None:
    """Times must be finite, within :data:`MAX_TIME_S` and strictly increasing."""
    if t.ndim != 1:
        raise DataError(f"{name}: time must be 1-D, got shape {t.shape}", field=name)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{name}: time is not finite at sample {bad[0]}", index=int(bad[0]), field=name)
    bad = np.flatnonzero(np.abs(t) > MAX_TIME_S)
    if bad.size:
        i = int(bad[0])
        raise DataError(
            f"{name}: time {float(t[i]):.6g} s at sample {i} is beyond {MAX_TIME_S:.0e} s (the year 2286 as Unix "
            "time); times are seconds (milli- or nanoseconds?)",
            index=i,
            field=name,
        )
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        kind = "duplicate" if d[bad[0]] == 0 else "decreasing"
        # the sample before is the odd one out when this one is still after the one before it: a jump ahead
        # there, which the line named (this one, the first not increasing) would not show
        ahead = kind == "decreasing" and i >= 2 and t[i] > t[i - 2]
        raise DataError(
            f"{name}: {kind} timestamp at sample {i}: {float(t[i])!r} s follows {float(t[i - 1])!r} s"
            + ("; the sample before is later than both its neighbours (a time jump ahead there?)" if ahead else "")
            + "; times must be strictly increasing",
            index=i,
            field=name,
        )


def check_len(name: str, a: np.ndarray, n: int) -> None:
    if a.shape[0] != n:
        raise DataError(f"{name}: {a.shape[0]} rows but the stream has {n} times", field=name)


def check_finite(name: str, a: np.ndarray, mask: np.ndarray | None = None) -> None:
    """All values finite (optionally only where ``mask`` is true, rows of ``a``)."""
    fin = np.isfinite(a)
    if mask is not None:
        fin = fin | ~mask
    if not fin.all():
        i = int(np.flatnonzero(~fin.reshape(fin.shape[0], -1).all(axis=1))[0])
        raise DataError(f"{name}: NaN or infinite value at sample {i}", index=i, field=name)


def check_abs_max(name: str, a: np.ndarray, limit: float, hint: str) -> None:
    """No finite value may exceed ``limit`` in magnitude; ``hint`` says what the unit probably is."""
    with np.errstate(invalid="ignore"):
        over = np.abs(a) > limit
    if over.any():
        flat = over.reshape(over.shape[0], -1).any(axis=1)
        i = int(np.flatnonzero(flat)[0])
        v = np.asarray(a)[i]
        raise DataError(
            f"{name}: value {np.round(v, 4).tolist()} at sample {i} exceeds {limit:g}: {hint}",
            index=i,
            field=name,
        )
