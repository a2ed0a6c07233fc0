"""Unix times in the exported files are exact: no float64 noise of ``t + start_unix_s`` (St Pere's start time)."""

from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from auvnav.eval import epoch_ns, format_tum, format_tum_times, read_tum
from auvnav.export import Georef, format_geojson, format_kml, format_tum_absolute, write_run_mcap
from auvnav.types import Trajectory

START = 1093455407.0  # St Pere Pescador's start_unix_s: a float64 step of 0.24 us at this size
T = np.array([0.042, 0.9, 1499.976, 1500.018])
GEO = Georef(42.20375, 3.10472, 0.0, START)


def _track() -> Trajectory:
    pos = np.column_stack([T, -T, np.full_like(T, -0.0)])  # a GPS reference at the surface: down = -0.0
    return Trajectory(T, pos, Rotation.from_euler("z", T[:, None] / 100), name="fused")


def test_epoch_ns_is_the_exact_sum():
    assert epoch_ns(T, START).tolist() == [
        1093455407042000000,
        1093455407900000000,
        1093456906976000000,
        1093456907018000000,
    ]
    # a fractional offset and negative mission times
    assert epoch_ns([-0.25, 0.5], 10.25).tolist() == [10_000_000_000, 10_750_000_000]
    assert format_tum_times([-0.042, 0.0, 2.5]) == ["-0.042000000", "0.000000000", "2.500000000"]


def test_tum_unix_times_have_no_float_noise_and_read_back():
    text = format_tum_absolute(_track(), GEO)
    lines = text.splitlines()
    assert lines[0].startswith("# fused: unix_time north east down")
    times = [ln.split()[0] for ln in lines[1:]]
    assert times == ["1093455407.042000000", "1093455407.900000000", "1093456906.976000000", "1093456907.018000000"]
    assert all(ln.split()[3] == "0" for ln in lines[1:])  # no "-0"
    # mission times are unchanged
    assert format_tum(_track()).splitlines()[1].split()[0] == "0.042000000"


def test_tum_file_reads_back(tmp_path):
    p = tmp_path / "fused.tum"
    p.write_text(format_tum_absolute(_track(), GEO))
    tr = read_tum(p)
    np.testing.assert_allclose(tr.t - START, T, atol=1e-6)
    np.testing.assert_allclose(tr.pos_n, _track().pos_n, atol=1e-9)


def test_geojson_and_kml_times_are_rounded_to_the_millisecond():
    t = np.array([0.0996, 1.0])  # 0.0996 s: the nearest millisecond is .100, truncation gave .099
    tr = Trajectory(t, np.zeros((2, 3)), None, name="fused")
    doc = json.loads(format_geojson({"fused": tr}, GEO))
    assert doc["features"][0]["properties"]["times"] == ["2004-08-25T17:36:47.100Z", "2004-08-25T17:36:48.000Z"]
    assert "<when>2004-08-25T17:36:47.100Z</when>" in format_kml({"fused": tr}, GEO)


def test_mcap_log_times_are_exact_nanoseconds(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    path = write_run_mcap(run, tmp_path / "run.mcap", tracks={"fused": _track()}, georef=GEO)
    with open(path, "rb") as f:
        got = [
            (m.log_time, json.loads(m.data)["timestamp"])
            for _, ch, m in make_reader(f).iter_messages()
            if ch.topic == "/fused/pose"
        ]
    assert [g[0] for g in got] == epoch_ns(T, START).tolist()
    assert got[-1][1] == {"sec": 1093456907, "nsec": 18_000_000}  # float64 gave 17_999_872


def test_mcap_ellipsoids_of_a_whole_track_at_once_rebuild_each_covariance():
    """The 3-sigma spheres are computed for a track at once (St Pere's export: 4.5-5.0 s -> 1.8-2.0 s of CPU for
    the MCAP, loaded): each rotated, scaled sphere gives back its planted covariance, and the rotation is proper."""
    from auvnav.export.mcap import _ellipsoids

    rng = np.random.default_rng(3)
    R = Rotation.random(50, random_state=rng).as_matrix()
    sig = rng.uniform(0.05, 3.0, (50, 3))
    cov = R @ (sig[:, :, None] ** 2 * np.eye(3)) @ np.swapaxes(R, 1, 2)
    q, size = _ellipsoids(cov)
    Rq = Rotation.from_quat(q).as_matrix()
    back = Rq @ ((size[:, :, None] / 6.0) ** 2 * np.eye(3)) @ np.swapaxes(Rq, 1, 2)
    np.testing.assert_allclose(back, cov, atol=1e-12)
    np.testing.assert_allclose(np.sort(size, axis=1), np.sort(6.0 * sig, axis=1), rtol=1e-12)
