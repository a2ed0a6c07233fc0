"""Sensor measurement models (layer L3), shared by the simulator and the filter.

Each function is the ideal (noise-free) measurement of a sensor given the vehicle state; the simulator adds noise
to it and the filter linearises it. Vectorised: state arrays may be (3,) or (N, 3).
"""

from .models import depth_of_sensor, dvl_velocity, heading_of

__all__ = ["depth_of_sensor", "dvl_velocity", "heading_of"]
