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

Sensor kinds, declared (:mod:`.registry`, :mod:`.kinds`)
-------------------------------------------------------
Every sensor kind is declared once, as data, by a ``KIND`` in its own module of :mod:`.kinds`: ``imu``, ``dvl``,
``depth``, ``heading`` (compass), ``attitude`` (AHRS), ``position`` (fixes), ``altimeter``, ``sonar``,
``camera``; ``kinds.trajectories`` declares the ``truth`` and ``reference`` streams. A ``KIND`` holds the
``--sensors`` name and role, the names of its compiled models above, its bundle stream (file, codec, columns
with their units mapped onto the stream dataclass, the ``mission.toml`` section model with its noise and
mounting keys) and its simulator hook. :mod:`.kinds` registers them, in the order of ``--sensors`` help and of
diagnostics, into :data:`REGISTRY` (sensor kinds) and :data:`STREAMS` (bundle streams). Bundle I/O,
``validate``, ``merge``, the simulator, ``--sensors`` and ``[run] sensors``, the fusion problem and the pipeline
iterate them; no other list of sensors exists. A new sensor kind is one module with its ``KIND`` and one line
of registration (or a :func:`register` call of its own, as ``tests/test_sensors_registry.py`` does with a kind
made up in the test).

The declarations import no compiled code; the compiled models are imported on first use (``from auvnav.sensors
import dvl_model`` works as before), so reading the registry does not load numba.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from . import kinds
from .registry import (
    REGISTRY,
    SENSORS,
    STREAMS,
    NpzArray,
    SensorKind,
    SimHook,
    StreamSchema,
    TableColumn,
    register,
    register_stream,
    sensor,
    unregister,
)

if TYPE_CHECKING:
    from ._so3 import yaw_jacobian
    from .attitude import roll_pitch_model
    from .depth import depth_model
    from .dvl import dvl_model
    from .heading import compass_model, heading_model
    from .models import depth_of_sensor, dvl_velocity, heading_of
    from .position import position_model
    from .relative import relative_motion_model

_LAZY = {
    "yaw_jacobian": "._so3",
    "roll_pitch_model": ".attitude",
    "depth_model": ".depth",
    "dvl_model": ".dvl",
    "compass_model": ".heading",
    "heading_model": ".heading",
    "depth_of_sensor": ".models",
    "dvl_velocity": ".models",
    "heading_of": ".models",
    "position_model": ".position",
    "relative_motion_model": ".relative",
}
"""The compiled (and numpy) models, imported on first use."""


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(mod, __name__), name)
    globals()[name] = value
    return value


__all__ = [
    "REGISTRY",
    "SENSORS",
    "STREAMS",
    "NpzArray",
    "SensorKind",
    "SimHook",
    "StreamSchema",
    "TableColumn",
    "kinds",
    "register",
    "register_stream",
    "sensor",
    "unregister",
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
