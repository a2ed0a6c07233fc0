"""Strapdown inertial navigation in a local NED frame (layer L4; paper Section IV).

Public API
----------
``preintegrate(imu, t_epochs, *, gyro_b=None, accel_b=None) -> Preintegrated``
    Coning/sculling-correct increments of every segment between epoch times, all at once, with bias Jacobians.
``mechanise(pre, pos0_n, vel0_n, R0_nb, *, g_n, omega_ie_n=None, accel_bias_b, gyro_bias_b) -> Trajectory``
    Free-inertial navigation through the segments.
``strapdown(imu, pos0_n, vel0_n, R0_nb, *, t_out=None, g_n, omega_ie_n=None) -> Trajectory``
    Both in one call (output at every IMU sample by default).
``propagate_segment``, ``exp_so3``, ``imu_in_body``
    Building blocks used by :mod:`auvnav.fusion`.
``gravity_n(lat_rad=None, alt_m=0)``, ``normal_gravity``, ``earth_rate_n(lat_rad)``, ``EARTH_RATE``
    Earth model (flat-earth default: ``(0, 0, G0)`` and no Earth rate).
"""

from .earth import EARTH_RATE, earth_rate_n, gravity_n, normal_gravity
from .strapdown import Preintegrated, exp_so3, imu_in_body, mechanise, preintegrate, propagate_segment, strapdown

__all__ = [
    "EARTH_RATE",
    "Preintegrated",
    "earth_rate_n",
    "exp_so3",
    "gravity_n",
    "imu_in_body",
    "mechanise",
    "normal_gravity",
    "preintegrate",
    "propagate_segment",
    "strapdown",
]
