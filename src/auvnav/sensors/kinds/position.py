"""Position fixes (USBL, GPS, NavSatFix) as a sensor kind: stream ``position.csv``, section, simulator hook.

Its measurement model is compiled in :mod:`auvnav.sensors.position` (named by ``models``).
"""

from __future__ import annotations

from ...types import PositionFixes, PositionSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

_COV = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

KIND = SensorKind(
    "position",
    "position",
    "aiding",
    "absolute position fixes (USBL, GPS), position.csv",
    models=("position_model",),
    schema=StreamSchema(
        "position",
        "position.csv",
        "table",
        PositionFixes,
        PositionSpec,
        columns=(
            TableColumn("t_s", "s", "t"),
            TableColumn("north_m", "m", "pos_n", 0),
            TableColumn("east_m", "m", "pos_n", 1),
            TableColumn("down_m", "m", "pos_n", 2, allow_nan=True),
            *(
                TableColumn(
                    f"cov_{'ned'[i]}{'ned'[j]}_m2",
                    "m^2",
                    "cov_n",
                    (i, j),
                    allow_nan=j == 2,
                    nan_with="down_m" if j == 2 else None,
                )
                for i, j in _COV
            ),
        ),
        description="sensor position in n with its covariance; down_m nan for a horizontal-only fix",
    ),
    sim=SimHook("simulate_usbl", "usbl", seed_slot=9),
)
