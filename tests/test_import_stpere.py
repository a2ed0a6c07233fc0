"""St Pere Pescador importer: the real logs (counts and spot values from the files), and bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from auvnav.errors import DataError
from auvnav.io import read_bundle
from auvnav.io.stpere import parse_ddmm, pressure_counts_to_depth, read_log_table, read_stpere
from conftest import shared_data

PREFIX = "_040825_1735"

MTI_ROWS = [
    "1093455407.042 0.506328 -2.5422 -126.276 0.0115654 -0.00641596 0.00508943 -0.427074 -0.0795686 -9.77331 ",
    "1093455407.149 0.537181 -2.56871 -126.325 -0.00123256 -0.00291132 0.000567025 -0.421376 -0.0790028 -9.77091 ",
    "1093455407.243 0.559865 -2.58797 -126.341 0.00358028 -0.0043971 -0.00500456 -0.448674 -0.0932269 -9.75874 ",
]
DVL_ROWS = [
    "1093455407.147 2007 3 16 13 0 56 38.20 -47.00 1.80 1 6.10 -4.90 2.80 1 1.84 1.88 1.86 143.00 142.00 149.00 100 "
    "207.70 -0.50 1.60 14.27 1488.00 12.80 0.50 1.50 0.08 -0.25",
    "1093455407.822 2007 3 16 13 0 57 4.80 51.40 18.30 1 32767 32767 32767 0 0 0 0 152.00 144.00 144.00 100 "
    "207.40 -0.50 1.60 14.27 1480.00 12.80 0.50 1.50 0.07 -0.20",
    "1093455408.465 2007 3 16 13 0 58 -63.00 82.40 8.30 1 -11.10 4.10 2.90 1 1.84 1.88 1.85 134.00 136.00 142.00 100 "
    "207.60 -0.50 1.60 14.27 1472.00 12.80 0.50 1.50 -0.00 -0.17",
]
DGPS_ROWS = [
    "1093455407.9 4212.225 306.2832 1 -2.1 51.8 23.6 24 0.1 0.1",
    "1093455408.9 4212.2250 306.2900 0 -2.1 51.8 25.5 25.9 0.1 0.1",
    "1093455409.9 4212.2200 306.2833 1 -2.1 51.8 25.7 26.1 0 0",
]


def _write(folder: Path, kind: str, rows: list[str], header: bool = True) -> Path:
    lines = ["% ---------------------------------------", "% Time: 17:35:35", "% Data columns: ", ""] if header else []
    body = []
    for r in rows:
        body.extend([r, ""])  # blank lines between rows, as in the PID log
    path = folder / f"{PREFIX}_{kind}.log"
    path.write_bytes(("\r\n".join(lines + body) + "\r\n").encode("latin-1"))
    return path


def _mini(folder: Path) -> Path:
    _write(folder, "MTI", MTI_ROWS)
    _write(folder, "DVL", DVL_ROWS)
    _write(folder, "DGPS", DGPS_ROWS)
    (folder / f"{PREFIX}_SETUP.log").write_text("50 0.1 0.031415926535900")
    (folder / f"{PREFIX}_IS_timestamps.log").write_text("1093455224.578 63224578\n1093455224.646 63224646\n")
    return folder


# --------------------------------------------------------------------------------------------------- closed forms


def test_parse_ddmm_closed_form() -> None:
    np.testing.assert_allclose(parse_ddmm(np.array([4212.225, 306.2832])), [42 + 12.225 / 60, 3 + 6.2832 / 60])
    # St Pere's first fix is the origin written to mission.toml: no float64 noise of 4212.225 - 4200
    assert parse_ddmm(np.array([4212.225, 306.2832])).tolist() == [42.20375, 3.10472]
    assert float(parse_ddmm(-4230.0)) == -42.5
    with pytest.raises(DataError, match="minutes outside"):
        parse_ddmm(4275.0)


def test_pressure_conversion() -> None:
    assert pressure_counts_to_depth(1440.0) == 0.0
    assert pressure_counts_to_depth(1488.0) == pytest.approx(0.00377225 * 48)


# ------------------------------------------------------------------------------------------------ synthetic folder


def test_mini_folder_values(tmp_path: Path) -> None:
    bundle, report = read_stpere(_mini(tmp_path), estimate_dvl_mount=False)  # the values as logged
    t0 = 1093455407.0
    assert bundle.meta.mission.start_unix_s == t0
    np.testing.assert_array_equal(bundle.imu.t, [0.042, 0.149, 0.243])
    np.testing.assert_allclose(bundle.imu.accel_b[0], [-0.427074, -0.0795686, -9.77331])
    np.testing.assert_allclose(bundle.attitude.rpy[1], np.deg2rad([0.537181, -2.56871, -126.325]))
    # DVL: cm/s -> m/s; the 32767 row with bottom status 0 is invalid (NaN, not zero)
    np.testing.assert_allclose(bundle.dvl.vel_d[0], [0.061, -0.049, 0.028])
    assert bundle.dvl.valid.tolist() == [[True] * 3, [False] * 3, [True] * 3]
    assert np.isnan(bundle.dvl.vel_d[1]).all()
    np.testing.assert_allclose(bundle.depth.depth, 0.00377225 * np.array([48.0, 40.0, 32.0]))
    np.testing.assert_allclose(bundle.heading.yaw, np.deg2rad([207.7, 207.4, 207.6]))
    assert bundle.altimeter.valid.tolist() == [True, False, True]
    np.testing.assert_allclose(bundle.altimeter.altitude[0], (1.84 + 1.88 + 1.86) / 3)
    # DGPS: the status-0 fix is dropped; NED from pymap3d about the first fix
    assert len(bundle.reference) == 2
    assert report.dropped["reference"] == {"DGPS status (column 4) is 0: no fix": 1}
    lat0, lon0 = 42 + 12.225 / 60, 3 + 6.2832 / 60
    n, e, d = pymap3d.geodetic2ned(42 + 12.22 / 60, 3 + 6.2833 / 60, 0.0, lat0, lon0, 0.0)
    np.testing.assert_allclose(bundle.reference.pos_n[1], [n, e, d], atol=1e-9)
    assert bundle.reference.pos_n[1, 0] == pytest.approx(-0.005 * 1852.0, rel=0.01)  # 0.005' of latitude south
    assert bundle.meta.mission.origin_lat_deg == pytest.approx(lat0)
    assert report.dropped["dvl"]["bottom status (c14) != 1: all axes invalid"] == 1
    assert report.sonar_spec is not None
    assert (report.sonar_spec.max_range_m, report.sonar_spec.n_bins, report.sonar_spec.step_deg) == (50.0, 500, 1.8)
    np.testing.assert_allclose(report.extras["is_timestamps"][0], [1093455224.578 - t0, 63224.578])
    assert bundle.meta.dvl is not None and bundle.meta.dvl.mount.rotation_rpy_deg == (180.0, 0.0, 0.0)


# ---------------------------------------------------------------------------------------------------- bad input


def test_truncated_line_names_file_and_line(tmp_path: Path) -> None:
    folder = _mini(tmp_path)
    path = _write(folder, "MTI", [*MTI_ROWS, "1093455407.341 0.574292 -2.60256"])
    # header 4 lines, then row/blank pairs: rows are on lines 5, 7, 9, 11
    with pytest.raises(DataError, match=rf"^{path}:11: 3 values, expected 10$"):
        read_stpere(folder)


def test_garbled_value(tmp_path: Path) -> None:
    folder = _mini(tmp_path)
    rows = list(DVL_ROWS)
    rows[2] = rows[2].replace(" 1.84 ", " 1.8#4 ", 1)
    path = _write(folder, "DVL", rows)
    with pytest.raises(DataError, match=rf"^{path}:9: value '1.8#4' is not a number$"):
        read_stpere(folder)


def test_decreasing_time(tmp_path: Path) -> None:
    folder = _mini(tmp_path)
    path = _write(folder, "MTI", [MTI_ROWS[0], MTI_ROWS[2], MTI_ROWS[1]])
    with pytest.raises(DataError, match=rf"^{path}:9: decreasing log time 1093455407.149"):
        read_stpere(folder)


def test_a_time_jump_ahead_is_named_where_it_is(tmp_path: Path) -> None:
    """One line stamped an hour late: the first line not increasing is the next one, and the message said only
    that, sending the user to a line that is right; it now names the line before as later than both sides."""
    folder = _mini(tmp_path)
    rows = list(MTI_ROWS)
    rows[1] = rows[1].replace("1093455407.149", "1093459007.149", 1)
    path = _write(folder, "MTI", rows)
    with pytest.raises(DataError) as exc:
        read_stpere(folder)
    assert str(exc.value) == (
        f"{path}:9: decreasing log time 1093455407.243 (line 7: 1093459007.149); line 7 is later than the lines on "
        "both sides (a time jump ahead?); times must be strictly increasing"
    )
    rows = [*MTI_ROWS, MTI_ROWS[0].replace("407.042", "407.100", 1)]  # a step back behind two lines: no jump
    path = _write(folder, "MTI", rows)
    with pytest.raises(DataError, match=rf"^{path}:11: decreasing log time 1093455407.100 \(line 9: [0-9.]+\); times"):
        read_stpere(folder)


def test_a_first_line_later_than_the_second_is_not_called_later_than_both_sides(tmp_path: Path) -> None:
    """The second line earlier than the first: the first has no line before it, so the message does not say it is
    later than the lines on both sides (it did: the line before the first counted as at minus infinity)."""
    folder = _mini(tmp_path)
    path = _write(folder, "MTI", [MTI_ROWS[1], MTI_ROWS[0], *MTI_ROWS[2:]])
    with pytest.raises(DataError) as exc:
        read_stpere(folder)
    assert str(exc.value) == (
        f"{path}:7: decreasing log time 1093455407.042 (line 5: 1093455407.149); times must be strictly increasing"
    )


def test_a_nan_names_its_column(tmp_path: Path) -> None:
    folder = _mini(tmp_path)
    rows = list(DVL_ROWS)
    rows[1] = rows[1].replace(" 2007 ", " nan ", 1)  # column 2: the DVL clock, which is not even imported
    path = _write(folder, "DVL", rows)
    with pytest.raises(DataError, match=rf"^{path}:7: value 'nan' in column 2 is not finite$"):
        read_stpere(folder)


def test_lenient_mode_drops_and_counts(tmp_path: Path) -> None:
    folder = _mini(tmp_path)
    path = _write(folder, "MTI", [*MTI_ROWS[:2], MTI_ROWS[0], MTI_ROWS[2], "1093455407.5 nan 1 2 3 4 5 6 7 8", "1 2"])
    bundle, report = read_stpere(folder, strict=False)
    assert len(bundle.imu) == 3
    assert report.dropped[path.name] == {
        "wrong number of values": 1,
        "not numeric or not finite": 1,
        "time not increasing": 1,
    }


def test_wrong_unit_rates_are_named(tmp_path: Path) -> None:
    folder = _mini(tmp_path)
    rows = [r.split() for r in MTI_ROWS]
    rows[1][6] = "57.3"  # deg/s written where rad/s is expected
    path = _write(folder, "MTI", [" ".join(r) for r in rows])
    with pytest.raises(DataError, match=rf"^{path}:7: imu.gyro_b: value .* exceeds 35"):
        read_stpere(folder)


def test_wrong_format_and_missing(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no \\*_MTI.log file"):
        read_stpere(tmp_path)
    folder = _mini(tmp_path)
    (folder / f"{PREFIX}_DVL.log").write_bytes(b"\x00\x01BR\x00" * 50)
    with pytest.raises(DataError, match=r"_DVL.log: binary data, expected a whitespace-separated text log$"):
        read_stpere(folder)
    with pytest.raises(DataError, match="not a folder"):
        read_stpere(tmp_path / "nope")


def test_a_missing_optional_log_is_said(tmp_path: Path) -> None:
    """Without its DGPS log a folder imports, but the report says there is no reference (it said nothing, and the
    run then had no metrics); other optional logs absent are listed."""
    folder = _mini(tmp_path)
    _, report = read_stpere(folder)
    assert not any(n.startswith("no *_DGPS.log") for n in report.notes)
    assert f"not in {folder} (optional, not imported): *_PID.log" in report.notes
    (folder / f"{PREFIX}_DGPS.log").unlink()
    (folder / f"{PREFIX}_SETUP.log").unlink()
    bundle, report = read_stpere(folder)
    assert bundle.reference is None
    assert (
        f"no *_DGPS.log in {folder}: the bundle has no reference, so run and eval have nothing to score" in report.notes
    )
    assert f"not in {folder} (optional, not imported): *_PID.log, *_SETUP.log" in report.notes


def test_read_log_table_empty(tmp_path: Path) -> None:
    p = tmp_path / "x_MTI.log"
    p.write_text("% only a header\r\n\r\n")
    with pytest.raises(DataError, match=r"x_MTI.log: 0 data lines, expected at least 1 lines of 10 values$"):
        read_log_table(p, 10)


# ---------------------------------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def real():
    return read_stpere(shared_data("stpere_marina"))


def test_real_counts(real) -> None:
    bundle, report = real
    # counts of data lines in the files (header and blank lines excluded), see shared/data/README.md
    assert len(bundle.imu) == len(bundle.attitude) == 14999
    assert len(bundle.dvl) == 2269
    assert int((~bundle.dvl.valid.all(axis=1)).sum()) == 45  # bottom status 0 rows, all carry the 32767 marker
    assert len(bundle.reference) == 1500
    assert report.extras["pid"].shape == (7500, 13)
    assert report.extras["is_timestamps"].shape == (24383, 2)
    assert report.n_dropped == 45
    assert bundle.meta.mission.start_unix_s == 1093455407.0
    assert bundle.imu.t[-1] == 1500.018  # log time 1093456907.018, kept to the printed precision


def test_real_spot_values_and_conventions(real) -> None:
    bundle, report = real
    # the MTi reads the specific force of a near-level body: z about -9.77 m/s^2
    assert np.median(bundle.imu.accel_b[:, 2]) == pytest.approx(-9.77, abs=0.02)
    # roll/pitch agree with the accelerometer through f_b = R_bn (0, 0, -g): f_x = g sin(pitch), f_y = -g sin(roll)
    f = np.median(bundle.imu.accel_b, axis=0)
    roll, pitch = np.median(bundle.attitude.rpy[:, :2], axis=0)
    assert f[0] == pytest.approx(9.77 * math.sin(pitch), abs=0.05)
    assert f[1] == pytest.approx(-9.77 * math.sin(roll), abs=0.05)
    # gyro z follows the logged yaw rate (same sign, z down)
    yaw_rate = np.gradient(np.unwrap(bundle.attitude.rpy[:, 2]), bundle.attitude.t)
    assert np.corrcoef(yaw_rate, bundle.imu.gyro_b[:, 2])[0, 1] > 0.9
    # DVL in m/s; depth from the documented conversion of c26 (1472..1488 counts in this log)
    assert np.nanmax(np.abs(bundle.dvl.vel_d)) < 1.6
    assert bundle.depth.depth.min() == pytest.approx(0.00377225 * 32)
    assert bundle.depth.depth.max() == pytest.approx(0.00377225 * 48)
    # GPS: first fix is the origin; the track spans about 68 m south and 104 m east
    assert np.abs(bundle.reference.pos_n[0]).max() < 1e-9
    assert bundle.reference.pos_n[:, 0].min() == pytest.approx(-67.6, abs=0.5)
    assert bundle.reference.pos_n[:, 1].max() == pytest.approx(103.5, abs=0.5)
    assert any("circular mean" in n for n in report.notes)


def test_real_dvl_frame_matches_gps(real) -> None:
    """Dead reckoning with the DVL compass and (vx, -vy) follows the GPS: the DVL frame is x fwd, y port."""
    bundle, _ = read_stpere(shared_data("stpere_marina"), estimate_dvl_mount=False)  # DVL compass as heading
    dvl = bundle.dvl
    ok = dvl.valid.all(axis=1)
    t = dvl.t[ok]
    v_b = dvl.vel_d[ok] * np.array([1.0, -1.0, -1.0])  # R_bd = roll 180 deg
    yaw = np.interp(t, bundle.heading.t, np.unwrap(bundle.heading.yaw))
    vn = v_b[:, 0] * np.cos(yaw) - v_b[:, 1] * np.sin(yaw)
    ve = v_b[:, 0] * np.sin(yaw) + v_b[:, 1] * np.cos(yaw)
    dt = np.diff(t, prepend=t[0])
    p = np.column_stack([np.cumsum(vn * dt), np.cumsum(ve * dt)])
    ref = bundle.reference
    g = np.column_stack([np.interp(t, ref.t, ref.pos_n[:, 0]), np.interp(t, ref.t, ref.pos_n[:, 1])])
    k = 450  # about 300 s
    err = (p[k:] - p[:-k]) - (g[k:] - g[:-k])
    gps_motion = np.sqrt(np.mean(np.sum((g[k:] - g[:-k]) ** 2, axis=1)))
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.25 * gps_motion


# ---------------------------------------------------------------------------------------------------------- CLI


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_cli_round_trip(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    src = _mini(tmp_path / "src")
    out = tmp_path / "bundle"
    r = _cli("import", "stpere", str(src), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    bundle, _ = read_stpere(src)
    back = read_bundle(out)
    np.testing.assert_array_equal(back.imu.t, bundle.imu.t)
    np.testing.assert_array_equal(back.imu.gyro_b, bundle.imu.gyro_b)
    np.testing.assert_array_equal(back.dvl.valid, bundle.dvl.valid)
    np.testing.assert_array_equal(back.reference.pos_n, bundle.reference.pos_n)
    assert back.meta.mission.start_unix_s == 1093455407.0
    side = (out / "extras" / "is_timestamps.csv").read_text().splitlines()
    assert side[0] == "t_s,sensor_time_s_since_midnight" and len(side) == 3
    assert json.loads((out / "extras" / "import_report.json").read_text())["kept"]["dvl"] == 3


def test_cli_bad_input_one_line_exit_2(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    folder = _mini(tmp_path / "src")
    path = _write(folder, "MTI", [*MTI_ROWS, "1093455407.341 0.574292"])
    out = tmp_path / "bundle"
    r = _cli("import", "stpere", str(folder), "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.strip() == f"auvnav: error: {path}:11: 2 values, expected 10"
    assert not out.exists()


def test_fast_and_line_by_line_paths_agree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import auvnav.io.stpere as sp

    folder = _mini(tmp_path)
    files = [folder / f"{PREFIX}_{k}.log" for k in ("MTI", "DVL", "DGPS")]
    try:
        files.append(shared_data("stpere_marina") / f"{PREFIX}_MTI.log")
    except pytest.skip.Exception:
        pass
    fast = [read_log_table(f, 10 if "DVL" not in f.name else 32) for f in files]
    monkeypatch.setattr(sp, "_fast_table", lambda text, ncols: None)
    slow = [read_log_table(f, 10 if "DVL" not in f.name else 32) for f in files]
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a.data, b.data)
        np.testing.assert_array_equal(a.lines, b.lines)


def test_estimated_dvl_mount(tmp_path: Path) -> None:
    bundle, report = read_stpere(_mini(tmp_path), estimate_dvl_mount=True)
    # DVL heading 207.7 deg at t = 0.147 s; MTi yaw there, interpolated, -126.3245 deg: offset -25.98 deg
    assert bundle.meta.dvl.mount.rotation_rpy_deg == pytest.approx((180.0, 0.0, -25.98), abs=0.01)
    assert any("applied: [dvl.mount] yaw -26.0 deg" in n for n in report.notes)
    # the compass is re-expressed as the yaw of b (the MTi frame): at t = 0.147 s it equals the MTi yaw
    assert math.degrees(bundle.heading.yaw[0]) == pytest.approx(-126.3245 + 360.0, abs=0.01)


def test_real_estimated_dvl_mount(real) -> None:
    bundle, report = real  # the default: the logs do not state the mounting, so it is estimated
    assert bundle.meta.dvl.mount.rotation_rpy_deg[2] == pytest.approx(-25.4, abs=0.1)
    dm = report.settings["dvl_mount_yaw"]
    assert dm["applied"] and dm["yaw_deg"] == pytest.approx(-25.4, abs=0.1)
    # its uncertainty from 60-s block means: below the 4.2 deg spread of single samples, above a white-noise
    # standard error spread / sqrt(n) (the differences wander slowly)
    assert 4.2 / math.sqrt(dm["n"]) < dm["sigma_deg"] < 2.0 and dm["spread_deg"] == pytest.approx(4.22, abs=0.05)
    plain, _ = read_stpere(shared_data("stpere_marina"), estimate_dvl_mount=False)
    assert plain.meta.dvl.mount.rotation_rpy_deg == (180.0, 0.0, 0.0)
    assert len(plain.heading) == len(plain.dvl)  # the DVL compass, at the DVL times


def test_real_heading_choice_declares_measured_noise(real) -> None:
    """Both headings are compared with the MTi gyro; the one used is declared with its measured noise, the other
    kept in the extras, and the report says why."""
    bundle, report = real
    hc = report.settings["heading_choice"]
    assert hc["chosen"] == "mti" and "inconclusive" in hc["decided_by"]
    assert len(bundle.heading) == len(bundle.attitude)
    np.testing.assert_allclose(np.angle(np.exp(1j * (bundle.heading.yaw - bundle.attitude.rpy[:, 2]))), 0.0, atol=1e-12)
    assert bundle.meta.heading.sigma_deg == pytest.approx(hc["mti"]["sigma_deg"])
    assert 0.5 <= bundle.meta.heading.sigma_deg < 5.0
    assert report.extras["heading_other"].shape == (len(bundle.dvl), 2)
    # the other heading is the DVL compass re-expressed in b: its mean difference to the MTi yaw is ~0
    other = report.extras["heading_other"]
    yaw_at = np.interp(other[:, 0], bundle.attitude.t, np.unwrap(bundle.attitude.rpy[:, 2]))
    assert abs(math.degrees(np.angle(np.mean(np.exp(1j * (other[:, 1] - yaw_at)))))) < 0.1


def test_file_names_case_insensitive(tmp_path: Path) -> None:
    """Copies of the data set name the AHRS log ``_MTi.log`` and others ``_MTI.log``: both are found."""
    folder = _mini(tmp_path)
    (folder / f"{PREFIX}_MTI.log").rename(folder / f"{PREFIX}_MTi.log")
    (folder / f"{PREFIX}_DVL.log").rename(folder / f"{PREFIX}_dvl.LOG")
    bundle, report = read_stpere(folder)
    np.testing.assert_array_equal(bundle.imu.t, [0.042, 0.149, 0.243])
    assert len(bundle.dvl) == 3 and report.files["mti"].endswith("_MTi.log")
    (folder / f"{PREFIX}_mti.log").write_bytes((folder / f"{PREFIX}_MTi.log").read_bytes())
    with pytest.raises(DataError, match=r"2 files end in '_MTI.log'"):
        read_stpere(folder)
