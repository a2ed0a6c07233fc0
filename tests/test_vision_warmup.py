"""The camera warm-up on tiny inputs (:func:`auvnav.vision.warmup.warm_vision_kernels` without a bundle) compiles
exactly what a run's frame pairs then call: on its cache, registering pairs of a simulated mission compiles nothing."""

from __future__ import annotations

import pytest

WARM = """
from auvnav.vision.warmup import vision_kernels_cached, warm_vision_kernels
assert not vision_kernels_cached()
warm_vision_kernels()
assert vision_kernels_cached()
"""

PAIRS = """
from auvnav.sim import make_sim_config, simulate
from auvnav.vision.egomotion import camera_relative_motions
b = simulate(make_sim_config({"sonar": {"enabled": False}}, duration_s=2.0), seed=1).bundle
count_compiles()
rel, rep = camera_relative_motions(
    b.camera, b.meta.camera, altimeter=b.altimeter, attitude=b.attitude, every=1, pairs=slice(0, 3)
)
result = int(rep.ok.sum())
"""


@pytest.mark.slow
def test_the_tiny_input_warm_up_leaves_nothing_for_the_pairs_to_compile(tmp_path, run_counting_compiles):
    """On a fresh cache, the warm-up leaves its stamp; three registered pairs afterwards compile nothing (~25 s)."""
    run_counting_compiles(WARM, tmp_path)
    compiled, ok = run_counting_compiles(PAIRS, tmp_path)
    assert ok == 3  # the pairs did run through the kernels
    assert compiled == [], compiled
    # the listener sees the compiles: the same pairs on a cache of their own compile the kernels (~10 s)
    compiled, ok = run_counting_compiles(PAIRS, tmp_path / "alone")
    assert ok == 3 and {"ransac_batch", "_ncc_mutual_window", "lm_system"} <= set(compiled), compiled
