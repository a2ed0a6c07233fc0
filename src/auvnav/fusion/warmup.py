"""Compile the fusion kernels once per install, off the critical path (numba ``cache=True``; layer L5).

The filter's epoch loop and the smoother (:mod:`auvnav.fusion._kernel`, with the compiled sensor models of
:mod:`auvnav.sensors`) compile on their first call on a machine: tens of seconds. A run started on a
fresh install hands :func:`warm_fusion_kernels` to a worker at once (:func:`auvnav.pipeline.start_kernel_warmup`),
so that the compilation overlaps the simulation or the camera work; the run's first filter then loads the cache.

Public API
----------
``fusion_kernels_cached() -> bool``
    Whether this install compiled the fusion kernels of the current source (auvnav's stamp,
    :mod:`auvnav.kernelstamp`).
``mark_fusion_kernels_compiled() -> None``
    Leave that stamp (after a warm-up, or after any ESKF run: its kernels are compiled then).
``warm_fusion_kernels(config=None) -> float``
    Filter and smooth a 6 s simulated mission (with one relative-motion source, so the cloning path compiles
    too); returns the seconds it took.
``warm_fusion_parts() -> float``
    Compile the kernel's independent parts (the sensors' measurement models, the rotation helpers, the update,
    the smoother's loop) by calling each on tiny arrays of the types the filter passes; returns the seconds.

Run :func:`warm_fusion_parts` in a second worker at the same time as :func:`warm_fusion_kernels`: it writes
those parts to numba's on-disk cache (``cache=True``) while the first worker simulates its mission and compiles
the epoch loop's own pieces, and when the epoch loop reaches a part that is already there, numba loads it from
the cache instead of compiling it (a part both reach first is compiled twice, once in each; nothing is lost but
CPU). The epoch loop itself, and the linking of the parts into it, stays in the first worker.
"""

from __future__ import annotations

import time
from types import ModuleType

import numpy as np

from ..kernelstamp import kernels_cached, mark_kernels_compiled
from ..types import RelativeMotions
from .config import FusionConfig

__all__ = ["fusion_kernels_cached", "mark_fusion_kernels_compiled", "warm_fusion_kernels", "warm_fusion_parts"]


def _modules() -> tuple[ModuleType, ...]:
    from ..sensors import _so3, attitude, depth, dvl, heading, position, relative
    from . import _kernel

    return (_kernel, _so3, attitude, depth, dvl, heading, position, relative)


def fusion_kernels_cached() -> bool:
    """Whether this install has compiled the fusion kernels of the current source (auvnav's stamp)."""
    return kernels_cached("fusion", _modules())


def mark_fusion_kernels_compiled() -> None:
    """Leave the stamp that the fusion kernels of this source are in numba's cache (best effort)."""
    mark_kernels_compiled("fusion", _modules())


def warm_fusion_kernels(config: FusionConfig | None = None) -> float:
    """Compile (and cache on disk) the fusion kernels by filtering and smoothing a short simulated mission.

    Run in a worker while the main process simulates or reads its bundle, so that the first filter of the run
    loads the cache instead of compiling. Returns the seconds it took.
    """
    from ..sim import make_sim_config, simulate
    from .filter import run_filter

    t0 = time.perf_counter()
    # the coarsest floor texture and height field: the world only serves the camera and the sonar, which are off,
    # and the default 1 cm texture of the 50 m x 20 m pool was most of the simulation's time here (~2-3 s CPU)
    sim = {
        "camera": {"enabled": False},
        "sonar": {"enabled": False},
        "pool": {"texture_res_m": 0.2, "height_res_m": 1.0},
    }
    b = simulate(make_sim_config(sim, duration_s=6.0), seed=0).bundle
    tr = b.truth
    k = np.arange(0, len(tr), max(1, len(tr) // 4))
    rel = RelativeMotions(
        t0=tr.t[k[:-1]],
        t1=tr.t[k[1:]],
        delta=np.zeros((k.size - 1, 3)),
        cov=np.tile(np.diag([1.0, 1.0, 0.1]), (k.size - 1, 1, 1)),
        source="camera",
    )
    run_filter(b, config, name="warm-up")
    run_filter(b, config, relative=[rel], smooth=True, name="warm-up")
    mark_fusion_kernels_compiled()
    return time.perf_counter() - t0


def warm_fusion_parts() -> float:
    """Compile (and cache on disk) the fusion kernel's parts that have a Python entry point, in the order the
    epoch loop needs them, each on tiny writable C-contiguous float64 arrays (the one signature the filter
    uses: see ``auvnav.fusion.filter._fixed``). Returns the seconds it took."""
    from ..sensors import _so3, attitude, depth, dvl, heading, position, relative
    from . import _kernel

    t0 = time.perf_counter()
    # in the order the epoch loop needs them: the first worker spends its first seconds simulating its mission and
    # compiling the propagation, so that each part is in the cache before the epoch loop asks for it (measured
    # against the reverse order: the first worker's CPU 13.3 s against 14.6 s, loaded)
    v = np.zeros(3)
    R = np.eye(3)
    _so3.exp_so3(v)
    _so3.skew(v)
    dvl.dvl_model(v, R, v.copy(), v.copy(), R.copy(), 0.0)
    depth.depth_model(v, R, v.copy())
    heading.compass_model(R, 0.0, np.zeros(4))
    _so3.wrap_angle(0.0)
    attitude.roll_pitch_model(R)
    position.position_model(v, R, v.copy())
    relative.relative_motion_model(v, R, v.copy(), R.copy())
    n = 15
    H = np.zeros((1, n))
    H[0, 2] = 1.0
    _kernel._update(np.eye(n), H, np.zeros(1), np.eye(1), 1.0, True)
    # the smoother's loop on a 2-epoch history of a 15-state filter
    xs = np.zeros((2, 12))
    Rs = np.tile(np.eye(3), (2, 1, 1))
    Pp = np.tile(np.eye(n), (2, 1, 1))
    _kernel.rts_loop(
        xs,
        Rs,
        np.zeros((2, 0)),
        np.zeros((2, 0)),
        Pp,
        Pp.copy(),
        Pp[:1].copy(),
        np.zeros((2, 12)),
        Rs.copy(),
        Pp.copy(),
    )
    return time.perf_counter() - t0
