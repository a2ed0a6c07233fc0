"""auvnav merge: a known clock offset recovered from the yaw rate, streams put on one clock, same-kind streams
refused unless told which wins, joined when apart in time, bad input lines, the CLI round trip."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.io import read_bundle, write_bundle
from auvnav.io.merge import estimate_clock_offset, merge_bundles
from auvnav.types import (
    DepthSamples,
    DepthSpec,
    HeadingSamples,
    HeadingSpec,
    ImuSamples,
    ImuSpec,
    MissionBundle,
    MissionInfo,
    MissionMeta,
)

START_A = 1_700_000_000.0


def _yaw(t: np.ndarray) -> np.ndarray:
    """A vehicle's yaw (rad): turns of a few seconds at irregular times, so that one offset fits best."""
    return 0.6 * np.sin(0.21 * t) + 0.3 * np.sin(0.77 * t + 1.0) + 0.15 * np.sin(1.9 * t + 0.3)


def _yaw_rate(t: np.ndarray) -> np.ndarray:
    return 0.6 * 0.21 * np.cos(0.21 * t) + 0.3 * 0.77 * np.cos(0.77 * t + 1.0) + 0.15 * 1.9 * np.cos(1.9 * t + 0.3)


def _a(noise: float = 0.0) -> MissionBundle:
    t = np.arange(0.0, 120.0, 0.02)
    rng = np.random.default_rng(0)
    gyro = np.zeros((t.size, 3))
    gyro[:, 2] = _yaw_rate(t) + noise * rng.standard_normal(t.size)
    acc = np.tile([0.0, 0.0, -9.81], (t.size, 1))
    meta = MissionMeta(mission=MissionInfo(name="bag", start_unix_s=START_A, source="a"), imu=ImuSpec(rate_hz=50.0))
    return MissionBundle(meta=meta, imu=ImuSamples(t, gyro, acc))


def _b(true_offset: float, start_b: float, *, depth: bool = False) -> MissionBundle:
    """B's clock runs ``true_offset`` s behind A's: an event at A-time T is stamped T - offset on B's clock."""
    tb = np.arange(5.0, 95.0, 0.1)  # seconds since start_b on B's clock
    t_true = tb + (start_b - START_A) + true_offset  # the same instants on A's clock
    yaw = (_yaw(t_true) + math.pi) % (2 * math.pi) - math.pi
    meta = MissionMeta(
        mission=MissionInfo(name="p360", start_unix_s=start_b, source="b"),
        heading=HeadingSpec(rate_hz=10.0),
        depth=DepthSpec(rate_hz=10.0) if depth else None,
    )
    return MissionBundle(
        meta=meta,
        heading=HeadingSamples(tb, yaw),
        depth=DepthSamples(tb, np.full(tb.size, 5.0)) if depth else None,
    )


def test_known_offset_recovered() -> None:
    a, b = _a(noise=0.01), _b(3.37, START_A + 2.0)
    est = estimate_clock_offset(a, b, max_offset_s=20.0)
    assert est.offset_s == pytest.approx(3.37, abs=0.01)
    assert est.correlation > 0.99 and est.next_best < est.correlation - 0.1
    assert (est.cue_a, est.cue_b) == ("imu gyro z", "heading yaw derivative")
    merged, report = merge_bundles(a, b, estimate=True, max_offset_s=20.0)
    assert report.offset_s == pytest.approx(3.37, abs=0.01)
    # every heading sample now sits at its true A-time: its yaw matches the truth there
    yaw_true = _yaw(merged.heading.t)
    err = np.angle(np.exp(1j * (merged.heading.yaw - yaw_true)))
    assert np.abs(err).max() < 0.01
    assert merged.heading.t[0] == pytest.approx(5.0 + 2.0 + report.offset_s)
    assert report.sources == {"imu": "a", "heading": "b"}
    assert merged.meta.mission.start_unix_s == START_A and merged.meta.heading is not None
    # a search centred on a rough guess finds the same offset
    _, r2 = merge_bundles(a, b, offset_s=3.0, estimate=True, max_offset_s=2.0)
    assert r2.offset_s == pytest.approx(3.37, abs=0.01)


