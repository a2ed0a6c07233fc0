"""``auvnav eval`` as a user runs it: in a subprocess, on a run folder with planted errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.eval import read_trajectory_csv, write_trajectory_csv, write_tum
from auvnav.types import Trajectory


def auvnav(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    code = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, COLUMNS="160", MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300, cwd=cwd, env=env
    )


def _truth() -> Trajectory:
    t = np.linspace(0.0, 100.0, 1001)
    pos = np.column_stack([0.5 * t, 5 * np.sin(t / 10), np.full_like(t, 2.0)])
    yaw = np.arctan2(np.gradient(pos[:, 1]), np.gradient(pos[:, 0]))
    return Trajectory(t, pos, Rotation.from_euler("z", yaw[:, None]), name="truth")


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    truth = _truth()
    d = tmp_path / "run"
    (d / "estimators").mkdir(parents=True)
    write_trajectory_csv(truth, d / "truth.csv")
    cov = np.tile(np.diag([0.25, 0.25, 0.01]), (len(truth), 1, 1))
    good = Trajectory(truth.t, truth.pos_n + [0.3, 0.4, 0.0], truth.att, pos_cov_n=cov, name="fused")
    bad = Trajectory(truth.t, truth.pos_n + [3.0, 4.0, 0.0], truth.att, name="ins_only")
    write_trajectory_csv(good, d / "estimators" / "fused.csv")
    write_trajectory_csv(bad, d / "estimators" / "ins_only.csv")
    write_trajectory_csv(good, d / "trajectory.csv")
    return d


def test_trajectory_csv_round_trip_keeps_covariance(run_dir):
    tr = read_trajectory_csv(run_dir / "estimators" / "fused.csv")
    assert tr.pos_cov_n is not None and tr.att is not None
    np.testing.assert_allclose(tr.pos_cov_n[5], np.diag([0.25, 0.25, 0.01]))
    header = (run_dir / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["t_s", "north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad"]
    assert {"sigma_north_m", "sigma_east_m", "sigma_down_m"} <= set(header)


def test_eval_prints_a_table_and_saves_metrics_without_touching_the_run(run_dir, tmp_path):
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    out = tmp_path / "eval-out"
    r = auvnav("eval", str(run_dir), "--align", "none", "--save", str(out))
    assert r.returncode == 0, r.stderr
    assert "fused" in r.stdout and "ins_only" in r.stdout
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before
    assert {"metrics.json", "ape.png", "errors.png", "errors"} <= {p.name for p in out.iterdir()}
    err = (out / "errors" / "ins_only.csv").read_text().splitlines()
    assert err[0].startswith("t_s,err_north_m,err_east_m,err_down_m,err_m")
    assert float(err[1].split(",")[4]) == pytest.approx(5.0)
    m = json.loads((out / "metrics.json").read_text())
    assert m["alignment"] == "none"
    assert m["estimators"]["fused"]["ate_m"] == pytest.approx(0.5)
    assert m["estimators"]["ins_only"]["ate_m"] == pytest.approx(5.0)
    assert m["estimators"]["ins_only"]["final_error_m"] == pytest.approx(5.0)
    assert m["estimators"]["fused"]["nees"]["dof"] == 3
    for k in ("distance_m", "ate_m", "final_error_m", "final_drift_pct", "alignment"):
        assert k in m["estimators"]["fused"]
    # without --save: a new eval folder inside the run (one per alignment: "none" is not the run's se2), the
    # run's own files untouched
    r = auvnav("eval", str(run_dir), "--align", "none")
    assert r.returncode == 0, r.stderr
    assert json.loads((run_dir / "eval-none" / "metrics.json").read_text()) == m
    assert not (run_dir / "metrics.json").exists()
    assert before == {p: p.read_bytes() for p in before}


def test_eval_with_a_tum_truth_and_se2_alignment(run_dir, tmp_path):
    truth = write_tum(_truth(), tmp_path / "ref.tum")
    out = tmp_path / "se2"
    r = auvnav("eval", str(run_dir), "--truth", str(truth), "--align", "se2", "--save", str(out))
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimators"]["ins_only"]["ate_m"] == pytest.approx(0.0, abs=1e-6)
    # a second --save into the same folder needs --overwrite; --save inside the run folder is refused
    r = auvnav("eval", str(run_dir), "--ref", str(truth), "--save", str(out))
    assert r.returncode == 2 and "--overwrite" in r.stderr
    r = auvnav("eval", str(run_dir), "--ref", str(truth), "--save", str(out), "--overwrite", "--align", "none")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "metrics.json").read_text())["alignment"] == "none"
    r = auvnav("eval", str(run_dir), "--save", str(run_dir / "sub"))
    assert r.returncode == 2 and "inside" in r.stderr
    assert not (run_dir / "sub").exists()


def test_eval_of_two_tum_files_with_frame_rpe(tmp_path):
    truth = _truth()
    est = Trajectory(truth.t, truth.pos_n + [0.0, 0.0, 1.0], truth.att, name="est")
    r = auvnav(
        "eval",
        str(write_tum(est, tmp_path / "est.tum")),
        "--ref",
        str(write_tum(truth, tmp_path / "ref.tum")),
        "--align",
        "none",
        "--delta",
        "10",
        "--save",
        str(tmp_path / "out"),
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())["estimators"]["est"]
    assert m["ate_m"] == pytest.approx(1.0, abs=1e-6)
    assert m["rpe_pairs"]["n"] == 100 and m["rpe_pairs"]["unit"] == "frames"
    assert m["rpe_pairs"]["trans_m"]["rmse"] == pytest.approx(0.0, abs=1e-6)
    r = auvnav("eval", str(tmp_path / "est.tum"))
    assert r.returncode == 2 and "--ref" in r.stderr


def test_eval_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, run_dir, capsys):
    from auvnav.cli import main

    r = auvnav("eval", str(tmp_path / "nope"))
    assert r.returncode == 2
    assert r.stderr.strip() == f"auvnav: error: {tmp_path / 'nope'}: run folder not found"
    empty = tmp_path / "empty"
    empty.mkdir()
    r = auvnav("eval", str(empty))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "no trajectory.csv" in r.stderr
    assert list(empty.iterdir()) == []
    r = auvnav("eval", str(run_dir), "--align", "foo")
    assert r.returncode == 2
    assert r.stderr.strip() == "auvnav: error: --align: 'foo' is not one of none, se2, posyaw, se3, sim3"
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "eval").exists()
    for args, says in (
        (("--delta", "-3"), "--delta: expected a whole number of frames >= 1 (--delta-unit f), got -3"),
        (("--delta", "2.5"), "--delta: expected a whole number of frames >= 1 (--delta-unit f), got 2.5"),
        (("--delta", "0", "--delta-unit", "m"), "--delta: expected a path length > 0 m (--delta-unit m), got 0"),
    ):  # named by the option the user typed (it was "rpe: ...", after the whole evaluation)
        assert main(["eval", str(run_dir), *args]) == 2
        err = capsys.readouterr().err
        assert err.strip() == f"auvnav: error: {says}", err
    assert not (run_dir / "eval").exists()
    (run_dir / "truth.csv").write_text("t_s,north_m,east_m,down_m\n0,0,0,0\n1,nan,0,0\n")
    r = auvnav("eval", str(run_dir))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "truth.csv:3" in r.stderr
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "eval").exists()


def test_each_alignment_has_its_own_default_folder_and_a_users_folder_is_never_replaced(run_dir, capsys):
    """``auvnav eval RUN`` then ``auvnav eval RUN --align se3`` (as evo's ``-a`` against its default): the second
    was refused (RUN/eval exists, pass --overwrite), which would have replaced the first. Now each alignment has
    its default folder; a second run of one refreshes it (the user wanted the table again: ux11), and nothing
    replaces a folder auvnav did not write."""
    from auvnav.cli import main

    def alignment(folder: str) -> str:
        return json.loads((run_dir / folder / "metrics.json").read_text())["alignment"]

    assert main(["eval", str(run_dir)]) == 0  # no metrics.json in the run: the configured se2
    assert main(["eval", str(run_dir), "--align", "se3"]) == 0, capsys.readouterr().err
    assert alignment("eval") == "se2" and alignment("eval-se3") == "se3"
    assert not (run_dir / "eval-se2").exists()  # --align se2 is the run's own alignment: RUN/eval
    capsys.readouterr()
    for args, folder in (((), "eval"), (("--align", "se2"), "eval"), (("--align", "se3"), "eval-se3")):
        assert main(["eval", str(run_dir), *args]) == 0
        out = capsys.readouterr().out.strip().splitlines()
        assert out[-1] == f"wrote {run_dir / folder} (replacing the earlier auvnav eval there)"
        assert alignment(folder) == ("se3" if folder == "eval-se3" else "se2")
    before = (run_dir / "eval" / "metrics.json").read_bytes()
    assert main(["eval", str(run_dir), "--align", "se3", "--overwrite"]) == 0
    assert alignment("eval-se3") == "se3" and (run_dir / "eval" / "metrics.json").read_bytes() == before
    mine = run_dir / "eval-sim3"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--align", "sim3", "--overwrite"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"auvnav: error: {mine}: is a non-empty folder that auvnav did not write") and "\n" not in err
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and (mine / "notes.txt").read_text() == "my notes"
