"""Earth model for the local-level mechanisation: gravity magnitude and Earth rotation in ``n``.

The navigation frame ``n`` is a local North-East-Down tangent plane fixed to the Earth at the mission origin
("flat earth"). Over the few kilometres of an AUV mission the tangent-plane approximation is far below the sensor
errors. Gravity is either the standard value :data:`auvnav.units.G0` or the WGS-84 normal gravity of Somigliana's
formula with the free-air height correction (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
Navigation Systems*, 2nd ed., 2013, eqs. 2.134 and 2.139); the Earth rate in ``n`` is
``omega_ie_n = Omega (cos lat, 0, -sin lat)`` (Groves eq. 2.123).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..units import G0

__all__ = ["EARTH_RATE", "earth_rate_n", "gravity_n", "normal_gravity"]

EARTH_RATE = 7.292115e-5
"""WGS-84 Earth rotation rate, rad/s."""

_A = 6378137.0
_E2 = 6.69437999014e-3
_GE = 9.7803253359
_K = 1.931853e-3


def normal_gravity(lat_rad: float, alt_m: float = 0.0) -> float:
    """WGS-84 normal gravity magnitude at geodetic latitude ``lat_rad`` (rad) and height ``alt_m`` (m, up), m/s^2.

    Somigliana's closed formula (Groves eq. 2.134) with the first-order free-air correction
    ``g(h) = g0 (1 - 2 h / R)`` (Groves eq. 2.139, leading term); depth below the sea surface is a negative height.
    """
    s2 = math.sin(lat_rad) ** 2
    g0 = _GE * (1.0 + _K * s2) / math.sqrt(1.0 - _E2 * s2)
    return g0 * (1.0 - 2.0 * alt_m / _A)


def gravity_n(lat_rad: float | None = None, alt_m: float = 0.0) -> NDArray[np.float64]:
    """Gravity vector in ``n`` (3,), m/s^2: ``(0, 0, G0)`` when ``lat_rad`` is None, else WGS-84 normal gravity."""
    g = G0 if lat_rad is None else normal_gravity(lat_rad, alt_m)
    return np.array([0.0, 0.0, g])


def earth_rate_n(lat_rad: float) -> NDArray[np.float64]:
    """Earth rotation rate expressed in the local NED frame at latitude ``lat_rad`` (3,), rad/s."""
    return EARTH_RATE * np.array([math.cos(lat_rad), 0.0, -math.sin(lat_rad)])
