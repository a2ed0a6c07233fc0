"""Sensor measurement models (layer L3), shared by the simulator and the filter.

Each function of :mod:`.models` is the ideal (noise-free) measurement of a sensor given the vehicle state; the
simulator adds noise to it. Vectorised: state arrays may be (3,) or (N, 3).

:mod:`.jacobians` holds the same models for one state with their analytic Jacobians with respect to the
error state of :mod:`auvnav.fusion` (DVL with lever arm, scale and misalignment; depth with lever arm; compass
heading; AHRS roll/pitch; planar relative motion), each tested against finite differences.

:mod:`.registry` is the one list of sensor kinds (``REGISTRY``, ``SENSORS``): their ``--sensors`` names, the
bundle stream each reads and its role; the pipeline, ``[run] sensors`` and the fusion problem iterate it.
"""

from .jacobians import (
    compass_deviation_model,
    depth_model,
    dvl_model,
    heading_model,
    relative_motion_model,
    roll_pitch_model,
    yaw_jacobian,
)
from .models import depth_of_sensor, dvl_velocity, heading_of
from .registry import REGISTRY, SENSORS, SensorKind, register, sensor

__all__ = [
    "REGISTRY",
    "SENSORS",
    "SensorKind",
    "register",
    "sensor",
    "depth_model",
    "depth_of_sensor",
    "dvl_model",
    "dvl_velocity",
    "compass_deviation_model",
    "heading_model",
    "heading_of",
    "relative_motion_model",
    "roll_pitch_model",
    "yaw_jacobian",
]
