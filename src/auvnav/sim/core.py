"""``simulate(config, seed=...)``: world + truth + every enabled sensor -> a :class:`SimResult`.

The sensors are those of the registry (:data:`auvnav.sensors.REGISTRY`) that declare a simulator hook
(:class:`auvnav.sensors.SimHook`): its function of this package, its :class:`SimConfig` section, its seed slot and
timing stage. Nothing here lists the sensors.
"""

from __future__ import annotations

import importlib
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..sensors.registry import REGISTRY, SensorKind
from ..types import MissionBundle, MissionInfo, MissionMeta
from . import camera as _camera
from . import nav as _nav
from . import sonar as _sonar
from .config import SimConfig, check_config
from .nav import ImuErrors
from .trajectory import TruthTrajectory, plan_path
from .world import World, make_pool, make_survey

__all__ = ["Progress", "SimResult", "build_world", "plan_truth", "simulate"]

Progress = Callable[[str, float], None]
"""Progress callback: ``progress(stage, fraction_done)`` with fraction in [0, 1] over the whole simulation."""

_WORLD_SEED_SLOT = 0
"""The world's child of ``SeedSequence(seed)``; each sensor's is its hook's ``seed_slot`` (independent random
streams, one per component, so enabling or adding a sensor never changes another's noise)."""

_HOOK_MODULES = (_nav, _sonar, _camera)
"""Where a hook's ``function`` is looked up."""


def _hook_function(kind: SensorKind) -> Callable[..., tuple[object, ...]]:
    """The function a kind's hook names: one of this package's, or ``module:function`` of the kind's own."""
    assert kind.sim is not None
    name = kind.sim.function
    if ":" in name:
        mod_name, fn_name = name.split(":", 1)
        fn = getattr(importlib.import_module(mod_name), fn_name, None)
    else:
        fn = next((f for f in (getattr(m, name, None) for m in _HOOK_MODULES) if f is not None), None)
    if not callable(fn):
        raise ConfigError(f"sensor {kind.name!r}: simulator hook {name!r} is no function of auvnav.sim or its module")
    return fn  # type: ignore[no-any-return]


def _rng(seed: int, slot: int) -> np.random.Generator:
    """The generator of child ``slot`` of ``SeedSequence(seed)`` (``SeedSequence(seed).spawn(n)[slot]``)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(slot,)))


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
    world = build_world(config, _rng(int(seed), _WORLD_SEED_SLOT))
    finish("world", t0)
    t0 = time.perf_counter()
    truth = plan_truth(config, world)
    truth_traj = truth.sample(config.trajectory.truth_rate_hz)
    finish("truth", t0)
    streams: dict[str, object] = {"truth": truth_traj}
    specs: dict[str, object] = {"truth": {"file": "truth.csv"}}
    extras: dict[str, object] = {"imu_errors": None}
    hooked = [k for k in REGISTRY.values() if k.sim is not None]
    for i, kind in enumerate(hooked):
        hook = kind.sim
        assert hook is not None
        first = i == 0 or hooked[i - 1].sim.stage != hook.stage  # type: ignore[union-attr]
        last = i == len(hooked) - 1 or hooked[i + 1].sim.stage != hook.stage  # type: ignore[union-attr]
        shared = not (first and last)  # a stage of several sensors is timed even when all of them are off
        if first:
            t0 = time.perf_counter()
        section = getattr(config, hook.config) if hook.config is not None else None
        if section is None or section.enabled:
            stage = hook.stage
            ctx: dict[str, object] = {
                "truth": truth,
                "world": world,
                "config": section,
                "rng": _rng(int(seed), hook.seed_slot),
                "progress": lambda f, stage=stage: step(stage, f),
                "camera_dir": camera_dir,
            }
            res = _hook_function(kind)(*(ctx[a] for a in hook.args), **{k: ctx[k] for k in hook.kwargs})
            streams[kind.stream], specs[kind.stream] = res[0], res[1]
            if hook.extra is not None:
                extras[hook.extra] = res[2]
            if not shared:
                finish(stage, t0)
        if shared and last:
            finish(hook.stage, t0)
    imu_errors = extras["imu_errors"]
    meta = MissionMeta.with_sections(
        specs,
        mission=MissionInfo(
            name=f"sim-{config.scenario}",
            description=(
                f"auvnav simulator: {config.scenario} scenario, {config.trajectory.pattern} pattern, "
                f"{config.duration_s:g} s, IMU grade {config.imu.grade}"
            ),
            source=f"auvnav.sim seed={int(seed)}",
        ),
    )
    bundle = MissionBundle.with_streams(meta, streams)
    if progress is not None:
        progress("done", 1.0)
    return SimResult(bundle, world, truth, imu_errors, timings, cpu, config, int(seed))


def _cpu_now() -> float:
    """CPU seconds used so far by this process and its finished children."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime
