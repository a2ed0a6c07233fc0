"""Compile the sonar front end's numba kernels once per install, in a worker, off the sonar task's path (layer L4).

The sonar kernels (:mod:`auvnav.sonar._kernels`: image formation, footprints, the correlation's coarse-to-fine
climb, the point matcher's search) compile on their first call on a machine, several seconds of CPU. In a run the
sonar task starts only when the prior aided-INS pass is done, and then compiled them first;
:func:`auvnav.pipeline.start_kernel_warmup` instead hands :func:`warm_sonar_kernels` to a worker at the start of
the run, so that the sonar task loads numba's on-disk cache (``cache=True``).

The warm-up registers one planted pair of full-circle scans (:func:`auvnav.sonar.synthetic.circle_pair`, Micron
geometry) through :func:`auvnav.sonar.sonar_relative_motions` with the run's ``[sonar]`` configuration, with a
trajectory prior (the path of a run with an IMU: the returns in float32) and/or without one (the sonar compensating
its own motion: float64), so that it reaches the kernels, and their argument types, that a run's sonar task
reaches. A run takes one of the two paths, so the caller that knows which (``trajectory=True`` / ``False``)
compiles only that one; each path leaves a stamp of its own, so a stamp of one never skips the other's warm-up.

Public API
----------
``sonar_kernels_cached(trajectory=None) -> bool``
    Whether this install compiled the sonar kernels of the current source for the path with a trajectory prior
    (True), without one (False) or both (None) (auvnav's stamps, :mod:`auvnav.kernelstamp`).
``mark_sonar_kernels_compiled(trajectory=None) -> None``
    Leave that path's stamp (None: both).
``warm_sonar_kernels(config=None, trajectory=None) -> float``
    Compile the kernels of that path (None: both) on the planted pair and leave its stamp; returns the seconds.
"""

from __future__ import annotations

import time
from types import ModuleType

import numpy as np

from ..errors import AuvnavError
from ..kernelstamp import kernels_cached, mark_kernels_compiled
from .config import SonarConfig

__all__ = ["mark_sonar_kernels_compiled", "sonar_kernels_cached", "warm_sonar_kernels"]


def _modules() -> tuple[ModuleType, ...]:
    from . import _kernels

    return (_kernels,)


def _paths(trajectory: bool | None) -> tuple[bool, ...]:
    return (True, False) if trajectory is None else (bool(trajectory),)


def _kind(with_trajectory: bool) -> str:
    """The stamp's kind of one path: ``sonar-trajectory`` (an outside prior) or ``sonar-self`` (none)."""
    return "sonar-trajectory" if with_trajectory else "sonar-self"


def sonar_kernels_cached(trajectory: bool | None = None) -> bool:
    """Whether this install has compiled the sonar kernels of the current source (auvnav's stamp).

    ``trajectory`` True: for a sonar task with an outside trajectory prior; False: without one; None: both.
    """
    return all(kernels_cached(_kind(p), _modules()) for p in _paths(trajectory))


def mark_sonar_kernels_compiled(trajectory: bool | None = None) -> None:
    """Leave the stamp that the sonar kernels of this source (that path; None: both) are in numba's cache."""
    for p in _paths(trajectory):
        mark_kernels_compiled(_kind(p), _modules())


def warm_sonar_kernels(config: SonarConfig | None = None, trajectory: bool | None = None) -> float:
    """Compile (and cache on disk) the sonar kernels by registering a planted pair of scans; returns the seconds.

    ``config`` is the run's ``[sonar]`` section (its matcher decides which kernels a run needs). ``trajectory``
    True registers the pair only with a trajectory prior (the path of a run with an IMU), False only without
    (self-compensation: a sonar-only log), None both (a caller that does not know). Each path registered leaves
    its stamp; a configuration under which the planted pair cannot be registered only leaves the rest to the
    run's sonar task (no stamp for that path).
    """
    from .odometry import sonar_relative_motions
    from .synthetic import circle_pair

    t0 = time.perf_counter()
    pings, truth = circle_pair(np.array([0.3, 0.1, 0.05]))
    for with_trajectory in _paths(trajectory):
        try:
            sonar_relative_motions(pings, None, config, trajectory=truth if with_trajectory else None)
        except AuvnavError:  # the warm-up is an optimisation: the run's sonar task compiles what is left
            continue
        mark_sonar_kernels_compiled(with_trajectory)
    return time.perf_counter() - t0
