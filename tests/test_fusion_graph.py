"""The GTSAM factor-graph backend: Jacobians against finite differences, the square-loop closed form, agreement
with the ESKF+RTS on a mission without loops, and a planted wrong loop closure down-weighted by the kernel."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from auvnav.fusion import FusionConfig, InitialState, run_filter
from auvnav.fusion.graph import GraphConfig, run_graph, run_pose_graph
from auvnav.fusion.graph import _models as M
from auvnav.fusion.graph.smoother import kernel_width
from auvnav.geometry import interp_rotations, interp_vectors
from auvnav.types import RelativeMotions
from test_fusion_truth import make_bundle

RNG = np.random.default_rng(7)


def _rot(rng):
    return Rotation.from_rotvec(rng.normal(0, 0.4, 3)).as_matrix()


def _state(rng):
    return {
        "R": Rotation.from_euler("ZYX", [1.0, 0.2, -0.3]).as_matrix(),
        "p": rng.normal(0, 3, 3),
        "v": rng.normal(0, 1, 3),
        "ba": rng.normal(0, 0.01, 3),
        "bg": rng.normal(0, 0.001, 3),
        "dev": rng.normal(0, 0.02, 4),
        "db": rng.normal(0, 0.05, 1),
    }


def _aiding_case(rng, kind, kwid):
    n = 3
    c = {
        "v_tau": rng.uniform(0, 0.8, n), "v_dR": np.stack([_rot(rng) for _ in range(n)]),
        "v_dv": rng.normal(0, 0.3, (n, 3)), "v_Jva": rng.normal(0, 0.3, (n, 3, 3)), "v_w": rng.normal(0, 0.2, (n, 3)),
        "v_z": rng.normal(0, 1, (n, 3)), "v_valid": np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], bool),
        "v_sig": None, "r_bd": np.array([0.3, -0.1, 0.2]), "R_bd": _rot(rng),
        "d_tau": rng.uniform(0, 0.8, n), "d_dR": np.stack([_rot(rng) for _ in range(n)]),
        "d_dp": rng.normal(0, 0.3, (n, 3)), "d_Jpa": rng.normal(0, 0.3, (n, 3, 3)), "d_z": rng.normal(0, 3, n),
        "r_dep": np.array([-0.2, 0.1, 0.4]),
        "h_dR": np.stack([_rot(rng) for _ in range(n)]), "h_z": rng.uniform(-3, 3, n),
        "q_dR": np.stack([_rot(rng) for _ in range(n)]), "q_z": rng.normal(0, 0.3, (n, 2)),
    }  # fmt: skip
    c["v_sig"] = 0.01 + 0.002 * np.linalg.norm(c["v_z"], axis=1)  # each sample's noise (dvl_sample_sigma)
    m = int(c["v_valid"].sum()) + n + n + 2 * n

    def ev(s):
        return M.aiding_eval(
            s["R"], s["p"], s["v"], s["ba"], s["bg"], s["dev"], s["db"], np.zeros(4), np.array([0, 0, 9.81]), kind,
            np.full(4, kwid), c["v_tau"], c["v_dR"], c["v_dv"], c["v_Jva"], c["v_w"], c["v_z"], c["v_valid"],
            c["v_sig"], c["r_bd"], c["R_bd"], 0, n, c["d_tau"], c["d_dR"], c["d_dp"], c["d_Jpa"], c["d_z"], 0.05,
            c["r_dep"], 0, n, c["h_dR"], c["h_z"], 0.02, 0, n, c["q_dR"], c["q_z"], 0.01, 0, n, m,
        )  # fmt: skip

    return ev


def _perturb(s, i, eps):
    """State perturbed along the i-th of the 20 tangent directions (GTSAM's Pose3 chart for the pose)."""
    s = {k: np.array(v, dtype=float, copy=True) for k, v in s.items()}
    d = np.zeros(20)
    d[i] = eps
    pose = gtsam.Pose3(gtsam.Rot3(s["R"]), s["p"]).retract(d[:6])
    s["R"], s["p"] = pose.rotation().matrix(), pose.translation()
    s["v"] = s["v"] + d[6:9]
    s["ba"] = s["ba"] + d[9:12]
    s["bg"] = s["bg"] + d[12:15]
    s["dev"] = s["dev"] + d[15:19]
    s["db"] = s["db"] + d[19:20]
    return s


@pytest.mark.parametrize(("kind", "kwid"), [(M.KERNEL_NONE, 3.0), (M.KERNEL_HUBER, 1.0), (M.KERNEL_CAUCHY, 1.0)])
def test_aiding_jacobian_matches_finite_differences(kind, kwid):
    """DVL (lever arm, partial lock), depth (lever arm, offset), compass (deviation) and roll/pitch rows, each
    predicted through the keyframe's IMU increments, with and without a kernel (residuals far outside it)."""
    rng = np.random.default_rng(3)
    ev = _aiding_case(rng, kind, kwid)
    s = _state(rng)
    r, J, blk, bn = ev(s)
    assert (bn > kwid).sum() > 5  # the kernels are active on most rows
    Jn = np.zeros((r.size, 20))
    eps = 1e-6
    for i in range(20):
        rp = ev(_perturb(s, i, eps))[0]
        rm = ev(_perturb(s, i, -eps))[0]
        Jn[:, i] = (rp - rm) / (2 * eps)
    np.testing.assert_allclose(J[:, :20], Jn, rtol=1e-5, atol=1e-5 * np.abs(Jn).max())
    if kind != M.KERNEL_NONE:
        # the returned residual's squared norm is twice the robust cost of each block
        rows = [(int(a), int(a + d)) for _, a, d in blk]
        for (a, b), sn in zip(rows, bn, strict=True):
            rho = sn**2 / 2 if kind == M.KERNEL_HUBER and sn <= kwid else None
            if kind == M.KERNEL_HUBER and sn > kwid:
                rho = kwid * sn - kwid**2 / 2
            if kind == M.KERNEL_CAUCHY:
                rho = kwid**2 / 2 * np.log1p((sn / kwid) ** 2)
            assert np.sum(r[a:b] ** 2) == pytest.approx(2 * rho, rel=1e-9)


def _bare(b):
    return dataclasses.replace(b, imu=None, dvl=None, depth=None, heading=None, attitude=None, truth=None)


def test_square_loop_spreads_the_misclosure_as_the_closed_form():
    """Square of 4 x 10 steps of 1 m (exact yaw), planted odometry errors, one closure back to the start: the
    misclosure w is spread over the 40 steps as linear least squares says, each step corrected by
    -sigma^2 / (N sigma^2 + sigma_L^2) w, and the start stays at its prior."""
    b = _bare(make_bundle(10.0, seed=0))
    rng = np.random.default_rng(11)
    N, so, sl = 40, 0.05, 0.02
    t = np.arange(N + 1, dtype=float)
    dyaw = np.where(np.arange(N) % 10 == 9, np.pi / 2, 0.0)
    d = np.column_stack([np.ones(N), np.zeros(N)]) + rng.normal(0, so, (N, 2))
    cov = np.tile(np.diag([so**2, so**2, 1e-8]), (N, 1, 1))
    odo = RelativeMotions(t[:-1], t[1:], np.column_stack([d, dyaw]), cov, "camera")
    loop = RelativeMotions(
        np.array([0.0]), np.array([float(N)]), np.zeros((1, 3)), np.diag([sl**2, sl**2, 1e-8])[None], "camera_loop"
    )
    init = InitialState(0.0, np.zeros(3), np.zeros(3), Rotation.identity(), "test")
    gc = GraphConfig(odometry_kernel="none", loop_kernel="none", pose_graph_motion_sigma_m_s=1e3)
    res = run_pose_graph(b, FusionConfig(), relative=[odo, loop], initial=init, graph=gc)
    # closed form: steps in n (yaw before step i), misclosure, spread
    th = np.concatenate([[0.0], np.cumsum(dyaw)])[:-1]
    c, s = np.cos(th), np.sin(th)
    dn = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])
    w = dn.sum(axis=0)  # p_N - p_0 by odometry; the closure says 0
    dn_c = dn - so**2 / (N * so**2 + sl**2) * w
    p = np.vstack([[0.0, 0.0], np.cumsum(dn_c, axis=0)])
    assert np.linalg.norm(w) > 0.1
    np.testing.assert_allclose(res.trajectory.pos_n[:, :2], p, atol=1e-4)
    # the closure's own residual is what is left: sigma_L^2 / (N sigma^2 + sigma_L^2) of the misclosure
    rep = res.report.factors["camera_loop"]
    assert rep.norm[0] == pytest.approx(np.linalg.norm(w) * sl / (N * so**2 + sl**2), rel=1e-3)


