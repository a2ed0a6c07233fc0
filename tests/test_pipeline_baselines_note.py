"""The baselines a run could not run are named in one note with their reasons, and kept by name in run.json.

A sonar-only or camera-only bundle has no IMU and no DVL: it used to print one ``not run`` line per baseline.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from auvnav.config import load_config
from auvnav.pipeline import run_mission, write_outputs
from auvnav.pipeline.stages import baselines, baselines_not_run_note
from auvnav.types import MissionBundle, MissionMeta, SonarPings, SonarSpec

ALL = ("ins_only", "constant_velocity", "dead_reckoning")


def _sonar_only() -> MissionBundle:
    """Two turns of a continuously rotating head, 10 pings/s, speckle (no IMU, DVL, compass or depth)."""
    rng = np.random.default_rng(3)
    n, nb = 400, 64
    t = 0.1 * np.arange(n) + 0.05
    angle = np.deg2rad(1.8 * np.arange(n)) % (2 * np.pi)
    bins = rng.integers(0, 60, (n, nb)).astype(np.float32)
    pings = SonarPings(t, angle, bins, np.full(n, nb), np.zeros(n), np.full(n, 0.1))
    spec = SonarSpec(n_bins=nb, sector_deg=360.0, step_deg=1.8, max_range_m=6.4)
    return MissionBundle(MissionMeta(sonar=spec), sonar=pings)


def test_a_sonar_only_bundle_names_every_baseline_in_one_note():
    base = baselines(_sonar_only(), load_config())
    assert base.estimates == {}
    assert list(base.not_run) == list(ALL)
    assert base.not_run["ins_only"] == "the bundle has no IMU stream (at least 2 samples are needed)"
    dvl = "needs a DVL stream with at least 2 samples"
    assert base.not_run["constant_velocity"] == base.not_run["dead_reckoning"] == dvl
    assert base.notes == (
        "baselines not run: ins_only, as the bundle has no IMU stream (at least 2 samples are needed); "
        f"constant_velocity and dead_reckoning, as each {dvl}",
    )


def test_the_note_groups_by_reason_and_is_absent_when_all_ran():
    assert baselines_not_run_note({}) is None
    assert baselines_not_run_note({"a": "x", "b": "y", "c": "x"}) == "baselines not run: a and c: x; b: y"
    one = baselines_not_run_note({"dead_reckoning": "needs a DVL stream with at least 2 samples"})
    assert one == "baselines not run: dead_reckoning, as it needs a DVL stream with at least 2 samples"


@pytest.fixture(scope="module")
def dvl_bundle():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=8.0)
    return simulate(cfg, seed=6).bundle


def test_a_run_without_imu_says_it_once_in_the_notes_and_run_json(dvl_bundle, tmp_path):
    cfg = load_config(overrides=["run.figures=false"])
    res = run_mission(dvl_bundle, cfg, sensors=("dvl", "depth", "heading"), smooth=False)
    assert set(res.estimates) >= {"fused", "constant_velocity", "dead_reckoning"}
    assert res.baselines_not_run == {"ins_only": "the bundle has no IMU stream (at least 2 samples are needed)"}
    said = [n for n in res.notes if "ins_only" in n]
    assert said == ["baselines not run: ins_only, as the bundle has no IMU stream (at least 2 samples are needed)"]
    write_outputs(res, tmp_path)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["baselines_not_run"] == res.baselines_not_run
    assert said[0] in run["notes"]
