"""Compile the camera front end's numba kernels once per install, in one worker (layer L4).

The RANSAC and NCC kernels (:mod:`auvnav.vision._kernels`) compile on their first call on a machine. When a run's
camera chunks start in several workers at once on a fresh install, each would compile the same kernels;
:func:`auvnav.pipeline.start_kernel_warmup` instead hands :func:`warm_vision_kernels` (every kernel once on tiny
inputs, :func:`auvnav.vision.warm_up_kernels`: it compiles the signatures a real run calls, so that a run's pairs
compile nothing afterwards) to one worker first, and the chunks load the cache.

Public API
----------
``vision_kernels_cached() -> bool``
    Whether this install compiled the camera kernels of the current source (auvnav's stamp,
    :mod:`auvnav.kernelstamp`).
``mark_vision_kernels_compiled() -> None``
    Leave that stamp.
``warm_vision_kernels(bundle=None, config=None) -> float``
    Compile the kernels (on tiny inputs, or by registering the first three frame pairs of ``bundle``: a mission
    with camera frames, an altimeter and, when it has one, an attitude stream) and leave the stamp; returns the
    seconds it took.
"""

from __future__ import annotations

import time
from types import ModuleType

from ..kernelstamp import kernels_cached, mark_kernels_compiled
from ..types import MissionBundle
from .config import VisionConfig

__all__ = ["mark_vision_kernels_compiled", "vision_kernels_cached", "warm_vision_kernels"]


def _modules() -> tuple[ModuleType, ...]:
    from . import _kernels

    return (_kernels,)


def vision_kernels_cached() -> bool:
    """Whether this install has compiled the camera kernels of the current source (auvnav's stamp)."""
    return kernels_cached("vision", _modules())


def mark_vision_kernels_compiled() -> None:
    """Leave the stamp that the camera kernels of this source are in numba's cache (best effort)."""
    mark_kernels_compiled("vision", _modules())


def warm_vision_kernels(bundle: MissionBundle | None = None, config: VisionConfig | None = None) -> float:
    """Compile (and cache on disk) the camera kernels, on tiny inputs or on the first three frame pairs of ``bundle``.

    Returns the seconds it took. Without a bundle no mission has to be simulated first (in the pipeline's worker,
    the 2 s mission it used was about 4 s of CPU next to 4 s of compilation, loaded); a run's pairs compile nothing
    after either.
    """
    t0 = time.perf_counter()
    if bundle is None:
        from ._kernels import warm_up

        warm_up()
        mark_vision_kernels_compiled()
        return time.perf_counter() - t0
    from .egomotion import camera_relative_motions

    camera_relative_motions(
        bundle.camera,
        bundle.meta.camera,
        altimeter=bundle.altimeter,
        attitude=bundle.attitude,
        config=config,
        every=1,
        pairs=slice(0, 3),
    )
    mark_vision_kernels_compiled()
    return time.perf_counter() - t0
