"""An unknown mission.toml key names the key it is likely a misspelling of, or the section it belongs to."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from auvnav.errors import DataError
from auvnav.io.bundle import read_meta

TINY = Path(__file__).resolve().parents[1] / "examples" / "tiny_bundle"


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    dst = tmp_path / "b"
    shutil.copytree(TINY, dst)
    toml = dst / "mission.toml"
    text = toml.read_text()
    assert old in text
    toml.write_text(text.replace(old, new, 1))
    return dst


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "[imu]\n",
            "[imu]\naccel_scale_pm = 300\n",
            r"imu\.accel_scale_pm: unknown key; did you mean 'accel_scale_ppm'\?",
        ),
        (
            "[dvl]\n",
            "[dvl]\naccel_scale_ppm = 300\n",
            r"dvl\.accel_scale_ppm: unknown key; 'accel_scale_ppm' is a key of \[imu\]",
        ),
        (
            "[dvl.mount]\n",
            "[dvl.mount]\ntime_ofset_s = 0.1\n",
            r"dvl\.mount\.time_ofset_s: unknown key; did you mean 'time_offset_s'\?",
        ),
        ("[imu]\n", "[imuu]\nrate_hz = 1.0\n[imu]\n", r"imuu: unknown key; did you mean 'imu'\?"),
    ],
)
def test_unknown_key_hint(tmp_path: Path, old: str, new: str, expected: str) -> None:
    with pytest.raises(DataError, match=expected + r" \(see docs/mission-format\.md"):
        read_meta(_edited(tmp_path, old, new))


def test_no_hint_for_a_key_like_none(tmp_path: Path) -> None:
    with pytest.raises(DataError) as err:
        read_meta(_edited(tmp_path, "[imu]\n", "[imu]\nzzz_qqq = 1\n"))
    assert str(err.value).endswith("imu.zzz_qqq: unknown key (see docs/mission-format.md for the keys of each section)")
