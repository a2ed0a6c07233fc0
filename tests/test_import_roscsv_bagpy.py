"""ROS CSV importer, bagpy layout: float-seconds ``Time``, dotted field names without ``field.``, split header
stamps, validity-flag and heading columns, a quoted string field with an embedded newline and comma."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import ConfigError, DataError
from auvnav.io.roscsv import load_map, read_roscsv, read_topic_csv, shipped_maps

T0 = 1_700_000_000

DVL_HEADER = (
    "Time,header.seq,header.stamp.secs,header.stamp.nsecs,header.frame_id,velocity.x,velocity.y,velocity.z,"
    "fom,altitude,velocity_valid,form,beams"
)


def _dvl_csv(folder: Path, bad: str | None = None) -> Path:
    rows = []
    for k in range(5):
        valid = "False" if k == 2 else "True"
        form = '"json v2,\nsecond line"' if k == 1 else "json_v2"
        rows.append(
            f"{T0 + 0.2 * k + 0.0123:.4f},{k},{T0},{200_000_000 * k + 7},dvl_link,{0.5 + 0.01 * k},-0.1,0.02,"
            f'0.004,{3.0 + k},{valid},{form},"(1.5, 2.5, 3.5, 4.5)"'
        )
    if bad == "time":
        rows[3] = rows[3].replace(f"{T0 + 0.6 + 0.0123:.4f}", "17e8", 1)
    if bad == "flag":
        rows[3] = rows[3].replace(",True,", ",maybe,", 1)
    p = folder / "dvl.csv"
    p.write_text(DVL_HEADER + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return p


def _heading_csv(folder: Path) -> Path:
    p = folder / "hdg.csv"
    lines = ["Time,data"] + [f"{T0 + 0.1 * k:.1f},{350.0 + 5 * k}" for k in range(5)]
    p.write_text("\n".join(lines) + "\n")
    return p


def _map(folder: Path, time_column: str = "field.header.stamp") -> Path:
    mp = folder / "m.toml"
    mp.write_text(
        f"""name = "g500"
[dvl]
file = "dvl.csv"
time_column = "{time_column}"
vel = ["field.velocity.x", "field.velocity.y", "field.velocity.z"]
valid = "velocity_valid"
[altimeter]
file = "dvl.csv"
ranges = ["altitude"]
[heading]
file = "hdg.csv"
time_column = "Time"
yaw = "data"
unit = "deg"
"""
    )
    return mp


def test_bagpy_layout_values(tmp_path: Path) -> None:
    _dvl_csv(tmp_path)
    _heading_csv(tmp_path)
    topic = read_topic_csv(tmp_path / "dvl.csv")
    assert topic.layout == "bagpy" and len(topic) == 5  # the quoted newline does not split a record
    assert topic.lines == [2, 3, 5, 6, 7]
    # header stamp = secs + nsecs in integer ns; Time read digit by digit (no float rounding)
    np.testing.assert_array_equal(
        topic.stamps_ns("field.header.stamp") - T0 * 10**9, [7 + 200_000_000 * k for k in range(5)]
    )
    np.testing.assert_array_equal(
        topic.stamps_ns("Time") - T0 * 10**9, [12_300_000 + 200_000_000 * k for k in range(5)]
    )
    np.testing.assert_allclose(topic.numbers("beams[2]"), 3.5)
    bundle, report = read_roscsv(tmp_path, _map(tmp_path))
    assert bundle.meta.mission.start_unix_s == float(T0)
    np.testing.assert_allclose(bundle.dvl.t, [7e-9 + 0.2 * k for k in range(5)], atol=1e-12)
    assert bundle.dvl.valid.all(axis=1).tolist() == [True, True, False, True, True]
    assert report.dropped["dvl (axes marked invalid)"]["validity flag velocity_valid false"] == 1
    np.testing.assert_allclose(bundle.dvl.vel_d[1], [0.51, -0.1, 0.02])
    np.testing.assert_allclose(bundle.altimeter.altitude, [3.0, 4.0, 5.0, 6.0, 7.0])
    # heading 350, 355, 360, 365, 370 deg -> wrapped radians
    np.testing.assert_allclose(np.unwrap(bundle.heading.yaw), np.radians([-10.0, -5.0, 0.0, 5.0, 10.0]), atol=1e-12)
    assert abs(bundle.heading.yaw).max() <= math.pi
    # the Time column (receive time) can be the time instead of the header stamp
    b2, _ = read_roscsv(tmp_path, _map(tmp_path, "Time"))
    np.testing.assert_allclose(b2.dvl.t, [0.0123 + 0.2 * k for k in range(5)], atol=1e-12)


def test_bagpy_bad_input_lines(tmp_path: Path) -> None:
    _heading_csv(tmp_path)
    _dvl_csv(tmp_path, bad="time")
    with pytest.raises(DataError, match=r"dvl.csv:6: column 'Time': '17e8' is not seconds"):
        read_roscsv(tmp_path, _map(tmp_path, "Time"))
    _dvl_csv(tmp_path, bad="flag")
    with pytest.raises(DataError, match=r"dvl.csv:6: column 'velocity_valid': 'maybe' is not a flag"):
        read_roscsv(tmp_path, _map(tmp_path))
    topic = read_topic_csv(tmp_path / "dvl.csv")
    with pytest.raises(DataError, match=r"dvl.csv:2: column 'beams': no element 7"):
        topic.numbers("beams[7]")
    (tmp_path / "x.csv").write_text("Stamp,a\n1,2\n")
    with pytest.raises(
        DataError, match=r"x.csv:1: header starts with \['Stamp'\], expected 'time' .* or 'Time' \(bagpy\)"
    ):
        read_topic_csv(tmp_path / "x.csv")


def test_map_kinds_are_kept_apart() -> None:
    assert shipped_maps() == ["eva_auv"]
    with pytest.raises(ConfigError, match=r"bluerov2.toml \(shipped\): kind = 'rosbag': not a ROS CSV map"):
        load_map("bluerov2")
