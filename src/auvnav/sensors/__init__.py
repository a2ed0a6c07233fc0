"""Sensor measurement models (layer L3), shared by the simulator and the filter.

Each function of :mod:`.models` is the ideal (noise-free) measurement of a sensor given the vehicle state; the
simulator adds noise to it. Vectorised: state arrays may be (3,) or (N, 3).

One module per aiding sensor holds its measurement model for one state with the analytic Jacobians with respect
to the error state of :mod:`auvnav.fusion`, written once and compiled with numba (``cache=True``): the filter
kernel calls them, and so do plain-Python users and the tests (central differences):
:mod:`.dvl` (lever arm, scale, misalignment), :mod:`.depth` (lever arm), :mod:`.heading` (compass offset and
deviation), :mod:`.attitude` (AHRS roll/pitch), :mod:`.position` (fixes with lever arm), :mod:`.relative`
(planar relative motion of sonar and camera). :mod:`._so3` holds their shared compiled rotation helpers.

Error conventions (every Jacobian is with respect to these errors):

* position and velocity: additive in ``n``, ``p_true = p + dp``, ``v_true = v + dv``;
* attitude: a small rotation in ``n`` on the left, ``R_nb,true = Exp(phi) R_nb`` (so ``phi`` is the attitude error
  of :class:`auvnav.types.Trajectory` ``att_cov``);
* gyro bias: additive, the bias is *subtracted* from the gyro output, ``omega_true = omega_meas - (bg + dbg)``;
* DVL scale factor ``s`` (the DVL reads ``(1 + s)`` times the true velocity) and misalignment ``mu`` (a small
  rotation on the right of the nominal mounting, ``R_bd,true = R_bd Exp(mu)``);
* compass heading offset ``c`` and deviation coefficients ``(B, C, D, E)`` (rad).

:mod:`.registry` is the one list of sensor kinds (``REGISTRY``, ``SENSORS``): their ``--sensors`` names, the
bundle stream each reads and its role; the pipeline, ``[run] sensors`` and the fusion problem iterate it.
"""

from ._so3 import yaw_jacobian
from .attitude import roll_pitch_model
from .depth import depth_model
from .dvl import dvl_model
from .heading import compass_model, heading_model
from .models import depth_of_sensor, dvl_velocity, heading_of
from .position import position_model
from .registry import REGISTRY, SENSORS, SensorKind, register, sensor
from .relative import relative_motion_model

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
    "compass_model",
    "heading_model",
    "heading_of",
    "position_model",
    "relative_motion_model",
    "roll_pitch_model",
    "yaw_jacobian",
]
