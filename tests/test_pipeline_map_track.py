"""The products placed with a track follow the run's primary estimate (``trajectory.csv``): the sonar map, the
camera mosaic and the MCAP's ``/tf`` use the smoothed track when the run smoothed, the fused one under
``--no-smooth``, and each says which (run.json ``placed_with``, the GeoTIFF's ``AUVNAV_TRACK``, the MCAP's
``auvnav.tf`` record). A short simulated mission with sonar and camera, run both ways."""

from __future__ import annotations

import json

import numpy as np
import pytest

from auvnav.config import load_config
from auvnav.eval import read_trajectory_csv, run_primary
from auvnav.export import export_run, read_geotiff, read_mcap_messages, read_mcap_metadata
from auvnav.export.mcap import TF_METADATA
from auvnav.pipeline import run_mission, stages, write_outputs


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    from auvnav.io import BundleWriter, read_bundle
    from auvnav.sim import make_sim_config, simulate

    path = tmp_path_factory.mktemp("maptrack") / "bundle"
    with BundleWriter(path) as w:
        sim = simulate(make_sim_config({"camera": {"fps": 2.0}}, duration_s=16.0), seed=5, camera_dir=w.camera_dir)
        w.write_all(sim.bundle)
    return read_bundle(path)


CFG = ["run.baselines=false", "run.figures=false", "run.workers=1"]


@pytest.fixture(scope="module")
def runs(bundle, tmp_path_factory):
    """The run smoothed (the default) and under --no-smooth, each written and exported as MCAP."""
    cfg = load_config(overrides=CFG)
    out = {}
    for name, smooth in (("smoothed", None), ("fused", False)):
        res = run_mission(bundle, cfg, smooth=smooth)
        folder = tmp_path_factory.mktemp(f"run_{name}")
        write_outputs(res, folder)
        export_run(folder, folder.parent / f"export_{name}", formats="mcap")
        out[name] = (res, folder, folder.parent / f"export_{name}" / "run.mcap")
    return out


def _tf(mcap):
    body = [m for topic, _, _, m in read_mcap_messages(mcap) if topic == "/tf" and m["child_frame_id"] == "base_link"]
    p = np.array([[m["translation"][k] for k in "xyz"] for m in body])
    q = np.array([[m["rotation"][k] for k in "xyzw"] for m in body])
    return p, q


@pytest.mark.parametrize("primary", ["smoothed", "fused"])
def test_the_maps_and_tf_follow_the_primary_estimate(runs, bundle, primary):
    res, folder, mcap = runs[primary]
    other = "fused" if primary == "smoothed" else None
    assert res.main_name == primary and res.main is res.estimates[primary]
    assert res.mosaic_kind == "pose"
    assert res.placed_with == {"sonar_map": primary, "camera_mosaic": primary}
    cfg = res.config
    # the sonar map: the one stitched with the primary track, to the bit
    from auvnav.sonar import build_sonar_map

    own = build_sonar_map(bundle.sonar, bundle.meta.sonar, res.main, cfg.sonar)
    np.testing.assert_array_equal(res.sonar_map.intensity, own.intensity)
    np.testing.assert_array_equal(res.sonar_map.origin_n, own.origin_n)
    # the camera mosaic: the one placed with the primary track's poses
    mos = stages.camera_mosaic(bundle, cfg, res.reports["camera"], res.main).placed
    np.testing.assert_array_equal(res.mosaic.image, mos.mosaic.image)
    np.testing.assert_array_equal(res.mosaic_ne_from_canvas, mos.ne_from_canvas)
    if other is not None:  # and not what the causal filter's track would have made (the test can tell them apart)
        fused = res.estimates[other]
        assert np.max(np.abs(fused.pos_n - res.main.pos_n)) > 0.01
        alt = build_sonar_map(bundle.sonar, bundle.meta.sonar, fused, cfg.sonar)
        assert alt.intensity.shape != own.intensity.shape or not np.array_equal(alt.intensity, own.intensity)
        alt_mos = stages.camera_mosaic(bundle, cfg, res.reports["camera"], fused).placed
        assert not np.allclose(alt_mos.ne_from_canvas, mos.ne_from_canvas)
    # said in run.json and the GeoTIFFs
    run = json.loads((folder / "run.json").read_text())
    assert run["primary"] == primary and run["placed_with"] == {"sonar_map": primary, "camera_mosaic": primary}
    for stem in ("sonar_map", "camera_mosaic"):
        tags = read_geotiff(folder / "maps" / f"{stem}.tif")[3]
        assert tags["AUVNAV_TRACK"] == primary and f"placed with the {primary} track" in tags["AUVNAV_DESCRIPTION"]
    # the MCAP's /tf: the primary track's poses (as trajectory.csv holds them), named in its metadata
    p, q = _tf(mcap)
    written = read_trajectory_csv(folder / "trajectory.csv")
    np.testing.assert_allclose(p, written.pos_n, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p, res.main.pos_n, rtol=0, atol=1e-6)
    dots = np.abs(np.sum(q * res.main.att.as_quat(), axis=1))  # q and -q are the same rotation
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    meta = read_mcap_metadata(mcap)[TF_METADATA]
    assert meta["source"] == primary and "run.json primary" in meta["note"]
    if other is not None:
        assert np.max(np.abs(p - res.estimates[other].pos_n)) > 0.01


