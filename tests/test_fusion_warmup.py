"""The fusion warm-up's second worker (:func:`auvnav.fusion.warmup.warm_fusion_parts`) compiles exactly the
signatures the filter and the smoother use, so that numba's on-disk cache hands them over to the first worker."""

from __future__ import annotations

import pytest

PARTS = """
from auvnav.fusion.warmup import warm_fusion_parts
warm_fusion_parts()
"""

KERNELS = """
from auvnav.fusion.warmup import warm_fusion_kernels
count_compiles()
warm_fusion_kernels()
"""


@pytest.mark.slow
def test_the_kernels_warm_up_loads_the_parts_from_the_cache(tmp_path, run_counting_compiles):
    """On a fresh cache, the parts' warm-up first; the kernels' warm-up then compiles the epoch loop alone (~20 s).

    Every piece of the loop, the sensors' models and rotation helpers they call and the smoother's loop come from
    the cache: the signatures of ``auvnav.fusion.warmup._LOOP_PIECES`` are the ones the filter uses. What else is
    compiled is numba's own (the array constructors the loop calls, ``...<locals>.impl``).
    """
    run_counting_compiles(PARTS, tmp_path)
    compiled, _ = run_counting_compiles(KERNELS, tmp_path)
    ours = sorted({name for name in compiled if "<locals>" not in name})
    assert ours == ["filter_loop"], ours
