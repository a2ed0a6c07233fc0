"""``auvnav run`` and ``auvnav demo`` as a user runs them (subprocess), plus their failure modes.

A short simulated pool mission is written once per module; every command is run in a subprocess.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auvnav.eval import read_tum
from auvnav.io import read_bundle, write_bundle

CODE = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"


def auvnav(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, COLUMNS="160", MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-c", CODE, *args], capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory) -> Path:
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=30.0)
    sim = simulate(cfg, seed=1)
    return write_bundle(sim.bundle, tmp_path_factory.mktemp("bundle") / "pool")


def _rows(csv: Path) -> np.ndarray:
    """A trajectory CSV's numbers (the columns every estimator's file has)."""
    return np.loadtxt(csv, delimiter=",", skiprows=1)


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_run_writes_every_output(bundle_dir, tmp_path):
    out = tmp_path / "run"
    r = auvnav("run", str(bundle_dir), "--out", str(out))  # the defaults smooth: trajectory.csv is the smoothed
    assert r.returncode == 0, r.stderr
    assert "trajectory.csv: smoothed (the smoother's track; the causal filter's is estimators/fused.csv)" in r.stderr
    for f in ("trajectory.csv", "trajectory.tum", "metrics.json", "run.json", "report.html", "truth.csv"):
        assert (out / f).is_file(), f
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    for col in ("t_s", "north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad", "vel_north_m_s"):
        assert col in header
    assert {"sigma_north_m", "sigma_vel_north_m_s", "sigma_att_d_rad"} <= set(header)
    assert len((out / "trajectory.tum").read_text().splitlines()[1].split()) == 8
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["estimators"]) == {"fused", "smoothed", "ins_only", "constant_velocity", "dead_reckoning"}
    for e in m["estimators"].values():
        for k in ("distance_m", "ate_m", "final_error_m", "final_drift_pct", "alignment"):
            assert e[k] is not None
    # the aided solution beats free inertial navigation by far
    assert m["estimators"]["fused"]["ate_m"] < 0.2 * m["estimators"]["ins_only"]["ate_m"]
    run = json.loads((out / "run.json").read_text())
    assert {"fusion", "baselines", "evaluate", "outputs", "figures"} <= set(run["timings_s"])
    assert run["versions"]["numpy"] == np.__version__
    assert run["config"]["eval"]["align"] == "se2"
    assert run["sensor_selection"]["absent"] == [] and "camera" not in run["sensor_selection"]["used"]
    assert run["estimator"].startswith("eskf")
    assert run["smooth"] is True and run["primary"] == "smoothed"
    np.testing.assert_array_equal(_rows(out / "trajectory.csv"), _rows(out / "estimators" / "smoothed.csv"))
    np.testing.assert_allclose(
        read_tum(out / "trajectory.tum").pos_n, _rows(out / "estimators" / "smoothed.csv")[:, 1:4]
    )
    assert run["fusion"]["diagnostics"]["dvl"]["accepted"] == run["fusion"]["accepted"]["dvl"]
    html = (out / "report.html").read_text()
    index = json.loads((out / "figures" / "figures.json").read_text())
    assert html.count("<img src='data:image/png;base64,") == len(index["figures"]) >= 5
    assert any(o["paper_fig"] == "6" for o in index["omitted"])
    assert _leftovers(tmp_path) == []
    # eval on the run folder reproduces the run's own metrics, in DIR/eval, leaving the run's files alone
    before = (out / "metrics.json").read_bytes()
    r = auvnav("eval", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "metrics.json").read_bytes() == before
    m2 = json.loads((out / "eval" / "metrics.json").read_text())
    assert m2["estimators"]["fused"]["ate_m"] == pytest.approx(m["estimators"]["fused"]["ate_m"], rel=1e-6)


def test_run_sensor_subset_and_missing_bundle(bundle_dir, tmp_path):
    out = tmp_path / "dr"
    r = auvnav(
        "run",
        str(bundle_dir),
        "--out",
        str(out),
        "--sensors",
        "imu,depth,heading",
        "--set",
        "run.figures=false",
        "--no-smooth",
    )
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "run.json").read_text())
    # --no-smooth: the causal filter alone, and it is trajectory.csv
    assert run["smooth"] is False and run["primary"] == "fused" and "smoothed" not in run["estimators"]
    assert "trajectory.csv: fused (no smoother run: --no-smooth or [run] smooth = false)" in r.stderr
    np.testing.assert_array_equal(_rows(out / "trajectory.csv"), _rows(out / "estimators" / "fused.csv"))
    assert run["sensors"] == ["imu", "depth", "heading"]
    assert "dvl" not in run["fusion"]["accepted"]
    assert "dvl" in run["sensor_selection"]["unused"]
    assert "note: sensor dvl: present in the bundle but not in --sensors (not used)" in r.stderr
    assert not (out / "report.html").exists()
    r = auvnav("run", str(tmp_path / "nope"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "nope" in r.stderr and r.stderr.startswith("auvnav: error:")
    assert not (tmp_path / "o").exists()


def test_run_bad_input_fails_with_one_line_and_no_partial_output(bundle_dir, tmp_path):
    bad = tmp_path / "bad"
    b = read_bundle(bundle_dir)
    write_bundle(b, bad)
    lines = (bad / "imu.csv").read_text().splitlines()
    lines[5] = lines[5].split(",")[0] + ",x" + ",0" * 5
    (bad / "imu.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    r = auvnav("run", str(bad), "--out", str(out))
    assert r.returncode == 2
    msg = r.stderr.strip()
    assert msg.count("\n") == 0 and "imu.csv:6" in msg, msg
    assert not out.exists() and _leftovers(tmp_path) == []
    # an output path that cannot become a folder
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    r = auvnav("run", str(bundle_dir), "--out", str(blocker))
    assert r.returncode == 2 and r.stderr.strip() == f"auvnav: error: {blocker}: exists and is not a folder"
    r = auvnav("run", str(bundle_dir), "--out", str(blocker / "sub"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "file.txt" in r.stderr
    r = auvnav("run", str(bundle_dir), "--out", str(out), "--sensors", "depth")
    assert r.returncode == 2
    assert r.stderr.strip().startswith("auvnav: error: ") and "no estimator for the sensors depth" in r.stderr
    r = auvnav("run", str(bundle_dir), "--out", str(out), "--sensors", "imu,gps")
    assert r.returncode == 2
    assert r.stderr.strip().startswith("auvnav: error: --sensors: unknown sensor 'gps'; expected some of imu, dvl")
    assert blocker.read_text() == "x" and not out.exists()


def test_a_failure_while_writing_leaves_the_previous_run_untouched(bundle_dir, tmp_path, monkeypatch):
    from auvnav.errors import OutputError
    from auvnav.outputs import MARKER, output_dir
    from auvnav.plot import run as run_figures
    from auvnav.report import run_to_folder

    out = tmp_path / "run"
    with output_dir(out, kind="run") as tmp:
        (tmp / "keep.txt").write_text("previous run")

    def boom(*a, **k):
        raise OutputError("disk full (planted)")

    monkeypatch.setattr(run_figures, "draw_run_figures", boom)
    with pytest.raises(OutputError, match="planted"):
        run_to_folder(read_bundle(bundle_dir), out)
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "keep.txt"]
    assert _leftovers(tmp_path) == []


@pytest.mark.slow
def test_demo_short_mission(tmp_path):
    """A 30 s demo with every sensor (sonar and camera included): about 25 s, so behind the slow marker."""
    out = tmp_path / "demo"
    t0 = time.perf_counter()
    r = auvnav("demo", "--out", str(out), "--duration", "30", "--seed", "2")
    wall = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr
    assert "fused" in r.stdout and "ins_only" in r.stdout and "report:" in r.stdout
    assert (out / "bundle" / "mission.toml").is_file() and (out / "report.html").is_file()
    run = json.loads((out / "run.json").read_text())
    assert run["demo"] == {
        "duration_s": 30.0,
        "seed": 2,
        "scenario": "pool",
        "sim_timings_s": run["demo"]["sim_timings_s"],
    }
    assert wall < 120
    r = auvnav("demo", "--out", str(tmp_path / "d2"), "--duration", "-5")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "duration" in r.stderr
    assert not (tmp_path / "d2").exists()


@pytest.mark.slow
def test_demo_defaults_meet_the_targets(tmp_path):
    """The README's first command: <= 120 s end to end, fused error beats INS-only and dead reckoning."""
    out = tmp_path / "demo"
    t0 = time.perf_counter()
    r = auvnav("demo", "--out", str(out))
    wall = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr
    assert wall <= 120, f"demo took {wall:.1f} s"
    m = json.loads((out / "metrics.json").read_text())["estimators"]
    assert m["fused"]["ate_m"] < m["ins_only"]["ate_m"]
    assert m["fused"]["ate_m"] < m["dead_reckoning"]["ate_m"]
