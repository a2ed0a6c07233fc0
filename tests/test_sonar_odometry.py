"""Sonar odometry on planted-truth scans, the sonar-only trajectory, the sonar map and the figures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import EstimationError
from auvnav.geometry import se2_between, se2_compose, se2_inverse
from auvnav.sonar import (
    SonarConfig,
    build_sonar_map,
    compose_relative_motions,
    sonar_relative_motions,
    sonar_trajectory,
)
from auvnav.sonar.odometry import constant_rate_trajectory
from auvnav.sonar.scans import fitted_poses, planar_poses, sensor_pose_b
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import Mount, RelativeMotions, SonarPings, SonarSpec, Trajectory

STEP = math.radians(1.8)


def moving_mission(*, v=0.15, yaw_rate_deg=0.5, n_scans=5, seed=0):
    """A head sweeping a 135 deg sector back and forth on a vehicle moving through a scatterer pool."""
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.0, 0.0)), max_range_m=20.0, n_bins=200)
    scene = pool_scene(rng=seed, size_m=(30.0, 24.0), n_objects=40)
    n = 76 * n_scans
    t = np.arange(n) * 0.1
    ang = sweep_angles(n, step=STEP, sector=math.radians(135), center=0.0)
    tt = np.linspace(-1.0, t[-1] + 1.0, 400)
    yaw = math.radians(yaw_rate_deg) * tt
    dt = np.gradient(tt)
    pos = np.column_stack([-4.0 + np.cumsum(dt * v * np.cos(yaw)), -1.0 + np.cumsum(dt * v * np.sin(yaw))])
    body = np.column_stack([pos, yaw])
    head = se2_compose(body, sensor_pose_b(spec))
    pings = render_pings(t, ang, (tt, head), scene, n_bins=200, bin_size=0.1, rng=seed + 1)
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, 0 * yaw, 0 * yaw]))
    truth = Trajectory(tt, np.column_stack([pos, np.zeros(tt.size)]), att=att, name="truth")
    return pings, spec, truth


def motion_errors(rm, truth):
    err = []
    for k in range(len(rm)):
        pp = planar_poses(truth, np.array([rm.t0[k], rm.t1[k]]))
        d = se2_between(pp[0], pp[1])
        err.append((np.hypot(*(rm.delta[k, :2] - d[:2])), math.degrees(abs(rm.delta[k, 2] - d[2])), np.hypot(*d[:2])))
    return np.array(err)


@pytest.fixture(scope="module")
def mission():
    return moving_mission()


def test_motion_compensated_pairs_recover_planted_motion(mission):
    pings, spec, truth = mission
    rm, rep = sonar_relative_motions(pings, spec, SonarConfig(), trajectory=truth)
    assert rep.n_scans == 5 and rep.motion_compensated
    assert len(rm) >= 3 and rm.source == "sonar"
    e = motion_errors(rm, truth)
    # the target: <= 0.05 m + 2 % of the motion and <= 0.3 deg, median
    assert np.median(e[:, 0]) <= 0.05 + 0.02 * np.median(e[:, 2])
    assert np.median(e[:, 1]) <= 0.3
    mids = {s.t_mid for s in rep.scans}
    assert all(t in mids for t in rm.t0) and all(t in mids for t in rm.t1)  # between scan mid-times


def test_self_compensation_beats_none(mission):
    pings, spec, truth = mission
    none, _ = sonar_relative_motions(pings, spec, SonarConfig(motion_compensation=False))
    own, _ = sonar_relative_motions(pings, spec, SonarConfig())
    e_none = np.median(motion_errors(none, truth)[:, 0])
    e_own = np.median(motion_errors(own, truth)[:, 0])
    assert e_own < e_none
    assert e_own <= 0.1


def test_self_compensated_points_do_not_follow_a_wrong_twist():
    """A still head; the self-compensation handed a twist of 0.1 m/s to starboard (as the previous pair's motion
    would be, were it wrong): the point matcher measures about zero, rather than staying near the 0.76 m per pair
    the twist predicts (0.32 m median when the twist was also the ICP's start; 0.24 m with 'maxima' returns)."""
    from auvnav.sonar import build_scans, filter_pings
    from auvnav.sonar.odometry import _register_self_compensated, _self_compensation_matchers

    pings, spec, _ = moving_mission(v=0.0, yaw_rate_deg=0.0, n_scans=4)
    cfg = SonarConfig(matcher="points")
    f, _ = filter_pings(pings, cfg)
    scans = build_scans(f, cfg)
    _, sector = _self_compensation_matchers(cfg)
    t = []
    for a, b in zip(scans[:-1], scans[1:], strict=True):
        m = _register_self_compensated(a, b, sector, spec, None, np.array([0.0, 0.1, 0.0]), 2)
        assert m, m.reason
        t.append(math.hypot(*m.delta_s[:2]))
    assert np.median(t) < 0.2


def test_compose_and_sonar_trajectory_follow_the_chain():
    d = np.array([[1.0, 0.0, math.pi / 2], [1.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0]])
    cov = np.repeat((np.eye(3) * 1e-4)[None], 3, axis=0)
    rm = RelativeMotions(np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 3.0]), d, cov, source="sonar")
    t, poses, covs = compose_relative_motions(rm)
    np.testing.assert_allclose(t, [0, 1, 2, 3])
    np.testing.assert_allclose(poses[-1], [0.0, 1.0, -math.pi], atol=1e-12)  # forward, left turn, forward, ...
    assert np.all(np.diff([np.trace(c) for c in covs]) > 0)  # uncertainty grows along the chain
    tr = sonar_trajectory(rm, start_pose=np.array([5.0, -2.0, 0.0]))
    np.testing.assert_allclose(tr.pos_n[-1, :2], [5.0, -1.0], atol=1e-12)
    assert tr.pos_cov_n.shape == (4, 3, 3)
    with pytest.raises(EstimationError, match="no accepted scan registration"):
        compose_relative_motions(RelativeMotions(np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3))))


