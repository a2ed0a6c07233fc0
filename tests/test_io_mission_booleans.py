"""A TOML boolean where mission.toml wants a number is refused, naming the key (pydantic alone reads true as 1)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from auvnav.errors import DataError
from auvnav.io.bundle import read_meta

TINY = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"


def _with_imu_lines(tmp_path: Path, lines: str) -> Path:
    dst = tmp_path / "b"
    shutil.copytree(TINY, dst)
    toml = dst / "mission.toml"
    text = toml.read_text()
    assert "[imu]\n" in text
    toml.write_text(text.replace("[imu]\n", "[imu]\n" + lines + "\n", 1))
    return dst


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("accel_scale_ppm = true", "imu.accel_scale_ppm"),
        ("accel_scale_ppm = false", "imu.accel_scale_ppm"),
        ("gyro_scale_ppm = true", "imu.gyro_scale_ppm"),
        ("mount = { time_offset_s = true }", "imu.mount.time_offset_s"),
        ("mount = { lever_arm_m = [0.0, true, 0.0] }", r"imu.mount.lever_arm_m\[1\]"),
    ],
)
def test_boolean_for_a_number_is_refused_with_its_key(tmp_path: Path, line: str, key: str) -> None:
    with pytest.raises(
        DataError, match=rf"mission\.toml: {key}: expected a number, got (true|false) \(a TOML boolean\)"
    ):
        read_meta(_with_imu_lines(tmp_path, line))


def test_numbers_still_read(tmp_path: Path) -> None:
    meta = read_meta(_with_imu_lines(tmp_path, "accel_scale_ppm = 300\ngyro_scale_ppm = 0"))
    assert meta.imu is not None
    assert meta.imu.accel_scale_ppm == 300.0
    assert meta.imu.gyro_scale_ppm == 0.0
    with pytest.raises(DataError, match=r"imu\.accel_scale_ppm: Input should be greater than or equal to 0, got -5"):
        read_meta(_with_imu_lines(tmp_path / "n", "accel_scale_ppm = -5"))