@pytest.mark.parametrize("per_dof", [False, True])
def test_planted_wrong_loop_is_downweighted(per_dof):
    """A loop closure 3 m off in a square loop: the Cauchy kernel gives it a small weight, keeps the path, and the
    report says so; without the kernel the wrong closure bends the path. The same with the kernel width read per
    dof (``kernel_width_per_dof``: 2.83 on the 3-dof norm)."""
    b = _bare(make_bundle(10.0, seed=0))
    N, so = 40, 0.02
    t = np.arange(N + 1, dtype=float)
    dyaw = np.where(np.arange(N) % 10 == 9, np.pi / 2, 0.0)
    d = np.column_stack([np.ones(N), np.zeros(N), dyaw])
    odo = RelativeMotions(t[:-1], t[1:], d, np.tile(np.diag([so**2, so**2, 1e-6]), (N, 1, 1)), "camera")
    good = (0.0, float(N), [0.0, 0.0, 0.0])
    bad = (5.0, 35.0, [3.0, 5.0, -np.pi / 2])  # truth: 0 m, 5 m, -90 deg
    t0 = np.array([bad[0], good[0]])
    t1 = np.array([bad[1], good[1]])
    lcov = np.tile(np.diag([0.05**2, 0.05**2, 1e-4]), (2, 1, 1))
    loops = RelativeMotions(t0, t1, np.array([bad[2], good[2]]), lcov, "camera_loop")
    init = InitialState(0.0, np.zeros(3), np.zeros(3), Rotation.identity(), "test")
    th = np.concatenate([[0.0], np.cumsum(dyaw)])[:-1]
    truth = np.vstack([[0.0, 0.0], np.cumsum(np.column_stack([np.cos(th), np.sin(th)]), axis=0)])
    robust = run_pose_graph(
        b,
        relative=[odo, loops],
        initial=init,
        graph=GraphConfig(pose_graph_motion_sigma_m_s=1e3, kernel_width_per_dof=per_dof),
    )
    plain = run_pose_graph(
        b, relative=[odo, loops], initial=init, graph=GraphConfig(loop_kernel="none", pose_graph_motion_sigma_m_s=1e3)
    )
    rep = robust.report.factors["camera_loop"]
    wrong = rep.t0 == 5.0
    assert rep.weight[wrong][0] < 0.01 and rep.weight[~wrong][0] > 0.9
    assert robust.report.downweighted["camera_loop"] == 1
    assert robust.rejected["camera_loop"] == 1
    e_r = np.abs(robust.trajectory.pos_n[:, :2] - truth).max()
    e_p = np.abs(plain.trajectory.pos_n[:, :2] - truth).max()
    assert e_r < 0.05 and e_p > 0.5


