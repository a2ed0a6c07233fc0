"""The sonar warm-up on a planted pair (:func:`auvnav.sonar.warmup.warm_sonar_kernels`) compiles exactly what a
run's sonar task then calls: on its cache, the sonar odometry of a simulated mission (read back from its bundle,
as a run reads it), with and without a trajectory prior, compiles nothing."""

from __future__ import annotations

import pytest

WARM = """
from auvnav.sonar.warmup import sonar_kernels_cached, warm_sonar_kernels
assert not sonar_kernels_cached()
warm_sonar_kernels()
assert sonar_kernels_cached()
"""

TASK = """
import tempfile
from auvnav.io.bundle import read_bundle, write_bundle
from auvnav.pipeline.frontends import _sonar_task
from auvnav.sim import make_sim_config, simulate
b = simulate(make_sim_config({"camera": {"enabled": False}}, duration_s=30.0), seed=0).bundle
d = tempfile.mkdtemp()
write_bundle(b, d)
b = read_bundle(d)
count_compiles()
result = []
for prior in (b.truth, None):
    (rel, rep), _ = _sonar_task(b.sonar, b.meta.sonar, None, prior, b.altimeter, b.meta.altimeter)
    result.append(len(rel.t0))
"""


@pytest.mark.slow
def test_the_planted_pair_warm_up_leaves_nothing_for_the_sonar_task_to_compile(tmp_path, run_counting_compiles):
    """On a fresh cache, the warm-up leaves its stamp; the sonar task afterwards compiles nothing (~30 s)."""
    run_counting_compiles(WARM, tmp_path)
    compiled, counts = run_counting_compiles(TASK, tmp_path)
    assert min(counts) >= 3  # the scans were registered (through the kernels), with and without the prior
    assert compiled == [], compiled
    # the listener sees the compiles: the same task on a cache of its own compiles the kernels
    compiled, counts = run_counting_compiles(TASK, tmp_path / "alone")
    assert {"crop_bin", "shift_window", "polar_bin", "fill_convex_polys"} <= set(compiled), compiled
