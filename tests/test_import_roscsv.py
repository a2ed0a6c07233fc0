"""ROS CSV (rostopic echo -p) importer: real csv parsing, axes conversion, map validation, EVA real data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import ConfigError, DataError
from auvnav.io import read_bundle
from auvnav.io.roscsv import (
    bottom_track_check,
    dvl_yaw_from_tilt,
    load_map,
    read_roscsv,
    read_topic_csv,
    shipped_maps,
)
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
    r = subprocess.run(
        [*args, "--out", str(out), "-q", "--overwrite"], capture_output=True, text=True, timeout=120, check=False
    )
    assert r.returncode == 2
    assert r.stderr.strip() == (
        f"auvnav: error: {folder / 'p.csv'}:1: no column 'field.header.stamp' in the header "
        "(the header: time, field.pressure)"
    )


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


BEAM_AZ = (45.0, -45.0, -135.0, 135.0)


def _beams(angle_deg: float = 25.0) -> np.ndarray:
    a, az = np.radians(angle_deg), np.radians(BEAM_AZ)
    return np.column_stack([np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), np.full(4, np.cos(a))])


def _ranges(normal_d: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Exact slant ranges to a plane at distance h (N,) with unit normal normal_d (N, 3) (towards the bottom)."""
    return h[:, None] / (normal_d @ _beams().T)


def test_bottom_track_check_planted() -> None:
    # a DVL tilted 7 deg about x glides over a flat bottom at 0.3 m/s along it while climbing 5 mm/s away from it
    t = np.arange(0.0, 60.0, 0.125)
    tilt = np.radians(7.0)
    n = np.tile([0.0, -np.sin(tilt), np.cos(tilt)], (t.size, 1))
    along = np.cross(n[0], [1.0, 0.0, 0.0])  # a unit vector in the bottom plane
    h = 1.2 + 0.005 * t
    v = 0.3 * along + (-0.005) * n  # v . n = -dh/dt
    depth = 50.0 - 0.005 * t / np.cos(0.0)  # the vehicle rises as it climbs: the seabed below stays put
    chk = bottom_track_check(
        t, v, _ranges(n, h), beam_angle_deg=25.0, beam_azimuths_deg=BEAM_AZ, depth_t=t, depth_m=depth
    )
    assert chk.n_used == t.size
    np.testing.assert_allclose(chk.mean_normal_d, n[0], atol=1e-12)
    np.testing.assert_allclose(chk.altitude_m, h, atol=1e-12)
    assert chk.tilt_deg == pytest.approx(7.0, abs=1e-9)
    assert chk.speed_along_m_s == pytest.approx(0.3, abs=1e-12)
    assert chk.normal_velocity_m_s == pytest.approx(-0.005, abs=1e-12)
    assert chk.altitude_rate_m_s == pytest.approx(0.005, abs=1e-12)
    assert chk.displacement_along_m == pytest.approx(0.3 * (t[-1] - t[0]), rel=1e-12)
    assert chk.seabed_change_m == pytest.approx(0.0, abs=1e-9)  # depth + altitude constant
    # a hovering DVL: zero velocity, constant altitude; one beam without echo still leaves a plane
    r = _ranges(n, np.full(t.size, 1.2))
    r[::3, 2] = 0.0
    still = bottom_track_check(t, np.zeros((t.size, 3)), r, beam_angle_deg=25.0, beam_azimuths_deg=BEAM_AZ)
    assert still.n_used == t.size and still.speed_along_m_s == 0.0 and still.displacement_along_m == 0.0
    assert still.altitude_change_m == pytest.approx(0.0, abs=1e-12) and still.seabed_change_m is None
    with pytest.raises(DataError, match=r"^bottom_track_check: no sample has 3 beam echoes and a valid velocity$"):
        bottom_track_check(t, v, np.zeros((t.size, 4)), beam_angle_deg=25.0, beam_azimuths_deg=BEAM_AZ)


def test_dvl_yaw_from_tilt_planted() -> None:
    # the vehicle rocks in roll and pitch over a level bottom; the DVL sits at 30 deg yaw (R_bd = Rz(30 deg))
    from scipy.spatial.transform import Rotation

    from auvnav.types import ImuSamples

    t = np.arange(0.0, 60.0, 0.004)
    roll = np.radians(3.0 * np.sin(2 * np.pi * t / 13.0))
    pitch = np.radians(5.0 + 2.0 * np.sin(2 * np.pi * t / 7.0))
    down_b = np.column_stack([-np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)])
    imu = ImuSamples(t, np.zeros((t.size, 3)), -9.81 * down_b)
    td = t[::31]
    n_d = Rotation.from_euler("z", 30.0, degrees=True).inv().apply(down_b[::31])
    chk = bottom_track_check(
        td, np.zeros((td.size, 3)), _ranges(n_d, np.full(td.size, 1.3)), beam_angle_deg=25.0, beam_azimuths_deg=BEAM_AZ
    )
    ty = dvl_yaw_from_tilt(chk, imu)
    assert ty and ty.yaw_deg == pytest.approx(30.0, abs=0.01) and ty.scale == pytest.approx(1.0, abs=0.01)
    assert ty.r2 > 0.999 and ty.r2_mirrored < 0.9
    level = ImuSamples(t, np.zeros((t.size, 3)), np.tile([0.0, 0.0, -9.81], (t.size, 1)))
    flat = dvl_yaw_from_tilt(chk, level)
    assert not flat and flat.reason == "the accelerometer tilt does not vary"


