"""A mission whose start time has a fraction of a second (a Ping360 log's file name: ``1601118118.491``) keeps
its stamps exact to the nanosecond through import, merge and export (the float64 of such a Unix time is
``1601118118.49099993...``: TUM files printed ``...118.490999937``, and a merge moved stamps by the float
difference of two starts)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from auvnav.eval import epoch_ns, format_tum_times
from auvnav.export import Georef, format_geojson, format_tum_absolute, write_run_mcap
from auvnav.types import Trajectory
from auvnav.units import decimal_ns
from conftest import shared_data

START = 1601118118.491  # 20200926-110158491.bin: 2020-09-26 11:01:58.491 UTC
T = np.array([0.0, 0.009, 2.644, 113.078])
EXACT = [1601118118491000000, 1601118118500000000, 1601118121135000000, 1601118231569000000]


def test_decimal_ns_reads_each_time_as_written():
    assert decimal_ns([START, 2.644, -0.25, 1093455407.042]).tolist() == [
        1601118118491000000,
        2644000000,
        -250000000,
        1093455407042000000,
    ]
    assert decimal_ns([15.960000000000003]).tolist() == [15960000000]  # no short decimal: the nearest ns
    assert epoch_ns(T, START).tolist() == EXACT
    assert format_tum_times(T[:3:2], START) == ["1601118118.491000000", "1601118121.135000000"]


def test_decimal_ns_refuses_what_int64_nanoseconds_cannot_hold():
    """NaN, inf and times from about 292 years on were cast to arbitrary int64 values (1e10 s gave
    -8446744073709551616 ns) without a word; they are refused, and the limit itself is not."""
    assert decimal_ns([-9.1e9, 9.1e9]).tolist() == [-9_100_000_000_000_000_000, 9_100_000_000_000_000_000]
    assert decimal_ns([]).tolist() == []
    for bad in (np.nan, np.inf, -np.inf, 1e10, -1e10):
        with pytest.raises(ValueError, match="not finite or beyond int64"):
            decimal_ns([0.5, bad])


def test_exported_times_of_a_fractional_start_are_exact(tmp_path):
    tr = Trajectory(T, np.zeros((4, 3)), None, name="fused")
    geo = Georef(None, None, 0.0, START)
    times = [ln.split()[0] for ln in format_tum_absolute(tr, geo).splitlines()[1:]]
    assert times == [f"{v // 10**9}.{v % 10**9:09d}" for v in EXACT]
    doc = json.loads(format_geojson({"fused": tr}, geo))
    assert doc["features"][0]["properties"]["times"][2] == "2020-09-26T11:02:01.135Z"
    run = tmp_path / "run"
    run.mkdir()
    with open(write_run_mcap(run, tmp_path / "run.mcap", tracks={"fused": tr}, georef=geo), "rb") as f:
        got = [m.log_time for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/fused/pose"]
    assert got == EXACT


def test_merged_ping360_logs_keep_their_stamps_exact(tmp_path):
    """Two real Ping360 logs of one night, 190.114 s apart by their file names, merged: the second's stamps move
    onto the first's clock by exactly that (they moved by the float64 difference of the two Unix starts, 82 ns off)."""
    from auvnav.cli import main
    from auvnav.io.bundle import read_bundle

    data = shared_data("ping360")
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["import", "ping360", str(data / "20210829-002428306.bin"), "--out", str(a)]) == 0
    assert main(["import", "ping360", str(data / "20210829-002738420-11.bin"), "--out", str(b)]) == 0
    assert main(["merge", str(a), str(b), "--prefer", "sonar=b", "--out", str(tmp_path / "m")]) == 0
    ba, bb, m = (read_bundle(p) for p in (a, b, tmp_path / "m"))
    assert (ba.meta.mission.start_unix_s, bb.meta.mission.start_unix_s) == (1630196668.306, 1630196858.42)
    moved = m.sonar.t  # b's pings on a's clock (a sonar stream is not joined: b's is the one kept)
    assert decimal_ns(moved).tolist() == (decimal_ns(bb.sonar.t) + 190_114_000_000).tolist()
    np.testing.assert_array_equal(moved, (decimal_ns(bb.sonar.t) + 190_114_000_000) / 1e9)
