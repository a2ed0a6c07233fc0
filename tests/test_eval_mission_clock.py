"""``auvnav eval RUN --ref BUNDLE`` when both know their mission's start: another mission's reference is refused
(both mission clocks start near 0, so it used to be evaluated and gave confident numbers), and a reference of the
same dive imported with another start is moved onto the run's mission clock."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.eval import evaluate_run, load_trajectory, write_trajectory_csv

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"  # truth: 0-2 s, 0.5 m/s north
START = 1_700_000_000.0
OFFSET = np.array([0.3, 0.4, 0.0])  # planted: ATE 0.5 m without alignment


def _bundle(tmp_path: Path) -> Path:
    b = tmp_path / "bundle"
    shutil.copytree(EXAMPLE, b)
    toml = (b / "mission.toml").read_text()
    (b / "mission.toml").write_text(toml.replace("[mission]\n", f"[mission]\nstart_unix_s = {START}\n", 1))
    return b


def _run(tmp_path: Path, bundle: Path, *, start: float, dt: float) -> Path:
    """A run folder whose mission started at ``start``: the truth planted with OFFSET, ``dt`` s later on its clock."""
    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    truth = load_trajectory(bundle)
    fused = dataclasses.replace(truth, t=truth.t + dt, pos_n=truth.pos_n + OFFSET, name="fused")
    write_trajectory_csv(fused, run / "estimators" / "fused.csv")
    (run / "georef.json").write_text(json.dumps({"georeferenced": False, "start_unix_s": start}))
    return run


def test_another_missions_reference_is_refused(tmp_path):
    b = _bundle(tmp_path)
    run = _run(tmp_path, b, start=START + 3.0e8, dt=0.0)  # years later; mission times overlap
    with pytest.raises(DataError, match=r"another mission's\?") as exc:
        evaluate_run(run, truth=b, align="none")
    assert "\n" not in str(exc.value) and "2023-11-14T22:13:20Z" in str(exc.value)


def test_a_reference_of_the_same_dive_with_another_start_is_moved_onto_the_runs_clock(tmp_path):
    b = _bundle(tmp_path)
    # the run's mission started 0.5 s before the bundle's: the same instants are 0.5 s later on its clock
    run = _run(tmp_path, b, start=START - 0.5, dt=0.5)
    m = evaluate_run(run, truth=b, align="none").metrics[0]
    assert m.ate_m == pytest.approx(0.5, abs=1e-9)  # compared as given, the 0.5 m/s * 0.5 s lag added error


def test_same_start_unchanged(tmp_path):
    b = _bundle(tmp_path)
    run = _run(tmp_path, b, start=START, dt=0.0)
    assert evaluate_run(run, truth=b, align="none").metrics[0].ate_m == pytest.approx(0.5, abs=1e-9)
