"""Dead-reckoning sensors: noiseless = truth, noise statistics, determinism, configuration errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.errors import ConfigError
from auvnav.sim import (
    IMU_GRADES,
    CircleCurve,
    ImuSimConfig,
    TruthTrajectory,
    make_sim_config,
    simulate,
)
from auvnav.sim.config import DvlSimConfig, HeadingSimConfig
from auvnav.sim.nav import compass_deviation, gauss_markov, simulate_dvl, simulate_heading, simulate_imu
from auvnav.units import DEG, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H

LIGHT = {"pool": {"texture_res_m": 0.05}}  # a coarse floor texture: these tests use no camera
QUIET = (
    {k: {"noiseless": True} for k in ("imu", "dvl", "depth", "heading", "mru", "altimeter")}
    | {
        "sonar": {"enabled": False},
        "camera": {"enabled": False},
    }
    | LIGHT
)


@pytest.fixture(scope="module")
def noiseless():
    return simulate(make_sim_config(QUIET, duration_s=60.0), seed=3)


def test_noiseless_dvl_is_rotated_velocity_plus_lever_arm(noiseless):
    b, tr = noiseless.bundle, noiseless.truth
    s = tr.state(b.dvl.t)
    r = np.array(b.meta.dvl.mount.lever_arm_m)
    R_bd = b.meta.dvl.mount.R_bs.as_matrix()
    R_nb = s.att.as_matrix()
    v_b = np.einsum("nkj,nk->nj", R_nb, s.vel_n) + np.cross(s.omega_b, r)  # R_bn v_n + omega x r
    expect = v_b @ R_bd  # R_db v_b = R_bd^T v_b
    ok = b.dvl.valid.all(axis=1)
    assert ok.mean() > 0.99
    np.testing.assert_allclose(b.dvl.vel_d[ok], expect[ok], atol=1e-12)


def test_noiseless_depth_heading_attitude_altimeter(noiseless):
    b, tr, w = noiseless.bundle, noiseless.truth, noiseless.world
    s = tr.state(b.depth.t)
    lever = np.array(b.meta.depth.mount.lever_arm_m)
    np.testing.assert_allclose(b.depth.depth, s.pos_n[:, 2] + (s.att.as_matrix() @ lever)[:, 2], atol=1e-12)
    s = tr.state(b.heading.t)
    np.testing.assert_allclose(np.angle(np.exp(1j * (b.heading.yaw - s.rpy[:, 2]))), 0.0, atol=1e-12)
    s = tr.state(b.attitude.t)
    np.testing.assert_allclose(b.attitude.rpy[:, :2], s.rpy[:, :2], atol=1e-12)
    assert np.all(np.isnan(b.attitude.rpy[:, 2]))
    # pool floor is flat away from objects: range along body z = (D - z_sensor) / cos(tilt of body z)
    s = tr.state(b.altimeter.t)
    p = s.pos_n + s.att.apply(b.meta.altimeter.mount.r_b)
    zz = s.att.as_matrix()[:, 2, 2]
    expect = (w.flat_floor_down - p[:, 2]) / zz
    bare = np.isclose(w.floor_at(p[:, 0], p[:, 1]), w.flat_floor_down)
    np.testing.assert_allclose(b.altimeter.altitude[bare], expect[bare], atol=1e-3)


def test_noiseless_imu_is_exact(noiseless):
    b, tr = noiseless.bundle, noiseless.truth
    s = tr.state(b.imu.t)
    np.testing.assert_array_equal(b.imu.gyro_b, s.omega_b)
    np.testing.assert_array_equal(b.imu.accel_b, s.accel_b)
    assert b.truth.t[1] - b.truth.t[0] == pytest.approx(0.01)


def _allan(x: np.ndarray, fs: float, m: int) -> float:
    """Non-overlapping Allan deviation of rate samples x at cluster size m."""
    n = x.size // m
    means = x[: n * m].reshape(n, m).mean(axis=1)
    return float(np.sqrt(0.5 * np.mean(np.diff(means) ** 2)))


def test_imu_white_noise_std_and_allan_slope():
    # hover-free circle, white noise only (bias and scale off), long enough for tight statistics
    tr = TruthTrajectory(CircleCurve((0.0, 0.0, 5.0), 10.0, 0.05, t1=2000.0))
    cfg = ImuSimConfig(
        grade="mems",
        rate_hz=100.0,
        gyro_bias_instability_deg_h=0.0,
        gyro_turn_on_bias_deg_h=0.0,
        gyro_scale_ppm=0.0,
        accel_bias_instability_mg=0.0,
        accel_turn_on_bias_mg=0.0,
        accel_scale_ppm=0.0,
    )
    imu, spec, _ = simulate_imu(tr, cfg, np.random.default_rng(5))
    s = tr.state(imu.t)
    eg, ea = imu.gyro_b - s.omega_b, imu.accel_b - s.accel_b
    arw = IMU_GRADES["mems"]["gyro_arw_deg_sqrt_h"] * DEG_PER_SQRT_H
    vrw = IMU_GRADES["mems"]["accel_vrw_m_s_sqrt_h"] * M_PER_S_PER_SQRT_H
    np.testing.assert_allclose(eg.std(axis=0), arw * 10.0, rtol=0.02)
    np.testing.assert_allclose(ea.std(axis=0), vrw * 10.0, rtol=0.02)
    # Allan deviation of white rate noise: sigma(tau) = N / sqrt(tau): slope -1/2, value N at tau = 1 s
    taus = np.array([0.1, 1.0, 10.0])
    ad = np.array([_allan(eg[:, 0], 100.0, int(tau * 100)) for tau in taus])
    slope = np.polyfit(np.log(taus), np.log(ad), 1)[0]
    assert slope == pytest.approx(-0.5, abs=0.05)
    assert ad[1] == pytest.approx(arw, rel=0.08)
    assert spec.gyro_arw_deg_sqrt_h == IMU_GRADES["mems"]["gyro_arw_deg_sqrt_h"]


def test_imu_output_is_quantised_to_the_grade_lsb():
    tr = TruthTrajectory(CircleCurve((0.0, 0.0, 5.0), 10.0, 0.05, t1=20.0))
    imu, _, _ = simulate_imu(tr, ImuSimConfig(grade="mems"), np.random.default_rng(1))
    q = IMU_GRADES["mems"]["gyro_quantum_rad_s"]
    np.testing.assert_allclose(imu.gyro_b / q, np.round(imu.gyro_b / q), atol=1e-6)
    qa = IMU_GRADES["mems"]["accel_quantum_m_s2"]
    np.testing.assert_allclose(imu.accel_b / qa, np.round(imu.accel_b / qa), atol=1e-6)


def test_gauss_markov_statistics():
    rng = np.random.default_rng(0)
    x = gauss_markov(200_000, 0.1, 2.0, 5.0, rng, dim=1)[:, 0]
    assert x.std() == pytest.approx(2.0, rel=0.05)
    lag = 50  # 5 s = one correlation time
    r = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.03)


def test_imu_bias_follows_the_configured_figures():
    tr = TruthTrajectory(CircleCurve((0.0, 0.0, 5.0), 10.0, 0.05, t1=60.0))
    cfg = ImuSimConfig(
        grade="tactical",
        rate_hz=10.0,
        gyro_arw_deg_sqrt_h=0.0,
        accel_vrw_m_s_sqrt_h=0.0,
        gyro_scale_ppm=0.0,
        accel_scale_ppm=0.0,
        gyro_quantum_rad_s=0.0,
    )
    biases = []
    for seed in range(40):
        imu, _, errs = simulate_imu(tr, cfg, np.random.default_rng(seed))
        biases.append(errs.gyro_bias_b[0])
        np.testing.assert_allclose(imu.gyro_b - tr.state(imu.t).omega_b, errs.gyro_bias_b, atol=1e-15)
    sd = np.std(np.array(biases))
    expect = math.hypot(1.0, 0.5) * DEG / 3600.0  # turn-on 1 deg/h and Gauss-Markov 0.5 deg/h
    assert sd == pytest.approx(expect, rel=0.25)


def test_dvl_noise_grows_with_speed_and_loses_lock():
    tr = TruthTrajectory(CircleCurve((10.0, 10.0, 1.0), 5.0, 0.2, t1=2000.0))  # 1 m/s
    from auvnav.sim import PoolConfig, make_pool

    world = make_pool(PoolConfig(n_boxes=0, n_cylinders=0, pipe=False, texture_res_m=0.1), np.random.default_rng(0))
    cfg = DvlSimConfig(sigma_m_s=0.01, sigma_per_speed=0.02, scale_error=0.0, dropout_rate_hz=0.01, dropout_mean_s=5.0)
    dvl, spec = simulate_dvl(tr, world, cfg, np.random.default_rng(1))
    quiet, _ = simulate_dvl(tr, world, cfg.model_copy(update={"noiseless": True}), np.random.default_rng(1))
    ok = dvl.valid.all(axis=1)
    err = dvl.vel_d[ok] - quiet.vel_d[ok]
    np.testing.assert_allclose(err.std(axis=0), 0.01 + 0.02 * 1.0, rtol=0.06)
    # random losses: about rate * mean = 5 % of the time, marked invalid and NaN (never zero)
    assert 0.02 < dvl.invalid_fraction < 0.1
    assert np.all(np.isnan(dvl.vel_d[~ok]))
    # above the maximum altitude the lock is lost everywhere
    high, _ = simulate_dvl(tr, world, cfg.model_copy(update={"max_altitude_m": 2.0}), np.random.default_rng(1))
    assert high.invalid_fraction == 1.0
    assert spec.sigma_m_s == 0.01 and spec.mount.rotation_rpy_deg == (0.0, 0.0, 45.0)


def test_compass_deviation_and_noise():
    tr = TruthTrajectory(CircleCurve((0.0, 0.0, 5.0), 10.0, 0.05, t1=1200.0))
    cfg = HeadingSimConfig(sigma_deg=0.5, deviation_deg=(2.0, -1.0, 0.5, 0.25))
    hd, _ = simulate_heading(tr, cfg, np.random.default_rng(2))
    yaw = tr.state(hd.t).rpy[:, 2]
    err = np.angle(np.exp(1j * (hd.yaw - yaw)))
    dev = compass_deviation(yaw, cfg.deviation_deg)
    assert np.std(err - dev) == pytest.approx(0.5 * DEG, rel=0.05)
    # deviation at north is C + E, at east B - E (degrees)
    np.testing.assert_allclose(
        np.degrees(compass_deviation(np.array([0.0, math.pi / 2]), (2.0, -1.0, 0.5, 0.25))), [-0.75, 1.75], atol=1e-12
    )


def test_same_seed_same_bundle_and_different_seed_differs():
    cfg = make_sim_config({"sonar": {"enabled": False}, "camera": {"enabled": False}} | LIGHT, duration_s=20.0)
    a, b, c = simulate(cfg, seed=7), simulate(cfg, seed=7), simulate(cfg, seed=8)
    for name in ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "truth"):
        sa, sb = a.bundle.streams()[name], b.bundle.streams()[name]
        for field in ("t", "gyro_b", "accel_b", "vel_d", "depth", "yaw", "rpy", "altitude", "pos_n"):
            if hasattr(sa, field):
                np.testing.assert_array_equal(getattr(sa, field), getattr(sb, field))
    assert a.bundle.meta == b.bundle.meta
    assert not np.array_equal(a.bundle.imu.gyro_b, c.bundle.imu.gyro_b)


def test_switching_a_sensor_off_keeps_the_others():
    base = {"sonar": {"enabled": False}, "camera": {"enabled": False}} | LIGHT
    a = simulate(make_sim_config(base, duration_s=10.0), seed=1)
    b = simulate(make_sim_config(base | {"dvl": {"enabled": False}}, duration_s=10.0), seed=1)
    assert b.bundle.dvl is None and b.bundle.meta.dvl is None
    np.testing.assert_array_equal(a.bundle.imu.gyro_b, b.bundle.imu.gyro_b)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"imu": {"rate_hz": -100.0}}, "sim.imu.rate_hz: Input should be greater than 0"),
        (
            {"sonar": {"beam_width_h_deg": 60.0, "sector_deg": 45.0}},
            "sim.sonar.beam_width_h_deg: 60.0 deg is wider than the sector sim.sonar.sector_deg = 45.0 deg",
        ),
        ({"camera": {"tilt_deg": 20.0}}, "sim.camera.tilt_deg: 20.0 deg leaves the top image row"),
        ({"trajectory": {"margin_m": 0.6}}, "sim.trajectory.margin_m: 0.6 m puts the camera"),
        ({"imu": {"grade": "consumer"}}, "sim.imu.grade: Input should be 'mems', 'tactical' or 'navigation'"),
        ({"dvl": {"bogus": 1}}, "sim.dvl.bogus: unknown key"),
        ({"trajectory": {"altitude_m": 3.4}}, "sim.trajectory.altitude_m: 3.4 m"),
    ],
)
def test_bad_config_gives_config_error(data, message):
    with pytest.raises(ConfigError) as exc:
        make_sim_config(data)
    assert str(exc.value).startswith(message)
    assert "\n" not in str(exc.value)


def test_negative_seed_is_a_config_error():
    with pytest.raises(ConfigError, match=r"sim seed: expected an integer >= 0, got -1"):
        simulate(make_sim_config(duration_s=5.0), seed=-1)
