"""The no-IMU pose graph's camera rows conditioned on the roll/pitch at their frames (issue 15, 15h)."""

from __future__ import annotations

import dataclasses
import math

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion import FusionConfig, InitialState
from auvnav.fusion.graph import GraphConfig, run_pose_graph
from auvnav.fusion.graph.pose_graph import conditioned_residual
from auvnav.types import AttitudeSamples, AttitudeSpec, RelativeMotions
from auvnav.units import DEG
from test_fusion_truth import make_bundle


def _h(p):
    """(dx, dy, dyaw) of pose b from pose a (x, y, theta) in world coordinates: the rows' model, written apart."""
    (xa, ya, ta), (xb, yb, tb) = p
    c, s = math.cos(ta), math.sin(ta)
    return np.array([c * (xb - xa) + s * (yb - ya), -s * (xb - xa) + c * (yb - ya), tb - ta])


def test_conditioned_residual_jacobians_match_central_differences():
    rng = np.random.default_rng(3)
    pa, pb = (1.0, -2.0, 0.7), (3.5, 0.4, 1.9)
    xa, xb = rng.normal(0, 0.05, 2), rng.normal(0, 0.05, 2)
    z, rp, G = rng.normal(0, 1, 3), rng.normal(0, 0.05, 4), rng.normal(0, 2, (3, 4))
    r, Ha, Hb, Hxa, Hxb = conditioned_residual(pa, pb, xa, xb, z, rp, G)
    e = np.eye(3) * 1e-6

    def at(p, v):  # Pose2's own chart (retract), so the Jacobians are on GTSAM's tangent space
        q = gtsam.Pose2(*p).retract(v)
        return (q.x(), q.y(), q.theta())

    def f(a=pa, b=pb, x0=xa, x1=xb):
        return conditioned_residual(a, b, x0, x1, z, rp, G)[0]

    num_a = np.column_stack([(f(a=at(pa, d)) - f(a=at(pa, -d))) / 2e-6 for d in e])
    num_b = np.column_stack([(f(b=at(pb, d)) - f(b=at(pb, -d))) / 2e-6 for d in e])
    e2 = np.eye(2) * 1e-6
    num_xa = np.column_stack([(f(x0=xa + d) - f(x0=xa - d)) / 2e-6 for d in e2])
    num_xb = np.column_stack([(f(x1=xb + d) - f(x1=xb - d)) / 2e-6 for d in e2])
    for an, nu in ((Ha, num_a), (Hb, num_b), (Hxa, num_xa), (Hxb, num_xb)):
        np.testing.assert_allclose(an, nu, atol=1e-7)
    want = _h((pa, pb)) + G @ (rp - np.concatenate([xa, xb])) - z
    want[2] = (want[2] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(r, want, atol=1e-12)


@pytest.fixture(scope="module")
def case():
    """Five frames, seven rows sharing frames (consecutive and skipping), each row with its own roll/pitch
    Jacobian; the AHRS (sigma 1 deg) at the frames is the roll/pitch every row assumed."""
    base = make_bundle(10.0, seed=0)
    rng = np.random.default_rng(5)
    ta = np.arange(0.0, 10.01, 0.1)
    att = AttitudeSamples(ta, np.column_stack([0.05 * np.sin(ta), 0.03 * np.cos(0.7 * ta), np.full(ta.size, np.nan)]))
    meta = base.meta.model_copy(update={"attitude": AttitudeSpec(sigma_deg=1.0)})
    b = dataclasses.replace(base, imu=None, dvl=None, depth=None, heading=None, truth=None, attitude=att, meta=meta)
    tf = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    truth = [(0.0, 0.0, 0.0)]
    for _ in range(4):
        x, y, t = truth[-1]
        truth.append((x + math.cos(t), y + math.sin(t), t + 0.3))
    pairs = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 2), (1, 3), (2, 4)]
    rpf = np.column_stack([np.interp(tf, b.attitude.t, b.attitude.rpy[:, i]) for i in range(2)])
    d, cov, rp, G, cg = [], [], [], [], []
    s = 1.0 * DEG
    for i, j in sorted(pairs, key=lambda p: p[1]):
        Gi = rng.normal(0, 2.0, (3, 4))
        Gi[2] *= 0.01
        Ci = np.diag([0.01**2, 0.01**2, 1e-6])
        d.append(_h((truth[i], truth[j])) + rng.normal(0, [0.02, 0.02, 0.001]))
        cov.append(Ci + s**2 * Gi @ Gi.T)
        rp.append(np.concatenate([rpf[i], rpf[j]]))
        G.append(Gi)
        cg.append(Ci)
    pr = sorted(pairs, key=lambda p: p[1])
    rows = RelativeMotions(tf[[p[0] for p in pr]], tf[[p[1] for p in pr]], np.array(d), np.array(cov), "camera",
                           rp_assumed=np.array(rp), rp_jacobian=np.array(G), cov_given_rp=np.array(cg))  # fmt: skip
    return b, rows, pr, s


