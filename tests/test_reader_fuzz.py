"""Hypothesis fuzz of the readers the other fuzz files do not cover: whatever the bytes, a result or one
``AuvnavError`` line, never another exception (no traceback for a user).

Readers: ROS bags (ROS 1, corrupted or truncated), Ping360 CSV, camera calibration (OpenCV FileStorage), frame-time
files, image-folder ground truth, TUM and trajectory CSV files (eval), the report's JSON files, configuration TOML,
import maps (roscsv, rosbag) and ``.npz`` headers. Each test runs ``AUVNAV_FUZZ_EXAMPLES`` examples (default 15;
the count in CI is stated in docs/reliability.md).
"""

from __future__ import annotations

import functools
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvnav.errors import AuvnavError

N = int(os.environ.get("AUVNAV_FUZZ_EXAMPLES", "15"))
FUZZ = settings(max_examples=N, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

_text = st.lists(
    st.sampled_from(list("0123456789.,-+eE:[]{}\"'=# \n\t") + ["nan", "inf", "1e400", "%YAML:1.0", "!!opencv-matrix"]),
    max_size=120,
).map("".join)


def _mutate(data: bytes, cut: int, pos: int, junk: bytes) -> bytes:
    data = data[: max(1, cut % (len(data) + 1))]
    p = pos % (len(data) + 1)
    return data[:p] + junk + data[p + len(junk) :]


def _only_auvnav_errors(fn, *args, **kwargs) -> None:
    try:
        fn(*args, **kwargs)
    except AuvnavError as exc:
        assert str(exc) and "\n" not in str(exc), str(exc)


@functools.cache
def _good_bag() -> bytes:
    from test_import_rosbag import _ros1_bag

    with tempfile.TemporaryDirectory(prefix="auvnav-fuzz-") as d:
        return _ros1_bag(Path(d) / "t.bag").read_bytes()


@FUZZ
@given(cut=st.integers(0, 200_000), pos=st.integers(0, 200_000), junk=st.binary(max_size=8))
def test_rosbag_fuzz(tmp_path: Path, cut: int, pos: int, junk: bytes) -> None:
    from auvnav.io.rosbag import read_rosbag

    p = tmp_path / "f.bag"
    p.write_bytes(_mutate(_good_bag(), cut, pos, junk))
    _only_auvnav_errors(read_rosbag, p)


@functools.cache
def _good_ping360_csv() -> bytes:
    from test_import_ping360csv import _csv

    with tempfile.TemporaryDirectory(prefix="auvnav-fuzz-") as d:
        return _csv(Path(d) / "p.csv", "list").read_bytes()


@FUZZ
@given(cut=st.integers(0, 20_000), pos=st.integers(0, 20_000), junk=st.binary(max_size=6))
def test_ping360_csv_fuzz(tmp_path: Path, cut: int, pos: int, junk: bytes) -> None:
    from auvnav.io.ping360csv import read_ping360_csv

    p = tmp_path / "p.csv"
    p.write_bytes(_mutate(_good_ping360_csv(), cut, pos, junk))
    _only_auvnav_errors(read_ping360_csv, p)


CALIBRATION = b"""%YAML:1.0
---
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.1, -0.01, 0., 0., 0. ]
"""


@FUZZ
@given(cut=st.integers(0, 400), pos=st.integers(0, 400), junk=st.binary(max_size=6) | _text.map(str.encode))
def test_calibration_fuzz(tmp_path: Path, cut: int, pos: int, junk: bytes) -> None:
    from auvnav.io.images import read_calibration

    p = tmp_path / "cal.yaml"
    p.write_bytes(_mutate(CALIBRATION, cut, pos, junk))
    _only_auvnav_errors(read_calibration, p)


@FUZZ
@given(body=_text)
def test_frame_times_and_ground_truth_fuzz(tmp_path: Path, body: str) -> None:
    from auvnav.io.images import read_ground_truth_cm, read_times_file

    p = tmp_path / "f.txt"
    p.write_text(body)
    _only_auvnav_errors(read_times_file, p, ["a.png", "b.png"])
    _only_auvnav_errors(read_ground_truth_cm, p)


TUM = b"# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0.1 0.995\n"
TRAJ = b"t_s,north_m,east_m,down_m,roll_rad,pitch_rad,yaw_rad\n0,0,0,0,0,0,0\n1,1,0,0,0,0,0.1\n2,2,0,0,0,0,0.2\n"


@FUZZ
@given(
    which=st.sampled_from(["tum", "csv"]),
    cut=st.integers(0, 200),
    pos=st.integers(0, 200),
    junk=st.binary(max_size=6) | _text.map(str.encode),
)
def test_eval_trajectory_readers_fuzz(tmp_path: Path, which: str, cut: int, pos: int, junk: bytes) -> None:
    from auvnav.eval import load_trajectory

    p = tmp_path / ("t.tum" if which == "tum" else "t.csv")
    p.write_bytes(_mutate(TUM if which == "tum" else TRAJ, cut, pos, junk))
    _only_auvnav_errors(load_trajectory, p)


_json = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(
            st.sampled_from(
                ["estimators", "nis", "mission", "notes", "figures", "omitted", "ate_m", "nees", "rpe", "x"]
            ),
            inner,
            max_size=4,
        )
    ),
    max_leaves=10,
)


@FUZZ
@given(metrics=_json, run=_json, figures=_json)
def test_report_json_fuzz(tmp_path: Path, metrics, run, figures) -> None:
    import json

    from auvnav.report import write_report

    d = tmp_path / "run"
    (d / "figures").mkdir(parents=True, exist_ok=True)
    for name, value in (("metrics.json", metrics), ("run.json", run), ("figures/figures.json", figures)):
        (d / name).write_text(json.dumps(value))
    _only_auvnav_errors(write_report, d)


@FUZZ
@given(body=_text, which=st.sampled_from(["config", "roscsv-map", "rosbag-map"]))
def test_config_and_map_toml_fuzz(tmp_path: Path, body: str, which: str) -> None:
    from auvnav.config import load_config
    from auvnav.io.rosbag import load_rosbag_map
    from auvnav.io.roscsv import load_map

    p = tmp_path / "x.toml"
    p.write_text(body)
    fn = {"config": load_config, "roscsv-map": load_map, "rosbag-map": load_rosbag_map}[which]
    _only_auvnav_errors(fn, p)


@FUZZ
@given(data=st.binary(max_size=400), zipped=st.booleans())
def test_npz_headers_fuzz(tmp_path: Path, data: bytes, zipped: bool) -> None:
    import zipfile

    from auvnav.io._files import npz_headers

    p = tmp_path / "a.npz"
    if zipped:
        with zipfile.ZipFile(p, "w") as z:
            z.writestr("bins.npy", b"\x93NUMPY\x01\x00" + data)
    else:
        p.write_bytes(data)
    _only_auvnav_errors(npz_headers, p)


@pytest.mark.parametrize("count", [N])
def test_the_fuzz_count_is_what_the_docs_say(count: int) -> None:
    """docs/reliability.md states the default number of examples per fuzz test; keep them in step."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text(encoding="utf-8")
    if "AUVNAV_FUZZ_EXAMPLES" not in os.environ:
        assert f"{count} examples" in doc
