"""The AHRS / MRU as a sensor kind (``attitude``): its stream ``attitude.csv``, section and simulator hook.

Its measurement model is compiled in :mod:`auvnav.sensors.attitude` (named by ``models``).
"""

from __future__ import annotations

from ...types import AttitudeSamples, AttitudeSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "attitude",
    "attitude",
    "aiding",
    "AHRS/MRU roll, pitch (and yaw), attitude.csv",
    models=("roll_pitch_model",),
    schema=StreamSchema(
        "attitude",
        "attitude.csv",
        "table",
        AttitudeSamples,
        AttitudeSpec,
        columns=(
            TableColumn("t_s", "s", "t"),
            TableColumn("roll_rad", "rad", "rpy", 0),
            TableColumn("pitch_rad", "rad", "rpy", 1),
            TableColumn("yaw_rad", "rad", "rpy", 2, allow_nan=True),
        ),
        invalid=("yaw_rad",),
        joinable=True,
        description="roll, pitch and (nan when it gives none) yaw of b",
    ),
    sim=SimHook("simulate_mru", "mru", seed_slot=5),
)
