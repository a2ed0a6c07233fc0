"""``simulate(config, seed=...)``: world + truth + every enabled sensor -> a :class:`SimResult`."""

from __future__ import annotations

import resource
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..types import MissionBundle, MissionInfo, MissionMeta
from .camera import simulate_camera
from .config import SimConfig, check_config
from .nav import (
    ImuErrors,
    simulate_altimeter,
    simulate_depth,
    simulate_dvl,
    simulate_heading,
    simulate_imu,
    simulate_mru,
    simulate_usbl,
)
from .sonar import simulate_sonar
from .trajectory import TruthTrajectory, plan_path
from .world import World, make_pool, make_survey

__all__ = ["Progress", "SimResult", "build_world", "plan_truth", "simulate"]

Progress = Callable[[str, float], None]
"""Progress callback: ``progress(stage, fraction_done)`` with fraction in [0, 1] over the whole simulation."""

# independent random streams, one per component, so enabling a sensor never changes another's noise
_STREAMS = ("world", "imu", "dvl", "depth", "heading", "mru", "altimeter", "sonar", "camera", "usbl")


@dataclass(frozen=True, eq=False)
class SimResult:
    """What :func:`simulate` returns.

    Attributes
    ----------
    bundle : MissionBundle
        The mission: ``meta`` (true mountings and noise figures), every simulated stream, ``truth``.
    world : World
        The scenario map (``world.save(bundle_dir / "world.npz")`` writes it with a PNG).
    truth : TruthTrajectory
        The exact continuous-time truth (``truth.state(t)`` at any time).
    imu_errors : ImuErrors or None
        The realised IMU biases and scale factors.
    timings : dict of str to float
        Wall-clock seconds spent per component.
    cpu_timings : dict of str to float
        CPU seconds per component (this process and its camera workers): comparable on a loaded machine.
    config : SimConfig
    seed : int
    """

    bundle: MissionBundle
    world: World
    truth: TruthTrajectory
    imu_errors: ImuErrors | None
    timings: dict[str, float] = field(default_factory=dict)
    cpu_timings: dict[str, float] = field(default_factory=dict)
    config: SimConfig | None = None
    seed: int = 0


def build_world(config: SimConfig, rng: np.random.Generator) -> World:
    """The scenario world of ``config.scenario``."""
    return make_pool(config.pool, rng) if config.scenario == "pool" else make_survey(config.survey, rng)


def plan_truth(config: SimConfig, world: World) -> TruthTrajectory:
    """The truth trajectory of ``config.trajectory`` inside the world's extent minus the margin."""
    n0, n1, e0, e1 = world.extent
    m = config.trajectory.margin_m
    floor = world.flat_floor_down if world.flat_floor_down is not None else float(np.median(world.bare_down))
    return plan_path(
        (n0 + m, n1 - m, e0 + m, e1 - m),
        config.trajectory,
        duration_s=config.duration_s,
        floor_down=floor,
        gravity=config.gravity_m_s2,
        floor_fn=None if world.flat_floor_down is not None else world.floor_at,
    )


