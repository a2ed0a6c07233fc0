"""Bundle stream times with a mount time offset: written as recorded (a stamp exact in decimal prints as that
decimal, not ``t - offset``'s float noise) and read back to the same bits (``auvnav.io.bundle.sensor_times``)."""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.io import read_bundle, write_bundle
from auvnav.io.bundle import sensor_times
from auvnav.types import (
    CameraFrames,
    CameraSpec,
    DepthSamples,
    DepthSpec,
    MissionBundle,
    MissionMeta,
    Mount,
    SonarPings,
    SonarSpec,
)
from test_foundation_bundle import make_bundle

OFFSETS = (0.1, -0.25, 0.035, 1234.5678, -0.3)


def _stamps(n: int = 4001, step: float = 0.05) -> np.ndarray:
    """Stamps as a logger records them: decimals with three places (the float of each decimal)."""
    return np.array([float(f"{k * step:.3f}") for k in range(n)])


@pytest.mark.parametrize("off", OFFSETS)
def test_a_decimal_stamp_is_written_as_recorded_and_reads_back_to_the_same_bits(off):
    x = _stamps()
    t = x + off  # the vehicle clock, as reading the file adds the offset
    noisy = t - off
    assert np.count_nonzero(noisy != x) > 0  # the subtraction alone gives e.g. 12.300000000000001
    y = sensor_times(t, off)
    np.testing.assert_array_equal(y, x)
    np.testing.assert_array_equal(y + off, t)
    assert max(len(repr(v)) for v in y.tolist()) <= len("200.05")


def test_unix_epoch_and_full_precision_stamps_read_back_exactly():
    """Beyond the nanosecond fast path (Unix-epoch stamps) the shortest decimal is searched digit by digit; times
    with every bit used read back to the same bits wherever any float does (the subtraction's result, else a
    neighbour)."""
    x = np.array([float(f"{1.7e9 + k * 0.01:.2f}") for k in range(2000)])
    np.testing.assert_array_equal(sensor_times(x + 0.125, 0.125), x)
    rng = np.random.default_rng(4)
    for t, off in ((np.sort(rng.uniform(0.0, 600.0, 5000)), -0.3), (1.7e9 + np.sort(rng.uniform(0, 600, 5000)), 0.3)):
        y = sensor_times(t, off)
        reachable = (t - off) + off == t
        for direction in (np.inf, -np.inf):
            reachable |= np.nextafter(t - off, direction) + off == t
        np.testing.assert_array_equal((y + off)[reachable], t[reachable])
        assert reachable.mean() > 0.99
    t = np.array([0.1, 0.25])
    assert sensor_times(t, 0.0) is not None and np.array_equal(sensor_times(t, 0.0), t)
    # no float x with x + 3000 == t at all: the subtraction's result is kept
    np.testing.assert_array_equal(sensor_times(np.array([1e-9]), 3000.0), np.array([1e-9]) - 3000.0)


def test_a_bundle_with_offsets_keeps_its_recorded_stamps_in_every_file(tmp_path):
    """Depth (a table), sonar (npz) and camera (csv) with offsets: the files hold the stamps as recorded, the
    bundle read back is on the vehicle clock to the bit, and writing it again gives the same bytes."""
    x = _stamps(201)
    n = len(x)
    meta = MissionMeta(
        depth=DepthSpec(mount=Mount(time_offset_s=0.1)),
        sonar=SonarSpec(n_bins=4, mount=Mount(time_offset_s=-0.25)),
        camera=CameraSpec(width=8, height=8, mount=Mount(time_offset_s=0.035)),
    )
    b = MissionBundle(
        meta,
        depth=DepthSamples(x + 0.1, np.linspace(1.0, 2.0, n)),
        sonar=SonarPings(x - 0.25, np.linspace(0, 3, n), np.ones((n, 4), np.float32), np.full(n, 4), np.zeros(n), 0.1),
        camera=CameraFrames((x + 0.035)[:3], images=np.zeros((3, 8, 8), np.uint8)),
    )
    write_bundle(b, tmp_path / "a")
    rows = (tmp_path / "a" / "depth.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == [repr(v) for v in x.tolist()]
    assert np.count_nonzero((x + 0.1) - 0.1 != x) > 0  # stamps the subtraction alone would write with noise
    cam = (tmp_path / "a" / "camera.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in cam] == ["0.0", "0.05", "0.1"]
    np.testing.assert_array_equal(np.load(tmp_path / "a" / "sonar.npz")["t"], x)
    r = read_bundle(tmp_path / "a")
    np.testing.assert_array_equal(r.depth.t, b.depth.t)
    np.testing.assert_array_equal(r.sonar.t, b.sonar.t)
    np.testing.assert_array_equal(r.camera.t, b.camera.t)
    write_bundle(r, tmp_path / "b")
    for f in ("depth.csv", "camera.csv", "sonar.npz", "mission.toml"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_the_every_stream_bundle_with_offsets_reads_back_to_the_bit(tmp_path):
    b = make_bundle(1, offsets=True)
    r = read_bundle(write_bundle(b, tmp_path / "b"))
    for name, s in b.streams().items():
        np.testing.assert_array_equal(getattr(r, name).t, s.t, err_msg=name)
