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
