"""Imaging sonar model: wall echo in the right bin, ping schedule, sweep geometry, noise terms, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.geometry import rotation_from_rpy
from auvnav.sim import (
    PoolConfig,
    SonarSimConfig,
    head_angles,
    make_pool,
    make_sim_config,
    ping_times,
    render_pings,
    simulate,
)


@pytest.fixture(scope="module")
def empty_pool():
    return make_pool(PoolConfig(n_boxes=0, n_cylinders=0, pipe=False, texture_res_m=0.1), np.random.default_rng(0))


@pytest.mark.parametrize(
    ("yaw_deg", "pos", "wall_range"),
    [(90.0, (25.0, 10.0, 1.75), 10.0), (0.0, (35.0, 7.0, 1.5), 15.0), (180.0, (12.3, 5.0, 2.0), 12.3)],
)
def test_ping_at_a_wall_peaks_in_the_right_bin(empty_pool, yaw_deg, pos, wall_range):
    cfg = SonarSimConfig(tilt_deg=0.0, noiseless=True)
    R_ns = rotation_from_rpy([[0.0, 0.0, yaw_deg * math.pi / 180]])
    bins = render_pings(empty_pool, np.array([pos]), R_ns, np.zeros(1), cfg)
    bin_size = cfg.max_range_m / cfg.n_bins
    assert int(np.argmax(bins[0])) == int(wall_range / bin_size)
    # beyond the wall there is nothing (not even floor echoes)
    assert bins[0, int(wall_range * 1.1 / bin_size) :].max() == 0.0


def test_head_angle_rotates_the_beam(empty_pool):
    # the head looks 90 deg to starboard of a north-facing vehicle: the east wall at 8 m
    cfg = SonarSimConfig(tilt_deg=0.0, noiseless=True)
    R_ns = rotation_from_rpy([[0.0, 0.0, 0.0]])
    bins = render_pings(empty_pool, np.array([[20.0, 12.0, 1.7]]), R_ns, np.array([math.pi / 2]), cfg)
    assert int(np.argmax(bins[0])) == 80


def test_ping_schedule_and_sector_sweep():
    cfg = SonarSimConfig(sector_deg=135.0, step_deg=1.8, max_range_m=20.0, ping_overhead_s=0.02)
    t = ping_times(0.0, 10.0, cfg)
    np.testing.assert_allclose(np.diff(t), 2 * 20.0 / 1500.0 + 0.02)
    a = np.degrees(head_angles(200, cfg))
    assert a[0] == pytest.approx(-67.5) and a.max() == pytest.approx(67.5) and a.min() == pytest.approx(-67.5)
    np.testing.assert_allclose(np.abs(np.diff(a)), 1.8, atol=1e-9)
    # it turns back at the sector edges
    assert a[75] == pytest.approx(67.5) and a[76] == pytest.approx(65.7)
    full = np.degrees(head_angles(400, cfg.model_copy(update={"sector_deg": 360.0})))
    assert np.ptp(np.unwrap(np.radians(full))) > 2 * np.pi


def test_moving_vehicle_pings_use_their_own_pose():
    # noiseless pool mission without objects: each ping's wall echo lies at the range seen from the truth pose at
    # the ping's own time (motion during the sweep), for pings that meet a wall nearly head-on
    cfg = make_sim_config(
        {
            "pool": {"n_boxes": 0, "n_cylinders": 0, "pipe": False, "texture_res_m": 0.1},
            "sonar": {"noiseless": True, "tilt_deg": 0.0},
            "camera": {"enabled": False},
        },
        duration_s=60.0,
    )
    res = simulate(cfg, seed=2)
    p, tr, L, W = res.bundle.sonar, res.truth, cfg.pool.length_m, cfg.pool.width_m
    s = tr.state(p.t)
    head = s.pos_n + s.att.apply(np.array(cfg.sonar.lever_arm_m))
    ax = s.att.apply(np.stack([np.cos(p.angle), np.sin(p.angle), np.zeros_like(p.angle)], axis=-1))
    psi = np.arctan2(ax[:, 1], ax[:, 0])
    cx, cy = np.cos(psi), np.sin(psi)
    with np.errstate(divide="ignore"):
        tx = np.where(cx > 0, (L - head[:, 0]) / cx, -head[:, 0] / cx)
        ty = np.where(cy > 0, (W - head[:, 1]) / cy, -head[:, 1] / cy)
    rng_w = np.minimum(tx, ty)
    cos_inc = np.where(tx < ty, np.abs(cx), np.abs(cy))
    sel = (rng_w < 18.0) & (cos_inc > 0.9)
    assert sel.sum() > 50
    peak = np.argmax(p.bins[sel], axis=1)
    expect = np.floor(rng_w[sel] / p.bin_size[sel]).astype(int)
    assert np.mean(np.abs(peak - expect) <= 1) > 0.95
    assert res.bundle.meta.sonar.sector_deg == 135.0 and res.bundle.meta.sonar.frequency_hz == 675e3


def test_noise_terms_crosstalk_speckle(empty_pool):
    cfg = SonarSimConfig()
    R_ns = rotation_from_rpy(np.tile([0.0, 0.0, 0.0], (300, 1)))
    pos = np.tile([20.0, 10.0, 1.75], (300, 1))
    rng = np.random.default_rng(4)
    noisy = render_pings(empty_pool, pos, R_ns, np.zeros(300), cfg, rng)
    quiet = render_pings(empty_pool, pos, R_ns, np.zeros(300), cfg.model_copy(update={"noiseless": True}))
    # near-range crosstalk: the first half metre is bright in every ping (paper Fig. 6), absent when noiseless
    assert noisy[:, :5].mean() > 150 and quiet[:, :5].max() == 0
    # speckle: identical poses give different pings; the quiet model is deterministic
    assert noisy.std(axis=0)[50:150].mean() > 5
    np.testing.assert_array_equal(quiet[0], quiet[-1])


def test_same_seed_same_pings():
    cfg = make_sim_config({"camera": {"enabled": False}, "pool": {"texture_res_m": 0.05}}, duration_s=8.0)
    a, b = simulate(cfg, seed=11).bundle.sonar, simulate(cfg, seed=11).bundle.sonar
    np.testing.assert_array_equal(a.bins, b.bins)
    np.testing.assert_array_equal(a.angle, b.angle)
    assert a.bins.dtype == np.float32 and a.bins.shape[1] == 200 and 0 <= a.bins.min() and a.bins.max() <= 255


def test_vertical_beam_meets_the_floor(empty_pool):
    # head 1.75 m above a flat floor, looking along the pool: nothing (noiseless) before the floor's nearest
    # slant range, floor backscatter from there on, up to the far wall at 30 m - beyond the 20 m range here
    cfg = SonarSimConfig(noiseless=True)
    R_ns = rotation_from_rpy([[0.0, 0.0, 0.0]])
    bins = render_pings(empty_pool, np.array([[20.0, 10.0, 1.75]]), R_ns, np.zeros(1), cfg)[0]
    assert bins[:17].max() == 0.0
    assert np.all(bins[20:195] > 0.0)
    # tilting the beam 20 deg up takes the floor out of the main lobe: weaker floor echoes
    level = render_pings(
        empty_pool, np.array([[20.0, 10.0, 1.75]]), R_ns, np.zeros(1), cfg.model_copy(update={"tilt_deg": -20.0})
    )[0]
    assert level[20:100].mean() < bins[20:100].mean()


def _linear(bins: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return 10 ** ((bins / 255.0 * (hi - lo) + lo) / 10.0)


@pytest.fixture(scope="module")
def deep_pool():
    # 50 m deep: the floor is out of the 20 m range, only walls echo
    cfg = PoolConfig(depth_m=50.0, n_boxes=0, n_cylinders=0, pipe=False, texture_res_m=0.1, height_res_m=0.25)
    return make_pool(cfg, np.random.default_rng(0))


CLEAN = dict(speckle_looks=1e7, noise_floor_db=-300.0, crosstalk_db=-300.0, display_min_db=-200.0, display_max_db=0.0)


def test_multipath_ghosts_arrive_after_the_direct_echo(deep_pool):
    cfg = SonarSimConfig(tilt_deg=0.0, sidelobe_db=-300.0, **CLEAN)
    R_ns = rotation_from_rpy([[0.0, 0.0, math.pi / 2]])
    pos = np.array([[25.0, 10.0, 0.5]])  # half a metre below the surface, east wall 10 m ahead
    rng = np.random.default_rng(0)
    with_mp = _linear(render_pings(deep_pool, pos, R_ns, np.zeros(1), cfg, rng)[0], -200, 0)
    cfg0 = cfg.model_copy(update={"multipath_db": -300.0})
    direct = _linear(render_pings(deep_pool, pos, R_ns, np.zeros(1), cfg0, np.random.default_rng(0))[0], -200, 0)
    ghost = with_mp - direct
    r = (np.arange(200) + 0.5) * 0.1
    assert np.all(ghost[:100] < 1e-6 * direct.max())  # nothing before the wall
    assert ghost.sum() > 0
    centroid = lambda e: float((e * r).sum() / e.sum())  # noqa: E731
    assert centroid(ghost) > centroid(direct)  # the surface bounce is a longer path
    assert ghost.sum() / direct.sum() < 10 ** (-8 / 10) * 1.01  # at most the configured -8 dB


def test_side_lobes_see_a_wall_outside_the_main_beam(deep_pool):
    # heading north 2 m from the west wall: the main beam sees nothing within 20 m, the side lobe at -12 deg
    # meets the west wall at 2 / sin(12 deg) = 9.6 m
    cfg = SonarSimConfig(tilt_deg=0.0, multipath_db=-300.0, **CLEAN)
    R_ns = rotation_from_rpy([[0.0, 0.0, 0.0]])
    pos = np.array([[10.0, 2.0, 0.5]])
    lobes = _linear(render_pings(deep_pool, pos, R_ns, np.zeros(1), cfg, np.random.default_rng(0))[0], -200, 0)
    cfg0 = cfg.model_copy(update={"sidelobe_db": -300.0})
    main = _linear(render_pings(deep_pool, pos, R_ns, np.zeros(1), cfg0, np.random.default_rng(0))[0], -200, 0)
    k = int(np.argmax(lobes))
    assert abs(k - int(2.0 / math.sin(math.radians(12.0)) / 0.1)) <= 2
    assert lobes[k] > 1e6 * main[k]
