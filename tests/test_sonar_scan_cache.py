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


def test_float32_returns_with_an_outside_prior_within_tolerance_of_float64():
    """``float32_returns`` with a trajectory prior holds a prepared pair's returns in float32 (half the memory
    through the cache per pass), each within float32 rounding of scan_points' float64; without it, or without a
    prior, scan_points' float64 arrays as they are. The bench pair matched from the float32 returns makes the
    same decision as the float64 pair (the default), its estimate within a tenth of a cell and 0.1 deg of it and
    no further from the planted motion than a tenth of a cell more. Cells on their edges round either way (arctan2
    in float32), and which ones do depends on the machine: 0.12 / 0.35 mm and 0.004 deg on the machine that
    measured 17l's figures, 2.8 / 1.2 mm and 0.047 deg on an AVX2-only AMD EPYC (the same with the code of
    96da63b), where the float64 estimate itself is 17 mm off the planted motion."""
    from auvnav.sonar.scanmatch import CorrelationMatcher
    from auvnav.sonar.scans import scan_points

    d_s = np.array([0.5, -0.3, math.radians(8.0)])
    (a, b), cfg, _ = _circle_pair_with_trajectory(d_s)
    # bench_sonar's pair: a trajectory prior off the planted motion by +5 cm, -5 cm, +1 deg
    q0 = d_s + np.array([0.05, -0.05, math.radians(1.0)])
    poses = np.array([[0, 0, 0], [0, 0, 0], q0, q0])
    att = Rotation.from_euler("ZYX", np.column_stack([poses[:, 2], np.zeros(4), np.zeros(4)]))
    traj = Trajectory(np.array([-1.0, 7.97, 7.99, 30.0]), np.column_stack([poses[:, :2], np.zeros(4)]), att=att)
    p32 = prepare_pair(a, b, cfg, trajectory=traj, float32_returns=True)
    p64 = prepare_pair(a, b, cfg, trajectory=traj)
    p0 = prepare_pair(a, b, cfg, float32_returns=True)  # no prior: float64 whatever is asked
    assert all(v.dtype == np.float32 for v in (*p32.pts_a, *p32.pts_b))
    assert all(v.dtype == np.float64 for p in (p64, p0) for v in (*p.pts_a, *p.pts_b))
    want = scan_points(
        a, cell=p32.cell, taper=cfg.taper, trajectory=traj, max_range=p32.rmax, height=cfg.slant_height_m
    )
    for got, g64, w in zip(p32.pts_a, p64.pts_a, want, strict=True):
        np.testing.assert_array_equal(g64, w)
        np.testing.assert_allclose(got, w, rtol=2.0**-24, atol=1e-30)
    # a chain never hands float32 products to a float64 pair, nor the other way round
    cache = ScanCache()
    q1 = prepare_pair(a, b, cfg, trajectory=traj, cache=cache, float32_returns=True)
    q2 = prepare_pair(b, a, cfg, trajectory=traj, cache=cache)
    assert q2.pts_a is not q1.pts_b and q2.pts_a[0].dtype == np.float64
    q3 = prepare_pair(a, b, cfg, trajectory=traj, cache=cache, float32_returns=True)
    assert q3.pts_a is not q2.pts_b and q3.pts_a[0].dtype == np.float32
    cm = CorrelationMatcher(cfg)
    m32, m64 = cm.match(p32), cm.match(p64)
    assert m32 and m64 and m32.reason == m64.reason
    assert m32.rotation_observed == m64.rotation_observed
    tenth = 0.1 * p32.cell  # m
    assert np.hypot(*(m32.delta_s[:2] - m64.delta_s[:2])) < tenth
    assert abs(m32.delta_s[2] - m64.delta_s[2]) < math.radians(0.1)
    assert np.hypot(*(m32.delta_s[:2] - d_s[:2])) < np.hypot(*(m64.delta_s[:2] - d_s[:2])) + tenth
    assert np.hypot(*(m32.delta_s[:2] - d_s[:2])) < 0.05
    # the float64 pair is the one a matcher forms by default, to the bit
    _same(make_matcher(cfg).match_scans(a, b, trajectory=traj), m64)
    _same(make_matcher(cfg).match_scans(a, b, trajectory=traj, float32_returns=True), m32)


def test_odometry_float32_only_under_an_outside_trajectory(monkeypatch):
    """sonar_relative_motions asks for float32 returns only for the pairs it registers under the caller's
    trajectory; the self-compensated pairs (the sonar's own extrapolated twist as the prior, its first
    uncompensated registration without one) and the pairs without any prior keep float64, so their arithmetic is
    the float64 path's to the bit (each estimate there becomes the next pair's prior)."""
    from auvnav.sonar import matching, scanmatch
    from auvnav.sonar.odometry import sonar_relative_motions

    seen: list[tuple[bool, object]] = []
    real = scanmatch.prepare_pair

    def spy(*args, **kw):
        pair = real(*args, **kw)
        if pair.pts_a is not None:
            seen.append((pair.has_prior, pair.pts_a[0].dtype))
        return pair

    monkeypatch.setattr(scanmatch, "prepare_pair", spy)
    monkeypatch.setattr(matching, "prepare_pair", spy)
    d_s = np.array([0.3, 0.1, 0.05])
    pings, truth = circle_pair(d_s)
    cfg = SonarConfig(max_gap_s=5.0)
    for kw, want in (({"trajectory": truth}, np.float32), ({}, np.float64)):
        seen.clear()
        rm, _ = sonar_relative_motions(pings, None, cfg, **kw)
        assert len(rm) == 1 and np.hypot(*(rm.delta[0, :2])) > 0.1
        assert seen and all(dt == want for _, dt in seen), seen
        if not kw:  # self-compensation: a first pair without a prior, then pairs about the twist (float64)
            assert {hp for hp, _ in seen} == {False, True}
    seen.clear()
    sonar_relative_motions(pings, None, cfg.model_copy(update={"self_compensation_iterations": 0}))
    assert seen and all(not hp and dt == np.float64 for hp, dt in seen)