def test_gap_is_bridged_with_constant_velocity():
    cov = np.eye(3) * 1e-4
    rm = RelativeMotions(
        np.array([0.0, 2.0]), np.array([1.0, 3.0]), np.array([[1.0, 0, 0], [1.0, 0, 0]]), np.stack([cov, cov])
    )
    t, poses, _ = compose_relative_motions(rm)
    np.testing.assert_allclose(t, [0, 1, 2, 3])
    np.testing.assert_allclose(poses[:, 0], [0, 1, 2, 3])


def test_constant_rate_trajectory_is_the_se2_exponential():
    tr = constant_rate_trajectory(np.array([1.0, 0.0, math.pi / 2]), 0.0, 0.0, 1.0, n=101)
    p = planar_poses(tr, np.array([1.0]))[0]
    np.testing.assert_allclose(p, [2 / math.pi, 2 / math.pi, math.pi / 2], atol=1e-4)  # quarter circle


def test_sonar_map_puts_walls_where_the_pool_is(mission):
    pings, spec, truth = mission
    m = build_sonar_map(pings, spec, truth, SonarConfig(map_cell_m=0.25))
    assert m.intensity.shape == m.hits.shape == m.observed.shape
    occ = m.occupancy
    i = int(round((15.0 - m.origin_n[0]) / m.cell_m))  # the north wall at x = +15 m
    row = np.nan_to_num(occ[max(i - 1, 0) : i + 2]).max(axis=0)
    inside = np.nan_to_num(occ[int(round((0.0 - m.origin_n[0]) / m.cell_m))])
    assert row.max() > 0.2 and row.mean() > inside.mean()
    small = build_sonar_map(pings, spec, truth, SonarConfig(map_cell_m=0.01, map_max_cells=10_000))
    assert small.intensity.size <= 10_000 and small.cell_m > 0.01  # memory bound: the cell grows