def test_an_older_run_folder_exports_the_fused_tf(runs, tmp_path):
    """A folder written before run.json had ``primary`` held the fused track in trajectory.csv and its maps: its
    MCAP's /tf stays the fused track's (and says why); a folder without run.json alike."""
    import shutil

    res, folder, _ = runs["smoothed"]
    old = tmp_path / "old"
    shutil.copytree(folder, old)
    run = json.loads((old / "run.json").read_text())
    for k in ("primary", "primary_note", "placed_with"):
        run.pop(k)
    (old / "run.json").write_text(json.dumps(run))
    assert run_primary(run, ["fused", "smoothed"]) == "fused"
    export_run(old, tmp_path / "e", formats="mcap")
    p, _ = _tf(tmp_path / "e" / "run.mcap")
    np.testing.assert_allclose(p, res.estimates["fused"].pos_n, rtol=0, atol=1e-6)
    meta = read_mcap_metadata(tmp_path / "e" / "run.mcap")[TF_METADATA]
    assert meta["source"] == "fused" and "predates run.json primary" in meta["note"]
    # a folder written after run.json named the primary but before the maps followed it: /tf is the primary's
    # (trajectory.csv), and the note says the sonar map was the fused track's
    run = json.loads((folder / "run.json").read_text())
    run.pop("placed_with")
    (old / "run.json").write_text(json.dumps(run))
    export_run(old, tmp_path / "e2", formats="mcap")
    p, _ = _tf(tmp_path / "e2" / "run.mcap")
    np.testing.assert_allclose(p, res.main.pos_n, rtol=0, atol=1e-6)
    meta = read_mcap_metadata(tmp_path / "e2" / "run.mcap")[TF_METADATA]
    assert meta["source"] == "smoothed" and "was placed with the fused track" in meta["note"]
    # the rule itself: run.json's primary when it is there, a folder with trajectory.csv alone has that
    assert run_primary({"primary": "smoothed"}, ["fused", "smoothed"]) == "smoothed"
    assert run_primary({"primary": "fused"}, ["fused", "smoothed"]) == "fused"
    assert run_primary({"primary": "smoothed"}, ["fused"]) == "fused"
    assert run_primary({}, ["trajectory"]) == "trajectory" and run_primary({}, ["ins_only"]) is None


def test_the_graph_backend_places_the_map_with_its_solution():
    """With the graph backend the primary (smoothed) track and ``estimators/fused.csv`` are both the factor graph's
    solution: the sonar map is stitched with it, smoothed or not."""
    from auvnav.sim import make_sim_config, simulate
    from auvnav.sonar import build_sonar_map

    b = simulate(make_sim_config({"camera": {"enabled": False}}, duration_s=20.0), seed=4).bundle
    cfg = load_config(overrides=["fusion.backend=graph", "fusion.graph.keyframe_s=2.0", *CFG])
    for smooth, primary in ((None, "smoothed"), (False, "fused")):
        res = run_mission(b, cfg, smooth=smooth)
        assert res.estimator.startswith("graph") and res.main_name == primary
        assert res.placed_with == {"sonar_map": primary}
        np.testing.assert_array_equal(res.main.pos_n, res.estimates["fused"].pos_n)
        own = build_sonar_map(b.sonar, b.meta.sonar, res.estimates["fused"], cfg.sonar)
        np.testing.assert_array_equal(res.sonar_map.intensity, own.intensity)
