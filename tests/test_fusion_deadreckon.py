"""Estimators without an IMU, on a simulated bundle stripped to that subset (truth known): DVL + heading (+ depth,
+ position fixes) dead reckoning with propagated covariance, and the relative-motion chain; NEES consistency."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.eval import evaluate
from auvnav.fusion import FusionConfig, build_problem, estimate
from auvnav.geometry import interp_vectors
from auvnav.pipeline import choose_estimator
from auvnav.types import RelativeMotions


@pytest.fixture(scope="module")
def sim():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config(
        {
            "camera": {"enabled": False},
            "sonar": {"enabled": False},
            "imu": {"enabled": False},
            "usbl": {"enabled": True, "rate_hz": 0.2, "outlier_probability": 0.0, "dropout_probability": 0.0},
        },
        duration_s=240.0,
    )
    return simulate(cfg, seed=11).bundle


def _nees_xy(traj, truth):
    p = interp_vectors(truth.t, truth.pos_n, traj.t)
    e = traj.pos_n[:, :2] - p[:, :2]
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(traj.pos_cov_n[:, :2, :2]), e)


def test_the_estimator_follows_the_sensors():
    assert choose_estimator(("imu", "dvl"), "eskf")[0] == "eskf"
    assert choose_estimator(("dvl", "heading", "depth"), "eskf")[0] == "dead_reckoning"
    assert choose_estimator(("dvl", "attitude"), "eskf")[0] == "dead_reckoning"
    assert choose_estimator(("sonar", "depth"), "eskf")[0] == "relative_chain"
    assert choose_estimator(("imu",), "eskf")[0] == "ahrs"


def test_dvl_dead_reckoning_is_consistent_and_fixes_bound_it(sim):
    assert sim.imu is None
    dr = estimate(build_problem(sim, sensors=["dvl", "heading", "depth"]), backend="dead_reckoning")
    nees = _nees_xy(dr.trajectory, sim.truth)
    # a consistent covariance: the mean horizontal NEES (2 dof) is not far above 2 (conservative below is allowed)
    assert 0.05 < nees[len(nees) // 4 :].mean() < 4.0
    m = evaluate(dr.trajectory, sim.truth, align="none")
    assert m.ate_m < 3.0
    assert dr.diagnostics["depth"].accepted > 0 and dr.diagnostics["dvl"].accepted > 0
    # the covariance grows without fixes and is bounded with them
    sig = np.sqrt(np.trace(dr.trajectory.pos_cov_n[:, :2, :2], axis1=1, axis2=2))
    assert sig[-1] > 2 * sig[len(sig) // 10]
    fx = estimate(build_problem(sim, sensors=["dvl", "heading", "depth", "position"]), backend="dead_reckoning")
    d = fx.diagnostics["position"]
    assert d.accepted == len(sim.position) and 1.0 < d.nis_mean < 6.0
    assert np.sqrt(np.trace(fx.trajectory.pos_cov_n[-1, :2, :2])) < 0.5 * sig[-1]
    assert evaluate(fx.trajectory, sim.truth, align="none").ate_m < m.ate_m
    assert _nees_xy(fx.trajectory, sim.truth).mean() < 6.0


def test_relative_chain_composes_the_truths_motions(sim):
    tr = sim.truth
    k = np.arange(0, len(tr), 20)
    yaw = tr.rpy[:, 2]
    t0, t1 = tr.t[k[:-1]], tr.t[k[1:]]
    d = []
    for a, b in zip(k[:-1], k[1:], strict=True):
        c, s = np.cos(yaw[a]), np.sin(yaw[a])
        dn = tr.pos_n[b, :2] - tr.pos_n[a, :2]
        d.append([c * dn[0] + s * dn[1], -s * dn[0] + c * dn[1], np.angle(np.exp(1j * (yaw[b] - yaw[a])))])
    cov = np.tile(np.diag([0.01, 0.01, 1e-4]), (len(d), 1, 1))
    rel = RelativeMotions(t0, t1, np.array(d), cov, source="sonar")
    no_sonar = dataclasses.replace(sim, dvl=None)
    prob = build_problem(no_sonar, FusionConfig(), sensors=["depth", "heading"], relative=[rel])
    # the bundle has no sonar stream: build the problem by hand with the sonar motions kept
    prob = dataclasses.replace(prob, relative=(rel,), sensors=("depth", "sonar"))
    res = estimate(prob, backend="relative_chain")
    p = interp_vectors(tr.t, tr.pos_n, res.trajectory.t)
    assert np.abs(res.trajectory.pos_n[:, :2] - p[:, :2]).max() < 1e-6
    # the compounded covariance grows along the chain
    var = res.trajectory.pos_cov_n[:, 0, 0] + res.trajectory.pos_cov_n[:, 1, 1]
    assert var[-1] > var[1] > 0 and res.accepted["sonar"] == len(rel)


def test_relative_chain_bridges_a_gap(sim):
    tr = sim.truth
    k = np.arange(0, len(tr), 40)[:8]
    t0, t1 = tr.t[k[:-1]], tr.t[k[1:]]
    d = np.tile([0.5, 0.0, 0.0], (len(t0), 1))
    cov = np.tile(np.diag([0.01, 0.01, 1e-4]), (len(t0), 1, 1))
    keep = np.array([0, 1, 2, 4, 5, 6])  # the pair 2 -> 3 did not register
    rel = RelativeMotions(t0[keep], t1[keep], d[keep], cov[keep], source="camera")
    prob = dataclasses.replace(build_problem(sim, sensors=["depth"]), relative=(rel,), sensors=("depth", "camera"))
    res = estimate(prob, backend="relative_chain")
    assert res.reasons["camera"] == {"gap": 1} and res.accepted["camera"] == 6
    var = res.trajectory.pos_cov_n[:, 0, 0]
    i = int(np.flatnonzero(np.isclose(res.trajectory.t, t0[4]))[0])
    # held across the gap, its uncertainty grown by init_vel_sigma_m_s times the gap
    assert np.allclose(res.trajectory.pos_n[i, :2], res.trajectory.pos_n[i - 1, :2])
    gap = t0[4] - t1[2]
    assert var[i] - var[i - 1] == pytest.approx((0.05 * gap) ** 2, rel=1e-6)


def test_dead_reckoning_recovers_from_a_gate_lock_out(sim):
    from auvnav.types import PositionFixes

    f = sim.position
    shifted = dataclasses.replace(sim, position=PositionFixes(f.t, f.pos_n + np.array([40.0, 0, 0]), f.cov_n))
    cfg = FusionConfig(gate_max_consecutive=3)
    res = estimate(build_problem(shifted, cfg, sensors=["dvl", "heading", "position"]), backend="dead_reckoning")
    r = res.reasons["position"]
    # three refusals, then one ungated fix moves the estimate onto the (shifted) fixes, which then pass the gate
    assert r["gate"] == 3 and r["forced"] == 1
    assert res.accepted["position"] == len(f) - 3 and res.rejected["position"] == 3
    assert abs(res.trajectory.pos_n[-1, 0] - (sim.truth.pos_n[-1, 0] + 40.0)) < 1.0