DVL_HEAD = "time,field.header.seq,field.header.stamp,field.header.frame_id,field.vx,field.vy,field.vz"


def test_water_track_is_not_a_ground_velocity(tmp_path: Path) -> None:
    folder = _folder(tmp_path)
    rows = [f"{T0 + i * 125_000_000},{i},{T0 + i * 125_000_000},dvl,0.1,0.2,0.0" for i in range(6)]
    (folder / "dvl.csv").write_text("\n".join([DVL_HEAD, *rows]) + "\n")
    text = MAP + '[dvl]\nfile = "dvl.csv"\nvel = ["field.vx", "field.vy", "field.vz"]\n'
    (folder / "tiny.toml").write_text(text + 'track = "water"\n')
    bundle, report = read_roscsv(folder, folder / "tiny.toml")
    assert bundle.dvl is None and bundle.meta.dvl is None
    np.testing.assert_allclose(report.extras["dvl_water_track"][:, 1:], np.tile([0.1, 0.2, 0.0, 1.0], (6, 1)))
    assert report.kept["dvl water track (extras only)"] == 6
    assert any("water track" in n and "not imported as the dvl stream" in n for n in report.notes)
    (folder / "tiny.toml").write_text(text + "beam_angle_deg = 25.0\n")
    with pytest.raises(ConfigError, match=r"tiny.toml: dvl: Value error, beam_ranges, beam_angle_deg and "):
        load_map(folder / "tiny.toml")
    (folder / "tiny.toml").write_text(text + "[dvl.mount]\ntime_offset_s = -0.25\n")
    bundle, _ = read_roscsv(folder, folder / "tiny.toml")
    assert bundle.dvl.t[1] == pytest.approx(bundle.imu.t[0] + 0.125 - 0.25, abs=1e-9)  # on the vehicle clock


def test_real_eva_dvl_is_bottom_track_and_moving() -> None:
    bundle, report = read_roscsv(shared_data("eva_auv"), "eva_auv")
    chk = report.settings["dvl_bottom_check"]
    assert chk["n_used"] == 576
    # the velocity lies in the bottom plane fitted through the four beam footprints (|v . n| < 3 % of the speed)
    assert chk["speed_along_m_s"] == pytest.approx(0.345, abs=0.002)
    assert abs(chk["normal_velocity_m_s"]) < 0.03 * chk["speed_along_m_s"]
    assert chk["tilt_deg"] == pytest.approx(8.9, abs=0.1)
    # the altitude grows 0.12 m while the vehicle goes 0.03 m deeper: the seabed below is not the same one
    assert chk["altitude_change_m"] == pytest.approx(0.124, abs=0.005)
    assert chk["depth_change_m"] == pytest.approx(0.028, abs=0.003)
    assert chk["seabed_change_m"] > 0.1
    assert chk["displacement_along_m"] == pytest.approx(24.8, abs=0.1)
    # the DVL's tilt changes are the accelerometer's turned by 45 deg: the map's mounting
    tilt = report.settings["dvl_tilt_yaw"]
    assert tilt["yaw_deg"] == pytest.approx(45.0, abs=0.3) and tilt["scale"] == pytest.approx(1.11, abs=0.02)
    assert bundle.meta.dvl.mount.rotation_rpy_deg == (0.0, 0.0, 45.0)
    # times: the header stamp 1680791200176588497 ns minus the 0.147 s from output message back to bottom echo
    assert bundle.dvl.t[0] == pytest.approx(0.176588497 - 0.147, abs=1e-9)
    assert bundle.meta.dvl.mount.time_offset_s == -0.147
    # the vehicle's controller closed its loop on this velocity: 1-s means of the thrust follow it with no lag
    motors = read_topic_csv(shared_data("eva_auv") / "EVA_VMES_MOTORS.txt")
    t_m = (motors.stamps_ns("field.header.stamp") - 1680791200 * 1_000_000_000) / 1e9
    thrust = np.abs(np.column_stack([motors.numbers(f"field.motor_refs{k}.ref") for k in range(12)])).sum(axis=1)
    edges = np.arange(1.0, 71.0)
    tb = [thrust[(t_m >= e) & (t_m < e + 1)].mean() for e in edges]
    vb = [bundle.dvl.vel_d[(bundle.dvl.t >= e) & (bundle.dvl.t < e + 1), 1].mean() for e in edges]
    assert np.corrcoef(tb, vb)[0, 1] < -0.95
