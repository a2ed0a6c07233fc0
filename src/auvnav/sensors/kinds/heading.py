"""The compass as a sensor kind (``heading``): its stream ``heading.csv``, section and simulator hook.

Its measurement model is compiled in :mod:`auvnav.sensors.heading` (named by ``models``).
"""

from __future__ import annotations

from ...types import HeadingSamples, HeadingSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "heading",
    "heading",
    "aiding",
    "compass heading, heading.csv",
    models=("compass_model", "heading_model"),
    schema=StreamSchema(
        "heading",
        "heading.csv",
        "table",
        HeadingSamples,
        HeadingSpec,
        columns=(TableColumn("t_s", "s", "t"), TableColumn("yaw_rad", "rad", "yaw")),
        joinable=True,
        description="compass heading (yaw of b from north)",
    ),
    sim=SimHook("simulate_heading", "heading", seed_slot=4),
)