def test_kernel_width_per_dof_keeps_the_one_dof_tail_probability():
    """The per-dof width is the m-dof norm with the 1-dof tail of k sigmas; off, k itself; 1 dof, k either way."""
    for k in (1.0, 2.0, 3.0, 5.0):
        assert kernel_width(k, 1, True) == k and kernel_width(k, 3, False) == k
        for m in (2, 3, 6):
            w = kernel_width(k, m, True)
            assert chi2.sf(w * w, m) == pytest.approx(chi2.sf(k * k, 1), rel=1e-9)
    assert kernel_width(2.0, 3, True) == pytest.approx(2.8328, abs=1e-4)
    assert kernel_width(3.0, 3, True) == pytest.approx(3.7625, abs=1e-4)
    # a correct 3-dof row (whitened N(0, I)) passes a width of 2 on its norm 26 % of the time, 2.83 as often as a
    # 1-dof residual passes 2 sigmas (4.6 %)
    z = np.linalg.norm(np.random.default_rng(5).normal(size=(200_000, 3)), axis=1)
    assert np.mean(z > 2.0) == pytest.approx(0.2615, abs=0.005)
    assert np.mean(z > kernel_width(2.0, 3, True)) == pytest.approx(0.0455, abs=0.002)


@pytest.mark.parametrize("kname", ["cauchy", "huber"])
def test_correct_loop_at_chi2_1_5_kept_with_per_dof_width(kname):
    """Exact odometry around a square, two correct loops with planted errors of chi^2/3 = 1.5 (whitened norm
    2.12, as likely as any correct 3-dof row at the 0.26 tail) and one loop 1 m off. With the width 2 on the
    norm the correct loops sit past the kernel's bend (Cauchy weight 0.49: counted down-weighted; Huber 0.97); read
    per dof (2.83 on the 3-dof norm) they keep weight 0.66 (Cauchy) and 1 (Huber), and the wrong loop is still
    down-weighted to nothing. Each reported weight is the kernel's at the reported norm (closed form)."""
    b = _bare(make_bundle(10.0, seed=0))
    N, so, sl = 40, 0.001, 0.05
    t = np.arange(N + 1, dtype=float)
    dyaw = np.where(np.arange(N) % 10 == 9, np.pi / 2, 0.0)
    d = np.column_stack([np.ones(N), np.zeros(N), dyaw])
    odo = RelativeMotions(t[:-1], t[1:], d, np.tile(np.diag([so**2, so**2, 1e-8]), (N, 1, 1)), "camera")
    e = 1.5 * sl  # (1.5, 1.5, 0) sigmas: chi^2 4.5, chi^2/3 1.5
    init = InitialState(0.0, np.zeros(3), np.zeros(3), Rotation.identity(), "test")
    th = np.concatenate([[0.0], np.cumsum(dyaw)])
    xy = np.vstack([[0.0, 0.0], np.cumsum(np.column_stack([np.cos(th[:-1]), np.sin(th[:-1])]), axis=0)])

    def rel(i, j, err):
        c, s_ = np.cos(th[i]), np.sin(th[i])
        dx, dy = xy[j] - xy[i]
        true = np.array([c * dx + s_ * dy, -s_ * dx + c * dy, np.angle(np.exp(1j * (th[j] - th[i])))])
        return true + np.asarray(err)

    # two correct loops (planted errors of 2.12 sigmas) and one 1 m off
    deltas = np.array([rel(5, 25, [1.0, 0.0, 0.0]), rel(12, 32, [e, -e, 0.0]), rel(0, 40, [e, e, 0.0])])
    loops = RelativeMotions(
        np.array([5.0, 12.0, 0.0]),
        np.array([25.0, 32.0, 40.0]),
        deltas,
        np.tile(np.diag([sl**2, sl**2, 0.01**2]), (3, 1, 1)),
        "camera_loop",
    )
    out = {}
    for per_dof in (False, True):
        gc = GraphConfig(
            loop_kernel=kname, odometry_kernel="none", pose_graph_motion_sigma_m_s=1e3, kernel_width_per_dof=per_dof
        )
        res = run_pose_graph(b, relative=[odo, loops], initial=init, graph=gc)
        rep = res.report.factors["camera_loop"]
        w = kernel_width(2.0, 3, per_dof)
        kid = M.KERNEL_CAUCHY if kname == "cauchy" else M.KERNEL_HUBER
        for s_, wt in zip(rep.norm, rep.weight, strict=True):
            assert wt == pytest.approx(M.kernel_weight(s_, kid, w), rel=1e-9)
        order = np.argsort(rep.t0)  # t0 0, 5 (the wrong loop), 12
        out[per_dof] = (rep.norm[order], rep.weight[order], res.report.downweighted["camera_loop"])
        # the tight odometry holds the path: the correct loops' residuals are about their planted errors
        np.testing.assert_allclose(rep.norm[order][[0, 2]], np.sqrt(4.5), rtol=0.05)
        # the wrong loop: 20 sigmas off, weight 0.02 (Cauchy) or 0.14 (Huber) at the wider width
        assert rep.norm[order][1] == pytest.approx(20.0, rel=0.02)
        assert rep.weight[order][1] < (0.03 if kname == "cauchy" else 0.15)
    (_, w0, n0), (_, w1, n1) = out[False], out[True]
    if kname == "cauchy":
        assert np.all(w0[[0, 2]] < 0.5) and n0 == 3  # the correct loops counted down-weighted
        assert np.all(w1[[0, 2]] > 0.6) and n1 == 1  # only the wrong one
    else:
        assert np.all(w0[[0, 2]] < 0.99) and n0 == 1  # past the bend at 2
        np.testing.assert_array_equal(w1[[0, 2]], 1.0)
        assert n1 == 1


