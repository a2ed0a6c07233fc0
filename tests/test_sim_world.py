"""Scenario worlds: geometry of the pool and the survey, the saved map, configuration checks."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from auvnav.errors import ConfigError
from auvnav.sim import PoolConfig, SurveyConfig, make_pool, make_sim_config, make_survey, simulate


def test_pool_geometry_and_objects():
    w = make_pool(PoolConfig(texture_res_m=0.05), np.random.default_rng(1))
    assert w.extent == (0.0, 50.0, 0.0, 20.0) and w.walls and w.flat_floor_down == 3.5
    kinds = sorted(o["kind"] for o in w.objects)
    assert kinds == ["box", "box", "box", "cylinder", "cylinder", "pipe"]
    # objects raise the floor where they lie, the bare floor stays flat
    for ob in w.objects:
        n, e, _ = ob["center_n"]
        assert w.floor_at(n, e) < 3.5 - 0.1
        assert w.floor_at(n, e, bare=True) == pytest.approx(3.5)
    assert w.texture.shape == (1001, 401, 3) and w.texture.dtype == np.uint8


def test_survey_relief_and_targets():
    cfg = SurveyConfig(size_m=60.0, texture_res_m=0.1, n_rocks=10, n_targets=2)
    w = make_survey(cfg, np.random.default_rng(2))
    assert not w.walls and w.flat_floor_down is None
    relief = w.bare_down - cfg.depth_m
    assert 0.5 < relief.std() < 1.2  # 0.8 m one-sigma relief plus ripples
    assert (w.bare_down - w.floor_down).max() > 0.5  # rocks and targets stand on the floor


def test_world_save_writes_npz_and_png(tmp_path):
    w = make_pool(PoolConfig(texture_res_m=0.05), np.random.default_rng(1))
    p = w.save(tmp_path / "world.npz")
    with np.load(p) as z:
        meta = json.loads(str(z["meta"]))
        np.testing.assert_array_equal(z["floor_down"], w.floor_down)
    assert meta["name"] == "pool" and meta["extent"] == [0.0, 50.0, 0.0, 20.0] and len(meta["objects"]) == 6
    img = cv2.imread(str(tmp_path / "world.png"))
    assert img.shape == (500, 200, 3)
    assert not list(tmp_path.glob(".*tmp"))


def test_survey_mission_follows_the_terrain():
    cfg = make_sim_config(
        {
            "scenario": "survey",
            "survey": {"size_m": 80.0, "texture_res_m": 0.1, "n_rocks": 5},
            "trajectory": {"altitude_m": 3.0},
            "camera": {"enabled": False},
            "sonar": {"enabled": False},
        },
        duration_s=120.0,
    )
    res = simulate(cfg, seed=0)
    alt = res.bundle.altimeter.altitude
    assert np.nanmedian(alt) == pytest.approx(3.0, abs=0.6)
    assert np.nanmin(alt) > 1.0


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"scenario": "survey", "trajectory": {"altitude_m": 19.0}}, "sim.trajectory.altitude_m: 19.0 m is too high"),
        ({"pool": {"width_m": 8.0}}, "sim.trajectory.turn_radius_m: 2.5 m with margin 4.0 m does not fit"),
        ({"trajectory": {"turn_speed_m_s": 1.2}}, "sim.trajectory.turn_speed_m_s: 1.2 m/s exceeds the cruise speed"),
        ({"sonar": {"step_deg": 40.0, "sector_deg": 30.0}}, "sim.sonar.step_deg: 40.0 deg exceeds the sector"),
        ({"duration_s": 0.0}, "sim.duration_s: Input should be greater than 0"),
    ],
)
def test_more_config_errors(data, message):
    with pytest.raises(ConfigError) as exc:
        make_sim_config(data)
    assert str(exc.value).startswith(message)
