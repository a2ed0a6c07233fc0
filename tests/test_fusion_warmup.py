"""The fusion warm-ups (:func:`auvnav.fusion.warmup.warm_fusion_parts` in a second worker,
:func:`auvnav.fusion.warmup.warm_fusion_kernels` in the first) compile exactly the signatures the filter and the
smoother use: numba's on-disk cache hands the parts to the first worker, and both to a run's filter."""

from __future__ import annotations

import pytest

PARTS = """
from auvnav.fusion.warmup import warm_fusion_parts
warm_fusion_parts()
"""

KERNELS = """
from auvnav.fusion.warmup import fusion_kernels_cached, warm_fusion_kernels
assert not fusion_kernels_cached()
count_compiles()
warm_fusion_kernels()
assert fusion_kernels_cached()
"""

# a run's filters: every sensor kind the kernel has (USBL fixes too), the cloning of a relative-motion source,
# every optional state, the smoother
FILTERS = """
import numpy as np
from auvnav.fusion.config import FusionConfig
from auvnav.fusion.filter import run_filter
from auvnav.sim import make_sim_config, simulate
from auvnav.types import RelativeMotions
sim = {"camera": {"enabled": False}, "sonar": {"enabled": False}, "usbl": {"enabled": True},
       "pool": {"texture_res_m": 0.2, "height_res_m": 1.0}}
b = simulate(make_sim_config(sim, duration_s=6.0), seed=0).bundle
tr = b.truth
k = np.arange(0, len(tr), max(1, len(tr) // 4))
rel = RelativeMotions(t0=tr.t[k[:-1]], t1=tr.t[k[1:]], delta=np.zeros((k.size - 1, 3)),
                      cov=np.tile(np.diag([1.0, 1.0, 0.1]), (k.size - 1, 1, 1)), source="camera")
every = FusionConfig(estimate_dvl_scale=True, estimate_dvl_misalignment=True, estimate_heading_offset=True,
                     estimate_depth_bias=True, estimate_compass_deviation=True, estimate_gyro_scale=True,
                     estimate_relative_scale=True)
count_compiles()
r = run_filter(b, None, name="plain")
s = run_filter(b, every, relative=[rel], smooth=True, name="all")
result = [int(sum(r.accepted.values())), int(s.smoothed is not None)]
"""


@pytest.mark.slow
def test_the_kernels_warm_up_loads_the_parts_from_the_cache(tmp_path, run_counting_compiles, monkeypatch):
    """On a fresh cache, the parts' warm-up first; the kernels' warm-up then compiles the epoch loop alone, and a
    run's filters and smoother afterwards compile nothing of ours (~25 s).

    Every piece of the loop, the sensors' models and rotation helpers they call and the smoother's loop come from
    the cache: the signatures of ``auvnav.fusion.warmup._LOOP_PIECES`` are the ones the filter uses. What else is
    compiled is numba's own (the array constructors the loop calls, ``...<locals>.impl``). The JIT path:
    ``AUVNAV_AOT=0`` (an install's ahead-of-time build, ``auvnav.fusion._aot``, would need no warm-up).
    """
    monkeypatch.setenv("AUVNAV_AOT", "0")
    run_counting_compiles(PARTS, tmp_path)
    compiled, _ = run_counting_compiles(KERNELS, tmp_path)
    ours = sorted({name for name in compiled if "<locals>" not in name})
    assert ours == ["filter_loop"], ours
    # the declared signatures of filter_loop and rts_loop are the ones run_filter passes
    compiled, (accepted, smoothed) = run_counting_compiles(FILTERS, tmp_path)
    assert accepted > 0 and smoothed == 1
    assert [name for name in compiled if "<locals>" not in name] == [], compiled


def test_every_declared_signature_has_one_type_per_parameter():
    """The warm-ups' declared argument types (``_HELPERS``, ``_LOOP_PIECES``, the epoch loop's, the smoother's)
    name one type per parameter of their function: a kernel that gains or loses an argument must update them (the
    slow test above checks the types themselves)."""
    import inspect

    from auvnav.fusion import _kernel, warmup
    from auvnav.sensors import _so3

    table = [*warmup._LOOP_PIECES, warmup._SMOOTHER, *warmup._SMOOTHER_CLONES, ("filter_loop", warmup._FILTER_LOOP)]
    assert len({name for name, _ in table}) == len(table)
    for name, spec in table:
        n_params = len(inspect.signature(getattr(_kernel, name).py_func).parameters)
        assert len(warmup._signature(spec)) == n_params, name
    for name, spec in warmup._HELPERS:
        n_params = len(inspect.signature(getattr(_so3, name).py_func).parameters)
        assert len(warmup._signature(spec)) == n_params, name
