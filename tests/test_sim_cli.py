"""``auvnav simulate`` as a user runs it, in a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from auvnav.io import read_bundle


def _run(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


FAST = ["--set", "sim.pool.texture_res_m=0.05"]


def test_simulate_writes_a_bundle(tmp_path):
    r = _run("simulate", "--duration", "3", "--camera-fps", "2", "--no-sonar", "--out", str(tmp_path / "m"), *FAST)
    assert r.returncode == 0, r.stderr
    assert "simulated pool 3 s (seed 0)" in r.stdout
    bundle = read_bundle(tmp_path / "m")
    assert bundle.sonar is None and len(bundle.camera) == 7 and bundle.meta.imu.gyro_arw_deg_sqrt_h == 0.05


@pytest.mark.slow
def test_simulate_writes_a_valid_deterministic_bundle(tmp_path):
    args = ["simulate", "--duration", "6", "--seed", "4", "--camera-fps", "2", "--imu-grade", "mems", "-q", *FAST]
    a = _run(*args, "--out", str(tmp_path / "a"))
    assert a.returncode == 0, a.stderr
    b = _run(*args, "--out", str(tmp_path / "b"), "--pattern", "figure8")
    assert b.returncode == 0, b.stderr
    c = _run(*args, "--out", str(tmp_path / "c"))
    bundle = read_bundle(tmp_path / "a")
    assert set(bundle.streams()) == {
        "imu",
        "dvl",
        "depth",
        "heading",
        "attitude",
        "altimeter",
        "sonar",
        "camera",
        "truth",
    }
    assert len(bundle.camera) == 13 and bundle.camera.path(0).is_file()
    assert (tmp_path / "a" / "world.npz").is_file() and (tmp_path / "a" / "world.png").is_file()
    info = json.loads((tmp_path / "a" / "simulation.json").read_text())
    assert info["seed"] == 4 and info["config"]["sim"]["imu"]["grade"] == "mems"
    # same command, same files; another pattern, another mission
    assert (tmp_path / "a" / "imu.csv").read_bytes() == (tmp_path / "c" / "imu.csv").read_bytes()
    assert (tmp_path / "a" / "sonar.npz").read_bytes() == (tmp_path / "c" / "sonar.npz").read_bytes()
    other = read_bundle(tmp_path / "b")
    assert not np.allclose(other.truth.pos_n, bundle.truth.pos_n)
    assert c.returncode == 0


def test_simulate_bad_input_is_one_line_exit_2(tmp_path):
    r = _run("simulate", "--out", str(tmp_path / "x"), "--scenario", "ocean", "-q")
    assert r.returncode == 2
    assert r.stderr.strip() == "auvnav: error: sim.scenario: Input should be 'pool' or 'survey'"
    assert not (tmp_path / "x").exists()
