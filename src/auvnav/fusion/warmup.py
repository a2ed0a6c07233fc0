"""Compile the fusion kernels once per install, off the critical path (numba ``cache=True``; layer L5).

The filter's epoch loop and the smoother (:mod:`auvnav.fusion._kernel`, with the compiled sensor models of
:mod:`auvnav.sensors`) compile on their first call on a machine: tens of seconds. A run started on a
fresh install hands :func:`warm_fusion_kernels` to a worker at once (:func:`auvnav.pipeline.start_kernel_warmup`),
so that the compilation overlaps the simulation or the camera work; the run's first filter then loads the cache.
An install whose ahead-of-time build of the kernels the fusion calls from Python is valid (:mod:`auvnav.fusion._aot`,
built by ``pip install``) needs none of this: :func:`fusion_kernels_cached` is then true and no warm-up starts.

Public API
----------
``fusion_kernels_cached() -> bool``
    Whether the fusion kernels need no compiling: the install's ahead-of-time build of them is valid
    (:func:`auvnav.fusion._aot.kernels`), or numba's cache holds them for the current source (auvnav's stamp,
    :mod:`auvnav.kernelstamp`).
``fusion_kernel_path_note() -> str``
    One line: whether the fusion kernels come from the ahead-of-time build or numba's JIT, and why
    (:func:`auvnav.fusion._aot.kernel_path_note`).
``mark_fusion_kernels_compiled() -> None``
    Leave that stamp (after a warm-up, or after any ESKF run: its kernels are compiled then).
``warm_fusion_kernels(config=None) -> float``
    Compile the filter's epoch loop (with every piece it calls) and the smoother's loop for the one signature
    :func:`auvnav.fusion.run_filter` uses (numba's ``Dispatcher.compile``, no mission filtered); returns the
    seconds it took.
``warm_fusion_parts() -> float``
    Compile the epoch loop's pieces (with the sensors' measurement models and the rotation helpers they call) and
    the smoother's loop with the argument types the filter passes (numba's ``Dispatcher.compile``), the loop's
    pieces in the reverse of the order in which the loop reaches them; returns the seconds.

Run :func:`warm_fusion_parts` in a second worker at the same time as :func:`warm_fusion_kernels`: it writes
those pieces to numba's on-disk cache (``cache=True``) from the loop's last piece backwards while the first worker
compiles the epoch loop from its first piece forwards; when the epoch loop reaches a
piece that is already there, numba loads it from the cache instead of compiling it, so the two workers meet in the
middle (a piece both reach at the same time is compiled twice, once in each; nothing is lost but CPU). The epoch
loop itself, and the linking of the pieces into it, stays in the first worker.
"""

from __future__ import annotations

import time
from types import ModuleType

from ..kernelstamp import kernels_cached, mark_kernels_compiled
from ._aot import CLONES_SMOOTH, FILTER_LOOP, RTS_LOOP, kernels, signature
from ._aot import kernel_path_note as fusion_kernel_path_note
from .config import FusionConfig

__all__ = [
    "fusion_kernel_path_note",
    "fusion_kernels_cached",
    "mark_fusion_kernels_compiled",
    "warm_fusion_kernels",
    "warm_fusion_parts",
]


def _modules() -> tuple[ModuleType, ...]:
    from ..sensors import _so3, attitude, depth, dvl, heading, position, relative
    from . import _kernel

    return (_kernel, _so3, attitude, depth, dvl, heading, position, relative)


def fusion_kernels_cached() -> bool:
    """Whether the fusion kernels need no compiling: they come from the install's ahead-of-time build
    (:mod:`auvnav.fusion._aot`), or numba's cache holds them for the current source (auvnav's stamp)."""
    return kernels().aot or kernels_cached("fusion", _modules())


def mark_fusion_kernels_compiled() -> None:
    """Leave the stamp that the fusion kernels of this source are in numba's cache (best effort)."""
    mark_kernels_compiled("fusion", _modules())


def warm_fusion_kernels(config: FusionConfig | None = None) -> float:
    """Compile (and cache on disk) the filter's epoch loop, with every piece it calls, and the smoother's loop.

    Each by numba's public ``Dispatcher.compile`` with the argument types :func:`auvnav.fusion.run_filter` passes
    (its one signature whatever the sensors and the configuration, ``auvnav.fusion.filter._fixed``; ``config`` is
    accepted for that reason and not needed), without a mission to filter: no simulation and no filter run before
    the compilation starts (they were about a second of CPU ahead of it). Run in a worker while the main process
    simulates or reads its bundle, so that the first filter of the run loads the cache instead of compiling.
    ``tests/test_fusion_warmup.py`` checks that a filter and a smoother run afterwards compile nothing. Returns the
    seconds it took.
    """
    from . import _kernel

    del config
    t0 = time.perf_counter()
    _kernel.filter_loop.compile(_signature(_FILTER_LOOP))
    _kernel.rts_loop.compile(_signature(_SMOOTHER[1]))
    mark_fusion_kernels_compiled()
    return time.perf_counter() - t0