def _dense(rows, pr, s, joint):
    """Covariance of the stacked rows: each row's cov_given_rp plus the frames' AHRS errors, shared by the rows
    that use the frame (``joint``), or each row's own ``cov`` (rows taken as independent)."""
    m = len(pr)
    S = np.zeros((3 * m, 3 * m))
    for i, (a, b) in enumerate(pr):
        if not joint:
            S[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = rows.cov[i]
            continue
        S[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += rows.cov_given_rp[i]
        for j, (c, d) in enumerate(pr):
            for fi, f in ((0, a), (1, b)):
                for fj, g in ((0, c), (1, d)):
                    if f == g:
                        Gi = rows.rp_jacobian[i][:, 2 * fi : 2 * fi + 2]
                        Gj = rows.rp_jacobian[j][:, 2 * fj : 2 * fj + 2]
                        S[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] += s**2 * Gi @ Gj.T
    return S


def _between(xa, xb, z):
    """GTSAM's BetweenFactorPose2 error (the unconditioned rows' factor): ``Logmap(Z^-1 (P_a^-1 P_b))``."""
    return gtsam.Pose2.Logmap(gtsam.Pose2(*z).between(gtsam.Pose2(*xa).between(gtsam.Pose2(*xb))))


def _gls(rows, pr, S, sp, sy, n=5, between=False):
    """Gauss-Newton on the stacked rows with the dense covariance ``S`` and the start prior (world coordinates,
    numeric Jacobians): the solution and its covariance. The pose graph links consecutive keyframes without DVL by
    a weak zero-motion prior (here 1e4 m, so only its 1 rad yaw sigma counts): included as a yaw-change term."""
    x = np.zeros(3 * n)
    for i, (a, b) in enumerate(pr):  # chain the consecutive rows for a start
        if b == a + 1:
            th = x[3 * a + 2]
            c, s_ = math.cos(th), math.sin(th)
            dx, dy, dt = rows.delta[i]
            x[3 * b : 3 * b + 3] = x[3 * a] + c * dx - s_ * dy, x[3 * a + 1] + s_ * dx + c * dy, th + dt
    W = np.linalg.inv(S)
    m = len(pr)
    W = np.block([[W, np.zeros((3 * m, n - 1))], [np.zeros((n - 1, 3 * m)), np.eye(n - 1)]])
    P0 = np.diag([1 / sp**2, 1 / sp**2, 1 / sy**2])

    def row(x, i, a, b):
        if between:
            return _between(x[3 * a : 3 * a + 3], x[3 * b : 3 * b + 3], rows.delta[i])
        return _h((x[3 * a : 3 * a + 3], x[3 * b : 3 * b + 3])) - rows.delta[i]

    def res(x):
        return np.concatenate([row(x, i, a, b) for i, (a, b) in enumerate(pr)] + [np.diff(x[2::3])])

    for _ in range(20):
        r = res(x)
        J = np.column_stack([(res(x + e) - res(x - e)) / 2e-7 for e in np.eye(3 * n) * 1e-7])
        H = J.T @ W @ J
        H[:3, :3] += P0
        g = J.T @ W @ r
        g[:3] += P0 @ x[:3]
        x = x - np.linalg.solve(H, g)
    return x.reshape(n, 3), np.linalg.inv(H)


@pytest.mark.parametrize("condition", [True, False])
def test_pose_graph_rows_conditioned_on_roll_pitch_are_the_joint_gaussian(case, condition):
    """The conditioned factors plus the AHRS priors give the solution and covariance of the stacked rows under
    their dense joint covariance (a frame's AHRS error shared by the rows that use it); switched off, those of the
    rows taken as independent with their full ``cov``; the two differ."""
    b, rows, pr, s = case
    cfg = FusionConfig()
    init = InitialState(0.0, np.zeros(3), np.zeros(3), Rotation.identity(), "test")
    gc = GraphConfig(odometry_kernel="none", pose_graph_condition_on_attitude=condition,
                     pose_graph_motion_sigma_m_s=1e4, relative_tolerance=1e-12)  # fmt: skip
    res = run_pose_graph(b, cfg, relative=[rows], initial=init, graph=gc, sensors={"camera"})
    assert res.report.timings_s["roll_pitch_variables"] == (5.0 if condition else 0.0)
    x_j, C_j = _gls(rows, pr, _dense(rows, pr, s, True), cfg.init_pos_sigma_m, cfg.init_yaw_sigma_deg * DEG)
    # the rows taken as independent: GTSAM's between factor (its translation error in the measured end's frame)
    x_i, C_i = _gls(rows, pr, _dense(rows, pr, s, False), cfg.init_pos_sigma_m, cfg.init_yaw_sigma_deg * DEG,
                    between=True)  # fmt: skip
    x_w, C_w = (x_j, C_j) if condition else (x_i, C_i)
    tr = res.trajectory
    th = Rotation.from_matrix(tr.att.as_matrix()).as_euler("ZYX")[:, 0]
    np.testing.assert_allclose(tr.pos_n[:, :2], x_w[:, :2], atol=1e-7)
    np.testing.assert_allclose(th, x_w[:, 2], atol=1e-8)
    for k in range(5):
        np.testing.assert_allclose(tr.pos_cov_n[k, :2, :2], C_w[3 * k : 3 * k + 2, 3 * k : 3 * k + 2], rtol=1e-5,
                                   atol=1e-12)  # fmt: skip
        assert tr.att_cov[k, 2, 2] == pytest.approx(C_w[3 * k + 2, 3 * k + 2], rel=1e-5)
    # the two models are not the same Gaussian on this case
    assert np.abs(x_j[:, :2] - x_i[:, :2]).max() > 1e-3
    assert abs(C_j[12, 12] - C_i[12, 12]) > 0.05 * C_i[12, 12]


def test_pose_graph_without_an_ahrs_keeps_the_full_covariance(case):
    """No attitude stream (a level vehicle's rows): no roll/pitch variable, the rows as before."""
    b, rows, pr, s = case
    bare = dataclasses.replace(b, attitude=None)
    init = InitialState(0.0, np.zeros(3), np.zeros(3), Rotation.identity(), "test")
    gc = GraphConfig(odometry_kernel="none", pose_graph_condition_on_attitude=True)
    on = run_pose_graph(bare, relative=[rows], initial=init, graph=gc, sensors={"camera"})
    gc_off = gc.model_copy(update={"pose_graph_condition_on_attitude": False})
    off = run_pose_graph(bare, relative=[rows], initial=init, graph=gc_off, sensors={"camera"})
    assert on.report.timings_s["roll_pitch_variables"] == 0.0
    np.testing.assert_array_equal(on.trajectory.pos_n, off.trajectory.pos_n)
