"""``auvnav eval`` of a Unix-time TUM file against a bundle (mission time), and of a run folder against a Unix-time
TUM reference: the two clocks are tied by the mission's ``start_unix_s``. And ``auvnav eval RUN --ref BUNDLE`` when
both know their mission's start: another mission's reference is refused (both mission clocks start near 0, so it
used to be evaluated and gave confident numbers), and a reference of the same dive imported with another start is
moved onto the run's mission clock."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.eval import evaluate_run, load_trajectory, write_trajectory_csv, write_tum
from auvnav.report.evaluation import eval_to_folder

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"  # truth: 0-2 s, 0.5 m/s north
START = 1_700_000_000.0
OFFSET = np.array([0.3, 0.4, 0.0])  # planted: ATE 0.5 m without alignment


@pytest.fixture
def bundle(tmp_path: Path) -> Path:
    b = tmp_path / "bundle"
    shutil.copytree(EXAMPLE, b)
    toml = (b / "mission.toml").read_text()
    (b / "mission.toml").write_text(toml.replace("[mission]\n", f"[mission]\nstart_unix_s = {START}\n", 1))
    return b


def _shifted(b: Path, dt: float):
    truth = load_trajectory(b)
    return dataclasses.replace(truth, t=truth.t + dt, pos_n=truth.pos_n + OFFSET, name="fused")


def test_unix_tum_against_a_bundle(bundle, tmp_path):
    tum = write_tum(_shifted(bundle, START), tmp_path / "fused.tum")
    ev = evaluate_run(tum, truth=bundle, align="none")
    assert ev.metrics[0].ate_m == pytest.approx(0.5, abs=1e-6)
    ev = eval_to_folder(tum, truth=bundle, save=tmp_path / "ev", align="none")
    err = (tmp_path / "ev" / "errors" / "fused.csv").read_text().splitlines()
    assert len(err) > 2 and ev.metrics[0].ate_m == pytest.approx(0.5, abs=1e-6)


def test_run_folder_against_a_unix_tum(bundle, tmp_path):
    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    write_trajectory_csv(_shifted(bundle, 0.0), run / "estimators" / "fused.csv")
    (run / "georef.json").write_text(json.dumps({"georeferenced": False, "start_unix_s": START}))
    truth = load_trajectory(bundle)
    ref = write_tum(dataclasses.replace(truth, t=truth.t + START), tmp_path / "ref.tum")
    assert evaluate_run(run, truth=ref, align="none").metrics[0].ate_m == pytest.approx(0.5, abs=1e-6)


def test_unknown_start_still_refuses(bundle, tmp_path):
    (bundle / "mission.toml").write_text((bundle / "mission.toml").read_text().replace(f"start_unix_s = {START}\n", ""))
    tum = write_tum(_shifted(bundle, START), tmp_path / "fused.tum")
    with pytest.raises(DataError, match="do not overlap"):
        evaluate_run(tum, truth=bundle, align="none")


def test_georef_is_one_class_below_eval_and_export():
    """``Georef`` lives in ``auvnav.types`` (L2), where ``eval`` may import it; the export path still works."""
    from auvnav.export import Georef as ExportGeoref
    from auvnav.export.geo import Georef as GeoGeoref
    from auvnav.types import Georef

    assert Georef is ExportGeoref is GeoGeoref


@pytest.mark.parametrize("bad", ['{"start_unix_s": "yesterday"}', '{"start_unix_s": true}', "[1, 2"])
def test_a_bad_georef_json_is_named_not_ignored(bundle, tmp_path, bad):
    """eval reads a run folder's start through ``Georef.read``: a broken ``georef.json`` is one line naming it
    (it was ignored, and the user got "do not overlap" for a Unix-time reference)."""
    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    write_trajectory_csv(_shifted(bundle, 0.0), run / "estimators" / "fused.csv")
    (run / "georef.json").write_text(bad)
    truth = load_trajectory(bundle)
    ref = write_tum(dataclasses.replace(truth, t=truth.t + START), tmp_path / "ref.tum")
    with pytest.raises(DataError, match=r"georef\.json: not a valid georef file"):
        evaluate_run(run, truth=ref, align="none")


def test_eval_save_reads_each_file_once(bundle, tmp_path, monkeypatch):
    """``eval --save`` writes its error tables from what ``evaluate_run`` read (it read the reference, every
    estimate and the start time a second time)."""
    import auvnav.eval.runfiles as rf
    import auvnav.io as aio

    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    for name in ("fused", "smoothed"):
        write_trajectory_csv(_shifted(bundle, 0.0), run / "estimators" / f"{name}.csv")
    reads: list[str] = []
    csv_reader, bundle_reader = rf.read_trajectory_csv, aio.read_bundle
    monkeypatch.setattr(rf, "read_trajectory_csv", lambda p, **kw: reads.append(Path(p).name) or csv_reader(p, **kw))
    monkeypatch.setattr(aio, "read_bundle", lambda p, **kw: reads.append("bundle") or bundle_reader(p, **kw))
    ev = eval_to_folder(run, truth=bundle, save=tmp_path / "ev", align="none")
    assert sorted(reads) == ["bundle", "bundle", "fused.csv", "smoothed.csv"]  # the truth, then the start
    assert [p[0].name for p in ev.pairs] == ["fused", "smoothed"]
    for name in ("fused", "smoothed"):
        err = np.loadtxt(tmp_path / "ev" / "errors" / f"{name}.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(err[:, 4], 0.5, atol=1e-9)  # the planted offset, at every sample


def _run(tmp_path: Path, bundle: Path, *, start: float, dt: float) -> Path:
    """A run folder whose mission started at ``start``: the truth planted with OFFSET, ``dt`` s later on its clock."""
    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    write_trajectory_csv(_shifted(bundle, dt), run / "estimators" / "fused.csv")
    (run / "georef.json").write_text(json.dumps({"georeferenced": False, "start_unix_s": start}))
    return run


def test_another_missions_reference_is_refused(bundle, tmp_path):
    run = _run(tmp_path, bundle, start=START + 3.0e8, dt=0.0)  # years later; mission times overlap
    with pytest.raises(DataError, match=r"another mission's\?") as exc:
        evaluate_run(run, truth=bundle, align="none")
    assert "\n" not in str(exc.value) and "2023-11-14T22:13:20Z" in str(exc.value)


def test_a_reference_of_the_same_dive_with_another_start_is_moved_onto_the_runs_clock(bundle, tmp_path):
    # the run's mission started 0.5 s before the bundle's: the same instants are 0.5 s later on its clock
    run = _run(tmp_path, bundle, start=START - 0.5, dt=0.5)
    m = evaluate_run(run, truth=bundle, align="none").metrics[0]
    assert m.ate_m == pytest.approx(0.5, abs=1e-9)  # compared as given, the 0.5 m/s * 0.5 s lag added error


def test_same_start_unchanged(bundle, tmp_path):
    run = _run(tmp_path, bundle, start=START, dt=0.0)
    assert evaluate_run(run, truth=bundle, align="none").metrics[0].ate_m == pytest.approx(0.5, abs=1e-9)