def test_figures_render(mission, tmp_path):
    pytest.importorskip("matplotlib")
    from auvnav.plot.sonar import fig_consecutive_scans, fig_range_bin_map, fig_sonar_map, save_figure

    pings, spec, truth = mission
    rm, rep = sonar_relative_motions(pings, spec, SonarConfig(), trajectory=truth)
    s = rep.scans
    p1 = save_figure(fig_range_bin_map(s[1]), tmp_path / "fig6.png")
    p2 = save_figure(fig_consecutive_scans(s[1], s[2], match=rep.matches[1]), tmp_path / "fig8.png")
    m = build_sonar_map(pings, spec, truth)
    p3 = save_figure(
        fig_sonar_map(m, [truth, sonar_trajectory(rm, start_pose=planar_poses(truth, rm.t0[:1])[0])]),
        tmp_path / "fig9.png",
    )
    for p in (p1, p2, p3):
        assert p.stat().st_size > 5000 and p.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_simulated_pool_with_and_without_motion_compensation():
    """auvnav.sim's pool (2.5-D echo model, speckle, crosstalk, ghosts): compensation is what makes it work."""
    sim = pytest.importorskip("auvnav.sim")
    cfg = sim.make_sim_config({"camera": {"enabled": False}, "trajectory": {"speed_m_s": 0.4}}, duration_s=120)
    b = sim.simulate(cfg, seed=1).bundle
    if b.sonar is None:
        pytest.skip("this simulator build writes no sonar stream")
    none, _ = sonar_relative_motions(b.sonar, b.meta.sonar, SonarConfig(motion_compensation=False))
    comp, rep = sonar_relative_motions(b.sonar, b.meta.sonar, SonarConfig(), trajectory=b.truth)
    e_none = motion_errors(none, b.truth)
    e_comp = motion_errors(comp, b.truth)
    assert rep.n_accepted >= 0.6 * rep.n_pairs
    assert np.median(e_comp[:, 0]) <= 0.05 + 0.02 * np.median(e_comp[:, 2]) + 0.01
    assert np.median(e_comp[:, 1]) <= 0.3
    assert np.median(e_none[:, 0]) > 3 * np.median(e_comp[:, 0])
    # no scale bias once slant ranges are projected on the floor with the altimeter (its mount included); the
    # whole-image correlation of before was 3-4 % short on this run
    alt, _ = sonar_relative_motions(
        b.sonar, b.meta.sonar, SonarConfig(), trajectory=b.truth, altitude=b.altimeter, altimeter=b.meta.altimeter
    )
    assert abs(motion_scale(alt, b.truth)[0] - 1.0) < 0.01
    whole, _ = sonar_relative_motions(
        b.sonar, b.meta.sonar, SonarConfig(footprint="off", rotation_method="search"), trajectory=b.truth
    )
    assert motion_scale(whole, b.truth)[0] < 0.975


@pytest.mark.slow
@pytest.mark.parametrize("compensation", ["aided_ins", "dead_reckoning"])
def test_simulated_pool_covariance_is_consistent(compensation):
    """The declared covariance (curvature part + model floors) against the rows' errors on pool runs whose seeds did
    not set the floors: NEES mean near 3 for 3 dof, most inside the 95 % bound. Two compensation trajectories: the
    pipeline's (the prior aided-INS pass, ``pipeline.frontends``' ``prior_pass``, with the default scan-alone pose
    fit, slant ranges projected on the floor with the altimeter) and DVL + compass dead reckoning with the
    three-scan fit that averages its compass noise.

    Each run is 300 s, the whole lane pattern (lanes and lane-end turns). Measured: NEES mean 3.17 (aided INS) and
    2.73 (dead reckoning), 92-94 % inside; seeds 6 and 7 give 3.52 (without the floor projection) and 2.62. Over
    the first 120 s alone (the first lanes and a turn) the dead-reckoning rows read 1.70 and the aided-INS rows
    3.69 (the test's former bound, failing since the three-scan fit): the floors hold for the whole pattern's mix of
    lanes and turns, not for each part of it.
    """
    sim = pytest.importorskip("auvnav.sim")
    fusion = pytest.importorskip("auvnav.fusion")
    from auvnav.geometry import wrap_angle
    from auvnav.pipeline.frontends import fusion_sensors

    nees = []
    for seed, speed in ((4, 0.4), (5, 0.3)):
        cfg = sim.make_sim_config(
            {"camera": {"enabled": False}, "trajectory": {"speed_m_s": speed, "turn_speed_m_s": min(speed, 0.4)}},
            duration_s=300,
        )
        b = sim.simulate(cfg, seed=seed).bundle
        if b.sonar is None:
            pytest.skip("this simulator build writes no sonar stream")
        if compensation == "aided_ins":
            used = tuple(s for s in ("imu", "dvl", "depth", "heading", "attitude") if getattr(b, s) is not None)
            traj = fusion.run_filter(b, fusion.FusionConfig(), sensors=fusion_sensors(used, relative=False)).trajectory
            scfg, alt = SonarConfig(), {"altitude": b.altimeter, "altimeter": b.meta.altimeter}
        else:
            traj = fusion.dead_reckoning(b)
            scfg, alt = SonarConfig(pose_fit_window=3.0), {}  # a noisy compass in every sample: three scans average it
        rm, rep = sonar_relative_motions(b.sonar, b.meta.sonar, scfg, trajectory=traj, **alt)
        assert rep.n_accepted >= 0.9 * rep.n_pairs
        for k in range(len(rm)):
            pp = planar_poses(b.truth, np.array([rm.t0[k], rm.t1[k]]))
            e = rm.delta[k] - se2_between(pp[0], pp[1])
            e[2] = wrap_angle(e[2])
            nees.append(float(e @ np.linalg.solve(rm.cov[k], e)))
    nees = np.array(nees)
    assert 2.0 < nees.mean() < 4.0
    assert np.mean(nees < 7.815) >= 0.85  # chi-square(3) 95 % bound


