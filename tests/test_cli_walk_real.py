"""Walk the CLI as a new user does on the real logs and on planted runs: what each command says on success.

Like ``tests/test_cli_walk.py`` all cases run in one subprocess through ``auvnav.cli.main``; each case records
its exit code, stdout and stderr. Cases on the real data skip with a reason when ``../shared/data`` is absent.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from conftest import shared_data

DRIVER = r"""
import contextlib, io, json, sys
from auvnav.cli import main

results = []
for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except BaseException as exc:  # an escaped exception fails the walk
            code = f"{type(exc).__name__}: {exc}"
    results.append({"argv": argv, "code": code, "stdout": out.getvalue(), "stderr": err.getvalue()})
print(json.dumps(results))
"""


def _walk(cases: list[list[str]]) -> list[dict]:
    env = dict(os.environ, MPLBACKEND="Agg", COLUMNS="160")
    r = subprocess.run(
        [sys.executable, "-c", DRIVER, json.dumps(cases)], capture_output=True, text=True, timeout=600, env=env
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # OpenCV and libtiff write to the process's stderr, not Python's: what a user sees is both
    results = json.loads(r.stdout.strip().splitlines()[-1])
    return [dict(res, process_stderr=r.stderr) for res in results]


def test_importing_the_skerki_tiffs_prints_no_opencv_warnings(tmp_path: Path) -> None:
    """libtiff's 'TIFFReadDirectoryCheckOrder: Invalid TIFF directory; tags are not sorted' came out twice per
    import (the frames read correctly): two lines of OpenCV noise above the importer's own."""
    data = shared_data("skerki_pair")
    times = tmp_path / "times.txt"
    times.write_text("0\n1\n")
    (res,) = _walk([["import", "images", str(data), "--times", str(times), "--out", str(tmp_path / "b")]])
    assert res["code"] == 0, res["stderr"]
    assert res["stdout"].startswith("images: kept camera 2")
    assert "TIFF" not in res["process_stderr"] and "WARN" not in res["process_stderr"]


def test_eval_says_where_it_wrote(tmp_path: Path) -> None:
    """``auvnav eval RUN`` writes RUN/eval (RUN/eval-se3 with --align se3) and said nothing of it, where every other
    command that writes ends with 'wrote ...'."""
    from test_report_html import make_run

    run, _ = make_run(tmp_path)
    save = tmp_path / "mine"
    cases = [["eval", str(run)], ["eval", str(run), "--align", "se3"], ["eval", str(run), "--save", str(save)]]
    results = _walk(cases)
    for res, folder in zip(results, (run / "eval", run / "eval-se3", save), strict=True):
        assert res["code"] == 0, res["stderr"]
        assert res["stdout"].strip().splitlines()[-1] == f"wrote {folder}"
        assert (folder / "metrics.json").is_file()


def test_montecarlo_progress_labels_the_wall_time_and_gives_the_ate() -> None:
    """'[1/2] seed 0: 272.6 s' read as the mission's length; it is the run's wall time."""
    from auvnav.cli.campaign_cmd import montecarlo_progress

    r = {"wall_s": 272.64, "metrics": {"fused": {"ate_m": 0.0782}, "smoothed": {"ate_m": 0.0273}, "ins_only": {}}}
    assert montecarlo_progress(r) == "done in 272.6 s wall, fused ATE 0.078 m, smoothed ATE 0.027 m"
    assert montecarlo_progress({"wall_s": 3.0, "metrics": {"fused": {"ate_m": float("nan")}}}) == "done in 3.0 s wall"


def test_two_bags_read_with_one_map_are_two_missions(tmp_path: Path) -> None:
    """Both Micron bags imported with ``--map sparus2`` were named 'sparus2' (the map's name), so ``auvnav export
    RUN --bundle`` took the other bag's pings for the run's (its check compares the mission names)."""
    import pytest

    from auvnav.errors import DataError
    from auvnav.export.mcap import _bundle_path
    from auvnav.io import read_meta

    data = shared_data("micron_bags")
    bags = sorted(data.glob("*.bag"))[:2]
    cases = [["import", "rosbag", str(b), "--map", "sparus2", "--out", str(tmp_path / b.stem)] for b in bags]
    for res in _walk(cases):
        assert res["code"] == 0, res["stderr"]
    names = [read_meta(tmp_path / b.stem).mission.name for b in bags]
    assert names == [b.stem for b in bags]
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"mission": names[0]}))
    assert _bundle_path(run, tmp_path / bags[0].stem) == tmp_path / bags[0].stem
    with pytest.raises(DataError, match="--bundle holds mission"):
        _bundle_path(run, tmp_path / bags[1].stem)


def test_the_eva_log_is_named_after_its_folder(tmp_path: Path) -> None:
    """EVA's CSV export was named 'eva_auv' after the map, whatever folder it came from (here a link to it)."""
    from auvnav.io import read_meta

    dive = tmp_path / "dive_2023-04-06"
    dive.symlink_to(shared_data("eva_auv"), target_is_directory=True)
    (res,) = _walk([["import", "roscsv", str(dive), "--map", "eva_auv", "--out", str(tmp_path / "b")]])
    assert res["code"] == 0, res["stderr"]
    assert read_meta(tmp_path / "b").mission.name == "dive_2023-04-06"


def test_a_scale_free_camera_run_without_a_reference_promises_no_metrics(tmp_path: Path) -> None:
    """The Skerki pair (camera only, no reference): the run said 'the metrics use a similarity (sim3) alignment',
    then 'metrics: the bundle has neither a truth nor a reference trajectory'; with a reference it still says it."""
    import numpy as np

    from auvnav.config import load_config
    from auvnav.io import read_bundle
    from auvnav.pipeline.stages import select
    from auvnav.types import Trajectory

    data = shared_data("skerki_pair")
    times = tmp_path / "times.txt"
    times.write_text("0\n1\n")
    (res,) = _walk([["import", "images", str(data), "--times", str(times), "--out", str(tmp_path / "b")]])
    assert res["code"] == 0, res["stderr"]
    bundle = read_bundle(tmp_path / "b")
    cfg = load_config()
    (note,) = [n for n in select(bundle, cfg, None, None).notes if n.startswith("camera: no altimeter")]
    assert note == "camera: no altimeter: the camera motions are scale-free (a unit floor distance)"
    ref = Trajectory(np.array([0.0, 1.0]), np.zeros((2, 3)), None, name="reference")
    with_ref = bundle.replace_streams({"reference": ref})
    (note,) = [n for n in select(with_ref, cfg, None, None).notes if n.startswith("camera: no altimeter")]
    assert note.endswith("; the metrics use a similarity (sim3) alignment")


def test_eval_says_a_run_s_truth_csv_holds_the_bundle_s_reference(tmp_path: Path) -> None:
    """St Pere's run folder keeps its GPS reference as truth.csv; ``auvnav eval RUN`` titled the table 'reference
    RUN/truth.csv', which read as a ground truth."""
    from auvnav.eval import evaluate_run
    from test_report_html import make_run

    run, _ = make_run(tmp_path)
    assert evaluate_run(run).reference == str(run / "truth.csv")  # a simulation's truth: as before
    (run / "run.json").write_text(json.dumps({"reference": "reference"}))
    assert evaluate_run(run).reference == f"{run / 'truth.csv'} (the bundle's reference.csv, not a ground truth)"


def test_a_misnamed_eva_column_is_shown_beside_its_family(tmp_path: Path) -> None:
    """EVA's IMU header with 'field.acc1' renamed: the error named only the missing column; it now shows the
    header's columns of a like name, among which the user finds the renamed one."""
    import shutil

    data = shared_data("eva_auv")
    dive = tmp_path / "dive"
    shutil.copytree(data, dive)
    imu = dive / "EVA_VMES_IMU.txt"
    head, rest = imu.read_text().split("\n", 1)
    imu.write_text(head.replace("field.acc1", "field.accY") + "\n" + rest)
    (res,) = _walk([["import", "roscsv", str(dive), "--map", "eva_auv", "--out", str(tmp_path / "b")]])
    assert res["code"] == 2 and res["stderr"].count("\n") == 1
    assert res["stderr"].startswith(f"auvnav: error: {imu}:1: no column 'field.acc1' in the header; columns with")
    assert "'field.accY'" in res["stderr"] and not (tmp_path / "b").exists()


def test_export_format_names_the_format_a_file_kind_is(tmp_path: Path) -> None:
    """``--format tiff`` (the GeoTIFF maps) was refused with the list alone."""
    import pytest

    from auvnav.errors import DataError
    from auvnav.export import plan_export

    with pytest.raises(
        DataError,
        match=r"^--format: tiff, json; expected some of .*, or all \('tiff' is 'geotiff'; 'json' is 'geojson'\)$",
    ):
        plan_export(tmp_path, "tiff,json")


def test_merging_two_sonar_logs_apart_in_time_says_sonar_is_never_joined(tmp_path: Path) -> None:
    """Two Ping360 logs of one night: 'both bundles have sonar (apart in time); say which wins (--prefer
    sonar=a)' read as if the logs overlapped, and offered only one side."""
    data = shared_data("ping360")
    a, b = tmp_path / "a", tmp_path / "b"
    cases = [
        ["import", "ping360", str(data / "20210829-002428306.bin"), "--out", str(a)],
        ["import", "ping360", str(data / "20210829-002738420-11.bin"), "--out", str(b)],
        ["merge", str(a), str(b), "--out", str(tmp_path / "m")],
    ]
    *imports, merge = _walk(cases)
    assert [r["code"] for r in imports] == [0, 0]
    assert merge["code"] == 2 and merge["stderr"] == (
        "auvnav: error: merge: both bundles have sonar, apart in time, and a sonar stream is not joined (only the "
        "plain tables are); say which to keep (--prefer sonar=a or sonar=b)\n"
    )
    assert not (tmp_path / "m").exists()


def test_a_bundle_given_where_a_run_folder_is_wanted_is_named_so(tmp_path: Path, example_bundle: Path) -> None:
    """``auvnav export BUNDLE`` (or eval, report) asked 'is it an auvnav run folder?' of a mission bundle: the
    first slip of a new user, who has not run it yet."""
    cases = [
        ["export", str(example_bundle), "--out", str(tmp_path / "e")],
        ["eval", str(example_bundle)],
        ["report", str(example_bundle)],
    ]
    hint = f"({example_bundle} is a mission bundle, not a run folder: auvnav run {example_bundle} --out RUN makes one)"
    for res in _walk(cases):
        assert res["code"] == 2 and res["stderr"].count("\n") == 1, res
        assert res["stderr"].strip().endswith(hint)
    assert not (tmp_path / "e").exists() and not (example_bundle / "eval").exists()


def test_a_folder_that_is_no_ros2_bag_is_named_so(tmp_path: Path, example_bundle: Path) -> None:
    """``auvnav import rosbag`` of EVA's CSV folder (or a bundle) said 'not a readable ROS bag (FileNotFoundError:
    Expected metadata file 'eva_auv' does not exist.)'."""
    data = shared_data("eva_auv")
    cases = [["import", "rosbag", str(p), "--out", str(tmp_path / "b")] for p in (data, example_bundle)]
    for res, what in zip(_walk(cases), ("a folder", "a mission bundle"), strict=True):
        assert res["code"] == 2 and res["stderr"].count("\n") == 1, res
        assert f": {what} without metadata.yaml, not a ROS 2 bag" in res["stderr"]
        assert "auvnav import roscsv" in res["stderr"] and "FileNotFoundError" not in res["stderr"]
    assert not (tmp_path / "b").exists()


def test_a_log_given_to_the_other_importer_is_pointed_to_the_right_one(tmp_path: Path) -> None:
    """A Micron bag given to ``import ping360`` got the QString parser's reason alone, a Ping360 log given to
    ``import rosbag`` rosbags' 'Unrecognized storage format'; each now names the importer its file is for."""
    bag = sorted(shared_data("micron_bags").glob("*.bag"))[0]
    log = shared_data("ping360") / "20240814-094253162.bin"
    cases = [
        ["import", "ping360", str(bag), "--out", str(tmp_path / "a")],
        ["import", "rosbag", str(log), "--out", str(tmp_path / "b")],
        ["import", "rosbag", str(log), "--inspect"],
    ]
    ping, *ros = _walk(cases)
    assert ping["code"] == 2 and ping["stderr"].count("\n") == 1
    assert ping["stderr"].endswith(f"({bag.name} is named like a ROS bag: auvnav import rosbag)\n")
    for res in ros:
        assert res["code"] == 2 and res["stderr"].count("\n") == 1
        assert res["stderr"].endswith("; a Ping Viewer log? auvnav import ping360\n")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def _diverged_run(tmp_path: Path) -> Path:
    """``make_run``'s planted run with its INS-only track 4,000 km away, as St Pere's (1,296,357 m ATE)."""
    from auvnav.eval import read_trajectory_csv, write_trajectory_csv
    from auvnav.types import Trajectory
    from test_report_html import make_run

    run, _ = make_run(tmp_path)
    ins = read_trajectory_csv(run / "estimators" / "ins_only.csv", name="ins_only")
    far = ins.pos_n + [4.0e6, 0.0, 0.0] * (ins.t / ins.t[-1])[:, None]
    write_trajectory_csv(Trajectory(ins.t, far, ins.att, name="ins_only"), run / "estimators" / "ins_only.csv")
    return run


def test_the_metrics_table_marks_a_diverged_baseline(tmp_path: Path) -> None:
    """St Pere's table printed ``ins_only`` at 1,296,357 m ATE beside the fused 2.9 m with no word that it diverged,
    which the exports (leaving its track out) say; the table, metrics.json and the report now mark it, by the
    exports' rule (a baseline that stayed near the mission is not marked)."""
    from auvnav.report import build_report_html
    from test_report_html import make_run

    run = _diverged_run(tmp_path)
    (res,) = _walk([["eval", str(run)]])
    assert res["code"] == 0, res["stderr"]
    rows = {line.split()[1]: line for line in res["stdout"].splitlines() if line.startswith("│")}
    assert "(diverged)" in rows["ins_only"] and "(diverged)" not in rows["fused"]
    # judged after the run's se2 alignment, what its ATE measures (1,000-odd km: the 4,000 km ramp, fitted)
    (why,) = (line.strip() for line in res["stdout"].splitlines() if line.strip().startswith("ins_only diverged"))
    assert re.fullmatch(
        r"ins_only diverged: it goes 1,\d{3}\.\d km outside the mission area after its se2 alignment "
        r"\(bound 1\.0 km\)",
        why,
    ), why
    est = json.loads((run / "eval" / "metrics.json").read_text())["estimators"]
    assert est["ins_only"]["diverged"] == why.removeprefix("ins_only diverged: it ") and "diverged" not in est["fused"]
    (run / "metrics.json").write_text((run / "eval" / "metrics.json").read_text())
    html = build_report_html(run)
    assert "<td>ins_only <b>(diverged)</b></td>" in html and "<td>fused</td>" in html
    assert f"ins_only diverged: it {est['ins_only']['diverged']}" in html

    # the planted run's own INS-only track (4 m off) is a baseline, not a divergence: unmarked
    near, _ = make_run(tmp_path / "n")
    (res,) = _walk([["eval", str(near)]])
    assert res["code"] == 0 and "diverged" not in res["stdout"]


def test_a_run_s_scores_mark_a_diverged_estimator() -> None:
    """``auvnav run`` prints and writes the scores the pipeline computes: they carry the same mark."""
    from types import SimpleNamespace

    import numpy as np

    from auvnav.config import load_config
    from auvnav.pipeline.stages import score
    from auvnav.types import Trajectory

    t = np.linspace(0.0, 100.0, 101)
    ref = Trajectory(t, np.column_stack([t, 0 * t, 0 * t]), None, name="reference")
    fused = Trajectory(t, ref.pos_n + 0.5, None, name="fused")
    ins = Trajectory(t, ref.pos_n + np.column_stack([50.0 * t, 0 * t, 0 * t]), None, name="ins_only")  # 5 km past
    sel = SimpleNamespace(scale_free=False)
    got = score(sel, load_config(), {"fused": fused, "ins_only": ins}, SimpleNamespace(nis={}), ref, "reference")
    assert got.evaluation is not None and got.evaluation.alignment == "se2"
    # judged after its se2 alignment (what its metrics measure): 51 t - 2500 m from the centroids, so 2.5 km
    # outside the reference's 0-100 m on both ends
    why = "goes 2.5 km outside the mission area after its se2 alignment (bound 1.0 km)"
    assert got.evaluation.diverged == {"ins_only": why}
    assert "diverged" in got.evaluation.to_dict()["estimators"]["ins_only"]


def _square(t: np.ndarray) -> np.ndarray:
    return np.column_stack([100.0 * np.sin(t / 16.0), 100.0 * np.cos(t / 16.0), 5.0 + 0.01 * t])  # 200 m across


def test_the_diverged_mark_judges_an_estimate_after_its_alignment() -> None:
    """The mark judged raw positions whatever the alignment: an estimate in another frame (an external track in
    UTM, evaluated with se3) or a scale-free chain 50 times the metres (sim3) was 'diverged' by thousands of km
    although its metrics, after that alignment, are centimetres. Now each is judged where its alignment puts it;
    a truly diverged track in the same frame is still marked, and says after which alignment."""
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from auvnav.config import load_config
    from auvnav.pipeline.stages import score
    from auvnav.types import Trajectory

    t = np.linspace(0.0, 100.0, 201)
    ref = Trajectory(t, _square(t), None, name="reference")
    wobble = 0.05 * np.column_stack([np.sin(t), np.cos(2 * t), 0 * t])
    to_utm = Rotation.from_euler("z", 30.0, degrees=True)
    utm = to_utm.apply(ref.pos_n + wobble) + [4.6e6, 5.0e5, 0.0]
    ramp = (t / t[-1])[:, None] * [4.0e6, 0.0, 0.0]
    estimates = {
        "fused": Trajectory(t, utm, None, name="fused"),
        "ins_only": Trajectory(t, utm + to_utm.apply(ramp), None, name="ins_only"),
    }
    cfg = load_config(overrides=["eval.align=se3"])
    got = score(SimpleNamespace(scale_free=False), cfg, estimates, SimpleNamespace(nis={}), ref, "reference")
    assert got.evaluation is not None and got.evaluation.alignment == "se3"
    assert got.evaluation.metrics[0].name == "fused" and got.evaluation.metrics[0].ate_m < 0.1
    assert set(got.evaluation.diverged) == {"ins_only"}
    assert got.evaluation.diverged["ins_only"].endswith(
        "km outside the mission area after its se3 alignment (bound 1.0 km)"
    )

    # a scale-free chain (units of 2 cm: 50 times the metres), evaluated with sim3, as a camera-only run is
    chain = {"fused": Trajectory(t, 50.0 * (ref.pos_n + wobble), None, name="fused")}
    got = score(SimpleNamespace(scale_free=True), load_config(), chain, SimpleNamespace(nis={}), ref, "reference")
    assert got.evaluation is not None and got.evaluation.alignment == "sim3"
    assert got.evaluation.metrics[0].ate_m < 0.1 and got.evaluation.diverged == {}


def test_a_sim3_table_says_the_scale_it_took(capsys) -> None:
    """Judged after its alignment, a metric track squeezed by sim3 lost its diverged mark: St Pere's ins_only
    (4,058 km out) read 32.5 m ATE with ``--align sim3``, unmarked, at a scale of 1.5e-05, which nothing printed.
    The table's caption and the report's metrics now give each estimate's sim3 scale and what one far from 1 means,
    and the mark of a metric estimate is judged without the scale, so it is marked; other alignments print no
    scale line."""
    from types import SimpleNamespace

    from auvnav.cli.eval_cmd import print_metrics_table
    from auvnav.config import load_config
    from auvnav.pipeline.stages import score
    from auvnav.types import Trajectory

    t = np.linspace(0.0, 100.0, 201)
    ref = Trajectory(t, _square(t), None, name="reference")
    wobble = 0.05 * np.column_stack([np.sin(t), np.cos(2 * t), 0 * t])
    ramp = (t / t[-1])[:, None] * [4.0e6, 0.0, 0.0]
    estimates = {
        "fused": Trajectory(t, ref.pos_n + wobble, None, name="fused"),
        "ins_only": Trajectory(t, ref.pos_n + ramp, None, name="ins_only"),
    }
    sel = SimpleNamespace(scale_free=False)
    got = score(sel, load_config(overrides=["eval.align=sim3"]), estimates, SimpleNamespace(nis={}), ref, "reference")
    ev = got.evaluation
    assert ev is not None and ev.alignment == "sim3"
    s = {m.name: m.transform.scale for m in ev.metrics}
    assert abs(s["fused"] - 1.0) < 1e-3 and s["ins_only"] < 1e-3  # squeezed in
    ins = {m.name: m for m in ev.metrics}["ins_only"]
    assert ins.ate_m < 1000.0  # its errors are of the squeezed track, under the bound: the mark must not use them
    # the 4,000 km ramp about its mean: 2,000 km each way, less the square's 100 m (and sim3's slight rotation)
    (why,) = ev.diverged.values()
    assert set(ev.diverged) == {"ins_only"} and re.fullmatch(
        r"goes 1,99\d\.\d km outside the mission area after its sim3 alignment without its scale of "
        + re.escape(f"{s['ins_only']:.3g}")
        + r" \(bound 1\.0 km\)",
        why,
    ), why
    print_metrics_table(ev)
    out = " ".join(capsys.readouterr().out.split())
    line = f"sim3 scale, m per estimate unit: fused {s['fused']:.3g}, ins_only {s['ins_only']:.3g}; a metric estimate"
    assert line in out and "(its diverged mark is judged without the scale)" in out, out
    assert f"ins_only diverged: it {why}" in out and "ins_only (diverged)" in out
    from auvnav.report.html import _metrics_section

    page = _metrics_section(ev.to_dict())  # the report says it under its metrics too
    assert f"<p>{line}" in page and "(its diverged mark is judged without the scale).</p>" in page
    assert f"ins_only diverged: it {why}" in page
    got = score(sel, load_config(), estimates, SimpleNamespace(nis={}), ref, "reference")  # se2: no scale line
    print_metrics_table(got.evaluation)
    assert "sim3 scale" not in capsys.readouterr().out and "sim3 scale" not in _metrics_section(
        got.evaluation.to_dict()
    )


def test_eval_with_sim3_marks_a_diverged_run_folder_track(tmp_path: Path) -> None:
    """``auvnav eval RUN --align sim3`` on a metric run folder marks the 4,000 km INS-only track (before, sim3's
    scale squeezed it in, unmarked); a scale-free run folder (``run.json`` ``length_unit``), a floor-distance CSV
    and a TUM file with a ``# length unit:`` line are judged with the scale as their unit."""
    from auvnav.eval import format_trajectory_csv, format_tum, read_trajectory_csv
    from auvnav.eval.runfiles import FLOOR_UNIT, LENGTH_UNITS
    from auvnav.report.evaluation import _scale_free

    run = _diverged_run(tmp_path)
    (res,) = _walk([["eval", str(run), "--align", "sim3"]])
    assert res["code"] == 0, res["stderr"]
    rows = {line.split()[1]: line for line in res["stdout"].splitlines() if line.startswith("│")}
    assert "(diverged)" in rows["ins_only"] and "(diverged)" not in rows["fused"]
    est = json.loads((run / "eval-sim3" / "metrics.json").read_text())["estimators"]
    assert est["ins_only"]["transform"]["scale"] < 1e-3 and "diverged" not in est["fused"]
    assert re.fullmatch(
        r"goes 1,\d{3}\.\d km outside the mission area after its sim3 alignment without its scale of "
        r"\d\.\d+e-0\d \(bound 1\.0 km\)",
        est["ins_only"]["diverged"],
    ), est["ins_only"]["diverged"]

    assert not _scale_free(run) and not _scale_free(run / "estimators" / "fused.csv")
    (run / "run.json").write_text(json.dumps({"length_unit": FLOOR_UNIT}))
    assert _scale_free(run)
    fused = read_trajectory_csv(run / "estimators" / "fused.csv", name="fused")
    (tmp_path / "chain.tum").write_text(format_tum(fused, length_unit=LENGTH_UNITS[FLOOR_UNIT]))
    (tmp_path / "metres.tum").write_text(format_tum(fused))
    assert _scale_free(tmp_path / "chain.tum") and not _scale_free(tmp_path / "metres.tum")
    (tmp_path / "chain.csv").write_text(format_trajectory_csv(fused, length_unit=FLOOR_UNIT))
    assert _scale_free(tmp_path / "chain.csv")


def test_eval_again_prints_the_table_again(tmp_path: Path) -> None:
    """A second ``auvnav eval RUN`` (the user wants the table again) was refused: 'RUN/eval already exists (an
    earlier auvnav eval output); pass --overwrite'. It now refreshes auvnav's own default folder and says so; a
    folder of the user's there is still never replaced, and a second ``--save DIR`` still needs --overwrite."""
    from test_report_html import make_run

    run, _ = make_run(tmp_path)
    save = tmp_path / "mine"
    cases = [["eval", str(run)], ["eval", str(run)], ["eval", str(run), "--save", str(save)]]
    cases += [["eval", str(run), "--save", str(save)]]
    first, again, saved, saved_again = _walk(cases)
    assert first["code"] == again["code"] == saved["code"] == 0, again["stderr"]
    assert "ATE m" in again["stdout"] and "fused" in again["stdout"]
    assert again["stdout"].strip().splitlines()[-1] == f"wrote {run / 'eval'} (replacing the earlier auvnav eval there)"
    assert saved_again["code"] == 2 and saved_again["stderr"] == (
        f"auvnav: error: {save}: already exists (an earlier auvnav eval output); pass --overwrite to replace it\n"
    )
    users = tmp_path / "u"
    users_run, _ = make_run(users)
    (users_run / "eval").mkdir()
    (users_run / "eval" / "notes.txt").write_text("mine")
    (res,) = _walk([["eval", str(users_run)]])
    assert res["code"] == 2 and "is a non-empty folder that auvnav did not write" in res["stderr"]
    assert [p.name for p in (users_run / "eval").iterdir()] == ["notes.txt"]


def test_campaign_csv_writes_its_columns_at_the_precision_they_mean() -> None:
    """``campaign.csv`` read ``wall_s 9.586102022999967``: seconds are written to the millisecond, metres to the
    millimetre (``campaign.json`` keeps the full values); empty where not finite, as before."""
    import csv
    import io

    from auvnav.campaign.batch import MissionRow, _csv_text

    row = MissionRow(
        "eva", "b", "done", duration_s=72.30000000000001, distance_m=41.12345678, ate_fused_m=0.0782346,
        drift_fused_pct=1.23456789, accepted=7, wall_s=9.586102022999967, cpu_s=12.0000001,
    )  # fmt: skip
    (line,) = csv.DictReader(io.StringIO(_csv_text([row])))
    assert (line["wall_s"], line["cpu_s"], line["duration_s"]) == ("9.586", "12.000", "72.300")
    assert (line["distance_m"], line["ate_fused_m"], line["drift_fused_pct"]) == ("41.123", "0.078", "1.235")
    assert line["ate_smoothed_m"] == "" and line["accepted"] == "7" and line["name"] == "eva"