def simulate(
    config: SimConfig,
    *,
    seed: int,
    progress: Progress | None = None,
    camera_dir: str | Path | None = None,
) -> SimResult:
    """Simulate a mission: the world, the truth trajectory and every enabled sensor.

    Deterministic for a given ``config`` and ``seed``: each component draws from its own child of
    ``numpy.random.SeedSequence(seed)``, so switching one sensor off leaves the others' data unchanged.

    Parameters
    ----------
    config : SimConfig
        Scenario, trajectory and sensor sections (checked by :func:`auvnav.sim.config.check_config`).
    seed : int
        Seed (>= 0).
    progress : callable, optional
        ``progress(stage, fraction)``, called as the work proceeds (the CLI draws a bar with it).
    camera_dir : str or Path, optional
        Folder the camera images are written into (e.g. ``BundleWriter.camera_dir``); without it the frames are
        kept in memory (``bundle.camera.images``), allowed only up to 2 GiB of images.

    Returns
    -------
    SimResult

    Raises
    ------
    ConfigError
        Inconsistent configuration or a negative seed.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"sim seed: expected an integer >= 0, got {seed!r}")
    check_config(config)
    children = np.random.SeedSequence(int(seed)).spawn(len(_STREAMS))
    rngs = {k: np.random.default_rng(c) for k, c in zip(_STREAMS, children, strict=True)}
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    cpu_start = [_cpu_now()]
    weights = {"world": 0.03, "truth": 0.02, "imu": 0.03, "nav": 0.02, "sonar": 0.2, "camera": 0.7}
    done = [0.0]

    def step(stage: str, frac: float = 1.0) -> None:
        if progress is not None:
            progress(stage, min(1.0, done[0] + weights.get(stage, 0.0) * frac))

    def finish(stage: str, t0: float) -> None:
        timings[stage] = timings.get(stage, 0.0) + time.perf_counter() - t0
        now = _cpu_now()
        cpu[stage] = cpu.get(stage, 0.0) + now - cpu_start[0]
        cpu_start[0] = now
        done[0] += weights.get(stage, 0.0)
        step(stage, 0.0)

    t0 = time.perf_counter()
    cpu_start[0] = _cpu_now()
    world = build_world(config, rngs["world"])
    finish("world", t0)
    t0 = time.perf_counter()
    truth = plan_truth(config, world)
    truth_traj = truth.sample(config.trajectory.truth_rate_hz)
    finish("truth", t0)
    streams: dict[str, object] = {"truth": truth_traj}
    specs: dict[str, object] = {"truth": {"file": "truth.csv"}}
    imu_errors = None
    if config.imu.enabled:
        t0 = time.perf_counter()
        streams["imu"], specs["imu"], imu_errors = simulate_imu(truth, config.imu, rngs["imu"])
        finish("imu", t0)
    t0 = time.perf_counter()
    if config.dvl.enabled:
        streams["dvl"], specs["dvl"] = simulate_dvl(truth, world, config.dvl, rngs["dvl"])
    if config.depth.enabled:
        streams["depth"], specs["depth"] = simulate_depth(truth, config.depth, rngs["depth"])
    if config.heading.enabled:
        streams["heading"], specs["heading"] = simulate_heading(truth, config.heading, rngs["heading"])
    if config.mru.enabled:
        streams["attitude"], specs["attitude"] = simulate_mru(truth, config.mru, rngs["mru"])
    if config.altimeter.enabled:
        streams["altimeter"], specs["altimeter"] = simulate_altimeter(truth, world, config.altimeter, rngs["altimeter"])
    if config.usbl.enabled:
        streams["position"], specs["position"], _ = simulate_usbl(truth, config.usbl, rngs["usbl"])
    finish("nav", t0)
    if config.sonar.enabled:
        t0 = time.perf_counter()
        streams["sonar"], specs["sonar"] = simulate_sonar(
            truth, world, config.sonar, rngs["sonar"], progress=lambda f: step("sonar", f)
        )
        finish("sonar", t0)
    if config.camera.enabled:
        t0 = time.perf_counter()
        streams["camera"], specs["camera"] = simulate_camera(
            truth, world, config.camera, rngs["camera"], camera_dir=camera_dir, progress=lambda f: step("camera", f)
        )
        finish("camera", t0)
    meta = MissionMeta(
        mission=MissionInfo(
            name=f"sim-{config.scenario}",
            description=(
                f"auvnav simulator: {config.scenario} scenario, {config.trajectory.pattern} pattern, "
                f"{config.duration_s:g} s, IMU grade {config.imu.grade}"
            ),
            source=f"auvnav.sim seed={int(seed)}",
        ),
        **specs,
    )
    bundle = MissionBundle(meta=meta, **streams)
    if progress is not None:
        progress("done", 1.0)
    return SimResult(bundle, world, truth, imu_errors, timings, cpu, config, int(seed))


def _cpu_now() -> float:
    """CPU seconds used so far by this process and its finished children."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime
