"""Position fixes in the factor graph: the fix factor's Jacobian against central differences, the closed form
(fixes of one instant: the covariance-weighted mean), a planted outlier fix down-weighted by the Cauchy kernel,
and a short simulated mission with USBL fixes against the same graph without them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.fusion.graph import _models as M
from auvnav.geometry import interp_rotations, interp_vectors
from auvnav.types import Mount, PositionFixes, PositionSpec
from test_fusion_graph import _perturb, _rot, _state
from test_fusion_truth import make_bundle

G = np.array([0.0, 0.0, 9.81])
SENSORS = {"imu", "dvl", "heading", "position"}  # no depth: nothing else fixes the absolute position


@pytest.mark.parametrize("m", [3, 2])
def test_position_jacobian_matches_central_differences(m):
    """``h = p_t + R_t r`` predicted through the keyframe's IMU increments (tau, dR, dp, J_pa), 3-D and
    horizontal-only: the analytic Jacobians on pose (GTSAM's Pose3 chart), velocity and bias against central
    differences."""
    rng = np.random.default_rng(9)
    s = _state(rng)
    c = (0.63, _rot(rng), rng.normal(0, 0.3, 3), rng.normal(0, 0.3, (3, 3)), rng.normal(0, 3, 3))
    r_lev = np.array([0.3, -0.2, 0.5])

    def ev(st):
        return M.position_eval(st["R"], st["p"], st["v"], st["ba"], G, *c, r_lev, m)

    r, Jx, Jv, Jb = ev(s)
    assert r.shape == (m,)
    J = np.hstack([Jx, Jv, Jb])
    eps = 1e-6
    Jn = np.zeros((m, 15))
    for i in range(15):
        Jn[:, i] = (ev(_perturb(s, i, eps))[0] - ev(_perturb(s, i, -eps))[0]) / (2 * eps)
    np.testing.assert_allclose(J, Jn, rtol=1e-6, atol=1e-7)
    assert np.abs(Jx[:, :3]).max() > 0.1  # the lever arm couples the attitude
    assert np.all(Jb[:, 3:] == 0.0)


@pytest.fixture(scope="module")
def short_mission():
    return make_bundle(10.0, seed=4)


def _with_fixes(b, t, z, cov, lever):
    meta = b.meta.model_copy(update={"position": PositionSpec(mount=Mount(lever_arm_m=tuple(lever)))})
    return dataclasses.replace(b, meta=meta, position=PositionFixes(np.asarray(t, float), z, cov))


def _transponder(b, t, lever):
    p = interp_vectors(b.truth.t, b.truth.pos_n, np.atleast_1d(t))
    R = interp_rotations(b.truth.t, b.truth.att, np.atleast_1d(t)).as_matrix()
    return p + R @ np.asarray(lever)


def _spd(rng, s):
    A = rng.normal(0, s, (3, 3))
    return A @ A.T + np.eye(3) * s**2


@pytest.mark.parametrize("lever", [(0.0, 0.0, 0.0), (0.4, -0.3, -0.6)])
def test_fixes_of_one_instant_give_the_weighted_mean(short_mission, lever):
    """Three fixes of one keyframe instant with full, different covariances, no other absolute position (no
    depth, a 1 km initial sigma): the transponder estimate is the information-weighted mean
    ``(sum C_i^-1)^-1 sum C_i^-1 z_i`` (through the lever arm and the estimated attitude), and without a lever
    arm the marginal position covariance is ``(sum C_i^-1)^-1``."""
    b = short_mission
    rng = np.random.default_rng(1)
    tf = 5.0
    tt = tf + np.array([0.0, 1e-7, 2e-7])  # one instant (times must increase; the graph snaps within 1 us)
    cov = np.stack([_spd(rng, s) for s in (0.3, 0.5, 1.0)])
    z = _transponder(b, tt, lever) + np.array([rng.multivariate_normal(np.zeros(3), c) for c in cov])
    bb = _with_fixes(b, tt, z, cov, lever)
    res = run_graph(bb, FusionConfig(init_pos_sigma_m=1e3), sensors=SENSORS, graph=GraphConfig(position_kernel="none"))
    tr = res.trajectory
    k = int(np.argmin(np.abs(tr.t - tf)))
    assert abs(tr.t[k] - tf) < 1e-9
    info = np.linalg.inv(cov)
    C = np.linalg.inv(info.sum(axis=0))
    mean = C @ np.einsum("nij,nj->i", info, z)
    h = tr.pos_n[k] + tr.att[k].apply(np.asarray(lever))
    np.testing.assert_allclose(h, mean, atol=1e-5)
    assert np.linalg.norm(mean - z.mean(axis=0)) > 0.05  # the weighting matters
    rep = res.report.factors["position"]
    assert rep.t.size == 3 and np.all(rep.dof == 3) and np.all(rep.weight == 1.0)
    if not any(lever):
        np.testing.assert_allclose(tr.pos_cov_n[k], C, rtol=1e-3, atol=1e-6)


def test_planted_outlier_fix_is_downweighted(short_mission):
    """Fixes every second (0.1 m, a third of them horizontal-only), one of them 5 m off: the Cauchy kernel gives
    it a weight below 0.01, the report counts it, and the path stays on the good fixes; without the kernel it is
    pulled off by decimetres."""
    b = short_mission
    rng = np.random.default_rng(2)
    lever = (0.0, 0.0, -0.3)
    t = np.arange(0.5, 9.6, 1.0)
    cov = np.tile(np.eye(3) * 0.1**2, (t.size, 1, 1))
    z = _transponder(b, t, lever) + rng.normal(0, 0.1, (t.size, 3))
    bad = 4
    z[bad] += np.array([4.0, -3.0, 0.5])
    z[1::3, 2] = np.nan  # some horizontal-only fixes (GPS-like): 2-D residuals
    cov[1::3, 2, :] = cov[1::3, :, 2] = 0.0
    bb = _with_fixes(b, t, z, cov, lever)
    cfg = FusionConfig(init_pos_sigma_m=10.0)
    robust = run_graph(bb, cfg, sensors=SENSORS)
    plain = run_graph(bb, cfg, sensors=SENSORS, graph=GraphConfig(position_kernel="none"))
    rep = robust.report.factors["position"]
    assert rep.weight[bad] < 0.01
    np.testing.assert_array_equal(rep.dof, np.where(np.arange(t.size) % 3 == 1, 2, 3))
    assert np.all(np.delete(rep.weight, bad) > 0.5)
    assert robust.report.downweighted["position"] == 1 and robust.rejected["position"] == 1
    np.testing.assert_allclose(robust.rejected_t["position"], [t[bad]])
    pt = interp_vectors(b.truth.t, b.truth.pos_n, robust.trajectory.t)
    e_r = np.linalg.norm(robust.trajectory.pos_n - pt, axis=1).max()
    e_p = np.linalg.norm(plain.trajectory.pos_n - pt, axis=1).max()
    assert e_r < 0.15 and e_p > 2 * e_r


def test_usbl_fixes_improve_the_graph_on_a_simulated_mission():
    """Simulated pool mission, 60 s, IMU + DVL + depth + compass + AHRS, USBL every 5 s (range-dependent noise,
    5 % outliers, 10 % dropouts: the simulator's defaults): with the fixes the graph's ATE against the truth (no
    alignment) is below 0.85 of the same graph without them (seeds 0-3: 0.74, 0.74, 0.59, 0.39), and the fixes
    the kernel down-weights are the simulator's outliers."""
    from auvnav.eval import evaluate
    from auvnav.sim import make_sim_config, simulate
    from auvnav.sim.nav import simulate_usbl

    seed = 0
    cfg = make_sim_config(
        {"sonar": {"enabled": False}, "camera": {"enabled": False}, "usbl": {"enabled": True, "rate_hz": 0.2}},
        duration_s=60.0,
    )
    sim = simulate(cfg, seed=seed)
    b = sim.bundle
    _, _, outlier = simulate_usbl(sim.truth, cfg.usbl, np.random.default_rng(np.random.SeedSequence(seed).spawn(10)[9]))
    assert outlier.size == len(b.position) and outlier.any()
    base = {"imu", "dvl", "depth", "heading", "attitude"}
    gc = GraphConfig(keyframe_s=2.0)
    without = run_graph(b, FusionConfig(), sensors=base, graph=gc)
    with_fixes = run_graph(b, FusionConfig(), sensors=base | {"position"}, graph=gc)
    ate0 = evaluate(without.trajectory, b.truth, align="none").ate_m
    ate1 = evaluate(with_fixes.trajectory, b.truth, align="none").ate_m
    assert ate1 < 0.85 * ate0
    rep = with_fixes.report.factors["position"]
    np.testing.assert_array_equal(rep.downweighted(gc.downweight_below), outlier)
    assert "position" not in without.report.factors
    d = with_fixes.diagnostics["position"]
    assert d.accepted + d.rejected == len(b.position) and d.rejected == int(outlier.sum())


@pytest.mark.slow
def test_isam2_with_fixes_matches_batch(short_mission):
    """iSAM2 (one update per 10 keyframes, the fix factors with their keyframe) ends at the batch solution, with the
    same kernel weights (the planted outlier included)."""
    b = short_mission
    rng = np.random.default_rng(2)
    lever = (0.0, 0.0, -0.3)
    t = np.arange(0.5, 9.6, 1.0)
    z = _transponder(b, t, lever) + rng.normal(0, 0.1, (t.size, 3))
    z[4] += np.array([4.0, -3.0, 0.5])
    bb = _with_fixes(b, t, z, np.tile(np.eye(3) * 0.1**2, (t.size, 1, 1)), lever)
    cfg = FusionConfig(init_pos_sigma_m=10.0)
    lm = run_graph(bb, cfg, sensors=SENSORS, graph=GraphConfig(keyframe_s=2.0))
    inc = run_graph(bb, cfg, sensors=SENSORS, graph=GraphConfig(keyframe_s=2.0, solver="isam2"))
    np.testing.assert_allclose(inc.trajectory.pos_n, lm.trajectory.pos_n, atol=2e-3)
    np.testing.assert_allclose(inc.trajectory.pos_cov_n, lm.trajectory.pos_cov_n, rtol=0.05, atol=1e-5)
    w_lm, w_inc = lm.report.factors["position"].weight, inc.report.factors["position"].weight
    np.testing.assert_allclose(w_inc, w_lm, atol=0.01)
    assert w_inc[4] < 0.01


def test_pose_graph_fix_jacobian_matches_central_differences():
    """No-IMU pose graph: the horizontal fix residual ``(x, y) + R(theta) u - z`` on Pose2's chart."""
    import gtsam

    from auvnav.fusion.graph.pose_graph import fix_residual

    u, z = np.array([0.4, -0.7]), np.array([3.0, -1.0])
    pose = gtsam.Pose2(1.2, -0.4, 2.1)
    r, H = fix_residual(pose.x(), pose.y(), pose.theta(), u, z)
    eps = 1e-6
    Hn = np.zeros((2, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        pp, pm = pose.retract(d), pose.retract(-d)
        Hn[:, i] = (
            fix_residual(pp.x(), pp.y(), pp.theta(), u, z)[0] - fix_residual(pm.x(), pm.y(), pm.theta(), u, z)[0]
        ) / (2 * eps)
    np.testing.assert_allclose(H, Hn, atol=1e-8)


def test_pose_graph_with_fixes_without_imu():
    """No IMU (DVL + compass dead reckoning over a pose graph), 60 s, horizontal fixes every 5 s at a lever arm,
    one planted 5 m off: the path is closer to the truth than without the fixes, the outlier's weight is below
    0.01 and the others are kept (weight > 0.4)."""
    b = make_bundle(60.0, seed=5)
    rng = np.random.default_rng(3)
    lever = (0.5, 0.3, 0.0)  # no AHRS in this bundle: the pose graph takes the roll and pitch as 0
    t = np.arange(2.0, 59.0, 5.0)
    cov = np.tile(np.diag([0.1**2, 0.1**2, 0.0]), (t.size, 1, 1))
    z = _transponder(b, t, lever) + rng.normal(0, 0.1, (t.size, 3))
    z[:, 2] = np.nan
    bad = 5
    z[bad, :2] += np.array([-3.0, 4.0])
    nb = dataclasses.replace(_with_fixes(b, t, z, cov, lever), imu=None)
    cfg = FusionConfig(init_pos_sigma_m=1.0)
    with_fixes = run_graph(nb, cfg)
    without = run_graph(nb, cfg, sensors={"dvl", "depth", "heading"})

    def rms(tr):
        pt = interp_vectors(b.truth.t, b.truth.pos_n, tr.t)
        return float(np.sqrt(np.mean(np.sum((tr.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))

    rep = with_fixes.report.factors["position"]
    assert rep.t.size == t.size and np.all(rep.dof == 2)
    # the good fixes' residuals reach 3.1 sigma here (Cauchy at 3 sigma: weight 0.49), the outlier's about 50
    assert rep.weight[bad] < 0.01 and np.all(np.delete(rep.weight, bad) > 0.4)
    assert t[bad] in with_fixes.rejected_t["position"]
    assert rms(with_fixes.trajectory) < 0.7 * rms(without.trajectory)  # 0.042 m against 0.078 m
