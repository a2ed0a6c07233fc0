"""Every bad input of issue 2 gives one DataError line naming file and line/field, and the CLI exits 2."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from auvnav.cli import main
from auvnav.errors import DataError
from auvnav.io import read_bundle, write_bundle
from test_foundation_bundle import EXAMPLE, make_bundle


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bundle(make_bundle(7, n=12), tmp_path_factory.mktemp("good") / "b")


def _lines(f: Callable[[list[str]], list[str]]) -> Callable[[Path], None]:
    def edit(p: Path) -> None:
        p.write_text("\n".join(f(p.read_text().splitlines())) + "\n")

    return edit


def _set_field(line: int, col: int, value: str) -> Callable[[list[str]], list[str]]:
    def f(lines: list[str]) -> list[str]:
        parts = lines[line - 1].split(",")
        parts[col] = value
        lines[line - 1] = ",".join(parts)
        return lines

    return f


def _sonar(**change: np.ndarray | None) -> Callable[[Path], None]:
    def edit(p: Path) -> None:
        with np.load(p) as z:
            arrays = {k: z[k] for k in z.files}
        for k, v in change.items():
            if v is None:
                arrays.pop(k)
            else:
                arrays[k] = v(arrays) if callable(v) else v
        with open(p, "wb") as f:
            np.savez(f, **arrays)

    return edit


def _toml(old: str, new: str) -> Callable[[Path], None]:
    def edit(p: Path) -> None:
        text = p.read_text()
        assert old in text
        p.write_text(text.replace(old, new, 1))

    return edit


# (case id, file to corrupt, how, expected message after the bundle path)
CASES = [
    ("empty file", "imu.csv", lambda p: p.write_text(""), r"imu\.csv: empty file; expected a header line 't_s,gyro_x"),
    ("header only", "imu.csv", _lines(lambda ls: ls[:1]), r"imu\.csv: header only, no data rows"),
    (
        "truncated line",
        "imu.csv",
        _lines(lambda ls: ls[:4] + [ls[4][:8]] + ls[5:]),
        r"imu\.csv:5: truncated line: expected 7 comma-separated values \(t_s,gyro_x_rad_s,.*\), got 1",
    ),
    (
        "truncated last line (no newline)",
        "depth.csv",
        lambda p: p.write_text(p.read_text().rstrip("\n").rsplit(",", 1)[0]),
        r"depth\.csv:13: truncated line: expected 2 comma-separated values",
    ),
    (
        "wrong column count",
        "dvl.csv",
        _lines(lambda ls: ls[:2] + [ls[2] + ",1"] + ls[3:]),
        r"dvl\.csv:3: too many values: expected 7 comma-separated values .*, got 8",
    ),
    (
        "text in a number",
        "imu.csv",
        _lines(_set_field(3, 2, "abc")),
        r"imu\.csv:3: column 'gyro_y_rad_s': expected a number, got 'abc'",
    ),
    (
        "NaN",
        "imu.csv",
        _lines(_set_field(6, 4, "nan")),
        r"imu\.csv:6: column 'accel_x_m_s2': expected a finite number, got nan",
    ),
    (
        "inf",
        "depth.csv",
        _lines(_set_field(2, 1, "inf")),
        r"depth\.csv:2: column 'depth_m': expected a finite number, got inf",
    ),
    (
        "inf where nan is allowed",
        "attitude.csv",
        _lines(_set_field(4, 3, "-inf")),
        r"attitude\.csv:4: column 'yaw_rad': expected a finite number or nan, got -inf",
    ),
    (
        "duplicate timestamps",
        "heading.csv",
        _lines(lambda ls: ls[:4] + [ls[3]] + ls[5:]),
        r"heading\.csv:5: heading\.t: duplicate timestamp at sample 3",
    ),
    (
        "decreasing timestamps",
        "depth.csv",
        _lines(_set_field(7, 0, "12.5")),
        r"depth\.csv:7: depth\.t: decreasing timestamp at sample 5: 12\.5 s follows 1700000000\.\d+ s; times",
    ),
    (
        "a time jump ahead",  # the first sample not increasing is the one after the jump: the message says so
        "depth.csv",
        _lines(_set_field(5, 0, "1700000099.5")),
        r"depth\.csv:6: depth\.t: decreasing timestamp at sample 4: 1700000000\.\d+ s follows 1700000099\.5 s; the "
        r"sample before is later than both its neighbours \(a time jump ahead there\?\)",
    ),
    (
        "file named in mission.toml but missing",
        "altimeter.csv",
        lambda p: p.unlink(),
        r"altimeter\.csv: file not found; mission\.toml has a \[altimeter\] section naming it",
    ),
    (
        "unknown key in mission.toml",
        "mission.toml",
        _toml("rate_hz = 200.0", "rate_hz = 200.0\ngyro_arw = 0.1"),
        r"mission\.toml: imu\.gyro_arw: unknown key",
    ),
    (
        "unknown section in mission.toml",
        "mission.toml",
        _toml("[imu]", "[gps]\nrate_hz = 1.0\n\n[imu]"),
        r"mission\.toml: gps: unknown key",
    ),
    (
        "out-of-range value in mission.toml",
        "mission.toml",
        _toml("rate_hz = 200.0", "rate_hz = -2.0"),
        r"mission\.toml: imu\.rate_hz: Input should be greater than 0, got -2\.0",
    ),
    ("invalid TOML", "mission.toml", _toml("[imu]", "[imu"), r"mission\.toml: invalid TOML \("),
    ("mission.toml missing", "mission.toml", lambda p: p.unlink(), r"mission\.toml: not found"),
    (
        "sonar bins shape disagrees with times",
        "sonar.npz",
        _sonar(bins=lambda a: a["bins"][:-1]),
        r"sonar\.npz: array 'bins' has shape \(11, 24\) but 't' has 12 ping times; expected \(12, B\)",
    ),
    (
        "sonar angle shape disagrees with times",
        "sonar.npz",
        _sonar(angle=lambda a: a["angle"][:5]),
        r"sonar\.npz: array 'angle' has shape \(5,\) but 't' has 12 ping times",
    ),
    ("sonar array missing", "sonar.npz", _sonar(angle=None), r"sonar\.npz: array 'angle' is missing"),
    (
        "sonar NaN intensity",
        "sonar.npz",
        _sonar(bins=lambda a: np.where(np.arange(24) == 3, np.nan, a["bins"].astype(np.float32))),
        r"sonar\.npz: ping 0: sonar\.bins: NaN or infinite value at sample 0",
    ),
    ("sonar not a zip", "sonar.npz", lambda p: p.write_bytes(b"PK\x03\x04garbage"), r"sonar\.npz: not a readable"),
    (
        "unknown column",
        "depth.csv",
        _lines(lambda ls: ["t_s,depth_ft"] + ls[1:]),
        r"depth\.csv:1: unknown column 'depth_ft'; expected the header 't_s,depth_m'",
    ),
    (
        "missing column",
        "imu.csv",
        _lines(lambda ls: [",".join(x.split(",")[:-1]) for x in ls]),
        r"imu\.csv:1: missing column 'accel_z_m_s2'",
    ),
    (
        "blank line inside",
        "depth.csv",
        _lines(lambda ls: ls[:3] + [""] + ls[3:]),
        r"depth\.csv:4: blank line; expected 2 comma-separated values",
    ),
    (
        "DVL valid velocity is nan",
        "dvl.csv",
        _lines(lambda ls: ls[:1] + [",".join(ls[1].split(",")[:1] + ["nan"] * 3 + ["1"] * 3)] + ls[2:]),
        r"dvl\.csv:2: column 'vel_x_m_s': nan but valid_x is 1",
    ),
    (
        "DVL validity not 0/1",
        "dvl.csv",
        _lines(_set_field(3, 5, "0.5")),
        r"dvl\.csv:3: column 'valid_y': expected 0 or 1, got 0\.5",
    ),
    (
        "heading in degrees",
        "heading.csv",
        _lines(_set_field(2, 1, "200")),
        r"heading\.csv:2: heading\.yaw: value 200\.0 at sample 0 exceeds 6\.28.*degrees",
    ),
    (
        "DVL in cm/s",
        "dvl.csv",
        _lines(lambda ls: ls[:1] + [",".join(ls[1].split(",")[:1] + ["35.0"] * 3 + ["1"] * 3)] + ls[2:]),
        r"dvl\.csv:2: dvl\.vel_d: value .* at sample 0 exceeds 15: velocity must be in m/s",
    ),
    (
        "camera image missing",
        "camera/frame_000001.png",
        lambda p: p.unlink(),
        r"camera\.csv:3: column 'file': image 'frame_000001\.png' not found",
    ),
    (
        "not UTF-8",
        "depth.csv",
        lambda p: p.write_bytes(p.read_bytes().replace(b"\n", b"\n\xff", 3)),
        r"depth\.csv:2: not UTF-8 text \(byte 0xff\)",
    ),
]


@pytest.mark.parametrize(("name", "fname", "edit", "expected"), CASES, ids=[c[0] for c in CASES])
def test_bad_input(
    good: Path, tmp_path: Path, name: str, fname: str, edit: Callable[[Path], None], expected: str, capsys
) -> None:
    b = write_bundle(read_bundle(good), tmp_path / "b")
    edit(b / fname)
    with pytest.raises(DataError) as info:
        read_bundle(b)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(b)), msg  # names the file by its path
    assert __import__("re").search(expected, msg), msg
    # the CLI turns it into that one line and exit code 2, writing nothing
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(["validate", str(b)]) == 2
    err = capsys.readouterr().err
    assert err == f"auvnav: error: {msg}\n"
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLUMNS="120")
    return subprocess.run(
        [str(Path(sys.executable).parent / "auvnav"), *args], capture_output=True, text=True, timeout=120, env=env
    )


def test_cli_subprocess_exit_codes(good: Path, tmp_path: Path) -> None:
    ok = _cli("validate", str(good))
    assert ok.returncode == 0, ok.stderr
    for stream in ("imu", "dvl", "sonar", "camera", "truth", "reference"):
        assert stream in ok.stdout
    b = write_bundle(read_bundle(good), tmp_path / "b")
    (b / "imu.csv").write_text("t_s,gyro_x_rad_s\n")
    bad = _cli("validate", str(b))
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0
    assert bad.stderr.startswith(f"auvnav: error: {b / 'imu.csv'}:1: missing column 'gyro_y_rad_s'")


def test_cli_missing_bundle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err == f"auvnav: error: {tmp_path / 'nope'}: bundle folder not found\n"
    (tmp_path / "file").write_text("x")
    assert main(["validate", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_validate_catches_streams_on_different_clocks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from auvnav.types import DepthSamples, DepthSpec, HeadingSamples, HeadingSpec, MissionBundle, MissionMeta

    meta = MissionMeta(depth=DepthSpec(), heading=HeadingSpec())
    b = MissionBundle(
        meta, depth=DepthSamples([0.0, 1.0], [1.0, 1.0]), heading=HeadingSamples([1.7e9, 1.7e9 + 1], [0.0, 0.0])
    )
    out = write_bundle(b, tmp_path / "b")
    read_bundle(out)  # each stream is fine on its own
    assert main(["validate", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"auvnav: error: {out}: stream 'depth' spans 0 .. 1 s but the other streams span 1.7e+09")
    assert "set [depth.mount] time_offset_s" in err
    assert main(["validate", str(EXAMPLE)]) == 0


def test_unsafe_file_name_in_mission_toml(good: Path, tmp_path: Path) -> None:
    b = write_bundle(read_bundle(good), tmp_path / "b")
    text = (b / "mission.toml").read_text().replace("[depth]\n", '[depth]\nfile = "../outside.csv"\n', 1)
    (b / "mission.toml").write_text(text)
    with pytest.raises(DataError, match=r"mission\.toml: depth\.file: file name '\.\./outside\.csv' must be a plain"):
        read_bundle(b)
    assert str(pytest.raises(DataError, read_bundle, b).value).startswith(str(b / "mission.toml"))
