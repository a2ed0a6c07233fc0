"""Strict mission values: NaN/inf refused in every number, implausible magnitudes warned about by name, BOM read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from auvnav.cli import main
from auvnav.errors import DataError
from auvnav.io import read_bundle, read_meta
from auvnav.types import MissionMeta


@pytest.fixture
def bundle(example_bundle_copy: Path) -> Path:
    return example_bundle_copy


def _edit(bundle: Path, old: str, new: str) -> None:
    p = bundle / "mission.toml"
    text = p.read_text()
    assert old in text, old
    p.write_text(text.replace(old, new))


# (replace in mission.toml, by, the dotted key the error must name)
NON_FINITE = {
    "lever-arm": ("lever_arm_m = [0.3, 0.0, 0.2]", "lever_arm_m = [0.3, nan, 0.2]", "dvl.mount.lever_arm_m.1"),
    "rotation": ("rotation_rpy_deg = [0.0, 0.0, 45.0]", "rotation_rpy_deg = [inf, 0.0, 45.0]", "rotation_rpy_deg.0"),
    "time-offset": ("time_offset_s = 0.05", "time_offset_s = -inf", "dvl.mount.time_offset_s"),
    "rate": ("[imu]\nrate_hz = 10.0", "[imu]\nrate_hz = nan", "imu.rate_hz"),
    "noise": ("gyro_arw_deg_sqrt_h = 0.15", "gyro_arw_deg_sqrt_h = inf", "imu.gyro_arw_deg_sqrt_h"),
    "origin": ('name = "tiny"', 'name = "tiny"\norigin_lat_deg = nan\norigin_lon_deg = 3.0', "origin_lat_deg"),
    "origin-alt": ('name = "tiny"', 'name = "tiny"\norigin_alt_m = inf', "mission.origin_alt_m"),
    "start-time": ('name = "tiny"', 'name = "tiny"\nstart_unix_s = nan', "mission.start_unix_s"),
}


@pytest.mark.parametrize("case", list(NON_FINITE))
def test_non_finite_values_are_refused_naming_the_key(bundle, case, capsys):
    old, new, key = NON_FINITE[case]
    _edit(bundle, old, new)
    with pytest.raises(DataError, match="finite") as err:
        read_meta(bundle)
    assert key in str(err.value) and "mission.toml" in str(err.value) and "\n" not in str(err.value)
    assert main(["validate", str(bundle)]) == 2
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and key in e


def test_models_refuse_non_finite_values_built_in_code():
    with pytest.raises(ValueError, match="finite"):
        MissionMeta.model_validate({"mission": {"start_unix_s": float("inf")}})


WARNINGS = {
    "lever-arm-in-mm": ("lever_arm_m = [0.3, 0.0, 0.2]", "lever_arm_m = [300.0, 0.0, 200.0]", "dvl.mount.lever_arm_m"),
    "rotation-in-radians": (
        "rotation_rpy_deg = [0.0, 0.0, 45.0]",
        "rotation_rpy_deg = [0.0, 0.0, 0.7853982]",
        "dvl.mount.rotation_rpy_deg: [0.0, 0.0, 0.7853982] look like radians",
    ),
    "rotation-beyond-a-turn": (
        "rotation_rpy_deg = [0.0, 0.0, 45.0]",
        "rotation_rpy_deg = [0.0, 0.0, 720.0]",
        "beyond one turn",
    ),
    "offset-in-ms": ("time_offset_s = 0.05", "time_offset_s = 50000.0", "dvl.mount.time_offset_s"),
    "rate-in-mhz": ("[imu]\nrate_hz = 10.0", "[imu]\nrate_hz = 1e6", "imu.rate_hz"),
    "start-in-ms": ('name = "tiny"', 'name = "tiny"\nstart_unix_s = 1.7e12', "(milliseconds?)"),
    "null-island": ('name = "tiny"', 'name = "tiny"\norigin_lat_deg = 0.0\norigin_lon_deg = 0.0', "Gulf of Guinea"),
}


@pytest.mark.parametrize("case", list(WARNINGS))
def test_implausible_mission_values_are_warned_about_by_name(bundle, case, capsys):
    old, new, expected = WARNINGS[case]
    _edit(bundle, old, new)
    warnings = read_bundle(bundle).plausibility_warnings()
    assert len(warnings) == 1 and expected in warnings[0], warnings
    if case == "offset-in-ms":  # validate's clock check then fails: the DVL no longer overlaps the other streams
        return
    assert main(["validate", str(bundle)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("warning: ") and expected in err


def _rewrite_column(path: Path, col: int, values) -> None:
    lines = path.read_text().splitlines()
    for i, v in enumerate(values, start=1):
        cells = lines[i].split(",")
        cells[col] = repr(float(v))
        lines[i] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def test_implausible_stream_magnitudes_are_warned_about(bundle):
    assert read_bundle(bundle).plausibility_warnings() == []
    n_imu = len((bundle / "imu.csv").read_text().splitlines()) - 1
    _rewrite_column(bundle / "imu.csv", 3, np.full(n_imu, 20.0))  # gyro z: 20 rad/s
    n_dvl = len((bundle / "dvl.csv").read_text().splitlines()) - 1
    _rewrite_column(bundle / "dvl.csv", 1, np.full(n_dvl, 8.0))  # 8 m/s: a torpedo, not an AUV
    w = read_bundle(bundle).plausibility_warnings()
    assert any(s.startswith("imu gyro:") and "20 rad/s" in s for s in w), w
    assert any(s.startswith("dvl velocity:") and "8.01 m/s" in s for s in w), w


def test_a_500_m_depth_in_a_2_m_pool_log_is_warned_about(tmp_path):
    from auvnav.io import write_bundle
    from auvnav.types import DepthSamples, DepthSpec, MissionBundle

    t = np.arange(0.0, 60.0, 0.1)
    d = 2.0 + 0.01 * np.sin(t)
    d[300] = 500.0
    b = read_bundle(
        write_bundle(MissionBundle(MissionMeta(depth=DepthSpec()), depth=DepthSamples(t, d)), tmp_path / "p")
    )
    w = b.plausibility_warnings()
    assert any("sample 300 (line 302 of the file) is 500 m" in s for s in w), w
    d[300] = 2.0
    b = MissionBundle(MissionMeta(depth=DepthSpec()), depth=DepthSamples(t, d))
    assert b.plausibility_warnings() == []


def test_simulated_missions_raise_no_warning():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=10.0)
    assert simulate(cfg, seed=3).bundle.plausibility_warnings() == []


def test_a_utf8_byte_order_mark_is_accepted(bundle):
    p = bundle / "mission.toml"
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    assert read_meta(bundle).mission.name == "tiny"
    assert main(["validate", str(bundle)]) == 0