def test_given_offset_and_conflicts(tmp_path: Path) -> None:
    a = _a()
    a = MissionBundle(
        meta=a.meta.model_copy(update={"depth": DepthSpec(rate_hz=50.0)}),
        imu=a.imu,
        depth=DepthSamples(a.imu.t, np.full(len(a.imu), 2.0)),
    )
    b = _b(1.5, START_A + 10.0, depth=True)
    with pytest.raises(DataError, match=r"merge: both bundles have depth over .* say which wins \(--prefer depth=a"):
        merge_bundles(a, b, offset_s=1.5)
    m, rep = merge_bundles(a, b, offset_s=1.5, prefer={"depth": "b"})
    np.testing.assert_allclose(m.depth.depth, 5.0)
    np.testing.assert_allclose(m.depth.t, b.depth.t + 11.5)
    assert rep.sources["depth"] == "b"
    # same kind, apart in time: joined
    late = _b(200.0, START_A, depth=True)
    j, rj = merge_bundles(a, late, offset_s=200.0)
    assert rj.sources["depth"] == "a + b (joined)"
    assert len(j.depth) == len(a.depth) + len(late.depth) and np.all(np.diff(j.depth.t) > 0)
    # b's streams would share no time with a's (an hour apart by start_unix_s): refused, not written unreadable
    far = _b(0.0, START_A + 3600.0)
    with pytest.raises(DataError, match=r"merge: stream 'heading' spans .* no overlap.* --offset S or --estimate"):
        merge_bundles(a, far)
    with pytest.raises(DataError, match=r"prefer lidar=a: expected a stream"):
        merge_bundles(a, b, prefer={"lidar": "a"})
    with pytest.raises(DataError, match=r"bundle b has no yaw-rate cue .*\(--offset SECONDS\)"):
        merge_bundles(a, MissionBundle(meta=b.meta.model_copy(update={"heading": None}), depth=b.depth), estimate=True)


def test_cli_merge(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from auvnav.cli import main

    pa = write_bundle(_a(), tmp_path / "a")
    pb = write_bundle(_b(3.37, START_A + 2.0), tmp_path / "b")
    rc = main(["merge", str(pa), str(pb), "--out", str(tmp_path / "c"), "--estimate-offset", "--max-offset", "20"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "merge: offset +3.37" in out
    c = read_bundle(tmp_path / "c")
    assert c.imu is not None and c.heading is not None
    np.testing.assert_allclose(c.heading.t[0], 5.0 + 2.0 + 3.37, atol=0.01)
    rc = main(["merge", str(pa), str(pb), "--out", str(tmp_path / "d"), "--prefer", "imu"])
    _, err = capsys.readouterr()
    assert rc == 2 and "--prefer 'imu': expected STREAM=a or STREAM=b" in err


def test_cli_merge_far_clocks_and_a_bad_offset_are_one_line_that_says_what_to_do(tmp_path, capsys) -> None:
    """The refusal of two clocks an hour apart ends with its remedy (it was cut at 300 characters, remedy and all,
    and carried validate's mission.toml advice); a non-number --offset is one line naming the option (it was
    click's four-line usage block)."""
    from auvnav.cli import main

    pa = write_bundle(_a(), tmp_path / "a")
    pb = write_bundle(_b(0.0, START_A + 3600.0), tmp_path / "b")
    assert main(["merge", str(pa), str(pb), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("auvnav: error: merge: stream 'imu' spans"), err
    assert err.rstrip().endswith("pass --offset S or --estimate-offset to put b on a's clock")
    assert "mission.toml" not in err and not (tmp_path / "c").exists()
    assert main(["merge", str(pa), str(pb), "--out", str(tmp_path / "c"), "--offset", "abc"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("auvnav: error: Invalid value for '--offset'"), err
    assert "(see 'auvnav merge --help')" in err


def test_a_long_error_line_loses_its_middle_not_its_end() -> None:
    from auvnav.cli import _one_line

    text = _one_line(DataError("f.csv:3: " + "x" * 600 + " expected the header 't_s,depth_m'"))
    assert len(text) == 400 and text.startswith("f.csv:3: xxx") and " ... " in text
    assert text.endswith("expected the header 't_s,depth_m'")
