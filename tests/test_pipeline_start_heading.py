"""A run with no absolute heading (EVA's log: IMU, DVL, pressure) is in the start-heading frame, and says so.

Its yaw 0 and 2 deg start sigma are right in that frame only, so run.json names the frame, every estimator's TUM
file says it, and nothing places the track on the Earth (it would be rotated by the unknown start heading): no
lat/lon columns, no KML, the GeoJSON/MCAP in the local engineering CRS, an explicit ``--format kml`` refused.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from auvnav.config import load_config
from auvnav.errors import DataError
from auvnav.eval import read_tum
from auvnav.export import START_HEADING_NOTE, export_run, plan_export, read_geojson_tracks
from auvnav.pipeline import run_mission, write_outputs

HEADINGLESS = ("imu", "dvl", "depth")  # the heading (compass) stream stripped


@pytest.fixture(scope="module")
def geo_bundle():
    """8 s of simulated IMU, DVL, depth and compass, given a geodetic origin and a start time."""
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=8.0)
    b = simulate(cfg, seed=6).bundle
    mission = b.meta.mission.model_copy(
        update={"origin_lat_deg": 41.98, "origin_lon_deg": 2.8, "origin_alt_m": 0.0, "start_unix_s": 1.7e9}
    )
    return dataclasses.replace(b, meta=b.meta.model_copy(update={"mission": mission}))


CFG = ["fusion.init_from_truth=false", "run.figures=false", "run.baselines=false"]


def test_a_headingless_run_is_marked_and_never_placed_on_the_earth(geo_bundle, tmp_path):
    res = run_mission(geo_bundle, load_config(overrides=CFG), sensors=HEADINGLESS, smooth=False)
    assert res.heading_reference == "start"
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    write_outputs(res, run_dir)
    run = json.loads((run_dir / "run.json").read_text())
    assert run["heading_reference"] == "start"
    assert "lat_deg" not in (run_dir / "trajectory.csv").read_text().splitlines()[0]
    assert not (run_dir / "trajectory.kml").exists()
    for tum in (run_dir / "trajectory.tum", run_dir / "tum" / "fused.tum"):
        assert tum.read_text().splitlines()[1] == f"# heading: {START_HEADING_NOTE}"
        assert len(read_tum(tum)) == len(res.main)  # the comment line is skipped by a TUM reader
    truth = (run_dir / "tum" / "truth.tum").read_text()
    assert "# heading:" not in truth  # the truth keeps geographic north
    doc = json.loads((run_dir / "trajectory.geojson").read_text())
    assert doc["heading_reference"] == "start" and START_HEADING_NOTE in doc["note"]
    assert doc["features"][0]["properties"]["georeferenced"] is False
    # read as local east/north metres, the GeoJSON gives back the estimate's own north/east
    _, pos_n = read_geojson_tracks(run_dir / "trajectory.geojson")["fused"]
    assert abs(pos_n - res.main.pos_n).max() < 1e-3

    with pytest.raises(DataError, match="--format kml: the run's north is its start heading"):
        plan_export(run_dir, "kml")
    plan = plan_export(run_dir)
    assert "kml" not in plan.formats
    assert any(n.startswith("kml left out: the run's north is its start heading") for n in plan.notes)
    files = export_run(run_dir, tmp_path / "export", formats="geojson,tum,mcap")
    names = {f.name for f in files}
    assert "trajectory.kml" not in names
    exported = json.loads((tmp_path / "export" / "trajectory.geojson").read_text())
    assert exported["heading_reference"] == "start"
    assert (tmp_path / "export" / "tum" / "fused.tum").read_text().splitlines()[1].startswith("# heading:")
    from auvnav.export import read_mcap_messages, read_mcap_metadata
    from auvnav.export.mcap import HEADING_METADATA

    mcap = tmp_path / "export" / "run.mcap"
    assert read_mcap_metadata(mcap)[HEADING_METADATA] == {"heading_reference": "start", "note": START_HEADING_NOTE}
    topics = {topic for topic, *_ in read_mcap_messages(mcap)}
    assert "/fused/pose" in topics and not [t for t in topics if t.endswith("/fix")]  # no LocationFix


def test_a_run_with_a_compass_keeps_the_map(geo_bundle, tmp_path):
    res = run_mission(geo_bundle, load_config(overrides=CFG), sensors=(*HEADINGLESS, "heading"), smooth=False)
    assert res.heading_reference == "north"
    write_outputs(res, tmp_path)
    assert json.loads((tmp_path / "run.json").read_text())["heading_reference"] == "north"
    assert (tmp_path / "trajectory.kml").exists()
    assert "# heading:" not in (tmp_path / "trajectory.tum").read_text()
    assert "heading_reference" not in json.loads((tmp_path / "trajectory.geojson").read_text())
    assert "kml" in plan_export(tmp_path).formats


def test_a_start_heading_geotiff_is_tagged_and_never_georeferenced(tmp_path):
    import rasterio

    from auvnav.errors import OutputError
    from auvnav.export import Georef, NorthUpGrid
    from auvnav.export.rasters import write_geotiff

    grid = NorthUpGrid(np.arange(12, dtype=np.float32).reshape(3, 4), 5.0, -2.0, 0.5, nodata=None, valid=None)
    local, geo = Georef(None, None, 0.0, None, ""), Georef(41.98, 2.8, 0.0, None, "test")
    write_geotiff(tmp_path / "a.tif", grid, local, description="sonar intensity", start_heading=True)
    with rasterio.open(tmp_path / "a.tif") as ds:
        tags = ds.tags()
        np.testing.assert_array_equal(ds.read(1), grid.image)
    assert tags["AUVNAV_HEADING_REFERENCE"] == "start" and tags["AUVNAV_GEOREFERENCED"] == "no"
    assert "north is the vehicle's heading at the start" in tags["AUVNAV_CRS"]
    with pytest.raises(OutputError, match="north is the start heading cannot be georeferenced"):
        write_geotiff(tmp_path / "b.tif", grid, geo, start_heading=True)
    assert not (tmp_path / "b.tif").exists()
    write_geotiff(tmp_path / "c.tif", grid, geo)
    with rasterio.open(tmp_path / "c.tif") as ds:
        assert ds.tags()["AUVNAV_HEADING_REFERENCE"] == "north"


def test_the_runs_diverged_note_names_only_the_maps_it_writes(geo_bundle):
    """The run leaves ins_only off its maps; with no KML written (start heading) the note names the GeoJSON alone."""
    from auvnav.report.run import _with_map_note

    cfg = load_config(overrides=["fusion.init_from_truth=false", "run.figures=false"])
    for sensors, where in ((HEADINGLESS, "the GeoJSON tracks"), (None, "the GeoJSON/KML tracks")):
        res = _with_map_note(run_mission(geo_bundle, cfg, sensors=sensors, smooth=False))
        (note,) = [n for n in res.notes if n.startswith("ins_only left out of")]
        assert note.startswith(f"ins_only left out of {where}: it is the INS-only baseline"), note
        assert "diverged" not in note.split(";")[0]  # kept off the maps by default, not because it diverged
