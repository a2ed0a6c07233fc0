"""The altimeter (range to the sea floor) as a sensor kind: its stream ``altimeter.csv`` and simulator hook.

Role ``support``: the camera front end reads it to scale its motions (no estimator update uses it). Its noise is
the ``[altimeter]`` section of ``mission.toml`` (:class:`auvnav.types.AltimeterSpec`).
"""

from __future__ import annotations

from ...types import AltimeterSamples, AltimeterSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "altimeter",
    "altimeter",
    "support",
    "altitude above the floor (scales the camera), altimeter.csv",
    schema=StreamSchema(
        "altimeter",
        "altimeter.csv",
        "table",
        AltimeterSamples,
        AltimeterSpec,
        columns=(
            TableColumn("t_s", "s", "t"),
            TableColumn("altitude_m", "m", "altitude", allow_nan=True, nan_unless_flag="valid"),
            TableColumn("valid", "1", "valid", kind="flag", required=False, default_finite_of="altitude_m"),
        ),
        invalid=("valid",),
        joinable=True,
        description="range to the floor; valid 0 (or nan without the column) when there is no bottom",
    ),
    sim=SimHook("simulate_altimeter", "altimeter", seed_slot=6, args=("truth", "world", "config", "rng")),
)