# the filter's epoch loop: the argument types run_filter passes (codes of auvnav.fusion._aot.signature)
_FILTER_LOOP = FILTER_LOOP

# The epoch loop's compiled pieces with the argument types the loop calls them with (``auvnav.fusion.filter._fixed``:
# C-contiguous writable arrays), in the REVERSE of the order in which the loop's compilation reaches them (its calls
# in source order): the second worker starts at the loop's end while the first starts at its beginning, so that
# they meet in the middle and each piece is compiled once (the loop worker loads the rest from numba's on-disk
# cache). Codes: f1/f2/f3 float64 arrays of 1-3 dimensions, i1 int64 vectors, b1/b2 bool arrays, i8/f8/b scalars.
# ``tests/test_fusion_warmup.py`` checks that the loop then compiles none of these.
_LOOP_PIECES = (
    ("_store_history", "i8 f2 f1 f1 f1 f1 f1 i8 i8 i8 i8 i8 i8 i8 i8 f3 f2"),
    ("_store", "i8 f2 f1 f1 f2 f1 f1 f1 f1 f1 f1 f1 i8 i8 i8 i8 i8 i8 i8 i8 f2 f2 f3 f2 f2 f3 f2 f2"),
    ("_cov_bad", "f2 i8"),
    ("_drop_clones", "f2 i8 i8 i1 i1 f2 f3"),
    ("_feedback", "f1 f1 f1 f2 f1 f1 f1 f2 f1 f1 f1 f1 i8 i8 f2 f3 i8 i8 i8 i8 i8 i8 i8 i8"),
    ("_lockout", "f2 f1 i8 i8 i8 i8 i1 b1 i1 b b f1 f1 f8 f8 f8 f8 f8 f8 i8 b f3 i1 i1 i1 i1"),
    ("_update", "f2 f2 f1 f2 f8 b"),
    ("_clone", "f2 i8 i8 f1 f2 i1 f2 f3"),
    ("_ev_rel", "f2 i8 i8 f2 f3 f1 f2 i8 f1 f1 f2"),
    ("_ev_pos", "f2 f1 f2 i8 f1 f2 f1"),
    ("_ev_zupt", "f2 f1 f8"),
    ("_ev_att", "f2 f1 f2 f8"),
    ("_ev_yaw", "f2 f8 f2 f8 f1 i8 i8 f8"),
    ("_ev_depth", "f2 f8 f1 f2 f1 f8 i8 f8"),
    ("_ev_dvl", "f2 f1 b1 f1 f1 f1 f2 f1 f2 f8 f8 f8 i8 i8 i8"),
    ("_store_prior", "i8 f2 f2 f1 f1 f2 f1 f1 f3 f3 f3 f2"),
    ("_propagate", "i8 f2 f2 f1 f1 f2 f1 f1 f1 i8 f2 f1 f3 f2 f2 f3 f3 f3 f3 f3 b1 f1 f1 b f8 f2 f2 f2 f2 f2 f2 f2"),
)
# the rotation helpers (auvnav.sensors._so3) that the loop's first piece (the propagation) and many later pieces
# call: compiled first, while the first worker is still typing the loop itself, so that neither piece's compile in
# the two workers compiles them twice
_HELPERS = (
    ("mat_mul", "f2 f2"),
    ("exp_so3", "f1"),
    ("mat_vec", "f2 f1"),
    ("skew", "f1"),
    ("mat_mul_t", "f2 f2"),
    ("mat_t_vec", "f2 f1"),
    ("yaw_jacobian", "f2"),
    ("wrap_angle", "f8"),
)
# the smoother's loop, which the first worker needs last (after the epoch loop has run)
_SMOOTHER = ("rts_loop", RTS_LOOP)
# the smoother's clone-aware pass, forward and backward (runs with relative motions: smoother._smooth_clones)
_SMOOTHER_CLONES = (("clones_smooth", CLONES_SMOOTH),)
_signature = signature


def warm_fusion_parts(clones: bool = True) -> float:
    """Compile (and cache on disk) the epoch loop's pieces and the smoother's loop with the filter's signatures.

    Each is compiled by numba's public ``Dispatcher.compile`` with the argument types the filter passes (the one
    signature it uses: see ``auvnav.fusion.filter._fixed``): the rotation helpers most pieces call, then the loop's
    pieces from the last one the loop reaches to the first (see ``_LOOP_PIECES``), then the smoother's loop, then
    (``clones``: for a bundle with relative motions) the smoother's clone-aware pass (``_SMOOTHER_CLONES``, about
    7 s of CPU; a run without relative motions never calls it). Returns the seconds it took.
    """
    from ..sensors import _so3
    from . import _kernel

    t0 = time.perf_counter()
    for name, spec in _HELPERS:
        getattr(_so3, name).compile(_signature(spec))
    for name, spec in (*_LOOP_PIECES, _SMOOTHER, *(_SMOOTHER_CLONES if clones else ())):
        getattr(_kernel, name).compile(_signature(spec))
    return time.perf_counter() - t0
