"""pipeline.run_mission / write_outputs in process, on a short simulated mission (no camera, no sonar)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from auvnav.config import AuvnavConfig, load_config
from auvnav.errors import ConfigError, DataError
from auvnav.eval import read_trajectory_csv, read_tum
from auvnav.pipeline import STAGES, run_mission, write_outputs
from auvnav.plot import FigureIndex


@pytest.fixture(scope="module")
def bundle():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=30.0)
    return simulate(cfg, seed=4).bundle


@pytest.fixture(scope="module")
def result(bundle):
    stages = []
    res = run_mission(bundle, progress=lambda s, f: stages.append((s, f)))  # the defaults: smoothed
    return res, stages


def test_every_estimator_runs_and_is_evaluated(result):
    res, stages = result
    assert list(res.estimates) == ["fused", "smoothed", "ins_only", "constant_velocity", "dead_reckoning"]
    assert [m.name for m in res.evaluation.metrics] == list(res.estimates)
    assert res.reference_kind == "truth" and res.evaluation.alignment == "se2"
    m = {x.name: x for x in res.evaluation.metrics}
    assert m["fused"].ate_m < m["ins_only"].ate_m
    # an offline run smooths by default, and the smoothed track is the primary output: on this short mission it
    # is the better one (the filter's start-up transient is corrected with the later data)
    assert res.smooth and res.main_name == "smoothed" and res.main is res.estimates["smoothed"]
    assert m["smoothed"].ate_m < m["fused"].ate_m
    assert res.primary_note.startswith("smoothed (the smoother's track")
    assert m["fused"].nees is not None and m["ins_only"].nees is None
    # progress: each stage that ran reports 0 then 1, in the documented order
    ran = [s for s, f in stages if f == 1.0]
    assert ran == [s for s in STAGES if s in ran]
    assert set(res.timings) >= {"fusion", "baselines", "evaluate"}
    # the default selection asks for nothing in particular: no sensor is "asked for but absent"
    assert not [n for n in res.notes if "asked for" in n]
    assert res.selection["used"] == ["imu", "dvl", "depth", "heading", "attitude", "altimeter"]
    # no camera in this bundle: the altimeter (which only scales the camera) is read by nothing, said loudly
    assert res.selection["idle"] == ["altimeter"]
    assert "sensor altimeter: present but not used (it scales the camera motions, and no camera is used)" in res.notes


def test_sensor_subset_is_what_the_filter_used(bundle):
    res = run_mission(bundle, sensors=("imu", "depth", "heading"), smooth=False)
    assert res.sensors == ("imu", "depth", "heading")
    assert "dvl" not in res.fusion.accepted and res.fusion.accepted.get("depth", 0) > 0
    assert "smoothed" not in res.estimates
    assert res.main_name == "fused" and res.main is res.estimates["fused"]
    assert res.primary_note == "fused (no smoother run: --no-smooth or [run] smooth = false)"
    # heading and attitude are separate sensors; each present one left out is one loud note
    assert "attitude" not in res.fusion.accepted
    for s in ("dvl", "attitude"):
        assert f"sensor {s}: present in the bundle but not in --sensors (not used)" in res.notes
    assert res.selection["unused"] == ["dvl", "attitude", "altimeter"]


def test_bad_sensor_lists_and_missing_imu(bundle):
    with pytest.raises(ConfigError, match=r"^--sensors: unknown sensor 'gps'; expected some of imu, dvl, depth"):
        run_mission(bundle, sensors=("imu", "gps"))
    with pytest.raises(DataError, match=r"^no estimator for the sensors depth: need an imu, a dvl with heading"):
        run_mission(bundle, sensors=("depth",))
    # asked for what the bundle lacks (ux9: --sensors dvl on a sonar-only log said only "(none)"): named
    with pytest.raises(DataError, match=r"^no estimator for the sensors \(none\): .* \(asked for dvl, which the"):
        run_mission(dataclasses.replace(bundle, dvl=None), sensors=("dvl",))
    # no IMU: DVL + heading + depth dead reckoning with propagated covariance, said so
    res = run_mission(dataclasses.replace(bundle, imu=None), load_config(overrides=["run.baselines=false"]))
    assert res.estimator.startswith("dead_reckoning: DVL + depth + heading + attitude")
    # smoothing asked for (the default) but this estimator has none: the primary output says so
    assert res.smooth and "smoothed" not in res.estimates and res.main_name == "fused"
    assert res.primary_note == "fused (the dead_reckoning estimator has no smoother)"
    m = {x.name: x for x in res.evaluation.metrics}["fused"]
    assert m.ate_m < 1.0 and m.nees is not None
    assert res.fusion.diagnostics["depth"].accepted > 0


def test_outputs_read_back(result, tmp_path, monkeypatch):
    res, _ = result
    # a bundle given as a relative path (`auvnav run pool --out R`): run.json keeps it as typed and resolved, so
    # that export and report find it from any folder (the typed path alone was relative to a folder now unknown)
    monkeypatch.chdir(tmp_path.parent)
    res = dataclasses.replace(res, bundle=dataclasses.replace(res.bundle, root=Path("pool")))
    index = write_outputs(res, tmp_path)
    assert isinstance(index, FigureIndex) and FigureIndex.read(tmp_path) == index
    fused = read_trajectory_csv(tmp_path / "trajectory.csv")
    np.testing.assert_allclose(fused.pos_n, res.main.pos_n, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fused.pos_cov_n, res.main.pos_cov_n, rtol=1e-12, atol=1e-18)
    tum = read_tum(tmp_path / "trajectory.tum")
    np.testing.assert_allclose(tum.pos_n, res.main.pos_n, rtol=1e-8, atol=1e-8)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["estimators"]["fused"]["ate_m"] == pytest.approx(res.evaluation.metrics[0].ate_m)
    assert m["nis"]["dvl"]["dof"] == 3 and m["nis"]["dvl"]["n"] == len(res.fusion.nis["dvl"])
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["smooth"] is True and run["primary"] == "smoothed" and run["primary_note"] == res.primary_note
    assert AuvnavConfig.model_validate(run["config"]) == res.config  # the run can be reproduced from run.json
    assert run["bundle"] == "pool" and run["bundle_abs"] == str((tmp_path.parent / "pool").resolve())
    # the mission constants the filter estimated, at the run's end, with their units (ux9: none was surfaced)
    consts = run["fusion"]["constants"]
    assert set(consts) == set(res.fusion.options) and consts
    for name, c in consts.items():
        np.testing.assert_array_equal(np.asarray(c["value"]), np.asarray(res.fusion.options[name])[-1])
        assert c["unit"] and "sigma" not in c  # the filter keeps no marginal of its constants' estimates
    for f in index.figures:
        assert (tmp_path / f.file).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    reasons = {o.paper_fig: o.reason for o in index.omitted}
    assert reasons["6"] == "the bundle has no sonar pings"
    assert reasons["2-5"] == "the run used no camera stream"


def test_georeferenced_outputs_when_the_origin_is_known(result, tmp_path):
    from auvnav.export import Georef, read_geojson_tracks

    res, _ = result
    assert not Georef.from_mission(res.bundle.meta).geodetic  # the simulator places no origin: local CRS
    write_outputs(dataclasses.replace(res, config=load_config(overrides=["run.figures=false"])), tmp_path / "local")
    geo = json.loads((tmp_path / "local" / "georef.json").read_text())
    assert geo["georeferenced"] is False and "ENGCRS" in geo["crs_wkt"]
    assert "lat_deg" not in (tmp_path / "local" / "trajectory.csv").read_text().splitlines()[0]
    assert not (tmp_path / "local" / "trajectory.kml").exists()

    mission = res.bundle.meta.mission.model_copy(
        update={"origin_lat_deg": 41.98, "origin_lon_deg": 2.8, "origin_alt_m": 50.0, "start_unix_s": 1.7e9}
    )
    bundle = dataclasses.replace(res.bundle, meta=res.bundle.meta.model_copy(update={"mission": mission}))
    cfg = load_config(overrides=["run.figures=false"])
    out = tmp_path / "geo"
    write_outputs(dataclasses.replace(res, bundle=bundle, config=cfg), out)
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["lat_deg", "lon_deg", "alt_m"]
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    g = Georef.read(out)
    assert g.geodetic and g.start_unix_s == 1.7e9
    back = g.geodetic_to_ned(rows[:, -3], rows[:, -2], rows[:, -1])
    assert np.abs(back - res.main.pos_n).max() < 1e-3
    tracks = read_geojson_tracks(out / "trajectory.geojson")
    # the diverged estimators (the INS-only baseline) are left off the map (tests/test_export_diverged.py)
    assert set(tracks) == (set(res.estimates) - {"ins_only"}) | {res.reference_kind}
    assert np.abs(tracks["smoothed"][1] - res.main.pos_n).max() < 1e-3
    assert np.abs(tracks["fused"][1] - res.estimates["fused"].pos_n).max() < 1e-3
    assert (out / "trajectory.kml").exists()
    tum = read_tum(out / "tum" / "fused.tum")
    np.testing.assert_allclose(tum.t, res.main.t + 1.7e9, atol=1e-6)
    assert {p.stem for p in (out / "tum").glob("*.tum")} == set(tracks) | {"ins_only"}  # TUM: every one
    nis = np.loadtxt(out / "nis" / "dvl.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(nis[:, 1], res.fusion.nis["dvl"])


def test_a_scale_free_run_says_its_unit_where_a_reader_sees_it(result, tmp_path):
    """A scale-free camera chain (``camera_scale`` free: lengths in floor distances) with a geodetic origin: the
    CSV columns are ``north_fd`` ..., no lat/lon columns, no KML, the GeoJSON in the local CRS naming the unit,
    the TUM files a ``# length unit`` comment, ``run.json`` ``length_unit``; the truth stays in metres. auvnav
    reads the files back."""
    from auvnav.eval import load_trajectory, read_tum
    from auvnav.export import plan_export

    res, _ = result
    mission = res.bundle.meta.mission.model_copy(
        update={"origin_lat_deg": 41.98, "origin_lon_deg": 2.8, "origin_alt_m": 0.0, "start_unix_s": 1.7e9}
    )
    bundle = dataclasses.replace(res.bundle, meta=res.bundle.meta.model_copy(update={"mission": mission}))
    sel = {**res.selection, "camera_scale": "free (unit floor distance)"}
    out = tmp_path / "sf"
    cfg = load_config(overrides=["run.figures=false"])
    write_outputs(dataclasses.replace(res, bundle=bundle, config=cfg, selection=sel), out)
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[1:4] == ["north_fd", "east_fd", "down_fd"] and "lat_deg" not in header
    assert (out / "truth.csv").read_text().startswith("t_s,north_m,")
    back = load_trajectory(out / "estimators" / "fused.csv")
    np.testing.assert_allclose(back.pos_n, res.estimates["fused"].pos_n, atol=1e-9)
    assert json.loads((out / "run.json").read_text())["length_unit"].startswith("unit floor distance")
    assert not (out / "trajectory.kml").exists()
    doc = json.loads((out / "trajectory.geojson").read_text())
    assert json.loads((out / "georef.json").read_text())["georeferenced"] is True  # georef.json keeps the origin
    assert doc["georef"]["georeferenced"] is False  # ... the GeoJSON does not place the floor units with it
    assert doc["crs"]["properties"]["name"] == "auvnav-local-engineering"
    assert doc["length_unit"].startswith("unit floor distance")
    units = {f["properties"]["estimator"]: f["properties"]["length_unit"] for f in doc["features"]}
    assert units[res.reference_kind] == "m" and units["fused"].startswith("unit floor distance")
    tum = (out / "tum" / "fused.tum").read_text().splitlines()
    assert tum[1].startswith("# length unit: unit floor distance")
    assert not (out / "tum" / f"{res.reference_kind}.tum").read_text().splitlines()[1].startswith("#")
    assert len(read_tum(out / "tum" / "fused.tum")) == len(res.estimates["fused"])
    with pytest.raises(DataError, match="kml: the run's estimates are in unit floor distance"):
        plan_export(out, "kml")
    assert any(n.startswith("kml left out: the run's estimates are in unit floor") for n in plan_export(out).notes)
