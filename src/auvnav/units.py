"""Unit constants and conversions (SI inside; these convert at the boundaries).

Multiply a value in the named unit by the constant to get SI: ``10 * DEG`` is 10 degrees in radians,
``0.1 * DEG_PER_SQRT_H`` is an angle random walk of 0.1 deg/sqrt(h) in rad/sqrt(s).
"""

from __future__ import annotations

import math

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
