"""mission.toml's accelerometer scale-factor figure (``[imu] accel_scale_ppm``): absent unless declared, read and
written back, refused with one line naming the file and key when bad, and declared by the simulator as drawn."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.io import read_bundle, read_meta, write_bundle
from auvnav.types import ImuSpec


@pytest.fixture
def bundle(example_bundle_copy: Path) -> Path:
    return example_bundle_copy


def _set_imu_key(bundle: Path, line: str) -> None:
    p = bundle / "mission.toml"
    text = p.read_text()
    assert "[imu]\nrate_hz = 10.0" in text
    p.write_text(text.replace("[imu]\nrate_hz = 10.0", f"[imu]\nrate_hz = 10.0\n{line}"))


def test_absent_means_not_declared_and_stays_absent_when_written(bundle, tmp_path):
    b = read_bundle(bundle)
    assert b.meta.imu.accel_scale_ppm is None and ImuSpec().accel_scale_ppm is None
    out = write_bundle(b, tmp_path / "out")
    text = (out / "mission.toml").read_text()
    assert "accel_scale_ppm" not in text  # a log that declares nothing is written back declaring nothing
    assert read_meta(out).imu.accel_scale_ppm is None


@pytest.mark.parametrize("value", [0.0, 300.0, 1234.5])
def test_declared_figure_round_trips(bundle, tmp_path, value):
    _set_imu_key(bundle, f"accel_scale_ppm = {value}")
    b = read_bundle(bundle)
    assert b.meta.imu.accel_scale_ppm == value
    out = write_bundle(b, tmp_path / "out")
    raw = tomllib.loads((out / "mission.toml").read_text())
    assert raw["imu"]["accel_scale_ppm"] == value  # written into the IMU block
    assert read_meta(out).imu == b.meta.imu


@pytest.mark.parametrize(
    ("line", "expect"),
    [
        ("accel_scale_ppm = -5.0", "greater than or equal to 0"),
        ('accel_scale_ppm = "300 ppm"', "valid number"),
        ("accel_scale_ppm = nan", "finite"),
        ("accel_scale_ppm = inf", "finite"),
    ],
)
def test_bad_value_is_one_line_naming_file_field_and_expectation(bundle, line, expect):
    _set_imu_key(bundle, line)
    with pytest.raises(DataError) as err:
        read_meta(bundle)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(bundle / "mission.toml") in msg and "imu.accel_scale_ppm" in msg and expect in msg


def test_simulator_declares_the_figure_it_draws_with(tmp_path):
    from auvnav.sim import make_sim_config, simulate
    from auvnav.sim.config import IMU_GRADES

    for grade in ("tactical", "mems"):
        cfg = make_sim_config({"imu": {"grade": grade}, "camera": {"enabled": False}, "sonar": {"enabled": False}},
                              duration_s=5.0)  # fmt: skip
        sim = simulate(cfg, seed=3)
        assert sim.bundle.meta.imu.accel_scale_ppm == IMU_GRADES[grade]["accel_scale_ppm"]
        # the drawn scale is that figure times the seed's standard normals (non-zero, of its size)
        s = sim.imu_errors.accel_scale * 1e6 / IMU_GRADES[grade]["accel_scale_ppm"]
        assert np.all(np.abs(s) > 0) and np.all(np.abs(s) < 6)
    out = write_bundle(sim.bundle, tmp_path / "sim")
    assert read_meta(out).imu.accel_scale_ppm == IMU_GRADES["mems"]["accel_scale_ppm"]
    explicit = make_sim_config({"imu": {"accel_scale_ppm": 55.0}, "camera": {"enabled": False},
                                "sonar": {"enabled": False}}, duration_s=5.0)  # fmt: skip
    assert simulate(explicit, seed=3).bundle.meta.imu.accel_scale_ppm == 55.0
    quiet = make_sim_config({"imu": {"noiseless": True}, "camera": {"enabled": False}, "sonar": {"enabled": False}},
                            duration_s=5.0)  # fmt: skip
    assert simulate(quiet, seed=3).bundle.meta.imu.accel_scale_ppm == 0.0  # exact samples: declared calibrated
