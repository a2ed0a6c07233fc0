"""The sonar warm-up on a planted pair (:func:`auvnav.sonar.warmup.warm_sonar_kernels`) compiles exactly what a
run's sonar task then calls: on its cache, the sonar odometry of a simulated mission (read back from its bundle,
as a run reads it), with and without a trajectory prior, compiles nothing; the warm-up of one path
(``trajectory=True`` or ``False``) leaves nothing for that path."""

from __future__ import annotations

import pytest

WARM = """
from auvnav.sonar.warmup import sonar_kernels_cached, warm_sonar_kernels
assert not sonar_kernels_cached()
warm_sonar_kernels()
assert sonar_kernels_cached()
"""

TASK = """
PATHS = @PATHS@
import tempfile
from auvnav.io.bundle import read_bundle, write_bundle
from auvnav.pipeline.frontends import _sonar_task
from auvnav.sim import make_sim_config, simulate
b = simulate(make_sim_config({"camera": {"enabled": False}}, duration_s=30.0), seed=0).bundle
_scratch = tempfile.TemporaryDirectory()  # removed at exit
d = _scratch.name
write_bundle(b, d)
b = read_bundle(d)
count_compiles()
result = []
for prior in [p for p, on in ((b.truth, True), (None, False)) if on in PATHS]:
    (rel, rep), _ = _sonar_task(b.sonar, b.meta.sonar, None, prior, b.altimeter, b.meta.altimeter)
    result.append(len(rel.t0))
"""


@pytest.mark.slow
def test_the_planted_pair_warm_up_leaves_nothing_for_the_sonar_task_to_compile(tmp_path, run_counting_compiles):
    """On a fresh cache, the warm-up leaves its stamp; the sonar task afterwards compiles nothing (~30 s)."""
    run_counting_compiles(WARM, tmp_path)
    compiled, counts = run_counting_compiles(TASK.replace("@PATHS@", repr((True, False))), tmp_path)
    assert min(counts) >= 3  # the scans were registered (through the kernels), with and without the prior
    assert compiled == [], compiled
    # the listener sees the compiles: the same task on a cache of its own compiles the kernels
    compiled, counts = run_counting_compiles(TASK.replace("@PATHS@", repr((True, False))), tmp_path / "alone")
    assert {"crop_bin", "shift_window", "polar_bin", "fill_convex_polys"} <= set(compiled), compiled


WARM_ONE = """
from auvnav.sonar.warmup import sonar_kernels_cached, warm_sonar_kernels
warm_sonar_kernels(None, {path})
assert sonar_kernels_cached({path}) and not sonar_kernels_cached(not {path})
"""


@pytest.mark.slow
@pytest.mark.parametrize("path", [True, False])
def test_the_warm_up_of_one_path_leaves_nothing_for_that_path_to_compile(tmp_path, run_counting_compiles, path):
    """A warm-up with ``trajectory=path`` on a fresh cache, then the sonar task of that path compiles nothing; the
    task of the other path still compiles (its float64 / float32 specialisations were left out) (~40 s)."""
    run_counting_compiles(WARM_ONE.format(path=path), tmp_path)
    compiled, counts = run_counting_compiles(TASK.replace("@PATHS@", repr((path,))), tmp_path)
    assert counts[0] >= 3  # the scans were registered through the kernels
    assert compiled == [], compiled
    compiled, counts = run_counting_compiles(TASK.replace("@PATHS@", repr((not path,))), tmp_path)
    assert counts[0] >= 3
    assert compiled, "the other path compiled nothing: the warm-up was not per path"