@pytest.fixture(scope="module")
def no_loop_mission():
    return make_bundle(120.0, seed=2)


def test_graph_agrees_with_rts_without_loops(no_loop_mission):
    """IMU + DVL + depth + compass: the graph and the RTS smoother estimate the same path (their difference inside
    the smoothed covariances at every keyframe) and both are consistent with the truth."""
    b = no_loop_mission
    rts = run_filter(b, FusionConfig(), smooth=True).smoothed
    g = run_graph(b, FusionConfig())
    tr = g.trajectory
    s = interp_vectors(rts.t, rts.pos_n, tr.t)
    sc = interp_vectors(rts.t, rts.pos_cov_n.reshape(-1, 9), tr.t).reshape(-1, 3, 3)
    d = tr.pos_n - s
    m2 = np.einsum("ni,nij,nj->n", d, np.linalg.inv(sc), d)
    assert np.all(m2 < 3.0)  # far inside 1 sigma (3 dof): the two smoothers agree
    # the marginal sigmas are those of the RTS (same model) within 15 %
    ratio = np.sqrt(np.trace(tr.pos_cov_n, axis1=1, axis2=2) / np.trace(sc, axis1=1, axis2=2))
    assert 0.85 < np.median(ratio) < 1.15
    pt = interp_vectors(b.truth.t, b.truth.pos_n, tr.t)
    e = tr.pos_n - pt
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(tr.pos_cov_n), e)
    assert np.mean(nees) < 3.0 * 2.0
    yaw_t = interp_rotations(b.truth.t, b.truth.att, tr.t).as_euler("ZYX")[:, 0]
    dyaw = np.angle(np.exp(1j * (tr.att.as_euler("ZYX")[:, 0] - yaw_t)))
    assert np.abs(dyaw).max() < 4 * np.sqrt(tr.att_cov[:, 2, 2]).max()
    assert g.report.downweighted.get("dvl", 0) <= 2
    assert g.report.error_final < g.report.error_initial


