"""``auvnav export``: every format from a run folder, the MCAP read back message by message, and the folder rules."""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError, OutputError
from auvnav.eval import write_trajectory_csv
from auvnav.export import (
    Georef,
    NorthUpGrid,
    export_run,
    plan_export,
    read_geojson_tracks,
    read_geotiff,
    read_mcap_messages,
    write_geotiff,
    write_png,
)
from auvnav.types import Trajectory

GEO = Georef(41.5, 2.2, 3.0, 1.7e9)


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory) -> Path:
    from auvnav.io import BundleWriter
    from auvnav.sim import make_sim_config, simulate

    d = tmp_path_factory.mktemp("mcap") / "bundle"
    cfg = make_sim_config({"camera": {"fps": 2.0}}, duration_s=4.0)
    with BundleWriter(d) as w:
        sim = simulate(cfg, seed=1, camera_dir=w.camera_dir)
        w.write_all(sim.bundle)
    return d


def _run(tmp_path: Path, bundle: Path | None, georef: Georef = GEO) -> Path:
    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    t = np.linspace(0.0, 4.0, 41)
    pos = np.column_stack([2 * t, np.sin(t), np.full_like(t, 1.5)])
    att = Rotation.from_euler("z", t[:, None] / 4)
    truth = Trajectory(t, pos, att, name="truth")
    cov = np.tile(np.diag([0.04, 0.09, 0.01]), (len(t), 1, 1))
    cov[:, 0, 1] = cov[:, 1, 0] = 0.02
    fused = Trajectory(t, pos + [0.1, -0.2, 0.0], att, pos_cov_n=cov, name="fused")
    write_trajectory_csv(truth, run / "truth.csv")
    write_trajectory_csv(fused, run / "estimators" / "fused.csv")
    (run / "georef.json").write_text(georef.to_json())
    grid = np.zeros((30, 20), dtype=np.float32)
    grid[5, 7] = 3.0  # row 5 from the north edge, column 7
    g = NorthUpGrid(grid, 10.0, -4.0, 0.5)
    write_geotiff(run / "maps" / "sonar_map.tif", g, georef)
    write_png(run / "maps" / "sonar_map.png", g)
    (run / "run.json").write_text(json.dumps({"bundle": str(bundle) if bundle else None}))
    return run