def floor_mission(*, seed=0, n_scans=12, v=0.4, yaw_rate_deg=0.5):
    """A 135 deg sector swept in 3.5 s at 0.4 m/s (1.4 m per sweep) over a gravel floor (3 scatterers per m^2),
    lit by a vertical beam fixed to the head: the echo strength follows a range window centred at 9 m
    (``exp(-(r - 9)^2 / (2 3^2))``), as a down-tilted beam lights a flat floor. Content therefore leaves the
    footprint at the far edge and is weighted by a head-fixed envelope: both pull a plain correlation towards
    zero motion."""
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.0, 0.0)), max_range_m=20.0, n_bins=200)
    rng = np.random.default_rng(seed)
    xy, refl = pool_scene(rng=seed, size_m=(60.0, 40.0), n_objects=60)
    k = 3 * 60 * 40
    scene = (np.r_[xy, rng.uniform([-30, -20], [30, 20], (k, 2))], np.r_[refl, rng.uniform(0.05, 0.3, k)])
    n = 76 * n_scans
    t = np.arange(n) * 0.046
    ang = sweep_angles(n, step=STEP, sector=math.radians(135), center=0.0)
    tt = np.linspace(-1.0, t[-1] + 1.0, 800)
    yaw = math.radians(yaw_rate_deg) * tt
    dt = np.gradient(tt)
    pos = np.column_stack([-12.0 + np.cumsum(dt * v * np.cos(yaw)), -1.0 + np.cumsum(dt * v * np.sin(yaw))])
    head = se2_compose(np.column_stack([pos, yaw]), sensor_pose_b(spec))
    p = render_pings(t, ang, (tt, head), scene, n_bins=200, bin_size=0.1, rng=seed + 1, speckle=False, noise=0.0)
    env = np.exp(-0.5 * ((np.arange(200) * 0.1 - 9.0) / 3.0) ** 2)
    pings = SonarPings(p.t, p.angle, (p.bins * env[None, :]).astype(np.float32), None, 0.0, 0.1)
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, 0 * yaw, 0 * yaw]))
    return pings, spec, Trajectory(tt, np.column_stack([pos, np.zeros(tt.size)]), att=att, name="truth")


def motion_scale(rm, truth):
    """Least-squares scale of the measured translations on the true ones (1: unbiased), and the true motions."""
    d = np.array([se2_between(*planar_poses(truth, np.array([a, b]))) for a, b in zip(rm.t0, rm.t1, strict=True)])
    return float(np.sum(rm.delta[:, :2] * d[:, :2]) / np.sum(d[:, :2] ** 2)), d


def test_planted_motion_has_no_scale_bias():
    """Regression of the measured on the planted displacement over a run: the scale is 1 within 0.5 %."""
    pings, spec, truth = floor_mission()
    rm, rep = sonar_relative_motions(pings, spec, SonarConfig(), trajectory=truth)
    assert rep.n_accepted >= 11
    scale, d = motion_scale(rm, truth)
    assert np.median(np.hypot(d[:, 0], d[:, 1])) == pytest.approx(1.4, abs=0.05)
    assert abs(scale - 1.0) < 0.005
    assert np.degrees(np.median(np.abs(rm.delta[:, 2] - d[:, 2]))) < 0.15
    # the former form (whole images, rotation by search, interpolated poses) is short on the same pings
    old = SonarConfig(footprint="off", rotation_method="search", pose_fit_degree=None)
    rm_old, _ = sonar_relative_motions(pings, spec, old, trajectory=truth)
    assert motion_scale(rm_old, truth)[0] < scale - 0.003


