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

# what warm_fusion_parts calls (and the loop helpers they call)
PART_NAMES = {
    "exp_so3",
    "skew",
    "wrap_angle",
    "dvl_model",
    "depth_model",
    "compass_model",
    "roll_pitch_model",
    "position_model",
    "relative_motion_model",
    "yaw_jacobian",
    "mat_mul",
    "mat_mul_t",
    "mat_vec",
    "mat_t_vec",
    "_update",
    "_chol_small",
    "rts_loop",
    "_solve_t",
    "_log",
}


@pytest.mark.slow
def test_the_kernels_warm_up_loads_the_parts_from_the_cache(tmp_path, run_counting_compiles):
    """On a fresh cache, the parts' warm-up first; the kernels' warm-up then compiles none of them (~20 s)."""
    run_counting_compiles(PARTS, tmp_path)
    compiled, _ = run_counting_compiles(KERNELS, tmp_path)
    assert "filter_loop" in compiled and "_propagate" in compiled  # the epoch loop's own pieces compiled here
    assert PART_NAMES.isdisjoint(compiled), sorted(PART_NAMES.intersection(compiled))
