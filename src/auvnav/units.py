"""Unit constants and conversions (SI inside; these convert at the boundaries).

Multiply a value in the named unit by the constant to get SI: ``10 * DEG`` is 10 degrees in radians,
``0.1 * DEG_PER_SQRT_H`` is an angle random walk of 0.1 deg/sqrt(h) in rad/sqrt(s).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEG = math.pi / 180.0
"""One degree in radians."""
HOUR = 3600.0
"""One hour in seconds."""
G0 = 9.80665
"""Standard gravity, m/s^2."""
MG = 1e-3 * G0
"""One milli-g in m/s^2."""
DEG_PER_HOUR = DEG / HOUR
"""1 deg/h in rad/s (gyro bias)."""
DEG_PER_SQRT_H = DEG / math.sqrt(HOUR)
"""1 deg/sqrt(h) in rad/sqrt(s) = rad/s/sqrt(Hz) (angle random walk)."""
M_PER_S_PER_SQRT_H = 1.0 / math.sqrt(HOUR)
"""1 m/s/sqrt(h) in m/s/sqrt(s) = m/s^2/sqrt(Hz) (velocity random walk)."""
UG_PER_SQRT_HZ = 1e-6 * G0
"""1 micro-g/sqrt(Hz) in m/s^2/sqrt(Hz)."""
KNOT = 1852.0 / 3600.0
"""One knot in m/s."""
SOUND_SPEED = 1500.0
"""Nominal speed of sound in sea water, m/s."""


DECIMAL_NS_LIMIT_S = 9.2e9
"""The largest ``|t|``, s, whose integer nanoseconds :func:`decimal_ns` gives (an int64 holds 9.22e18 ns)."""


def decimal_ns(seconds: ArrayLike) -> NDArray[np.int64]:
    """Integer nanoseconds of float64 times (s), each read as the decimal it was written as.

    A time is taken as the shortest decimal of at most nine fractional digits that reads back to the same
    float64 (``1601118118.491``, as Python prints it, not the float's exact ``1601118118.4909999370...``), else
    as the float rounded to the nearest nanosecond. Unix times near 1.6e9 s have a float64 step of 0.24 us, so
    the sum of a fractional start time and a mission time as floats, or the float itself printed to the
    nanosecond, shows that step (``...118.490999937``); summing these integers instead is exact.

    Raises ValueError for a time that is not finite or whose nanoseconds an int64 does not hold (``|t|`` from
    ``DECIMAL_NS_LIMIT_S``, about 292 years; the cast wrapped them to arbitrary integers without a word).
    """
    t = np.asarray(seconds, dtype=np.float64)
    if t.size and not (np.isfinite(t).all() and float(np.abs(t).max()) < DECIMAL_NS_LIMIT_S):
        bad = t[~(np.isfinite(t) & (np.abs(t) < DECIMAL_NS_LIMIT_S))].ravel()[0]
        raise ValueError(f"decimal_ns: time {float(bad)!r} s is not finite or beyond int64 nanoseconds")
    whole = np.floor(t)
    frac = t - whole  # exact: t and floor(t) share their binade's step, |t| < 2**52
    ns = np.rint(frac * 1e9)
    found = np.zeros(t.shape, dtype=bool)
    half_step = 0.5 * np.spacing(np.abs(t))
    for d in range(9):  # the fewest fractional digits whose decimal lies within half a float step of t
        scale = 10.0**d
        q = np.rint(frac * scale)
        ok = ~found & ((whole + q / scale == t) | (np.abs(q / scale - frac) < half_step))
        ns = np.where(ok, q * 10.0 ** (9 - d), ns)
        found |= ok
    return ns.astype(np.int64) + whole.astype(np.int64) * np.int64(1_000_000_000)
