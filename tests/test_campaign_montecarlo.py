"""``run_montecarlo(start="perturbed")``: each run's filter starts from the truth plus a draw of its initial
covariance (the Monte-Carlo NEES set-up of Bar-Shalom, Li & Kirubarajan 2001, Sec. 5.4.2) on the local executor.

The default start (``"truth"``) is the code path the Dask test (``tests/test_executor_dask.py``) already holds equal
between executors; here the perturbed start is checked against its closed form and planted in the runs.
"""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest

from auvnav.campaign import run_montecarlo
from auvnav.campaign.montecarlo import perturbed_start
from auvnav.config import load_config
from auvnav.errors import ConfigError
from auvnav.fusion import initial_state
from auvnav.io import read_bundle

FAST = ["run.figures=false", "run.baselines=false", "sim.camera.enabled=false", "sim.sonar.enabled=false"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    cfg = load_config(overrides=FAST)
    out = tmp_path_factory.mktemp("mc") / "study"
    mc = run_montecarlo(2, out, scenario="pool", duration_s=10.0, config=cfg, workers=1, start="perturbed")
    return mc, cfg


def test_perturbed_start_draws_the_filters_initial_covariance(study):
    """Over 1000 seeds the offsets from the truth's start have the configured sigmas (position, velocity, tilt and
    yaw, each axis within 8.5 % of it: 3.8 standard errors of a sample sigma), zero mean, and repeat per seed."""
    mc, cfg = study
    b = read_bundle(mc.out / "runs" / "seed-0000" / "bundle")
    f = cfg.fusion
    at = initial_state(b, use_truth=True)
    draws = [perturbed_start(b, f, s) for s in range(1000)]
    dp = np.array([d.pos_n - at.pos_n for d in draws])
    dv = np.array([d.vel_n - at.vel_n for d in draws])
    da = np.array([(d.att * at.att.inv()).as_rotvec() for d in draws])
    deg = math.pi / 180.0
    for x, sig in (
        (dp, [f.init_pos_sigma_m] * 3),
        (dv, [f.init_vel_sigma_m_s] * 3),
        (da, np.array([f.init_tilt_sigma_deg, f.init_tilt_sigma_deg, f.init_yaw_sigma_deg]) * deg),
    ):
        np.testing.assert_allclose(x.std(axis=0), sig, rtol=0.085)
        assert np.all(np.abs(x.mean(axis=0)) < 4 * np.asarray(sig) / math.sqrt(len(draws)))
    assert all(d.t == at.t for d in draws[:5])
    again = perturbed_start(b, f, 7)
    np.testing.assert_array_equal(again.pos_n, draws[7].pos_n)
    np.testing.assert_array_equal(again.att.as_quat(), draws[7].att.as_quat())


def test_montecarlo_runs_start_from_their_seeds_draw(study):
    """Each run's filter starts at its seed's draw (the first horizontal position in estimators/fused.csv, which
    the depth update at the start time leaves alone), not at the truth; the study records its start.
    trajectory.csv is the smoothed track, which the later data move away from the draw."""
    mc, cfg = study
    assert mc.seeds == (0, 1) and not mc.failed and mc.start == "perturbed"
    assert json.loads((mc.out / "montecarlo.json").read_text())["start"] == "perturbed"
    for s in mc.seeds:
        run = mc.out / "runs" / f"seed-{s:04d}"
        b = read_bundle(run / "bundle")
        draw = perturbed_start(b, cfg.fusion, s)
        with (run / "run" / "estimators" / "fused.csv").open() as fh:
            first = next(csv.DictReader(fh))
        ne = np.array([float(first["north_m"]), float(first["east_m"])])
        np.testing.assert_allclose(ne, draw.pos_n[:2], rtol=0, atol=1e-9)
        assert json.loads((run / "run" / "run.json").read_text())["primary"] == "smoothed"
        assert np.linalg.norm(ne - initial_state(b, use_truth=True).pos_n[:2]) > 1e-3
    assert mc.nees["fused"].shape[:2] == (2, len(mc.t)) and set(mc.consistency) == {"fused", "smoothed"}


def test_montecarlo_refuses_an_unknown_start(tmp_path):
    with pytest.raises(ConfigError, match="--start: expected truth or perturbed"):
        run_montecarlo(1, tmp_path / "x", start="zero")


def test_montecarlo_csv_writes_its_columns_at_the_precision_they_mean():
    """``montecarlo.csv`` read ``fused_ate_m 0.0782051127535891`` beside campaign.csv's three decimals: the same
    now (seconds to the ms, metres to the mm, percent of the distance), empty where not finite or not run;
    ``montecarlo.json`` keeps the full values (the runs are what it writes)."""
    import io

    from auvnav.campaign.montecarlo import _csv_text

    fused0 = {"ate_m": 0.0782051127535891, "final_drift_pct": 44.39583825390697}
    runs = [
        {"seed": 0, "wall_s": 272.6310004, "metrics": {"fused": fused0}},
        {"seed": 1, "wall_s": 3.0, "metrics": {"fused": {"ate_m": math.nan, "final_drift_pct": None},
                                               "ins_only": {"ate_m": 107.35024862358694}}},
    ]  # fmt: skip
    rows = list(csv.DictReader(io.StringIO(_csv_text(runs))))
    assert rows[0] == {
        "seed": "0", "wall_s": "272.631", "fused_ate_m": "0.078", "fused_final_drift_pct": "44.396",
        "ins_only_ate_m": "", "ins_only_final_drift_pct": "",
    }  # fmt: skip
    assert rows[1] == {
        "seed": "1", "wall_s": "3.000", "fused_ate_m": "", "fused_final_drift_pct": "",
        "ins_only_ate_m": "107.350", "ins_only_final_drift_pct": "",
    }  # fmt: skip


def test_montecarlo_prints_each_running_seed_s_stages_from_the_local_pool(tmp_path):
    """``auvnav montecarlo`` on the local pool (two spawned workers) printed one line per seed when it finished and
    nothing while it ran; each seed's stages now come back through the pool's channel as they start (``seed 1:
    fusion``), a seed's before its ``done`` line, and no stage line after it."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]))
    sets = [a for s in FAST for a in ("--set", s)]
    argv = ["montecarlo", "--out", str(tmp_path / "mc"), "--runs", "2", "--duration", "10", "--workers", "2", *sets]
    entry = "import sys\nfrom auvnav.cli import main\nsys.exit(main())"  # the program, as the auvnav script runs it
    r = subprocess.run(
        [sys.executable, "-c", entry, *argv], env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert r.returncode == 0, r.stderr[-3000:]
    executor = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())["executor"]
    assert executor["kind"] == "local" and executor["workers"] == 2  # the seeds ran in the pool's workers
    lines = r.stderr.splitlines()
    for seed in (0, 1):
        staged = [k for k, line in enumerate(lines) if line.startswith(f"seed {seed}: ")]
        (done,) = [k for k, line in enumerate(lines) if re.match(rf"\[[12]/2\] seed {seed}: done in ", line)]
        assert staged and max(staged) < done, r.stderr
        stages = [lines[k].split(": ", 1)[1] for k in staged]
        assert stages[0] == "simulate" and "fusion" in stages and len(set(stages)) == len(stages), stages


def test_a_stage_line_is_printed_when_a_seed_starts_a_stage_and_never_after_its_done_line():
    from auvnav.cli.campaign_cmd import SEED_DONE, montecarlo_stage_line

    at: dict[int, str] = {}
    said = [montecarlo_stage_line(at, 3, s, f) for s, f in [("simulate", 0.0), ("simulate", 0.5), ("fusion", 0.0)]]
    assert said == ["seed 3: simulate", "", "seed 3: fusion"]
    at[3] = SEED_DONE
    assert montecarlo_stage_line(at, 3, "outputs", 1.0) == ""  # a message that came after the seed's done line
    assert montecarlo_stage_line(at, 4, "simulate", 0.0) == "seed 4: simulate"
