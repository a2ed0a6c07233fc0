"""The scan matcher's decisions against planted truth: the peak-to-sidelobe threshold from the correlation
window's own statistics (``scanmatch.psr_threshold``), and the self-compensation's fallback when the sequence's
constant-velocity prior breaks (``odometry._register_self_compensated``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from auvnav.geometry import se2_between
from auvnav.sonar import SonarConfig, build_scans, find_peak, register_scans, sonar_relative_motions
from auvnav.sonar.odometry import _self_compensation_matchers, _twist, constant_rate_trajectory
from auvnav.sonar.scanmatch import psr_threshold
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import SonarPings


def _smooth_noise(rng, n: int, sigma: float) -> np.ndarray:
    return gaussian_filter(rng.standard_normal((n + 8 * int(sigma), n + 8 * int(sigma))), sigma)[
        4 * int(sigma) : 4 * int(sigma) + n, 4 * int(sigma) : 4 * int(sigma) + n
    ]


def test_psr_threshold_holds_its_false_alarm_rate_on_windows_without_a_match():
    """Planted null: smooth Gaussian noise windows (no match anywhere). The window's largest sidelobe reaches its
    own threshold in about ``false_alarm`` of them, for a speckled and a smooth window alike, where a fixed 3 is
    exceeded in a fifth or more of the smooth ones: a window of few independent lobes needs a higher ratio."""
    rng = np.random.default_rng(0)
    n, trials, alpha = 61, 300, 0.05
    rates, levels, over3 = {}, {}, {}
    for sigma in (1.5, 5.0):
        hits, us, h3 = 0, [], 0
        for _ in range(trials):
            y = _smooth_noise(rng, n, sigma) + 10.0  # a positive correlation-like window
            est = find_peak(y, max_shift=(n // 2, n // 2))
            u, resels = psr_threshold(y, alpha)
            assert resels > 0
            hits += est.psr >= u
            h3 += est.psr >= 3.0
            us.append(u)
        rates[sigma], levels[sigma], over3[sigma] = hits / trials, float(np.median(us)), h3 / trials
    for sigma, r in rates.items():
        assert 0.01 <= r <= 0.12, (sigma, r)
    assert levels[5.0] > levels[1.5]
    assert over3[5.0] > 0.2  # the fixed 3: a false match in a fifth or more of the smooth windows


def test_psr_threshold_passes_a_planted_peak_and_not_its_absence():
    rng = np.random.default_rng(1)
    n = 61
    y = _smooth_noise(rng, n, 2.0)
    y = (y - y.mean()) / y.std()
    ii, jj = np.mgrid[:n, :n]
    bump = 8.0 * np.exp(-((ii - 40) ** 2 + (jj - 22) ** 2) / (2 * 2.0**2))
    with_peak = find_peak(y + bump + 10.0, max_shift=(30, 30))
    u, _ = psr_threshold(y + bump + 10.0, 0.05)
    assert with_peak.psr > u
    np.testing.assert_allclose(with_peak.shift, [40 - 30, 22 - 30], atol=0.5)
    assert psr_threshold(np.ones((3, 3)), 0.05)[0] == math.inf  # no window to judge


def _full_circle_pings(t0: float, poses_t, poses, scene, *, n_beams=200, ping_dt=0.04, seed=0):
    ang = sweep_angles(n_beams, step=2 * math.pi / n_beams)
    t = t0 + np.arange(n_beams) * ping_dt
    return render_pings(t, ang, (poses_t, poses), scene, n_bins=200, bin_size=0.05, rng=seed)


def _head_pose(t, knots_t, knots):
    return np.array([np.interp(t, knots_t, knots[:, k]) for k in range(3)])


def test_self_compensation_survives_a_change_of_motion_between_sweeps():
    """Planted truth: a full-circle head (8 s sweeps) moving ahead at 0.15 m/s for three sweeps, then back at
    0.3 m/s. About the previous pair's twist, the last pair's +-1.5 m window is centred 1.2 m ahead while the
    head moved 0.6 m back: that registration declines; the pair's own uncompensated registration seeds it
    instead, and all three pairs are accepted with the true motion (the last within its sweeps' distortion: the
    motion changes between its two scans, which no constant twist describes)."""
    scene = pool_scene(rng=3, size_m=(30.0, 24.0), n_objects=70)
    knots_t = np.array([-1.0, 24.0, 40.0])
    p0 = np.array([-2.0, 1.0, 0.3])
    c, s = math.cos(p0[2]), math.sin(p0[2])

    def moved(p, v, dt, dyaw=0.0):
        return np.array([p[0] + (c * v[0] - s * v[1]) * dt, p[1] + (s * v[0] + c * v[1]) * dt, p[2] + dyaw])

    p1 = moved(p0, (0.15, 0.0), 25.0)
    knots = np.array([p0, p1, moved(p1, (-0.3, 0.05), 16.0, 0.05)])
    dense_t = np.linspace(-1.0, 40.0, 821)
    dense = np.array([_head_pose(t, knots_t, knots) for t in dense_t])
    parts = [_full_circle_pings(8.0 * k, dense_t, dense, scene, seed=k) for k in range(4)]
    pings = SonarPings(
        np.concatenate([p.t for p in parts]),
        np.concatenate([p.angle for p in parts]),
        np.concatenate([p.bins for p in parts]),
        None,
        0.0,
        0.05,
    )
    cfg = SonarConfig(max_gap_s=5.0, max_shift_m=1.5)
    motions, rep = sonar_relative_motions(pings, None, cfg)
    assert rep.n_scans == 4
    assert rep.n_accepted == 3, rep.rejections
    # the last pair: its second scan moves 2.4 m during its own 8 s sweep, which the uncompensated registration
    # that serves it leaves in (0.3 m, 4.3 deg here)
    for k, tol, tol_deg in ((0, 0.1, 0.5), (1, 0.1, 0.5), (2, 0.35, 6.0)):
        a, b = (_head_pose(t, knots_t, knots) for t in (motions.t0[k], motions.t1[k]))
        truth = se2_between(a, b)
        assert np.hypot(*(motions.delta[k, :2] - truth[:2])) < tol, (k, motions.delta[k], truth)
        assert abs(math.degrees(motions.delta[k, 2] - truth[2])) < tol_deg
    # the last pair about the previous pair's twist alone (the constant-velocity prior) is declined
    full, _ = _self_compensation_matchers(cfg)
    scans = rep.scans
    rate = _twist(rep.matches[1], None)
    traj = constant_rate_trajectory(rate, scans[2].t_mid, scans[2].t_start, scans[3].t_end)
    assert not full.match_scans(scans[2], scans[3], trajectory=traj)


@pytest.mark.parametrize("false_alarm", [0.05, None])
def test_different_scenes_are_rejected_with_the_reason(false_alarm):
    """Two scans of different pools (nothing in common): no match, with a reason, under either threshold."""
    kw = {"n_bins": 200, "bin_size": 0.05, "speckle": True, "noise": 0.02}
    ang = sweep_angles(200, step=2 * math.pi / 200)
    still = (np.array([0.0]), np.array([[-2.0, 1.0, 0.3]]))
    a = render_pings(
        np.arange(200) * 0.04, ang, still, pool_scene(rng=11, size_m=(30.0, 24.0), n_objects=70), rng=1, **kw
    )
    b = render_pings(
        8 + np.arange(200) * 0.04, ang, still, pool_scene(rng=12, size_m=(9.0, 30.0), n_objects=5), rng=2, **kw
    )
    pings = SonarPings(np.r_[a.t, b.t], np.r_[a.angle, b.angle], np.r_[a.bins, b.bins], None, 0.0, 0.05)
    cfg = SonarConfig(max_gap_s=5.0, psr_false_alarm=false_alarm, ambiguous_rotation="reject")
    scans = build_scans(pings, cfg)
    assert len(scans) == 2
    m = register_scans(scans[0], scans[1], cfg)
    assert not m and m.reason


class _Scripted:
    """A matcher that answers from a script: the uncompensated call (no trajectory) and the compensated ones."""

    def __init__(self, unaided, aided):
        self.unaided, self.aided, self.calls = unaided, list(aided), []

    def match_scans(self, a, b, *, spec=None, trajectory=None, height=None):
        self.calls.append("aided" if trajectory is not None else "unaided")
        return self.unaided if trajectory is None else self.aided.pop(0)


def _match(ok, d, reason=""):
    from auvnav.sonar.scanmatch import ScanMatch

    return ScanMatch(ok, reason, 0, 1, 4.0, 12.0, np.asarray(d, float), np.diag([1e-3, 1e-3, 1e-5]), 0.7, 5.0, 0.1, "x")


@pytest.mark.parametrize("direction_b", [1, -1])
def test_uncompensated_registration_serves_only_scans_swept_the_same_way(direction_b):
    """The decision of ``_register_self_compensated`` when the compensation declines: about the previous twist
    declined, about the pair's own uncompensated seed declined; the seed serves two scans swept the same way
    (alike distortions: nearly unbiased), not the opposite passes of a back-and-forth sector, which keep the
    reason."""
    from types import SimpleNamespace

    from auvnav.sonar.odometry import _register_self_compensated

    a = SimpleNamespace(t_mid=4.0, t_start=0.0, t_end=8.0, direction=1)
    b = SimpleNamespace(t_mid=12.0, t_start=8.0, t_end=16.0, direction=direction_b)
    seed = _match(True, [0.8, 0.1, 0.02])
    declined = _match(False, [np.nan] * 3, "ambiguous peak: peak-to-sidelobe ratio 2.80 below 3")
    m = _Scripted(seed, [declined, declined])
    out = _register_self_compensated(a, b, m, None, None, np.array([0.5, 0.0, 0.0]), 2)
    assert m.calls == ["aided", "unaided", "aided"]
    if direction_b == 1:
        assert out is seed
    else:
        assert not out and out.reason.startswith("ambiguous peak")
    # a compensated match far beyond what compensating the seed can move it (0.1 m/s over an 8 s sweep: 0.8 m)
    far = _match(True, [3.0, 0.1, 0.02])
    m = _Scripted(seed, [declined, far])
    out = _register_self_compensated(a, b, m, None, None, np.array([0.5, 0.0, 0.0]), 2)
    assert (out is seed) if direction_b == 1 else (not out and "beyond what compensating" in out.reason)
    # a compensated match within it serves
    near = _match(True, [0.9, 0.1, 0.02])
    m = _Scripted(seed, [declined, near, near])
    assert _register_self_compensated(a, b, m, None, None, np.array([0.5, 0.0, 0.0]), 2) is near


def test_a_reason_prints_its_value_on_the_side_of_the_limit_it_fell():
    """A ratio of 2.996 against 3 reads '2.996 below 3', not '3.00 below 3' (the user's 'wrong comparison')."""
    from auvnav.sonar.correlation import beside

    assert beside(2.80, 3.0) == ("2.80", "3")
    assert beside(2.996, 3.0) == ("2.996", "3")
    assert beside(0.9004, 0.9) == ("0.9004", "0.9")
    v, lim = beside(0.3333, 1 / 3)
    assert float(v) < float(lim)
