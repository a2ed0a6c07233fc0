"""Per-scan products formed once for consecutive pairs (ScanCache): the same matches as without it."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from auvnav.sonar import SonarConfig, build_scans, filter_pings, make_matcher, prepare_pair
from auvnav.sonar.scanmatch import ScanCache
from auvnav.sonar.synthetic import circle_pair
from auvnav.types import Trajectory


def _circle_pair_with_trajectory(d_s):
    """Two full-circle scans from head poses 0 and ``d_s`` (the head still during each), and that trajectory."""
    pings, traj = circle_pair(d_s)
    cfg = SonarConfig(max_gap_s=5.0)
    f, _ = filter_pings(pings, cfg)
    scans = build_scans(f, cfg)
    assert len(scans) == 2
    return scans, cfg, traj


def _same(m1, m2):
    assert bool(m1) == bool(m2) and m1.reason == m2.reason
    np.testing.assert_array_equal(m1.delta_s, m2.delta_s)
    np.testing.assert_array_equal(m1.cov_s, m2.cov_s)
    assert (m1.peak, m1.psr, m1.second_peak) == (m2.peak, m2.psr, m2.second_peak)


def test_consecutive_pairs_reuse_the_shared_scan_and_match_as_without():
    d_s = np.array([0.5, -0.3, math.radians(8.0)])
    (a, b), cfg, traj = _circle_pair_with_trajectory(d_s)
    chain = make_matcher(cfg)  # one matcher for a chain a -> b -> a -> b: each pair reuses one scan
    for x, y in ((a, b), (b, a), (a, b)):
        _same(chain.match_scans(x, y, trajectory=traj), make_matcher(cfg).match_scans(x, y, trajectory=traj))
    m = chain.match_scans(b, a, trajectory=traj)
    assert m and np.hypot(*(m.delta_s[:2] + d_s[:2])) < 0.2  # b -> a: roughly the inverse motion
    # the products are handed on only for the same scan, trajectory and grid
    cache = ScanCache()
    p1 = prepare_pair(a, b, cfg, trajectory=traj, cache=cache)
    p2 = prepare_pair(b, a, cfg, trajectory=traj, cache=cache)
    assert p2.pts_a is p1.pts_b and p2.wedges_a is p1.wedges_b and p2.products[0] is p1.products[1]
    p3 = prepare_pair(a, b, cfg, trajectory=traj, cache=cache)
    assert p3.pts_a is p2.pts_b and p3.pts_a is not p1.pts_a
    np.testing.assert_array_equal(p3.pts_a[0], p1.pts_a[0])
    other = Trajectory(traj.t, traj.pos_n, att=traj.att, name="copy")
    p4 = prepare_pair(b, a, cfg, trajectory=other, cache=cache)
    assert p4.pts_a is not p3.pts_b
    p5 = prepare_pair(b, a, cfg.model_copy(update={"cell_size_m": 0.08}), trajectory=other, cache=cache)
    assert p5.pts_a is not p4.pts_b


def test_point_and_auto_matchers_chain_as_without():
    d_s = np.array([0.5, -0.3, math.radians(8.0)])
    (a, b), cfg, traj = _circle_pair_with_trajectory(d_s)
    for method in ("points", "auto"):
        c = cfg.model_copy(update={"matcher": method})
        chain = make_matcher(c)
        for x, y in ((a, b), (b, a), (a, b)):
            m1, m2 = chain.match_scans(x, y, trajectory=traj), make_matcher(c).match_scans(x, y, trajectory=traj)
            _same(m1, m2)
            assert m1.method == m2.method and m1.tried == m2.tried
        assert chain.match_scans(a, b, trajectory=traj)


def test_polar_step_starts_from_the_rotation_profile_and_finds_the_same_rotation():
    """With a prior the wide rotation's polar step takes the profile's window (twice its grid's steps) as its
    coarse stage instead of correlating its own images decimated by 2: on the planted pair, at priors off by up
    to 2 deg, the same rotation and variance bit for bit, near the truth."""
    from auvnav.sonar.scanmatch import _Correlator, _polar_rotation, rotation_profile

    d_s = np.array([0.5, -0.3, math.radians(8.0)])
    (a, b), cfg, _ = _circle_pair_with_trajectory(d_s)
    for err_deg in (-2.0, 0.5, 1.0, 2.0):
        q0 = d_s + np.array([0.05, -0.05, math.radians(err_deg)])
        tt = np.array([-1.0, 7.97, 7.99, 30.0])  # as circle_pair's: head still during each scan
        poses = np.array([[0, 0, 0], [0, 0, 0], q0, q0])
        att = Rotation.from_euler("ZYX", np.column_stack([poses[:, 2], np.zeros(4), np.zeros(4)]))
        prior = Trajectory(tt, np.column_stack([poses[:, :2], np.zeros(4)]), att=att, name="prior")
        pair = prepare_pair(a, b, cfg, trajectory=prior)
        c = _Correlator(pair, cfg, False, image=False)
        assert c.crop_common(polar=True, profile=True) == ""
        prof = rotation_profile(pair, cfg)
        assert prof.window is not None and prof.grid == (a.bearing_step, 2.0 * pair.cell)
        args = (pair.pts_a, pair.pts_b, a, cfg, pair.prior, pair.rmax, c.cell)
        own = _polar_rotation(*args, images=c.polar_images)
        shared = _polar_rotation(*args, images=c.polar_images, profile=prof)
        assert isinstance(own, tuple) and shared == own
        assert abs(math.degrees(shared[0] - d_s[2])) < 0.5
