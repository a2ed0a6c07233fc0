"""The pressure depth sensor as a sensor kind: its stream ``depth.csv``, section and simulator hook.

Its measurement model is compiled in :mod:`auvnav.sensors.depth` (named by ``models``).
"""

from __future__ import annotations

from ...types import DepthSamples, DepthSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "depth",
    "depth",
    "aiding",
    "pressure depth, depth.csv",
    models=("depth_model",),
    schema=StreamSchema(
        "depth",
        "depth.csv",
        "table",
        DepthSamples,
        DepthSpec,
        columns=(TableColumn("t_s", "s", "t"), TableColumn("depth_m", "m", "depth")),
        joinable=True,
        description="depth of the sensor below the surface",
    ),
    sim=SimHook("simulate_depth", "depth", seed_slot=3),
)
