"""Filter consistency on the auvnav simulator's own sensor errors: the compass deviation states recover the planted
deviation, the random-constant bias model keeps the turn-on biases, and the seeded Monte-Carlo NEES of the
DVL-aided filter lies inside the 95 % chi-square bounds (Bar-Shalom, Li, Kirubarajan 2001, Section 5.4.2)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from auvnav.eval import state_nees
from auvnav.fusion import FusionConfig, InitialState, run_filter
from auvnav.geometry import interp_rotations, interp_vectors

BASE = {"dvl", "depth", "heading"}


def _sim(seed: int, duration: float = 300.0):
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"sonar": {"enabled": False}, "camera": {"enabled": False}}, duration_s=duration)
    return simulate(cfg, seed=seed)


@pytest.fixture(scope="module")
def sim3():
    return _sim(3)


def test_compass_deviation_states_recover_the_simulators_deviation(sim3):
    """The simulated compass reads yaw + B sin + C cos + D sin 2 + E cos 2 of the yaw with (1, 0.5, 0.3, 0) deg;
    the four states find it as the vehicle turns, and the heading NIS drops from about 2.5 to about 1."""
    b = sim3.bundle
    dev = np.array(sim3.config.heading.deviation_deg)
    r = run_filter(b, FusionConfig(estimate_compass_deviation=True), sensors=BASE)
    est = np.rad2deg(r.options["compass_deviation"][-1])
    assert np.allclose(est, dev, atol=0.1), est
    assert 0.85 < r.nis["heading"].mean() < 1.15
    plain = run_filter(b, FusionConfig(estimate_compass_deviation=False), sensors=BASE)
    assert "compass_deviation" not in plain.options
    assert plain.nis["heading"].mean() > 2.0
    # by default the filter follows mission.toml: the simulator declares its deviation (1 deg) and gyro scale error
    assert b.meta.heading.deviation_sigma_deg == pytest.approx(1.0) and b.meta.imu.gyro_scale_ppm > 0
    auto = run_filter(b, FusionConfig(), sensors=BASE)
    assert "compass_deviation" in auto.options and "gyro_scale" in auto.options
    calibrated = dataclasses.replace(
        b,
        meta=b.meta.model_copy(
            update={
                "heading": b.meta.heading.model_copy(update={"deviation_sigma_deg": 0.0}),
                "imu": b.meta.imu.model_copy(update={"gyro_scale_ppm": 0.0}),
            }
        ),
    )
    none = run_filter(calibrated, FusionConfig(), sensors=BASE)
    assert "compass_deviation" not in none.options and "gyro_scale" not in none.options


def test_random_constant_bias_model_keeps_the_turn_on_bias(sim3):
    """The simulator's gyro bias is a turn-on constant (1 deg/h) plus a Gauss-Markov part (0.5 deg/h, 300 s): the
    random-walk bias state keeps the constant (a Gauss-Markov state would decay its estimate back to zero): its x/y
    error is smaller over the second half of the mission (the mean over 150-300 s, 2.1e-6 against 2.6e-6 rad/s;
    the last epoch alone is within noise of a tie)."""
    b = sim3.bundle
    true_bg = sim3.imu_errors.gyro_bias_b[-1]
    rw = run_filter(b, FusionConfig(estimate_compass_deviation=True), sensors=BASE)
    gm = run_filter(b, FusionConfig(estimate_compass_deviation=True, bias_model="gauss_markov"), sensors=BASE)
    e_rw = np.abs(rw.gyro_bias_b[-1, :2] - true_bg[:2])
    assert np.all(e_rw < 0.3 * np.abs(true_bg[:2]) + np.deg2rad(0.1) / 3600), (e_rw, true_bg)

    def late_error(r):
        t = r.trajectory.t
        bg = interp_vectors(b.imu.t, sim3.imu_errors.gyro_bias_b, t)
        return np.abs(r.gyro_bias_b - bg)[t >= 0.5 * t[-1], :2].mean(axis=0).sum()

    assert late_error(rw) < 0.9 * late_error(gm)


def test_gyro_scale_states_find_the_yaw_gyro_scale_error(sim3):
    """The simulated gyros read (1 + s) times the rate (150 ppm one-sigma per axis); over 300 s of turns the z
    state moves to the planted z scale error (x and y see almost no rate and stay near their prior mean)."""
    for sim in (sim3, _sim(4)):
        true_s = sim.imu_errors.gyro_scale
        r = run_filter(
            sim.bundle, FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True), sensors=BASE
        )
        est = r.options["gyro_scale"][-1]
        assert abs(est[2] - true_s[2]) < 100e-6, (est, true_s)
        assert np.all(np.abs(est[:2]) < 200e-6)


def _nees(sim, cfg: FusionConfig, tq: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(M, 4) NEES of position (3 dof), velocity (3 dof), roll/pitch (2 dof) and yaw (1 dof) at ``tq``, from the truth
    perturbed by a draw of the initial covariance."""
    b = sim.bundle
    tr = b.truth
    t0 = float(b.imu.t[0])
    sa = np.deg2rad([cfg.init_tilt_sigma_deg, cfg.init_tilt_sigma_deg, cfg.init_yaw_sigma_deg])
    init = InitialState(
        t0,
        interp_vectors(tr.t, tr.pos_n, [t0])[0] + rng.normal(0, cfg.init_pos_sigma_m, 3),
        interp_vectors(tr.t, tr.vel_n, [t0])[0] + rng.normal(0, cfg.init_vel_sigma_m_s, 3),
        Rotation.from_rotvec(rng.normal(0, 1, 3) * sa) * interp_rotations(tr.t, tr.att, [t0])[0],
        "perturbed truth",
    )
    return state_nees(run_filter(b, cfg, sensors=BASE, initial=init).at(tq), tr)


@pytest.mark.slow
def test_simulator_monte_carlo_nees_inside_the_95_percent_bounds():
    """Ten seeded 300 s simulator missions (tactical IMU with turn-on biases and scale errors, DVL with its 0.2 %
    scale error, compass deviation, depth offset), filtered with the compass deviation and gyro scale states: the
    average position and velocity NEES (3 dof each), roll/pitch NEES (2 dof) and yaw NEES (1 dof) lie inside the
    two-sided 95 % chi-square interval for at least 90 % of the epochs."""
    M = 10
    tq = np.arange(10.0, 300.0, 2.0)
    cfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    rng = np.random.default_rng(7)
    nees = np.stack([_nees(_sim(seed), cfg, tq, rng) for seed in range(M)])  # (M, T, 4)
    avg = nees.mean(axis=0)
    for j, dof in enumerate((3, 3, 2, 1)):
        lo, hi = chi2.ppf([0.025, 0.975], M * dof) / M
        inside = (avg[:, j] > lo) & (avg[:, j] < hi)
        assert inside.mean() >= 0.9, (j, inside.mean(), avg[:, j].mean(), lo, hi)
