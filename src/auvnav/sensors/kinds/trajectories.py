"""The two trajectory streams of a bundle, ``truth.csv`` and ``reference.csv``: declared like the sensors' streams.

They are no sensor kind (``--sensors`` does not name them): the ground truth of a simulation and a reference
(e.g. GPS) of a real log, read by the evaluation. Their ``mission.toml`` sections hold only ``file`` and
``mount`` (:class:`auvnav.types.mission.SensorSpec`).
"""

from __future__ import annotations

from ...types import Trajectory
from ...types.mission import SensorSpec
from ..registry import StreamSchema, TableColumn

__all__ = ["REFERENCE", "TRUTH"]

_COV = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_COLUMNS = (
    TableColumn("t_s", "s", "t"),
    *(TableColumn(f"{a}_m", "m", "pos_n", i) for i, a in enumerate(("north", "east", "down"))),
    *(TableColumn(f"{a}_rad", "rad", "rpy", i, required=False) for i, a in enumerate(("roll", "pitch", "yaw"))),
    *(TableColumn(f"vel_{a}_m_s", "m/s", "vel_n", i, required=False) for i, a in enumerate(("north", "east", "down"))),
    *(TableColumn(f"cov_{'ned'[i]}{'ned'[j]}_m2", "m^2", "pos_cov_n", (i, j), required=False) for i, j in _COV),
)


def _trajectory(name: str, file: str, description: str) -> StreamSchema:
    return StreamSchema(
        name,
        file,
        "table",
        Trajectory,
        SensorSpec,
        columns=_COLUMNS,
        rotations=(("rpy", "att"),),
        constants=(("name", name),),
        description=description,
    )


TRUTH = _trajectory("truth", "truth.csv", "ground-truth trajectory (position, optional attitude, velocity, covariance)")
REFERENCE = _trajectory("reference", "reference.csv", "reference trajectory (e.g. GPS fixes)")
