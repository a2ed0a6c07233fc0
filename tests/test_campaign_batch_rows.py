"""``auvnav batch``'s campaign table: what its columns hold."""

from __future__ import annotations

from pathlib import Path

import pytest


def test_campaign_duration_is_the_missions_span(tmp_path):
    """``campaign.csv duration_s`` is the mission's span (its sensor streams), as its docstring says; it was the
    fused track's span. Planted: the DVL records 1 s past the IMU, whose span the fused track has."""
    import csv
    import shutil

    from auvnav.campaign import run_batch

    b = tmp_path / "tiny"
    shutil.copytree(Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle", b)
    rows = (b / "dvl.csv").read_text().splitlines()
    last = float(rows[-1].split(",")[0])
    extra = [",".join([f"{last + 0.5 * k:.2f}", *rows[-1].split(",")[1:]]) for k in (1, 2)]
    (b / "dvl.csv").write_text("\n".join(rows + extra) + "\n")  # 1.95 -> 2.95 s (+0.05 s DVL time offset: 3.0)
    (row,) = run_batch([b], tmp_path / "camp", workers=1).rows
    assert row.status == "done", row.error
    assert row.duration_s == pytest.approx(3.0)  # 0 .. 3.0 s; the fused track ends with the IMU at 2.0 s
    with (tmp_path / "camp" / "campaign.csv").open() as fh:
        assert float(next(csv.DictReader(fh))["duration_s"]) == pytest.approx(3.0)


def test_a_resumed_campaign_rewrites_the_old_duration_rows(tmp_path):
    """A row saved before ``duration_s`` meant the mission's span (no ``row_version``: the fused track's span) is
    rewritten from the bundle when the campaign is resumed, and saved with its version; a row whose bundle can no
    longer be read gets an empty duration, never the old meaning."""
    import csv
    import json
    import shutil

    from auvnav.campaign import run_batch
    from auvnav.campaign.batch import ROW_VERSION
    from auvnav.outputs import mark_output

    tiny = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"
    a, gone = tmp_path / "a", tmp_path / "gone"
    shutil.copytree(tiny, a)
    shutil.copytree(tiny, gone)
    camp = tmp_path / "camp"
    (camp / "rows").mkdir(parents=True)
    mark_output(camp, kind="campaign", command="auvnav batch")
    for name, bundle in (("a", a), ("gone", gone)):
        (camp / "missions" / name).mkdir(parents=True)
        old = {"name": name, "bundle": str(bundle), "status": "done", "error": "", "duration_s": 1.25}
        old |= {"distance_m": 0.5, "reference": "truth", "ate_fused_m": 0.1, "ate_smoothed_m": None}
        old |= {"ate_dead_reckoning_m": 0.2, "drift_fused_pct": 3.0, "accepted": 7, "gated": 0, "wall_s": 1.0}
        old |= {"cpu_s": 1.0, "worker": "host:1"}
        (camp / "rows" / f"{name}.json").write_text(json.dumps(old))
    (gone / "mission.toml").unlink()
    rows = run_batch([a, gone], camp, workers=1).rows
    assert [r.status for r in rows] == ["complete", "complete"]  # skipped, not run again
    assert rows[0].duration_s == pytest.approx(2.0)  # the tiny bundle: 0 .. 2.0 s (IMU; DVL 1.95 + 0.05 s offset)
    assert rows[0].ate_fused_m == 0.1 and rows[1].accepted == 7  # the rest of each row is kept
    assert rows[1].duration_s != rows[1].duration_s  # NaN: unknown, not the fused track's 1.25 s
    saved = json.loads((camp / "rows" / "a.json").read_text())
    assert saved["row_version"] == ROW_VERSION and saved["duration_s"] == pytest.approx(2.0)
    with (camp / "campaign.csv").open() as fh:
        assert [r["duration_s"] for r in csv.DictReader(fh)] == [f"{rows[0].duration_s:.3f}", ""]
