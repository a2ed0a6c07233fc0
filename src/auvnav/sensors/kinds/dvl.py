"""The DVL (bottom-track velocity) as a sensor kind: its stream ``dvl.csv``, section and simulator hook.

Its measurement model is compiled in :mod:`auvnav.sensors.dvl` (named by ``models``).
"""

from __future__ import annotations

from ...types import DvlSamples, DvlSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "dvl",
    "dvl",
    "aiding",
    "Doppler velocity log bottom-track velocity, dvl.csv",
    models=("dvl_model",),
    schema=StreamSchema(
        "dvl",
        "dvl.csv",
        "table",
        DvlSamples,
        DvlSpec,
        columns=(
            TableColumn("t_s", "s", "t"),
            *(
                TableColumn(f"vel_{a}_m_s", "m/s", "vel_d", i, allow_nan=True, nan_unless_flag=f"valid_{a}")
                for i, a in enumerate("xyz")
            ),
            *(TableColumn(f"valid_{a}", "1", "valid", i, kind="flag") for i, a in enumerate("xyz")),
        ),
        invalid=("valid_x", "valid_y", "valid_z"),
        joinable=True,
        description="velocity over ground in the DVL's axes; valid 0 (and nan) without bottom lock",
    ),
    sim=SimHook("simulate_dvl", "dvl", seed_slot=2, args=("truth", "world", "config", "rng")),
)
