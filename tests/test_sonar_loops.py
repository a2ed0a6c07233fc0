"""Sonar loop closure (auvnav.sonar.loops): candidates, the re-centred trajectory, a planted prior error."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.geometry import se2_between, se2_compose, se2_inverse
from auvnav.sonar import SonarConfig, build_scans, filter_pings
from auvnav.sonar.loops import _recentred, loop_candidates, sonar_loop_closures
from auvnav.sonar.register import ScanMatch, _prior_s
from auvnav.sonar.scans import ping_transforms, planar_poses, sensor_pose_b
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import Mount, SonarPings, SonarSpec, Trajectory

STEP = math.radians(1.8)


def stepped_trajectory(t_knots, poses) -> Trajectory:
    """Body poses held at ``poses[k]`` (north, east, yaw) around ``t_knots[k]`` and moving linearly between."""
    t, p = [], []
    for tk, pk in zip(t_knots, poses, strict=True):
        for dt in (-4.0, 4.0):
            t.append(tk + dt)
            p.append(pk)
    t, p = np.array(t), np.array(p, dtype=np.float64)
    att = Rotation.from_euler("ZYX", np.column_stack([p[:, 2], 0 * p[:, 2], 0 * p[:, 2]]))
    return Trajectory(t, np.column_stack([p[:, :2], np.zeros(len(t))]), att=att, name="planted")


def dummy_scans(t_mid):
    """One short one-way sweep (20 pings, random bins) around each time in ``t_mid``."""
    rng = np.random.default_rng(0)
    t = np.concatenate([tm - 0.95 + 0.1 * np.arange(20) for tm in t_mid])
    ang = np.tile(np.arange(20) * STEP, len(t_mid))
    bins = rng.random((t.size, 50)).astype(np.float32)
    return build_scans(SonarPings(t=t, angle=ang, bins=bins, range0=np.zeros(t.size), bin_size=np.full(t.size, 0.1)))


def test_loop_candidates_follow_the_gap_distance_yaw_and_geometry_rules():
    t_mid = 10.0 * np.arange(8)
    poses = [
        (0.0, 0.0, 0.0),  # 0
        (10.0, 0.0, 0.0),  # 1
        (0.5, 0.0, 0.0),  # 2: 20 s after 0 (below the gap)
        (0.8, 0.0, 0.0),  # 3: 30 s after 0, 0.8 m: candidate 0 (and 2 is too recent)
        (1.5, 0.5, math.radians(5.0)),  # 4: 0 within 2 m and 10 deg (2 is 20 s before); 1 far
        (0.2, 0.1, math.radians(30.0)),  # 5: heading differs by 30 deg from all
        (9.5, 0.0, 0.0),  # 6: 1 (50 s earlier) within 0.5 m
        (0.1, 0.0, 0.0),  # 7: 0, 2, 3, 4 qualify; earliest first, then the nearest
    ]
    scans = dummy_scans(t_mid)
    assert len(scans) == 8 and np.allclose([s.t_mid for s in scans], t_mid)
    tr = stepped_trajectory(t_mid, poses)
    cfg = SonarConfig(loop_min_gap_s=25.0, loop_max_distance_m=2.0, loop_max_yaw_deg=10.0, loop_tries=3)
    c = loop_candidates(scans, tr, cfg)
    assert c[0] == c[1] == c[2] == []
    assert c[3] == [0]
    assert c[4] == [0]
    assert c[5] == []
    assert c[6] == [1]
    # earliest (0) first, then by distance: 2 (0.4 m), 3 (0.7 m); 4 would be fourth
    assert c[7] == [0, 2, 3]
    # a scan of another geometry (other bin count) is never a candidate
    other = dataclasses.replace(scans[2], polar=np.zeros((scans[2].polar.shape[0], 49), np.float32))
    c2 = loop_candidates([*scans[:2], other, *scans[3:]], tr, cfg)
    assert c2[7] == [0, 3, 4]
    assert loop_candidates(scans[:1], tr, cfg) == [[]]


def test_recentred_trajectory_has_the_match_relative_pose_and_keeps_each_span():
    t_mid = np.array([0.0, 100.0])
    scans = dummy_scans(t_mid)
    tr = stepped_trajectory(t_mid, [(1.0, 2.0, 0.3), (4.0, -1.0, 0.5)])
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.1, 0.0), rotation_rpy_deg=(0.0, 0.0, 10.0)))
    a, b = scans
    want = _prior_s(a, b, spec, tr) + np.array([0.2, -0.15, math.radians(1.0)])
    fake = ScanMatch(True, "", a.index, b.index, a.t_mid, b.t_mid, want, np.eye(3), 1.0, 10.0, 0.0, "cartesian")
    t2 = _recentred(tr, a, b, fake, spec)
    assert np.allclose(_prior_s(a, b, spec, t2), want, atol=1e-9)
    # a's span is untouched; b's span moved rigidly (its internal motion kept: here none)
    assert np.allclose(planar_poses(t2, np.array([a.t_start, a.t_mid, a.t_end])), planar_poses(tr, np.full(3, 0.0)))
    pb = planar_poses(t2, np.array([b.t_start, b.t_end]))
    assert np.allclose(pb[0], pb[1], atol=1e-9)
    # the body motion between the mid-times is the head motion conjugated by the mount
    T_bs = sensor_pose_b(spec)
    pa2, pb2 = planar_poses(t2, np.array([a.t_mid, b.t_mid]))
    assert np.allclose(se2_between(pa2, pb2), se2_compose(se2_compose(T_bs, want), se2_inverse(T_bs)), atol=1e-9)


@pytest.mark.parametrize("window", [SonarConfig().loop_pose_fit_window, 3.0, 5.0])
def test_recentred_places_each_scans_pings_as_the_first_registration_does(window):
    """The loop's refinement registers on the re-centred trajectory: over the pose fit's window (``window`` scan
    lengths, not the scan +-1 s) its samples are the trajectory's own, so each scan's pings are placed as in the
    first registration (a noisy compass: the fit depends on every sample in the window)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 120.0, 0.1)
    yaw = 0.01 * t + 0.2 * np.sin(0.05 * t) + rng.normal(0.0, math.radians(0.5), t.size)
    pos = np.column_stack([np.cos(0.02 * t) * 10.0, 0.3 * t, np.zeros(t.size)])
    tr = Trajectory(t, pos, att=Rotation.from_euler("ZYX", np.column_stack([yaw, 0 * t, 0 * t])), name="noisy")
    a, b = dummy_scans(np.array([20.0, 100.0]))
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.1, 0.0), rotation_rpy_deg=(0.0, 0.0, 10.0)))
    want = _prior_s(a, b, spec, tr) + np.array([0.3, -0.2, math.radians(2.0)])
    fake = ScanMatch(True, "", a.index, b.index, a.t_mid, b.t_mid, want, np.eye(3), 1.0, 10.0, 0.0, "cartesian")
    t2 = _recentred(tr, a, b, fake, spec, window=window)
    assert np.allclose(_prior_s(a, b, spec, t2), want, atol=1e-9)
    fit = {"pose_fit_degree": SonarConfig().pose_fit_degree, "pose_fit_window": window}
    for s in (a, b):
        first = ping_transforms(s, spec=spec, trajectory=tr, **fit)
        refined = ping_transforms(s, spec=spec, trajectory=t2, **fit)
        np.testing.assert_allclose(refined, first, rtol=0.0, atol=1e-9)


