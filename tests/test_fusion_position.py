"""Position fixes (USBL/GPS): the model against central differences, the simulator's USBL (range-dependent noise,
outliers, dropouts, latency), and the filter's gated update on planted outliers against the truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion import FusionConfig, InitialState, build_problem, estimate, initial_state
from auvnav.ins import exp_so3
from auvnav.sensors.position import position_model
from auvnav.sim.nav import simulate_usbl
from auvnav.types import PositionFixes

EPS = 1e-6


def _fd(f, x0):
    cols = []
    for i in range(len(x0)):
        d = np.zeros(len(x0))
        d[i] = EPS
        cols.append((f(x0 + d) - f(x0 - d)) / (2 * EPS))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_position_model_jacobians_are_central_differences(seed):
    rng = np.random.default_rng(seed)
    R = Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.6)]).as_matrix()
    p, r = rng.normal(0, 10, 3), rng.normal(0, 0.8, 3)
    h, Hp, Ha = position_model(p, R, r)
    assert np.allclose(h, p + R @ r, atol=1e-12)
    assert np.allclose(Hp, _fd(lambda x: position_model(x, R, r)[0], p), atol=1e-7)
    assert np.allclose(Ha, _fd(lambda x: position_model(p, exp_so3(x) @ R, r)[0], np.zeros(3)), atol=1e-7)


@pytest.fixture(scope="module")
def sim():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config(
        {
            "camera": {"enabled": False},
            "sonar": {"enabled": False},
            "usbl": {"enabled": True, "rate_hz": 0.5, "outlier_probability": 0.0, "dropout_probability": 0.0},
        },
        duration_s=90.0,
    )
    return simulate(cfg, seed=7)


def test_simulated_usbl_noise_outliers_and_dropouts(sim):
    from auvnav.sim import make_sim_config

    cfg = make_sim_config(
        {"usbl": {"enabled": True, "rate_hz": 5.0, "outlier_probability": 0.1, "dropout_probability": 0.2}}
    ).usbl
    fixes, spec, outlier = simulate_usbl(sim.truth, cfg, np.random.default_rng(1))
    s = sim.truth.state(fixes.t)
    exact = s.pos_n + s.att.apply(np.array(cfg.lever_arm_m))
    sig = np.sqrt(fixes.cov_n[:, 0, 0])
    rng_m = np.linalg.norm(exact - np.array(cfg.transceiver_n_m), axis=1)
    assert np.allclose(sig, cfg.sigma_m + cfg.sigma_per_range * rng_m, rtol=0.02)
    z = (fixes.pos_n - exact) / sig[:, None]
    assert np.std(z[~outlier]) == pytest.approx(1.0, abs=0.1)
    n_all = int(round(sim.truth.t1 - sim.truth.t0) * 5) + 1
    assert len(fixes) / n_all == pytest.approx(0.8, abs=0.06)
    assert outlier.mean() == pytest.approx(0.1, abs=0.05)
    assert np.abs(z[outlier]).max() > 10
    assert spec.mount.r_b.tolist() == list(cfg.lever_arm_m)


def _offset_start(bundle, dn=6.0):
    init = initial_state(bundle)
    return InitialState(init.t, init.pos_n + np.array([dn, -dn, 0.0]), init.vel_n, init.att, "offset")


def test_fixes_pull_a_wrong_start_onto_the_truth(sim):
    b = sim.bundle
    cfg = FusionConfig(init_pos_sigma_m=10.0)
    tr = b.truth
    end = {}
    for sensors in (["imu", "dvl", "depth", "heading", "attitude"], ["imu", "dvl", "depth", "heading", "position"]):
        res = estimate(build_problem(b, cfg, sensors=sensors, initial=_offset_start(b)))
        p_true = tr.pos_n[-1]
        end[sensors[-1]] = float(np.linalg.norm(res.trajectory.pos_n[-1, :2] - p_true[:2]))
        if sensors[-1] == "position":
            d = res.diagnostics["position"]
            assert d.accepted == len(b.position) and d.gated == 0
            # consistent: mean NIS near the 3 degrees of freedom
            assert 1.0 < d.nis_mean < 6.0
            assert res.trajectory.pos_cov_n[-1, 0, 0] < 0.5**2
    assert end["attitude"] > 5.0  # dead reckoning keeps the start error
    assert end["position"] < 0.5


def test_planted_outliers_are_gated_and_do_not_move_the_track(sim):
    b = sim.bundle
    f = b.position
    bad = np.array([5, 17, 30])
    pos = np.array(f.pos_n)
    pos[bad] += np.array([[15.0, 0.0, 0.0], [0.0, -12.0, 0.0], [8.0, 8.0, 3.0]])
    planted = dataclasses.replace(b, position=PositionFixes(f.t, pos, f.cov_n))
    keep = np.setdiff1d(np.arange(len(f)), bad)
    without = dataclasses.replace(b, position=PositionFixes(f.t[keep], f.pos_n[keep], f.cov_n[keep]))
    sensors = ["imu", "dvl", "depth", "heading", "attitude", "position"]
    clean = estimate(build_problem(without, sensors=sensors))
    dirty = estimate(build_problem(planted, sensors=sensors))
    d = dirty.diagnostics["position"]
    assert d.gated == 3 and d.accepted == len(f) - 3
    assert np.allclose(np.sort(dirty.rejected_t["position"]), f.t[bad], atol=1e-3)
    # the gated run is the run without those fixes (up to the three extra epochs of the time grid)
    at = dirty.at(clean.trajectory.t).pos_n
    assert np.linalg.norm(at - clean.trajectory.pos_n, axis=1).max() < 0.02
    # ungated, the same outliers drag the track by metres
    off = estimate(build_problem(planted, FusionConfig(gate=False), sensors=sensors))
    assert np.linalg.norm(off.trajectory.pos_n - clean.trajectory.pos_n, axis=1).max() > 1.0


def test_horizontal_only_fixes_leave_depth_to_the_depth_sensor(sim):
    b = sim.bundle
    f = b.position
    pos = np.array(f.pos_n)
    pos[:, 2] = np.nan
    flat = dataclasses.replace(b, position=PositionFixes(f.t, pos, f.cov_n))
    res = estimate(build_problem(flat, sensors=["imu", "dvl", "depth", "heading", "position"]))
    assert set(res.nis_dof["position"].tolist()) == {2}
    assert res.diagnostics["position"].accepted == len(f)
