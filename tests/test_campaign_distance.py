"""``campaign.csv distance_m`` is the distance ``drift_fused_pct`` divides by, and says whose path it is."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest


def _result(metrics, reference_kind):
    # the fused track zig-zags 0.1 m across a 10 m line: 200 steps of 0.1 m across plus 10 m along
    n = 201
    pos = np.zeros((n, 3))
    pos[:, 0] = np.linspace(0.0, 10.0, n)
    pos[1::2, 1] = 0.1
    fusion = SimpleNamespace(reasons={}, accepted={})
    evaluation = None if metrics is None else SimpleNamespace(metrics=metrics)
    return SimpleNamespace(
        estimates={"fused": SimpleNamespace(pos_n=pos)},
        evaluation=evaluation,
        reference_kind=reference_kind,
        fusion=fusion,
    )


def test_the_distance_is_the_references_when_there_is_one():
    """Planted: a jittery fused track (path 10 m along + 200 x ~0.1 m across) against a 10 m reference whose
    evaluation gives a 5 % drift: the row's distance is the reference's 10 m (as St Pere's GPS 290.9 m against its
    filtered track's 515.9 m), so that drift_fused_pct * distance_m / 100 is the final error."""
    from auvnav.campaign.batch import _row_from_result

    fused = SimpleNamespace(name="fused", ate_m=0.3, final_drift_pct=5.0, distance_m=10.0)
    row = _row_from_result("m", "b", _result([fused], "reference"), 1.0, 1.0, duration_s=100.0)
    assert row.distance_m == pytest.approx(10.0)
    assert row.distance_source == "reference"
    assert row.drift_fused_pct * row.distance_m / 100.0 == pytest.approx(0.5)


def test_without_a_reference_the_distance_is_the_fused_tracks_and_says_so():
    from auvnav.campaign.batch import _row_from_result

    row = _row_from_result("m", "b", _result(None, None), 1.0, 1.0, duration_s=100.0)
    along = 10.0 / 200
    assert row.distance_m == pytest.approx(200 * math.hypot(along, 0.1))  # the zig-zag's own horizontal length
    assert row.distance_source == "fused"
    assert math.isnan(row.drift_fused_pct)


def test_a_campaign_row_matches_its_missions_metrics(tmp_path):
    """End to end on the tiny bundle: campaign.csv's distance is metrics.json's ``fused`` distance, named."""
    import csv
    import json

    from auvnav.campaign import run_batch

    tiny = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"
    (row,) = run_batch([tiny], tmp_path / "camp", workers=1).rows
    assert row.status == "done", row.error
    metrics = json.loads((tmp_path / "camp" / "missions" / row.name / "metrics.json").read_text())
    fused = metrics["estimators"]["fused"]
    assert row.distance_m == pytest.approx(fused["distance_m"])
    assert row.drift_fused_pct == pytest.approx(fused["final_drift_pct"])
    with (tmp_path / "camp" / "campaign.csv").open() as fh:
        line = next(csv.DictReader(fh))
    assert line["distance_source"] == "truth"
    assert float(line["distance_m"]) == pytest.approx(fused["distance_m"], abs=5e-4)  # written to the millimetre


def test_a_resumed_campaign_rewrites_the_old_distance_rows(tmp_path):
    """A version-2 row (``distance_m`` = the fused track's path length) is rewritten from the mission's
    ``metrics.json`` when it has a reference, and named ``fused`` when it has none; the rest is kept."""
    import json

    from auvnav.campaign import run_batch
    from auvnav.campaign.batch import ROW_VERSION
    from auvnav.outputs import mark_output

    tiny = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"
    camp = tmp_path / "camp"
    (camp / "rows").mkdir(parents=True)
    mark_output(camp, kind="campaign", command="auvnav batch")
    bundles = []
    for name, ref in (("a", "reference"), ("b", "")):
        b = tmp_path / name
        b.mkdir()
        (b / "mission.toml").write_text((tiny / "mission.toml").read_text())
        bundles.append(b)
        (camp / "missions" / name).mkdir(parents=True)
        old = {"name": name, "bundle": str(b), "status": "done", "error": "", "duration_s": 2.0, "row_version": 2}
        old |= {"distance_m": 515.9, "reference": ref, "ate_fused_m": 0.1, "ate_smoothed_m": None}
        old |= {"ate_dead_reckoning_m": 0.2, "drift_fused_pct": 3.0, "accepted": 7, "gated": 0, "wall_s": 1.0}
        old |= {"cpu_s": 1.0, "worker": "host:1"}
        (camp / "rows" / f"{name}.json").write_text(json.dumps(old))
    metrics = {"reference": "reference", "alignment": "se2", "estimators": {"fused": {"distance_m": 290.9}}}
    (camp / "missions" / "a" / "metrics.json").write_text(json.dumps(metrics))
    rows = run_batch(bundles, camp, workers=1).rows
    assert [r.status for r in rows] == ["complete", "complete"]
    assert (rows[0].distance_m, rows[0].distance_source) == (pytest.approx(290.9), "reference")
    assert (rows[1].distance_m, rows[1].distance_source) == (pytest.approx(515.9), "fused")
    assert rows[0].duration_s == pytest.approx(2.0) and rows[0].accepted == 7
    saved = json.loads((camp / "rows" / "a.json").read_text())
    assert saved["row_version"] == ROW_VERSION and saved["distance_source"] == "reference"


def test_eval_and_report_name_the_distance_the_drift_divides_by(capsys):
    """``auvnav eval`` / ``auvnav run`` and the report print Metrics.distance_m, the reference's path length, and
    say so (it was "distance", read as the estimate's own path)."""
    from auvnav.cli.eval_cmd import print_metrics_table
    from auvnav.eval import evaluate
    from auvnav.eval.runfiles import RunEvaluation
    from auvnav.report.html import _metrics_section
    from auvnav.types import Trajectory

    t = np.arange(0.0, 101.0)
    ref = np.c_[t * 0.1, np.zeros_like(t), np.zeros_like(t)]  # 10 m along north
    est = ref + np.c_[np.zeros_like(t), 0.05 * (-1.0) ** np.arange(len(t)), np.zeros_like(t)]
    est[-1, 1] = 0.5
    m = evaluate(Trajectory(t=t, pos_n=est, name="fused"), Trajectory(t=t, pos_n=ref, name="ref"), align="none")
    assert m.distance_m == pytest.approx(10.0)
    assert m.final_drift_pct == pytest.approx(5.0)
    print_metrics_table(RunEvaluation(reference="reference", alignment="none", metrics=(m,)))
    out = capsys.readouterr().out
    assert "ref path m" in out and "10.0" in out and "reference's 3-D path length" in out
    page = _metrics_section(RunEvaluation(reference="reference", alignment="none", metrics=(m,)).to_dict())
    assert "<th>reference path (m)</th>" in page and "<td class='num'>10.0</td>" in page