def test_fitted_poses_remove_heading_noise_but_keep_the_motion():
    """A noisy heading buffer (0.5 deg white noise at 5 Hz) is smoothed by the per-scan polynomial."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 10.0, 0.2)
    yaw = 0.05 * t + 0.01 * t**2
    noisy = yaw + np.radians(0.5) * rng.standard_normal(t.size)
    att = Rotation.from_euler("ZYX", np.column_stack([noisy, 0 * t, 0 * t]))
    traj = Trajectory(t, np.column_stack([0.4 * t, 0.1 * t**2, 0 * t]), att=att, name="dr")
    tq = np.linspace(3.0, 6.5, 50)
    fit = fitted_poses(traj, tq, 3.0, 6.5, degree=2)
    true_yaw = 0.05 * tq + 0.01 * tq**2
    raw = planar_poses(traj, tq)
    assert np.std(fit[:, 2] - true_yaw) < 0.5 * np.std(raw[:, 2] - true_yaw)
    np.testing.assert_allclose(fit[:, 0], 0.4 * tq, atol=1e-9)  # a polynomial motion is kept exactly
    np.testing.assert_allclose(fit[:, 1], 0.1 * tq**2, atol=1e-9)
    np.testing.assert_allclose(fitted_poses(traj, tq, 3.0, 6.5, degree=None), raw)


def _scan_net_rotation(degree, window, *, sigma_deg, rate_deg=3.0, draws=200, seed=11):
    """Per drawn 3.5 s scan (76 pings) on a compass-like heading (white noise at 10 Hz over a constant turn): the
    mean over the pings of the fitted heading relative to the mid-time's, less the truth's (the rotation the
    compensation gives the whole scan against its reference pose), rad; and its closed form ``sigma |w|``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 40.0, 0.1)
    yaw = math.radians(rate_deg) * t
    tp = np.linspace(-1.75, 1.75, 76)
    k = []
    for _ in range(draws):
        noisy = yaw + math.radians(sigma_deg) * rng.standard_normal(t.size)
        att = Rotation.from_euler("ZYX", np.column_stack([noisy, 0 * t, 0 * t]))
        traj = Trajectory(t, np.column_stack([0.4 * t, 0 * t, 0 * t]), att=att, name="dr")
        mid = rng.uniform(10.0, 30.0)
        tq = np.concatenate([[mid], mid + tp])
        fit = fitted_poses(traj, tq, mid - 1.75, mid + 1.75, degree=degree, window=window)
        e = np.unwrap(fit[:, 2]) - math.radians(rate_deg) * tq
        k.append(np.mean(e[1:]) - e[0])
    # closed form for the scan-only quadratic (window 1): the fit is linear in the samples, k = w^T noise
    ts = t[(t >= 10.0 - 1.75) & (t <= 10.0 + 1.75)] - 10.0
    X = np.vander(ts / 1.75, degree + 1, increasing=True)
    phi = np.vander(tp / 1.75, degree + 1, increasing=True).mean(axis=0) - np.eye(degree + 1)[0]
    w = X @ np.linalg.solve(X.T @ X, phi)
    return np.array(k), math.radians(sigma_deg) * float(np.linalg.norm(w))