def test_every_format_and_the_mcap_read_back_message_by_message(tmp_path, bundle_dir):
    from auvnav.io import read_bundle

    run = _run(tmp_path, bundle_dir)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    files = export_run(run, tmp_path / "out", formats=("geojson", "kml", "tum", "kitti", "geotiff", "mcap"))
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    names = {f.relative_to(tmp_path / "out").as_posix() for f in files}
    assert {"trajectory.geojson", "trajectory.kml", "tum/fused.tum", "kitti/fused.txt", "maps/sonar_map.tif"} <= names
    assert set(read_geojson_tracks(tmp_path / "out" / "trajectory.geojson")) == {"fused", "truth"}
    _, crs, _, _ = read_geotiff(tmp_path / "out" / "maps" / "sonar_map.tif")
    assert "Transverse_Mercator" in crs.to_wkt() or "Transverse Mercator" in crs.to_wkt()

    msgs = read_mcap_messages(tmp_path / "out" / "run.mcap")
    by_topic: dict[str, list] = {}
    for topic, schema, t_ns, m in msgs:
        by_topic.setdefault(topic, []).append((schema, t_ns, m))
    fused = by_topic["/fused/pose"]
    assert len(fused) == 41 and all(s == "foxglove.PoseInFrame" for s, _, _ in fused)
    schema, t_ns, m = fused[10]
    assert t_ns == 1_700_000_001_000_000_000 and m["timestamp"] == {"sec": 1_700_000_001, "nsec": 0}
    assert (m["pose"]["position"]["x"], m["pose"]["position"]["y"]) == pytest.approx((2.1, np.sin(1.0) - 0.2))
    q = Rotation.from_euler("z", 0.25).as_quat()
    assert [m["pose"]["orientation"][k] for k in "xyzw"] == pytest.approx(q)
    # the 3-sigma ellipsoid: axes 6 sqrt(eig), rotated onto the eigenvectors
    _, _, cov_msg = by_topic["/fused/covariance"][0]
    sph = cov_msg["entities"][0]["spheres"][0]
    P = np.array([[0.04, 0.02, 0.0], [0.02, 0.09, 0.0], [0.0, 0.0, 0.01]])
    R = Rotation.from_quat([sph["pose"]["orientation"][k] for k in "xyzw"]).as_matrix()
    size = np.array([sph["size"][k] for k in "xyz"])
    np.testing.assert_allclose(R @ np.diag((size / 6) ** 2) @ R.T, P, atol=1e-12)
    # the geodetic fix with the ENU covariance
    _, _, fix = by_topic["/fused/fix"][0]
    lat, lon, alt = GEO.ned_to_geodetic([[0.1, -0.2, 1.5]])
    assert (fix["latitude"], fix["longitude"], fix["altitude"]) == pytest.approx((lat[0], lon[0], alt[0]))
    assert np.reshape(fix["position_covariance"], (3, 3))[0, 0] == pytest.approx(0.09)  # east first
    assert "/truth/covariance" not in by_topic and len(by_topic["/truth/pose"]) == 41
    # the map as a Grid: the bright cell sits at its north/east place
    _, _, grid = by_topic["/map/sonar_map"][0]
    data = np.frombuffer(base64.b64decode(grid["data"]), dtype="<f4").reshape(-1, grid["column_count"])
    row, col = np.unravel_index(np.argmax(data), data.shape)  # row: east index, column: north index
    north = grid["pose"]["position"]["x"] + (col + 0.5) * grid["cell_size"]["x"]
    east = grid["pose"]["position"]["y"] + (row + 0.5) * grid["cell_size"]["y"]
    assert (north, east) == pytest.approx((10.0 - 5.5 * 0.5, -4.0 + 7.5 * 0.5)) and data.max() == 3.0
    # sonar pings and camera images, one message each, equal to the bundle
    b = read_bundle(bundle_dir, streams=("sonar", "camera"))
    pings = by_topic["/sonar/ping"]
    assert len(pings) == len(b.sonar.t)
    for k in (0, len(pings) // 2, len(pings) - 1):
        _, t_ns, p = pings[k]
        nb = int(b.sonar.n_bins[k])
        assert t_ns == round(b.sonar.t[k] * 1e9) + 1_700_000_000 * 10**9  # exact, no float64 noise
        assert p["start_angle"] == pytest.approx(b.sonar.angle[k])
        np.testing.assert_allclose(p["intensities"], b.sonar.bins[k, :nb], atol=1e-3)
        np.testing.assert_allclose(p["ranges"], b.sonar.range0[k] + b.sonar.bin_size[k] * np.arange(nb), atol=1e-4)
    imgs = by_topic["/camera/image"]
    assert len(imgs) == len(b.camera.t)
    for k, (schema, _, im) in enumerate(imgs):
        assert schema == "foxglove.CompressedImage"
        assert base64.b64decode(im["data"]) == b.camera.path(k).read_bytes()


def test_export_folder_rules_and_a_local_run(tmp_path):
    run = _run(tmp_path, None, Georef())
    with pytest.raises(OutputError, match="inside the input"):
        export_run(run, run / "x", formats=("geojson",))
    with pytest.raises(DataError, match="KML needs a geodetic origin"):
        export_run(run, tmp_path / "o", formats=("kml",))
    with pytest.raises(DataError, match="expected some of"):
        export_run(run, tmp_path / "o", formats=("shp",))
    export_run(run, tmp_path / "o", formats=("geojson", "mcap"))
    with pytest.raises(OutputError, match="--overwrite"):
        export_run(run, tmp_path / "o", formats=("geojson",))
    export_run(run, tmp_path / "o", formats=("tum",), overwrite=True)
    assert not (tmp_path / "o" / "trajectory.geojson").exists() and (tmp_path / "o" / "tum" / "fused.tum").exists()


def test_export_cli(tmp_path):
    run = _run(tmp_path, None)
    code = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run(
        [sys.executable, "-c", code, "export", str(run), "--format", "geojson,kml", "--out", str(tmp_path / "e")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    e = tmp_path / "e"
    assert r.stdout.split() == [str(e / "trajectory.geojson"), str(e / "trajectory.kml"), str(e / "georef.json")]
    r = subprocess.run(
        [sys.executable, "-c", code, "export", str(run), "--format", "kml", "--out", str(run / "in")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 2 and r.stderr.startswith("auvnav: error:") and r.stderr.count("\n") == 1


def test_a_format_the_run_cannot_give(tmp_path, caplog):
    """A run without a map or origin: ``geotiff`` / ``kml`` asked by name are refused before anything is written
    (naming what is missing and which runs make one); ``all`` (the default) leaves them out with one note each."""
    import shutil

    from auvnav.export import plan_export

    run = _run(tmp_path, None, Georef())
    shutil.rmtree(run / "maps")
    for fmt, says in (("geojson,tum,geotiff", "the run made no map"), ("kml", "needs a geodetic origin")):
        with pytest.raises(DataError, match=f"--format {fmt.split(',')[-1]}: .*{says}"):
            export_run(run, tmp_path / "o", formats=tuple(fmt.split(",")))
        assert not (tmp_path / "o").exists()
    assert "used sonar" in str(pytest.raises(DataError, plan_export, run, "geotiff").value)
    plan = plan_export(run, "all")
    assert plan.formats == ("geojson", "tum", "kitti", "mcap") and len(plan.notes) == 2
    assert plan.notes[0].startswith("kml left out") and plan.notes[1].startswith("geotiff left out")
    with caplog.at_level("WARNING", logger="auvnav.export.run"):
        files = export_run(run, tmp_path / "o")  # the default: all
    names = {f.relative_to(tmp_path / "o").as_posix() for f in files}
    assert {"trajectory.geojson", "tum/fused.tum", "kitti/fused.txt", "run.mcap"} <= names
    assert not any(n.startswith("maps/") or n.endswith(".kml") for n in names)
    assert [r.getMessage().split(": ", 1)[1] for r in caplog.records] == list(plan.notes)
    # a georeferenced run with a map: all is every format
    run2 = _run(tmp_path / "geo", None)
    assert plan_export(run2, "all") == plan_export(
        run2, ",".join(("geojson", "kml", "tum", "kitti", "geotiff", "mcap"))
    )
    assert plan_export(run2, "all").formats == ("geojson", "kml", "tum", "kitti", "geotiff", "mcap")


def test_export_cli_default_is_all_with_a_note(tmp_path):
    import shutil

    run = _run(tmp_path, None, Georef())
    shutil.rmtree(run / "maps")
    code = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run(
        [sys.executable, "-c", code, "export", str(run), "--out", str(tmp_path / "e")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    notes = r.stderr.splitlines()
    assert len(notes) == 2 and notes[0].startswith("note: kml left out") and notes[1].startswith("note: geotiff")
    assert str(tmp_path / "e" / "run.mcap") in r.stdout.split()
    r = subprocess.run(
        [sys.executable, "-c", code, "export", str(run), "-f", "tum,geotiff", "--out", str(tmp_path / "f")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--format geotiff: the run made no map" in r.stderr
    assert not (tmp_path / "f").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    r = subprocess.run(  # a refused folder: one line, the refusal (the notes were printed before it)
        [sys.executable, "-c", code, "export", str(run), "--out", str(mine)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "auvnav did not write" in r.stderr
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_a_gps_reference_keeps_its_name_and_every_file_is_listed(tmp_path):
    """A run whose ``truth.csv`` is a GPS reference (``run.json`` ``reference``) wrote ``tum/reference.tum``; the
    export wrote it as ``tum/truth.tum``. The KITTI times files are listed with the rest."""
    run = _run(tmp_path, None)
    (run / "run.json").write_text(json.dumps({"bundle": None, "reference": "reference"}))
    files = export_run(run, tmp_path / "o", formats=("geojson", "tum", "kitti"))
    names = sorted(f.relative_to(tmp_path / "o").as_posix() for f in files)
    assert names == [
        "georef.json",
        "kitti/fused.txt",
        "kitti/fused_times.txt",
        "kitti/reference.txt",
        "kitti/reference_times.txt",
        "trajectory.geojson",
        "tum/fused.tum",
        "tum/reference.tum",
    ]
    on_disk = (p.relative_to(tmp_path / "o").as_posix() for p in (tmp_path / "o").rglob("*") if p.is_file())
    assert sorted(n for n in on_disk if n != ".auvnav-output") == names  # the list is what was written
    assert set(read_geojson_tracks(tmp_path / "o" / "trajectory.geojson")) == {"fused", "reference"}


def test_a_broken_run_json_is_one_line(tmp_path):
    """``run.json`` not an object was an AttributeError (internal error) in ``export``; a non-text ``bundle`` a
    TypeError. Now: one line naming the file, and a ``bundle`` that is not a path is no bundle."""
    run = _run(tmp_path, None)
    (run / "run.json").write_text("[1, 2]")
    with pytest.raises(DataError, match=r"run\.json: expected a JSON object, got list"):
        export_run(run, tmp_path / "o", formats=("geojson", "mcap"))
    (run / "run.json").write_text('{"bundle": 5, "reference": 3}')
    files = export_run(run, tmp_path / "o", formats=("tum", "mcap"))
    assert {f.name for f in files} == {"fused.tum", "truth.tum", "georef.json", "run.mcap"}


def test_the_bundle_the_mcap_reads_is_an_input(tmp_path, bundle_dir):
    """``run.json``'s bundle, which the MCAP reads, is guarded like ``--bundle``: an export folder inside it was
    written into the user's bundle."""
    run = _run(tmp_path, bundle_dir)
    with pytest.raises(OutputError, match="inside the input"):
        export_run(run, bundle_dir / "export", formats=("mcap",))
    assert not (bundle_dir / "export").exists()


def test_the_mcap_reads_only_the_runs_own_bundle(tmp_path, bundle_dir):
    """The MCAP's sonar and camera come from the run's bundle only: ``--bundle`` of another mission is refused (it
    was embedded without a word); ``run.json``'s relative path is found beside the run folder when the export runs
    elsewhere (it was silently left out), and when it cannot be found the plan says so."""
    import shutil

    from auvnav.cli import main
    from auvnav.io import read_meta

    mission = read_meta(bundle_dir).mission.name
    here = tmp_path / "work"
    here.mkdir()
    shutil.copytree(bundle_dir, here / "b")
    run = _run(here, None)
    (run / "run.json").write_text(json.dumps({"bundle": "b", "mission": mission, "sensors": ["imu", "camera"]}))
    plan = plan_export(run, "mcap")  # from the test's folder, not `here`: "b" is beside the run folder
    assert plan.bundle == here / "b" and plan.notes == ()
    topics = {t for t, *_ in read_mcap_messages(export_run(run, tmp_path / "o1", formats=plan)[-1])}
    assert "/camera/image" in topics

    other = tmp_path / "other"
    shutil.copytree(bundle_dir, other)
    toml = (other / "mission.toml").read_text()
    (other / "mission.toml").write_text(toml.replace(f'name = "{mission}"', 'name = "another dive"', 1))
    with pytest.raises(DataError, match=r"--bundle holds mission 'another dive', but .* is a run of"):
        plan_export(run, "mcap", bundle=other)
    assert main(["export", str(run), "--format", "mcap", "--bundle", str(other), "--out", str(tmp_path / "o2")]) == 2
    assert not (tmp_path / "o2").exists()

    (run / "run.json").write_text(json.dumps({"bundle": "gone", "mission": mission, "sensors": ["camera"]}))
    plan = plan_export(run, "all")
    assert plan.bundle is None and any(n.startswith("mcap without camera: the run's bundle 'gone'") for n in plan.notes)


def test_the_runs_bundle_is_found_by_its_resolved_path_from_any_folder(tmp_path, bundle_dir):
    """``auvnav run data/pool --out runs/r1`` in one folder, ``auvnav export runs/r1`` from another: run.json's
    typed path ``data/pool`` is neither there nor beside the run folder, so the MCAP went without the camera; the
    resolved path run.json now keeps too (``bundle_abs``) finds it."""
    import shutil

    from auvnav.io import read_meta

    mission = read_meta(bundle_dir).mission.name
    shutil.copytree(bundle_dir, tmp_path / "work" / "data" / "pool")
    (tmp_path / "runs").mkdir()
    run = _run(tmp_path / "runs", None)
    info = {"bundle": "data/pool", "bundle_abs": str(tmp_path / "work" / "data" / "pool"), "mission": mission}
    (run / "run.json").write_text(json.dumps({**info, "sensors": ["imu", "camera"]}))
    plan = plan_export(run, "mcap")  # from the test's folder: neither "data/pool" nor runs/data/pool exists
    assert plan.bundle == tmp_path / "work" / "data" / "pool" and plan.notes == ()
    # a resolved path to another mission's bundle is not taken for the run's
    (run / "run.json").write_text(json.dumps({**info, "mission": "another dive", "sensors": ["camera"]}))
    assert plan_export(run, "all").bundle is None