@pytest.mark.slow
def test_isam2_matches_batch():
    """iSAM2, one update per 10 keyframes, ends at the batch Levenberg-Marquardt solution and marginals."""
    b = make_bundle(40.0, seed=2)
    lm = run_graph(b, graph=GraphConfig(solver="lm", keyframe_s=2.0))
    inc = run_graph(b, graph=GraphConfig(solver="isam2", keyframe_s=2.0))
    np.testing.assert_allclose(inc.trajectory.pos_n, lm.trajectory.pos_n, atol=5e-3)
    np.testing.assert_allclose(inc.trajectory.pos_cov_n, lm.trajectory.pos_cov_n, rtol=0.05, atol=1e-5)


def test_backend_graph_through_the_seam():
    """``[fusion] backend = "graph"``: estimate(build_problem(...)) runs the graph and returns its result."""
    from auvnav.fusion import build_problem, estimate
    from auvnav.fusion.graph import GraphResult

    b = make_bundle(30.0, seed=3)
    cfg = FusionConfig(backend="graph", graph={"keyframe_s": 2.0})
    res = estimate(build_problem(b, cfg, sensors=("imu", "dvl", "depth", "heading")))
    assert isinstance(res, GraphResult)
    assert res.report.keyframes == 16
    assert res.smoothed is res.trajectory and res.trajectory.pos_cov_n is not None
    assert set(res.diagnostics) >= {"dvl", "depth", "heading"}