def test_pose_fit_window_stops_the_heading_noise_rotating_the_scan():
    """The compensation's degree-2 fit on the scan alone rotates the scan against its mid-time by a third of its
    curvature, which carries the heading's noise (planted: 0.5 deg at 10 Hz, the simulator's compass): about
    0.1 deg a scan, in closed form. The dead reckoning's window (three scans, a cubic) takes it below a third of
    that, and a noiseless constant turn stays exact."""
    k_old, closed = _scan_net_rotation(2, 1.0, sigma_deg=0.5)
    rms_old = float(np.sqrt(np.mean(k_old**2)))
    assert rms_old == pytest.approx(closed, rel=0.15)  # the mechanism, in closed form
    assert math.degrees(closed) > 0.07
    # the dead reckoning's setting (a noisy compass in every sample): a cubic over three scans
    degree, window = SonarConfig().pose_fit_degree, 3.0
    k_new, _ = _scan_net_rotation(degree, window, sigma_deg=0.5)
    assert float(np.sqrt(np.mean(k_new**2))) < rms_old / 3.0
    # no noise, constant turn: every window keeps the motion exactly
    k_exact, _ = _scan_net_rotation(degree, window, sigma_deg=0.0, draws=5)
    assert np.max(np.abs(k_exact)) < 1e-9
    # window 1 is the former fit: the polynomial on the scan's own samples
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 12.0, 0.1)
    att = Rotation.from_euler("ZYX", np.column_stack([0.02 * t + 0.01 * rng.standard_normal(t.size), 0 * t, 0 * t]))
    traj = Trajectory(t, np.column_stack([0.4 * t, 0.01 * t**2, 0 * t]), att=att, name="dr")
    tq = np.linspace(4.0, 7.5, 30)
    a = fitted_poses(traj, tq, 4.0, 7.5, degree=2, window=1.0)
    sel = t[(t >= 4.0) & (t <= 7.5)]
    vals = planar_poses(traj, sel)
    vals[:, 2] = np.unwrap(vals[:, 2])
    coef = np.polynomial.polynomial.polyfit((sel - 5.75) / 1.75, vals, 2)
    np.testing.assert_allclose(a, np.polynomial.polynomial.polyval((tq - 5.75) / 1.75, coef).T, atol=1e-12)
    assert not np.array_equal(a, fitted_poses(traj, tq, 4.0, 7.5, degree=2, window=3.0))


def test_the_pose_fit_functions_default_to_the_configs_fit():
    """A library caller of ``fitted_poses`` / ``ping_transforms`` / ``scan_points`` / ``footprint_wedges`` without
    the fit's arguments places the pings as the pipeline does (``SonarConfig``'s ``pose_fit_degree`` and
    ``pose_fit_window``), not with the former fit (degree 2 or the interpolated samples, on the scan alone)."""
    from auvnav.sonar import build_scans
    from auvnav.sonar.scans import footprint_wedges, ping_transforms, scan_points
    from auvnav.types import SonarPings

    cfg = SonarConfig()
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 12.0, 0.1)
    att = Rotation.from_euler("ZYX", np.column_stack([0.02 * t + 0.01 * rng.standard_normal(t.size), 0 * t, 0 * t]))
    traj = Trajectory(t, np.column_stack([0.4 * t, 0.01 * t**2, 0 * t]), att=att, name="dr")
    tq = np.linspace(4.0, 7.5, 30)
    fit = fitted_poses(traj, tq, 4.0, 7.5, degree=cfg.pose_fit_degree, window=cfg.pose_fit_window)
    np.testing.assert_array_equal(fitted_poses(traj, tq, 4.0, 7.5), fit)
    assert not np.allclose(fitted_poses(traj, tq, 4.0, 7.5, degree=2, window=1.0), fit, rtol=0.0, atol=1e-6)
    tp = 5.0 + 0.1 * np.arange(20)
    bins = rng.random((20, 50)).astype(np.float32)
    pings = SonarPings(
        t=tp, angle=np.radians(3.6 * np.arange(20)), bins=bins, range0=np.zeros(20), bin_size=np.full(20, 0.1)
    )
    scan = build_scans(pings)[0]
    kw = {"pose_fit_degree": cfg.pose_fit_degree, "pose_fit_window": cfg.pose_fit_window}
    want = ping_transforms(scan, spec=None, trajectory=traj, **kw)
    np.testing.assert_array_equal(ping_transforms(scan, spec=None, trajectory=traj), want)
    old = ping_transforms(scan, spec=None, trajectory=traj, pose_fit_degree=None, pose_fit_window=1.0)
    assert not np.allclose(old, want, rtol=0.0, atol=1e-6)
    for got, ref in zip(scan_points(scan, trajectory=traj), scan_points(scan, trajectory=traj, **kw), strict=True):
        np.testing.assert_array_equal(got, ref)
    for got, ref in zip(
        footprint_wedges(scan, trajectory=traj), footprint_wedges(scan, trajectory=traj, **kw), strict=True
    ):
        np.testing.assert_array_equal(got, ref)