def test_sonar_loop_closures_off_or_without_trajectory_say_why():
    scans = dummy_scans(np.array([0.0, 100.0]))
    m, rep = sonar_loop_closures(scans, None, None, SonarConfig())
    assert len(m) == 0 and m.source == "sonar_loop"
    assert rep.reason == "loop_closure is off" and rep.summary() == "sonar loop closure: none (loop_closure is off)"
    m, rep = sonar_loop_closures(scans, None, None, SonarConfig(loop_closure=True))
    assert len(m) == 0 and rep.reason == "no trajectory to find revisits with"
    assert rep.summary() == "sonar loop closure: none (no trajectory to find revisits with)"


def revisit(seed=0):
    """A stationary head scanning a 135 deg sector of a scatterer pool at one pose, and 100 s later at a pose
    0.8 m and 3 deg away (a revisit): pings, spec, the true trajectory."""
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.0, 0.0)), max_range_m=20.0, n_bins=200)
    scene = pool_scene(rng=seed, size_m=(30.0, 24.0), n_objects=40)
    n = 76
    t = np.concatenate([np.arange(n) * 0.1, 100.0 + np.arange(n) * 0.1])
    ang = np.concatenate([sweep_angles(n, step=STEP, sector=math.radians(135))] * 2)
    poses = np.array([(-4.0, -1.0, 0.2), (-3.4, -0.5, 0.2 + math.radians(3.0))])
    t_mid = np.array([t[n // 2 - 1 : n // 2 + 1].mean(), t[n + n // 2 - 1 : n + n // 2 + 1].mean()])
    truth = stepped_trajectory(0.5 * (t[[0, n]] + t[[n - 1, 2 * n - 1]]), poses)
    head = se2_compose(planar_poses(truth, t), sensor_pose_b(spec))
    pings = render_pings(t, ang, (t, head), scene, n_bins=200, bin_size=0.1, rng=seed + 1)
    return pings, spec, truth, t_mid


@pytest.fixture(scope="module")
def revisit_scans():
    pings, spec, truth, _ = revisit()
    fp, _ = filter_pings(pings, SonarConfig())
    scans = build_scans(fp)
    assert len(scans) == 2
    return scans, spec, truth


def loop_with_prior_error(revisit_scans, error, **cfg_kw):
    """The loop row's error against the truth, its covariance, and the prior's error, when the prior's relative
    pose is off by ``error`` (m, m, deg in the head frame)."""
    (a, b), spec, truth = revisit_scans
    true_s = _prior_s(a, b, spec, truth)
    err = np.array([error[0], error[1], math.radians(error[2])])
    fake = ScanMatch(True, "", a.index, b.index, a.t_mid, b.t_mid, true_s + err, np.eye(3), 1.0, 10.0, 0.0, "x")
    prior = _recentred(truth, a, b, fake, spec)
    cfg = SonarConfig(loop_closure=True, loop_min_gap_s=30.0, loop_max_distance_m=3.0, **cfg_kw)
    m, rep = sonar_loop_closures([a, b], prior, spec, cfg)
    assert rep.n_accepted == 1, rep.rejections
    assert rep.summary() == "sonar loop closure: 1/2 scans revisit a place, 1/1 registrations accepted"
    pa, pb = planar_poses(truth, np.array([a.t_mid, b.t_mid]))
    pa_p, pb_p = planar_poses(prior, np.array([a.t_mid, b.t_mid]))
    e = m.delta[0] - se2_between(pa, pb)
    e_prior = se2_between(pa_p, pb_p) - se2_between(pa, pb)
    return e, m.cov[0], e_prior


@pytest.mark.parametrize(
    "error", [(0.0, 0.0, 0.0), (0.0, 0.2, 0.0), (0.2, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
)
def test_loop_closure_does_not_follow_a_planted_prior_error(revisit_scans, error):
    e, cov, e_prior = loop_with_prior_error(revisit_scans, error)
    if any(error):
        assert np.hypot(*e_prior[:2]) > 0.15 or abs(math.degrees(e_prior[2])) > 0.9
    # consistent with its stated covariance (chi-square(3) 95 % bound), whatever the prior's error
    assert float(e @ np.linalg.solve(cov, e)) < 7.81
    # and well inside the planted error: the translation within 0.1 m, the rotation within 0.6 deg
    assert np.hypot(e[0], e[1]) < 0.1, e
    assert abs(math.degrees(e[2])) < 0.6, math.degrees(e[2])
    # the covariance couples the lateral translation to the rotation (the sector's weak direction)
    assert cov[1, 2] / math.sqrt(cov[1, 1] * cov[2, 2]) < -0.3


def test_polar_loop_rotation_follows_a_lateral_prior_error(revisit_scans):
    """The odometry's polar rotation step takes the prior's translation as given: a 0.2 m lateral error at
    ~10 m range turns into most of a degree (why loops search the rotation instead)."""
    kw = {"loop_rotation_method": "polar", "loop_iterations": 0}
    e0, _, _ = loop_with_prior_error(revisit_scans, (0.0, 0.0, 0.0), **kw)
    e, _, _ = loop_with_prior_error(revisit_scans, (0.0, 0.2, 0.0), **kw)
    assert abs(math.degrees(e[2] - e0[2])) > 0.5


def turning_revisit(seed=0, rate_deg=6.0):
    """The revisit of :func:`revisit` with the body still during each scan but turning in place at ``rate_deg``
    deg/s for 7 s starting 0.5 s after the first visit's scan (inside the odometry's three-scan fit window, outside
    the scan); then moving on to the second visit. Dense (10 Hz), noiseless truth: pings, spec, truth."""
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.0, 0.0)), max_range_m=20.0, n_bins=200)
    scene = pool_scene(rng=seed, size_m=(30.0, 24.0), n_objects=40)
    n = 76
    t = np.concatenate([np.arange(n) * 0.1, 100.0 + np.arange(n) * 0.1])
    ang = np.concatenate([sweep_angles(n, step=STEP, sector=math.radians(135))] * 2)
    pa, pb = np.array([-4.0, -1.0, 0.2]), np.array([-3.4, -0.5, 0.2 + math.radians(3.0)])
    tt = np.arange(-20.0, 130.0, 0.1)
    turn = math.radians(rate_deg) * np.clip(tt - 8.0, 0.0, 7.0)
    u = np.clip((tt - 15.0) / (92.0 - 15.0), 0.0, 1.0)[:, None]
    end_a = pa + np.array([0.0, 0.0, turn.max()])
    p = np.where((tt < 15.0)[:, None], pa + np.column_stack([0 * tt, 0 * tt, turn]), (1 - u) * end_a + u * pb)
    att = Rotation.from_euler("ZYX", np.column_stack([p[:, 2], 0 * tt, 0 * tt]))
    truth = Trajectory(tt, np.column_stack([p[:, :2], np.zeros(tt.size)]), att=att, name="turning")
    head = se2_compose(planar_poses(truth, t), sensor_pose_b(spec))
    pings = render_pings(t, ang, (t, head), scene, n_bins=200, bin_size=0.1, rng=seed + 1)
    return pings, spec, truth


def test_loop_places_pings_over_the_scan_not_the_odometry_window_where_the_vehicle_turns():
    """A loop's trajectory is the aided-INS pass: no per-sample heading noise for a long fit window to average,
    so the loop places each scan's pings with the fit over the scan itself (``loop_pose_fit_window`` 1), in its
    first registration and its refinements alike. Planted: the body is still during both visits' scans and turns
    right after the first one. Over the scan the cubic is exact; over three scan lengths (the dead reckoning's window)
    it bends the turn into the scan, which the loop row then reports as rotation (that window as the peer)."""
    pings, spec, truth = turning_revisit()
    fp, _ = filter_pings(pings, SonarConfig())
    a, b = build_scans(fp)
    assert SonarConfig().loop_pose_fit_window == 1.0
    # the placement itself: still body, so every ping's head pose equals the mid-time's
    deg = SonarConfig().pose_fit_degree
    exact = ping_transforms(a, spec=spec, trajectory=truth, pose_fit_degree=deg, pose_fit_window=1.0)
    np.testing.assert_allclose(exact, 0.0, atol=1e-9)
    long = ping_transforms(a, spec=spec, trajectory=truth, pose_fit_degree=deg, pose_fit_window=3.0)
    assert math.degrees(np.ptp(long[:, 2])) > 0.5
    pa, pb = planar_poses(truth, np.array([a.t_mid, b.t_mid]))
    err = {}
    for w in (1.0, 3.0):
        cfg = SonarConfig(loop_closure=True, loop_min_gap_s=30.0, loop_max_distance_m=3.0, loop_pose_fit_window=w)
        m, rep = sonar_loop_closures([a, b], truth, spec, cfg)
        assert rep.n_accepted == 1, rep.rejections
        err[w] = m.delta[0] - se2_between(pa, pb)
    # the scan's own fit: as good as the still revisit (0.1 m / 0.6 deg there, 0.03 m / 0.13 deg here)
    assert np.hypot(*err[1.0][:2]) < 0.06 and abs(math.degrees(err[1.0][2])) < 0.3, err[1.0]
    # the odometry's window: the turn outside the scan rotates the row (0.48 deg, 0.15 m measured)
    assert abs(math.degrees(err[3.0][2])) > 0.4 and abs(err[3.0][2]) > 2.0 * abs(err[1.0][2]), err[3.0]
