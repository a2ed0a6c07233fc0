"""The mechanically scanned imaging sonar as a sensor kind: its stream ``sonar.npz`` and simulator hook.

Role ``relative``: the front end (:mod:`auvnav.sonar`, paper Section III) turns the pings into scan-to-scan
motions and loop closures. Its geometry is the ``[sonar]`` section of ``mission.toml``
(:class:`auvnav.types.SonarSpec`); per-ping settings that change mid-log are arrays of the archive.
"""

from __future__ import annotations

from ...types import SonarPings, SonarSpec
from ..registry import NpzArray, SensorKind, SimHook, StreamSchema

__all__ = ["KIND"]

KIND = SensorKind(
    "sonar",
    "sonar",
    "relative",
    "imaging-sonar scan registration and loop closures, sonar.npz",
    models=("relative_motion_model",),
    schema=StreamSchema(
        "sonar",
        "sonar.npz",
        "sonar.npz",
        SonarPings,
        SonarSpec,
        arrays=(
            NpzArray("t", "s", "(N,)"),
            NpzArray("angle", "rad", "(N,)"),
            NpzArray("bins", "1", "(N, B)"),
            NpzArray("n_bins", "1", "(N,)", required=False),
            NpzArray("range0", "m", "(N,) or scalar", required=False),
            NpzArray("bin_size", "m", "(N,) or scalar"),
        ),
        description="ping times, head angles, echo intensities and the range of each bin",
    ),
    sim=SimHook(
        "simulate_sonar",
        "sonar",
        seed_slot=7,
        args=("truth", "world", "config", "rng"),
        kwargs=("progress",),
        stage="sonar",
    ),
)
