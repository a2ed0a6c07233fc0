"""Compile the sonar front end's numba kernels once per install, in a worker, off the sonar task's path (layer L4).

The sonar kernels (:mod:`auvnav.sonar._kernels`: image formation, footprints, the correlation's coarse-to-fine
climb, the point matcher's search) compile on their first call on a machine, several seconds of CPU. In a run the
sonar task starts only when the prior aided-INS pass is done, and then compiled them first;
:func:`auvnav.pipeline.start_kernel_warmup` instead hands :func:`warm_sonar_kernels` to a worker at the start of
the run, so that the sonar task loads numba's on-disk cache (``cache=True``).

The warm-up registers one planted pair of full-circle scans (:func:`auvnav.sonar.synthetic.circle_pair`, Micron
geometry) through :func:`auvnav.sonar.sonar_relative_motions` with the run's ``[sonar]`` configuration, once with
a trajectory prior (the path of a run with an IMU) and once without (the sonar compensating its own motion), so
that it reaches the kernels, and their argument types, that a run's sonar task reaches.

Public API
----------
``sonar_kernels_cached() -> bool``
    Whether this install compiled the sonar kernels of the current source (auvnav's stamp,
    :mod:`auvnav.kernelstamp`).
``mark_sonar_kernels_compiled() -> None``
    Leave that stamp.
``warm_sonar_kernels(config=None) -> float``
    Compile the kernels on the planted pair and leave the stamp; returns the seconds it took.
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


def sonar_kernels_cached() -> bool:
    """Whether this install has compiled the sonar kernels of the current source (auvnav's stamp)."""
    return kernels_cached("sonar", _modules())


def mark_sonar_kernels_compiled() -> None:
    """Leave the stamp that the sonar kernels of this source are in numba's cache (best effort)."""
    mark_kernels_compiled("sonar", _modules())


def warm_sonar_kernels(config: SonarConfig | None = None) -> float:
    """Compile (and cache on disk) the sonar kernels by registering a planted pair of scans; returns the seconds.

    ``config`` is the run's ``[sonar]`` section (its matcher decides which kernels a run needs). A configuration
    under which the planted pair cannot be registered only leaves the rest to the run's sonar task (no stamp).
    """
    from .odometry import sonar_relative_motions
    from .synthetic import circle_pair

    t0 = time.perf_counter()
    pings, truth = circle_pair(np.array([0.3, 0.1, 0.05]))
    try:
        sonar_relative_motions(pings, None, config, trajectory=truth)
        sonar_relative_motions(pings, None, config)
    except AuvnavError:  # the warm-up is an optimisation: the run's sonar task compiles what is left
        return time.perf_counter() - t0
    mark_sonar_kernels_compiled()
    return time.perf_counter() - t0