def test_pose_graph_without_imu():
    """No IMU: camera odometry (frame i to i+3) and a loop closure alone give a smoothed path within 0.5 % of the
    distance; with DVL dead reckoning and the compass it is no worse than the same dead reckoning integrated
    directly; the marginal covariances are of a consistent size."""
    from auvnav.fusion import dead_reckoning
    from test_fusion_relative import _relative_from_truth

    b = make_bundle(120.0, seed=6)
    rng = np.random.default_rng(6)
    tc = np.arange(0.3, 119.0, 1.0)
    sig = [0.02, 0.02, np.deg2rad(0.3)]
    cam = _relative_from_truth(b.truth, tc[:-3], tc[3:], sig, rng, "camera")
    loop = _relative_from_truth(b.truth, np.array([1.0]), np.array([118.0]), sig, rng, "camera_loop")
    nb = dataclasses.replace(b, imu=None)

    def rms(tr):
        pt = interp_vectors(b.truth.t, b.truth.pos_n, tr.t)
        return float(np.sqrt(np.mean(np.sum((tr.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))

    cam_only = run_graph(dataclasses.replace(nb, dvl=None), FusionConfig(), relative=[cam, loop])
    assert rms(cam_only.trajectory) < 0.005 * b.truth.distance
    res = run_graph(nb, FusionConfig(), relative=[cam, loop])
    assert rms(res.trajectory) <= 1.05 * rms(dead_reckoning(nb))
    tr = res.trajectory
    d = tr.pos_n[:, :2] - interp_vectors(b.truth.t, b.truth.pos_n, tr.t)[:, :2]
    nees = np.einsum("ni,nij,nj->n", d, np.linalg.inv(tr.pos_cov_n[:, :2, :2]), d)
    assert 0.1 < np.mean(nees) < 3 * 2.0
    assert res.report.solver.startswith("lm (pose graph)")


def test_python_levenberg_marquardt_matches_gtsam_optimizer():
    """The Python-driven LM (``_solve``) reaches GTSAM's own LM solution on a nonlinear Pose2 loop with custom
    factors (range measurements), from a perturbed start."""
    from auvnav.fusion.graph._solve import levenberg_marquardt

    rng = np.random.default_rng(3)
    n = 12
    truth = [gtsam.Pose2(5 * np.cos(2 * np.pi * k / n), 5 * np.sin(2 * np.pi * k / n), 2 * np.pi * k / n + np.pi / 2)
             for k in range(n)]  # fmt: skip
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose2(0, truth[0], gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    odo = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.05]))
    for k in range(n):
        d = truth[k].between(truth[(k + 1) % n])
        g.add(gtsam.BetweenFactorPose2(k, (k + 1) % n, d, odo))

    def rng_factor(k, z):
        def err(this, values, H):
            p = values.atPose2(k).translation()
            r = float(np.hypot(*p))
            if H is not None:
                R = values.atPose2(k).rotation().matrix()
                H[0] = np.concatenate([(p / r) @ R, [0.0]])[None, :]
            return np.array([r - z])

        return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, 0.05), [k], err)

    for k in range(n):
        g.add(rng_factor(k, 5.0 + rng.normal(0, 0.05)))
    v = gtsam.Values()
    for k, p in enumerate(truth):
        v.insert(k, p.compose(gtsam.Pose2(*rng.normal(0, [0.5, 0.5, 0.2]))))
    ours = levenberg_marquardt(g, v, max_iterations=100, relative_tolerance=1e-12)
    peer = gtsam.LevenbergMarquardtOptimizer(g, v, gtsam.LevenbergMarquardtParams()).optimize()
    assert ours.converged and ours.error_final < 1e-2 * ours.error_initial
    assert ours.error_final <= g.error(peer) * (1 + 1e-6)
    for k in range(n):
        np.testing.assert_allclose(ours.values.atPose2(k).translation(), peer.atPose2(k).translation(), atol=1e-5)
        assert abs(ours.values.atPose2(k).theta() - peer.atPose2(k).theta()) < 1e-6
