"""ROS CSV (rostopic echo -p) importer: real csv parsing, axes conversion, map validation, EVA real data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import ConfigError, DataError
from auvnav.io import read_bundle
from auvnav.io.roscsv import load_map, read_roscsv, read_topic_csv, shipped_maps
from conftest import shared_data

IMU_HEAD = (
    "time,field.header.seq,field.header.stamp,field.header.frame_id,"
    "field.acc0,field.acc1,field.acc2,field.gyro0,field.gyro1,field.gyro2"
)
T0 = 1680791200162749186

MAP = """
name = "tiny"
[imu]
file = "imu.csv"
gyro = ["field.gyro0", "-field.gyro1", "-field.gyro2"]
accel = ["field.acc0", "-field.acc1", "-field.acc2"]
[depth]
file = "p.csv"
value = "field.pressure"
scale = 0.99484
"""


def _imu_rows(n: int = 12) -> list[str]:
    rows = []
    for i in range(n):
        t = T0 + i * 4_000_000
        frame = '"imu,\nlink"' if i == 2 else "imu"  # a quoted field holding a comma and a newline
        rows.append(f"{t},{i},{t},{frame},0.1,0.2,9.8,0.01,0.02,0.03")
    return rows


def _folder(tmp: Path, imu_rows: list[str] | None = None) -> Path:
    rows = _imu_rows() if imu_rows is None else imu_rows
    (tmp / "imu.csv").write_text("\n".join([IMU_HEAD, *rows]) + "\n")
    p = ["time,field.header.seq,field.header.stamp,field.header.frame_id,field.pressure"]
    p += [f"{T0 + i * 5_000_000},{i},{T0 + i * 5_000_000},,{56.0 + 0.001 * i}" for i in range(5)]
    (tmp / "p.csv").write_text("\n".join(p) + "\n")
    (tmp / "tiny.toml").write_text(MAP)
    return tmp


def test_quoted_newline_and_line_numbers(tmp_path: Path) -> None:
    folder = _folder(tmp_path)
    topic = read_topic_csv(folder / "imu.csv")
    assert len(topic) == 12
    assert topic.rows[2][3] == "imu,\nlink"
    # record 2 starts on line 4 and spans two lines, so record 3 starts on line 6
    assert topic.lines[:4] == [2, 3, 4, 6]


def test_axes_conversion_and_times(tmp_path: Path) -> None:
    bundle, report = read_roscsv(_folder(tmp_path), tmp_path / "tiny.toml")
    imu = bundle.imu
    np.testing.assert_allclose(imu.accel_b[0], [0.1, -0.2, -9.8])  # REP-103 +g up -> FRD specific force
    np.testing.assert_allclose(imu.gyro_b[0], [0.01, -0.02, -0.03])
    assert bundle.meta.mission.start_unix_s == 1680791200.0
    assert imu.t[0] == 0.162749186 and imu.t[1] == pytest.approx(0.166749186, abs=1e-12)
    np.testing.assert_allclose(bundle.depth.depth, 0.99484 * (56.0 + 0.001 * np.arange(5)))
    assert report.kept == {"imu": 12, "depth": 5}


def test_truncated_last_line(tmp_path: Path) -> None:
    rows = _imu_rows()
    rows[-1] = rows[-1][:25]
    folder = _folder(tmp_path, rows)
    with pytest.raises(DataError, match=rf"^{folder / 'imu.csv'}:14: 3 fields, expected 10 \(as in the header\)$"):
        read_roscsv(folder, folder / "tiny.toml")


def test_garbled_cells(tmp_path: Path) -> None:
    rows = _imu_rows()
    rows[5] = rows[5].replace("0.02", "0.0x2")
    folder = _folder(tmp_path, rows)
    with pytest.raises(DataError, match=rf"^{folder / 'imu.csv'}:8: column 'field.gyro1': '0.0x2' is not a number$"):
        read_roscsv(folder, folder / "tiny.toml")
    rows = _imu_rows()
    cells = rows[0].split(",")
    cells[2] = "1.5e9"
    rows[0] = ",".join(cells)
    (folder / "imu.csv").write_text("\n".join([IMU_HEAD, *rows]) + "\n")
    with pytest.raises(DataError, match=r"imu.csv:2: column 'field.header.stamp': .* is not integer nanoseconds$"):
        read_roscsv(folder, folder / "tiny.toml")
    rows = _imu_rows()
    rows[3], rows[4] = rows[4], rows[3]
    (folder / "imu.csv").write_text("\n".join([IMU_HEAD, *rows]) + "\n")
    with pytest.raises(DataError, match=r"imu.csv:7: imu.t: decreasing timestamp at sample 4"):
        read_roscsv(folder, folder / "tiny.toml")


def test_wrong_format(tmp_path: Path) -> None:
    folder = _folder(tmp_path)
    (folder / "imu.csv").write_bytes(b"\x89PNG\x00\x00" * 10)
    with pytest.raises(DataError, match=r"imu.csv: binary data, expected a 'rostopic echo -p' CSV file$"):
        read_roscsv(folder, folder / "tiny.toml")
    (folder / "imu.csv").write_text("a,b\n1,2\n")
    with pytest.raises(DataError, match=r"imu.csv:1: header starts with \['a'\], expected 'time'"):
        read_roscsv(folder, folder / "tiny.toml")
    (folder / "imu.csv").write_text(IMU_HEAD + '\n1,2,3,"open quote\n')
    with pytest.raises(DataError, match=r"imu.csv:2: "):
        read_topic_csv(folder / "imu.csv")
    (folder / "imu.csv").unlink()
    with pytest.raises(DataError, match=r"imu.csv: file named by the map \[imu\] is missing$"):
        read_roscsv(folder, folder / "tiny.toml")


def test_map_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(MAP.replace("scale = 0.99484", "scael = 0.99484"))
    with pytest.raises(ConfigError, match=r"bad.toml: depth.scael: unknown key"):
        load_map(bad)
    bad.write_text("name = [")
    with pytest.raises(ConfigError, match="bad.toml: TOML syntax error"):
        load_map(bad)
    with pytest.raises(ConfigError, match=r"^nope: no such map file or shipped map \(shipped: eva_auv\)$"):
        load_map("nope")
    assert "eva_auv" in shipped_maps()
    assert load_map("eva_auv").imu.accel == ("field.acc0", "-field.acc1", "-field.acc2")


def test_cli_roscsv(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    folder = _folder(tmp_path / "src")
    out = tmp_path / "b"
    cmd = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    args = [sys.executable, "-c", cmd, "import", "roscsv", str(folder), "--map", str(folder / "tiny.toml")]
    r = subprocess.run([*args, "--out", str(out), "-q"], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    back = read_bundle(out)
    np.testing.assert_allclose(back.imu.accel_b[:, 2], -9.8)
    (folder / "p.csv").write_text("time,field.pressure\n1,2\n")
    r = subprocess.run([*args, "--out", str(out), "-q"], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2
    assert r.stderr.strip() == f"auvnav: error: {folder / 'p.csv'}:1: no column 'field.header.stamp' in the header"


def test_real_eva() -> None:
    bundle, report = read_roscsv(shared_data("eva_auv"), "eva_auv")
    # record counts of the files (header excluded), see shared/data/eva_auv/SOURCE.txt
    assert (len(bundle.imu), len(bundle.dvl), len(bundle.depth), len(bundle.altimeter)) == (17974, 576, 14380, 576)
    assert bundle.meta.mission.start_unix_s == 1680791200.0
    assert bundle.imu.t[0] == pytest.approx(0.162749186, abs=1e-9)  # first header stamp 1680791200162749186 ns
    assert bundle.imu.duration == pytest.approx(71.9, abs=0.1)
    f = bundle.imu.accel_b
    assert np.median(f[:, 2]) == pytest.approx(-9.71, abs=0.02)  # FRD specific force of a near-level vehicle
    assert np.mean(np.linalg.norm(f, axis=1)) == pytest.approx(9.81, abs=0.01)
    assert np.median(1 / np.diff(bundle.imu.t)) == pytest.approx(250.0, rel=0.01)
    # first pressure record 56.0721435546875 (taken as dbar)
    assert bundle.depth.depth[0] == pytest.approx(0.99484 * 56.0721435546875)
    assert bundle.dvl.valid.all()
    np.testing.assert_allclose(bundle.dvl.vel_d[0], [0.00830668956041336, 0.3631511926651001, 0.01673978567123413])
    assert any("EVA_VMES_MOTORS.txt" in n for n in report.notes)


def test_bad_spec_value_is_one_data_error(tmp_path: Path) -> None:
    folder = _folder(tmp_path)
    (folder / "tiny.toml").write_text(
        MAP.replace(
            'accel = ["field.acc0", "-field.acc1", "-field.acc2"]',
            'accel = ["field.acc0", "-field.acc1", "-field.acc2"]\nspec = { gyro_arw_deg_sqrt_h = -1.0 }',
        )
    )
    with pytest.raises(
        DataError, match=rf"^{folder}: mission description ImuSpec.gyro_arw_deg_sqrt_h: Input should be"
    ):
        read_roscsv(folder, folder / "tiny.toml")
