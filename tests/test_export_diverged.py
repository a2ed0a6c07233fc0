"""Diverged estimators (the INS-only baseline, any that leaves the mission area) stay off the GeoJSON/KML maps."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from auvnav.export import DIVERGED_MARGIN_M, Georef, diverged_tracks, export_run, read_geojson_tracks
from auvnav.types import Trajectory

GEO = Georef(42.2, 3.1, 0.0, 1.7e9, "test")


def _tracks() -> dict[str, Trajectory]:
    t = np.linspace(0.0, 100.0, 101)
    square = np.c_[100.0 * np.sin(t / 16.0), 100.0 * np.cos(t / 16.0), np.full_like(t, 5.0)]  # 200 m across
    ramp = (t / t[-1])[:, None]

    def tr(name: str, pos: np.ndarray) -> Trajectory:
        return Trajectory(t=t, pos_n=pos, name=name)

    return {
        "fused": tr("fused", square + 1.0),
        "ins_only": tr("ins_only", square + ramp * [0.0, 50.0, 0.0]),  # stays near, still the INS-only baseline
        "wanders": tr("wanders", square + ramp * [0.0, 900.0, 0.0]),  # 800 m out: inside the 1 km bound
        "gone": tr("gone", square + ramp * [4e6, 0.0, 1.3e6]),  # St Pere's ins_only: thousands of km
        "truth": tr("truth", square),
    }


def test_the_rule_leaves_out_the_ins_baseline_and_what_leaves_the_area():
    left = diverged_tracks(_tracks())
    assert set(left) == {"ins_only", "gone"}
    assert left["gone"] == "goes 3,999.9 km outside the mission area before any alignment (bound 1.0 km)"
    assert left["ins_only"] == "the INS-only baseline"
    assert DIVERGED_MARGIN_M == 1000.0
    # without a reference the smoothed, else the fused, track is the area; it is never left out itself
    no_ref = {k: v for k, v in _tracks().items() if k != "truth"}
    assert set(diverged_tracks(no_ref)) == {"ins_only", "gone"}


def test_a_reason_says_on_which_positions_it_judged():
    """St Pere's run printed two distances for one estimator, ``ins_only diverged: it goes 2,760.6 km outside the
    mission area after its se2 alignment`` under the metrics and ``... it goes 4,058.1 km outside the mission area
    (bound 1.0 km)`` in the maps' note, the second with no word that it is of the track as estimated (a map shows
    it unaligned). Each now says which: the map rule's ``before any alignment``, the metrics' ``after its se2
    alignment``; the distances themselves unchanged."""
    from auvnav.eval import AlignmentResult
    from auvnav.export import diverged_estimators, left_out_note

    tracks = _tracks()
    back = AlignmentResult("se2", np.eye(3), np.array([-2e6, 0.0, 0.0]))  # 2,000 km back: out on both ends
    raw, aligned = diverged_tracks(tracks), diverged_estimators(tracks, aligned={"gone": back})
    assert raw["gone"] == "goes 3,999.9 km outside the mission area before any alignment (bound 1.0 km)"
    assert aligned["gone"] == "goes 1,999.9 km outside the mission area after its se2 alignment (bound 1.0 km)"
    assert diverged_estimators(tracks)["gone"] == raw["gone"]  # no alignment given: judged as estimated
    note = left_out_note({"gone": raw["gone"]})
    assert note is not None and f"gone left out of the GeoJSON/KML tracks: it diverged: {raw['gone']};" in note


def test_a_sim3_scale_does_not_squeeze_a_metric_track_out_of_its_mark():
    """With ``--align sim3`` St Pere's ``ins_only`` (4,058 km out) read 32.5 m ATE at a scale of 1.5e-05 and went
    unmarked: judged after the alignment, scale included. A metric estimate is now judged after the alignment's
    rotation and translation without its scale (about its mean position, which goes where sim3 puts it); a
    scale-free chain, whose scale is its unit, is still judged after the whole alignment."""
    from auvnav.eval import AlignmentResult
    from auvnav.export import diverged_estimators

    tracks = _tracks()
    s, c = 1e-5, tracks["gone"].pos_n.mean(axis=0)
    squeeze = AlignmentResult("sim3", np.eye(3), -s * c, scale=s)  # 'gone' scaled down onto the square's centre
    assert np.ptp(squeeze.apply(tracks["gone"].pos_n), axis=0).max() < 50.0  # inside the 200 m square
    assert diverged_estimators(tracks, aligned={"gone": squeeze}, scale_free=True) == {}  # the scale as its unit
    # without the scale: the ramp about its mean, 2,000 km each way from the square's centre (less its 100 m)
    got = diverged_estimators(tracks, aligned={"gone": squeeze})
    assert got == {
        "gone": "goes 1,999.9 km outside the mission area after its sim3 alignment without its scale of 1e-05 "
        "(bound 1.0 km)"
    }
    # a metric track that stayed near keeps no mark whatever scale sim3 took ('wanders': 800 m out, in the bound)
    near = AlignmentResult("sim3", np.eye(3), np.zeros(3), scale=0.5)
    assert set(diverged_estimators(tracks, aligned={"wanders": near})) == {"gone"}


def test_export_leaves_them_off_the_maps_with_a_note_and_keeps_them_on_request(tmp_path):
    """A hand-made run folder exported: GeoJSON/KML without ``ins_only``/``gone`` (and each file names them),
    the TUM files with every estimator; ``include_diverged`` keeps them. The GeoJSON's extent, read back with
    json and pyproj, is the mission's few hundred metres."""
    pyproj = pytest.importorskip("pyproj")
    from auvnav.eval import write_trajectory_csv
    from auvnav.export import plan_export

    run = tmp_path / "run"
    for name, tr in _tracks().items():
        write_trajectory_csv(tr, run / ("truth.csv" if name == "truth" else f"estimators/{name}.csv"))
    (run / "georef.json").write_text(GEO.to_json())
    (run / "run.json").write_text(json.dumps({"reference": "truth"}))
    plan = plan_export(run, "geojson,kml,tum")
    (note,) = plan.notes
    assert note.startswith("ins_only and gone left out of the GeoJSON/KML tracks: ins_only is the INS-only baseline")
    assert "; gone diverged: goes " in note and note.endswith("auvnav export --include-diverged keeps them")
    export_run(run, tmp_path / "e", formats=plan)
    doc = json.loads((tmp_path / "e" / "trajectory.geojson").read_text())
    assert [f["properties"]["estimator"] for f in doc["features"]] == ["fused", "wanders", "truth"]
    assert set(doc["left_out"]) == {"ins_only", "gone"}
    lonlat = np.concatenate([np.asarray(f["geometry"]["coordinates"])[:, :2] for f in doc["features"]])
    tm = pyproj.Transformer.from_crs("EPSG:4326", pyproj.CRS.from_wkt(GEO.crs_wkt()), always_xy=True)
    east, north = tm.transform(lonlat[:, 0], lonlat[:, 1])
    assert np.ptp(east) < 1200.0 and np.ptp(north) < 300.0  # the mission, not half the globe
    kml = ET.parse(tmp_path / "e" / "trajectory.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    assert [f.findtext("k:name", namespaces=ns) for f in kml.iter(f"{{{ns['k']}}}Folder")] == [
        "fused",
        "wanders",
        "truth",
    ]
    desc = kml.find("k:Document/k:description", ns).text
    assert desc.startswith("left out: ins_only is the INS-only baseline") and "; gone diverged: goes " in desc
    assert {p.stem for p in (tmp_path / "e" / "tum").glob("*.tum")} == set(_tracks())
    export_run(run, tmp_path / "all", formats="geojson", include_diverged=True)
    assert set(read_geojson_tracks(tmp_path / "all" / "trajectory.geojson")) == set(_tracks())
    assert not plan_export(run, "geojson", include_diverged=True).notes


