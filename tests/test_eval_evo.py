"""Eval against the evo command-line tools on the same TUM files.

evo (GPL) is a test-only dependency: it runs here as a subprocess and is never imported.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.eval import evaluate, read_tum, rpe, write_tum
from auvnav.types import Trajectory

# the scripts folder of the interpreter running the tests: `.venv/bin/pytest` finds evo without an activated venv
BIN = Path(sys.executable).parent


def _evo(tool: str) -> str:
    exe = str(BIN / tool) if (BIN / tool).exists() else shutil.which(tool)
    if exe is None:
        pytest.skip(f"{tool} (evo 1.38.1, test-only dependency) is not installed")
    return exe


def _run(tool: str, args: list[str], tmp: Path) -> dict:
    out = tmp / f"{tool}-{len(list(tmp.glob('*.zip')))}.zip"
    env = dict(os.environ, HOME=str(tmp), MPLBACKEND="Agg")
    subprocess.run(
        [_evo(tool), "tum", *args, "--save_results", str(out), "--no_warnings"],
        check=True,
        capture_output=True,
        env=env,
        timeout=120,
    )
    with zipfile.ZipFile(out) as z:
        return json.loads(z.read("stats.json"))


def _pair(tmp: Path, seed: int = 1) -> tuple[Trajectory, Trajectory, Path, Path]:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 300.0, 601)
    truth_pos = np.column_stack([15 * np.cos(t / 40) + 0.1 * t, 10 * np.sin(t / 25), 3 + np.sin(t / 50)])
    yaw = np.unwrap(np.arctan2(np.gradient(truth_pos[:, 1]), np.gradient(truth_pos[:, 0])))
    truth = Trajectory(t, truth_pos, Rotation.from_euler("z", yaw[:, None]), name="truth")
    R = Rotation.from_euler("ZYX", [0.4, 0.05, -0.03])
    drift = np.cumsum(rng.normal(scale=0.05, size=(len(t), 3)), axis=0)
    est_pos = 1.05 * R.apply(truth_pos + drift) + [2.0, -1.0, 0.5]
    est = Trajectory(t, est_pos, R * Rotation.from_euler("z", (yaw + 0.01 * np.sin(t / 9))[:, None]), name="est")
    return truth, est, write_tum(truth, tmp / "ref.tum"), write_tum(est, tmp / "est.tum")


@pytest.mark.parametrize(("mode", "flags"), [("none", []), ("se3", ["-a"]), ("sim3", ["-as"])])
def test_ate_matches_evo_ape(tmp_path, mode, flags):
    _, _, ref, est = _pair(tmp_path)
    stats = _run("evo_ape", [str(ref), str(est), *flags], tmp_path)
    # evaluate the very files evo read
    m = evaluate(read_tum(est), read_tum(ref), align=mode)
    assert m.ate_m == pytest.approx(stats["rmse"], rel=1e-6)
    assert m.ate_mean_m == pytest.approx(stats["mean"], rel=1e-6)
    assert m.ate_median_m == pytest.approx(stats["median"], rel=1e-6)
    assert m.ate_max_m == pytest.approx(stats["max"], rel=1e-6)


def test_rpe_matches_evo_rpe_on_equal_path_steps(tmp_path):
    # equal chords on a helix-free circle: every reference path step is the same, so "first index reaching d"
    # (ours) and "index nearest to d" (evo --all_pairs) pick the same pairs
    n = 400
    ang = np.linspace(0.0, 4 * np.pi, n)
    t = np.arange(n, dtype=float)
    ref_pos = np.column_stack([20 * np.cos(ang), 20 * np.sin(ang), np.full(n, 2.0)])
    yaw = ang + np.pi / 2
    ref = Trajectory(t, ref_pos, Rotation.from_euler("z", yaw[:, None]), name="ref")
    rng = np.random.default_rng(4)
    est_pos = ref_pos + np.cumsum(rng.normal(scale=0.03, size=(n, 3)), axis=0)
    est = Trajectory(t, est_pos, Rotation.from_euler("z", (yaw + rng.normal(scale=0.01, size=n))[:, None]), name="e")
    chord = float(np.linalg.norm(ref_pos[1] - ref_pos[0]))
    d = 10 * chord * (1 - 1e-5)  # below 10 chords by more than the TUM rounding of the positions
    stats = _run(
        "evo_rpe",
        [
            str(write_tum(ref, tmp_path / "r.tum")),
            str(write_tum(est, tmp_path / "e.tum")),
            "--delta",
            repr(d),
            "--delta_unit",
            "m",
            "--delta_tol",
            "0.01",
            "--all_pairs",
            "--pairs_from_reference",
            "-r",
            "trans_part",
        ],
        tmp_path,
    )
    e, r = read_tum(tmp_path / "e.tum"), read_tum(tmp_path / "r.tum")
    (seg,) = rpe(e.pos_n, r.pos_n, [d], est_att=e.att, ref_att=r.att)
    assert seg.n == n - 10
    assert seg.trans_rmse_m == pytest.approx(stats["rmse"], rel=1e-5)


@pytest.mark.parametrize(
    ("mode", "flags", "delta", "unit", "all_pairs"),
    [
        ("none", [], 1, "frames", False),  # evo_rpe's defaults
        ("se3", ["-a"], 7, "frames", True),
        ("sim3", ["-as"], 5, "frames", False),
        ("none", ["--pairs_from_reference"], 4.0, "m", False),
    ],
)
def test_pair_rpe_matches_evo_rpe(tmp_path, mode, flags, delta, unit, all_pairs):
    _, _, ref, est = _pair(tmp_path)
    args = [str(ref), str(est), *flags, "--delta", str(delta), "--delta_unit", "f" if unit == "frames" else "m"]
    args += ["--all_pairs"] if all_pairs else []
    trans = _run("evo_rpe", [*args, "-r", "trans_part"], tmp_path)
    angle = _run("evo_rpe", [*args, "-r", "angle_deg"], tmp_path)
    m = evaluate(read_tum(est), read_tum(ref), align=mode, rpe_delta=delta, rpe_unit=unit, rpe_all_pairs=all_pairs)
    p = m.rpe_pairs
    for key in ("rmse", "mean", "median", "std", "min", "max"):
        assert getattr(p.trans, key) == pytest.approx(trans[key], rel=1e-6, abs=1e-9), key
        assert getattr(p.rot_deg, key) == pytest.approx(angle[key], rel=1e-5, abs=1e-7), key


def test_se2_horizontal_ate_matches_evo_ape_on_plane_projected_files(tmp_path):
    # evo aligns in 3-D before --project_to_plane, so the peer of our se2 (yaw + north/east shift) is evo_ape -a
    # on files whose down column is zeroed beforehand: Umeyama on the plane points is the se2 transform
    truth, est, ref_f, est_f = _pair(tmp_path)

    def flat(tr: Trajectory, name: str) -> Path:
        pos = tr.pos_n * [1.0, 1.0, 0.0]
        return write_tum(Trajectory(tr.t, pos, tr.att, name=tr.name), tmp_path / name)

    stats = _run("evo_ape", [str(flat(truth, "ref2d.tum")), str(flat(est, "est2d.tum")), "-a"], tmp_path)
    m = evaluate(read_tum(est_f), read_tum(ref_f), align="se2")
    assert m.ate_horizontal_m == pytest.approx(stats["rmse"], rel=1e-6)


def test_ate_stats_match_evo_ape_std_and_min(tmp_path):
    _, _, ref, est = _pair(tmp_path)
    stats = _run("evo_ape", [str(ref), str(est), "-a"], tmp_path)
    m = evaluate(read_tum(est), read_tum(ref), align="se3")
    assert m.ate_std_m == pytest.approx(stats["std"], rel=1e-6)
    assert m.ate_min_m == pytest.approx(stats["min"], rel=1e-6)
