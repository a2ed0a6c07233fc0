"""The translation window per sweep (a border peak searched again when the scans lie sweeps apart) and the
refusal of a full circle against a fragment of one: planted motions on the scatterer pool."""

from __future__ import annotations

import math

import numpy as np

from auvnav.sonar import SonarConfig, build_scans, filter_pings, make_matcher
from auvnav.sonar.scanmatch import pair_refusal
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import SonarPings

STEP = 2 * math.pi / 200  # Micron geometry: 200 beams a circle, 0.04 s a ping (an 8 s sweep)


def _scans(d_s, t_b: float, *, beams_b: int = 200, sector=None):
    """Scan a at t = 0 from the head pose 0, scan b at ``t_b`` from ``d_s`` (its first ``beams_b`` beams of the
    circle; with ``sector`` (rad), both scans that sector about the bow instead)."""
    scene = pool_scene(rng=0, size_m=(30.0, 24.0), n_objects=70)
    if sector is None:
        ang = sweep_angles(200, step=STEP)
    else:
        ang = sweep_angles(int(round(sector / STEP)), step=STEP, sector=sector, center=0.0)
    p0 = np.array([-2.0, 1.0, 0.3])
    c, s = math.cos(p0[2]), math.sin(p0[2])
    p1 = np.array([p0[0] + c * d_s[0] - s * d_s[1], p0[1] + s * d_s[0] + c * d_s[1], p0[2] + d_s[2]])
    kw = {"n_bins": 200, "bin_size": 0.05, "rng": 0}
    a = render_pings(np.arange(ang.size) * 0.04, ang, (np.array([0.0]), p0[None]), scene, **kw)
    ang_b = ang[:beams_b] if sector is None else ang[::-1][:beams_b]
    b = render_pings(t_b + np.arange(ang_b.size) * 0.04, ang_b, (np.array([0.0]), p1[None]), scene, **kw)
    both = SonarPings(np.r_[a.t, b.t], np.r_[a.angle, b.angle], np.r_[a.bins, b.bins], None, 0.0, 0.05)
    cfg = SonarConfig(max_gap_s=3.0)
    scans = build_scans(filter_pings(both, cfg)[0], cfg)
    assert len(scans) == 2
    return scans, cfg


def test_border_peak_is_searched_again_about_it_when_the_scans_lie_sweeps_apart():
    """4 m between scans 20 s (2.5 sweeps) apart: beyond the 3 m window, inside 2.5 x 3 m. Without the second
    search the peak lies at the window's border and the pair is refused; with the window centred on that border
    peak the planted motion is found."""
    d_s = np.array([3.4, -2.1, math.radians(12.0)])
    (a, b), cfg = _scans(d_s, 20.0)
    fixed = make_matcher(cfg.model_copy(update={"shift_grows_with_gap": False})).match_scans(a, b)
    assert not fixed and fixed.reason.startswith("peak at the border of the search window"), fixed.reason
    m = make_matcher(cfg).match_scans(a, b)
    assert m, m.reason
    e = m.delta_s - d_s
    # the right peak (a wrong one lies metres and degrees off); 0.9 deg off in rotation, as with a 4.5 m window
    assert math.hypot(e[0], e[1]) < 0.07 and abs(math.degrees(math.remainder(e[2], 2 * math.pi))) < 1.5, e
    assert np.all(np.abs(e) < 4.5 * np.sqrt(np.diag(m.cov_s)))


def test_consecutive_scans_keep_the_window():
    """The same 4 m between consecutive scans (one sweep apart) is beyond max_shift_m: refused at the border,
    not searched again."""
    d_s = np.array([3.4, -2.1, math.radians(12.0)])
    (a, b), cfg = _scans(d_s, 8.0)  # the next sweep
    assert (b.t_mid - a.t_mid) / (a.t_end - a.t_start) < 1.25
    m = make_matcher(cfg).match_scans(a, b)
    assert not m and m.reason.startswith("peak at the border of the search window") and "grown" not in m.reason


def test_full_circle_against_a_fragment_of_one_is_refused_with_the_reason():
    (a, b), cfg = _scans(np.array([0.3, -0.2, 0.1]), 20.0, beams_b=28)
    assert a.kind == "full" and b.kind == "sector"
    for matcher in ("correlation", "points", "auto"):
        m = make_matcher(cfg.model_copy(update={"matcher": matcher})).match_scans(a, b)
        assert not m and "incomplete sweep" in m.reason and "28 beams" in m.reason, m.reason
    assert pair_refusal(a, b, cfg.model_copy(update={"min_sweep_ratio": 0.1})) == ""  # 50 deg of 360: 0.14


def test_sector_sweeps_of_different_spans_are_not_refused():
    """A sector head's short sweep against a long one is registered as sectors are (the overlap decides)."""
    (a, b), cfg = _scans(np.array([0.3, -0.2, 0.05]), 20.0, beams_b=15, sector=math.radians(90.0))
    assert a.kind == b.kind == "sector" and b.span < 0.5 * a.span
    assert pair_refusal(a, b, cfg) == ""