def test_the_mcap_map_leaves_them_out_too_with_the_same_note(tmp_path):
    """The MCAP's map part (``/<estimator>/fix`` LocationFix) follows the GeoJSON/KML rule: no fix of ``ins_only``
    or ``gone`` by default, a metadata record and the one note line name them, their poses stay;
    ``include_diverged`` gives them their fixes back. (The old export drew St Pere's INS-only fix at -1,310 km.)"""
    from auvnav.eval import write_trajectory_csv
    from auvnav.export import plan_export, read_mcap_messages, read_mcap_metadata
    from auvnav.export.mcap import LEFT_OUT_METADATA

    run = tmp_path / "run"
    for name, tr in _tracks().items():
        write_trajectory_csv(tr, run / ("truth.csv" if name == "truth" else f"estimators/{name}.csv"))
    (run / "georef.json").write_text(GEO.to_json())
    (run / "run.json").write_text(json.dumps({"reference": "truth"}))
    (note,) = plan_export(run, "mcap").notes
    assert note.startswith("ins_only and gone left out of the MCAP map (/<estimator>/fix): ins_only is the INS-only")
    assert note.endswith("auvnav export --include-diverged keeps them")
    (both,) = plan_export(run, "geojson,mcap").notes
    assert "left out of the GeoJSON tracks and the MCAP map (/<estimator>/fix): " in both  # no KML asked
    export_run(run, tmp_path / "e", formats="mcap")
    topics = {topic for topic, *_ in read_mcap_messages(tmp_path / "e" / "run.mcap")}
    assert {f"/{n}/fix" for n in ("fused", "wanders", "truth")} <= topics
    assert not {"/ins_only/fix", "/gone/fix"} & topics
    assert {"/ins_only/pose", "/gone/pose"} <= topics  # the poses keep every estimator
    left = read_mcap_metadata(tmp_path / "e" / "run.mcap")[LEFT_OUT_METADATA]
    assert left == diverged_tracks(_tracks())
    export_run(run, tmp_path / "all", formats="mcap", include_diverged=True)
    topics = {topic for topic, *_ in read_mcap_messages(tmp_path / "all" / "run.mcap")}
    assert {f"/{n}/fix" for n in _tracks()} <= topics
    assert LEFT_OUT_METADATA not in read_mcap_metadata(tmp_path / "all" / "run.mcap")
    assert not plan_export(run, "mcap", include_diverged=True).notes