def _turn_after_scan(*, rate_deg=6.0, seed=0):
    """A head sweeping a 135 deg sector on a vehicle moving straight at 0.15 m/s for two scans (15.2 s), which turns
    at ``rate_deg`` deg/s for 7 s starting 0.5 s after the second scan (inside a three-scan fit window, outside the
    scan); dense (10 Hz), noiseless truth as the compensation's trajectory: pings, spec, truth."""
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.0, 0.0)), max_range_m=20.0, n_bins=200)
    scene = pool_scene(rng=seed, size_m=(30.0, 24.0), n_objects=40)
    n = 76 * 2
    t = np.arange(n) * 0.1
    ang = sweep_angles(n, step=STEP, sector=math.radians(135), center=0.0)
    tt = np.arange(-20.0, 40.0, 0.1)
    yaw = math.radians(rate_deg) * np.clip(tt - (t[-1] + 0.5), 0.0, 7.0)
    pos = np.column_stack([-4.0 + 0.15 * (tt - tt[0]) - 3.0, -1.0 + 0 * tt])
    # the turn in place (the position stops with it), so that the truth's position is a straight line throughout
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, 0 * tt, 0 * tt]))
    truth = Trajectory(tt, np.column_stack([pos, np.zeros(tt.size)]), att=att, name="turning")
    head = se2_compose(planar_poses(truth, t), sensor_pose_b(spec))
    pings = render_pings(t, ang, (t, head), scene, n_bins=200, bin_size=0.1, rng=seed + 1)
    return pings, spec, truth


def test_default_places_the_pings_over_the_scan_not_a_turn_outside_it():
    """The pipeline compensates the odometry with the aided-INS prior, whose heading has no per-sample noise for a
    long fit window to average, so the default fit is over the scan itself (``pose_fit_window`` 1): planted a turn
    0.5 s after the second scan on an exact trajectory, the default places that scan's pings exactly (the body moves
    straight during it), while the three-scan cubic (the dead reckoning's setting) bends the turn into the scan, and
    the pair's row reports it as rotation."""
    from auvnav.sonar import build_scans, filter_pings
    from auvnav.sonar.scans import ping_transforms

    cfg = SonarConfig()
    assert cfg.pose_fit_window == 1.0
    pings, spec, truth = _turn_after_scan()
    fp, _ = filter_pings(pings, cfg)
    a, b = build_scans(fp)
    # the placement: each ping's head pose in the head frame at the scan's mid-time, against the truth's own
    T_bs = sensor_pose_b(spec)
    body = planar_poses(truth, np.concatenate([[b.t_mid], b.pings.t]))
    want = se2_compose(se2_compose(se2_inverse(T_bs), se2_between(body[0], body[1:])), T_bs)
    err = {}
    for w in (1.0, 3.0):
        got = ping_transforms(b, spec=spec, trajectory=truth, pose_fit_degree=cfg.pose_fit_degree, pose_fit_window=w)
        err[w] = np.max(np.abs(got - want), axis=0)
    assert np.all(err[1.0] < 1e-9), err[1.0]
    assert math.degrees(err[3.0][2]) > 0.3, err[3.0]
    # the row: the default's rotation error is the still pair's; the three-scan fit's follows the bent placement
    d_true = se2_between(*planar_poses(truth, np.array([a.t_mid, b.t_mid])))
    rot = {}
    for w in (1.0, 3.0):
        rm, rep = sonar_relative_motions(pings, spec, cfg.model_copy(update={"pose_fit_window": w}), trajectory=truth)
        assert rep.n_accepted == 1
        rot[w] = math.degrees(abs(rm.delta[0, 2] - d_true[2]))
    assert rot[1.0] < 0.15 and rot[3.0] > 2.0 * rot[1.0], rot
    # without a trajectory the pings are placed on the constant-twist trajectory with the self-compensation's window
    from auvnav.sonar.odometry import _self_compensation_config

    assert _self_compensation_config(cfg).pose_fit_window == cfg.self_compensation_pose_fit_window == 3.0
    other = cfg.model_copy(update={"self_compensation_pose_fit_window": 1.5, "pose_fit_window": 2.0})
    assert _self_compensation_config(other).pose_fit_window == 1.5
