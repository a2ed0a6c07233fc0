"""Ping filter (paper III-A order) and scan grouping (full circle, one-way and back-and-forth sectors)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.sonar import SonarConfig, build_scans, estimate_ringing, filter_pings, scan_cartesian, scan_footprint
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import SonarPings

STEP = 2 * math.pi / 200


def pings_at(angles, *, nb=50, bin_size=0.1, dt=0.1, bins=None):
    n = len(angles)
    b = np.ones((n, nb), dtype=np.float32) if bins is None else bins
    return SonarPings(np.arange(n) * dt, np.mod(angles, 2 * math.pi), b, None, 0.0, bin_size)


def test_full_circle_scans():
    p = pings_at(np.arange(600) * STEP)  # three turns
    scans = build_scans(p)
    assert [s.kind for s in scans] == ["full"] * 3
    assert [(s.start, s.stop) for s in scans] == [(0, 200), (200, 400), (400, 600)]
    assert all(s.beam_mask.all() and s.direction == 1 for s in scans)


def test_back_and_forth_sector_scans_alternate():
    ang = sweep_angles(300, step=STEP, sector=math.radians(90), center=math.pi)
    scans = build_scans(pings_at(ang))
    assert len(scans) >= 5
    assert all(s.kind == "sector" for s in scans)
    dirs = [s.direction for s in scans]
    assert all(d0 == -d1 for d0, d1 in zip(dirs[:-1], dirs[1:], strict=True))
    assert scans[1].span == pytest.approx(math.radians(90) + STEP, abs=1.5 * STEP)


def test_one_way_sector_with_flyback():
    one = np.arange(50) * STEP
    ang = np.concatenate([one, one, one])
    scans = build_scans(pings_at(ang))
    assert [(s.start, s.stop, s.direction) for s in scans] == [(0, 50, 1), (50, 100, 1), (100, 150, 1)]


def test_settings_change_and_gap_start_new_scans():
    ang = np.arange(120) * STEP
    p = pings_at(ang)
    bs = np.where(np.arange(120) < 70, 0.1, 0.2)
    p2 = SonarPings(p.t, p.angle, p.bins, None, 0.0, bs)
    scans = build_scans(p2)
    assert [(s.start, s.stop) for s in scans] == [(0, 70), (70, 120)]
    assert scans[1].bin_size == 0.2 and not scans[0].same_geometry(scans[1])
    sid = (np.arange(120) >= 40).astype(int)
    assert [(s.start, s.stop) for s in build_scans(p, settings_id=sid)] == [(0, 40), (40, 120)]
    t = np.arange(120) * 0.1
    t[60:] += 100.0
    p3 = SonarPings(t, p.angle, p.bins, None, 0.0, 0.1)
    assert [(s.start, s.stop) for s in build_scans(p3)] == [(0, 60), (60, 120)]


def test_static_head_cannot_form_scans():
    with pytest.raises(DataError, match="the head never moves"):
        build_scans(pings_at(np.zeros(30)))


def test_threshold_is_taken_before_smoothing_and_discards():
    b = np.zeros((3, 60), dtype=np.float32)
    b[:, 30] = 100.0  # principal return
    b[:, 10] = 25.0  # weaker return: below 30 % of the raw maximum
    p = pings_at(np.arange(3) * STEP, nb=60, bins=b)
    cfg = SonarConfig(threshold_fraction=0.3, smooth_sigma_m=0.2, blanking="off", background_pings=0)
    f, rep = filter_pings(p, cfg)
    np.testing.assert_allclose(rep.thresholds, 30.0)  # from the raw peak, not the smoothed one (which is lower)
    assert np.all(f.bins[:, 5:16] == 0)
    assert np.all(f.bins[:, 30] > 0) and f.bins[0, 30] < 100  # smoothed after thresholding
    # a threshold computed after smoothing (peak ~40) would have kept nothing different, but a 25 % threshold
    # on the raw ping keeps the weak return
    f2, _ = filter_pings(p, cfg.model_copy(update={"threshold_fraction": 0.2}))
    assert np.all(f2.bins[:, 10] > 0)


def test_ringing_length_estimated_from_data():
    rng = np.random.default_rng(0)
    scene = pool_scene(rng=0)
    ang = np.mod(np.arange(400) * STEP, 2 * math.pi)
    poses = (np.array([0.0]), np.array([[0.0, 0.0, 0.0]]))
    for ring in (0.0, 1.0, 2.0):
        p = render_pings(np.arange(400) * 0.05, ang, poses, scene, n_bins=150, bin_size=0.1, ringing_m=ring, rng=1)
        k = estimate_ringing(p.bins)
        assert abs(k * 0.1 - ring) <= 0.35, (ring, k)
        f, rep = filter_pings(p)
        assert rep.ringing_m[0] == pytest.approx(k * 0.1)
        assert np.all(f.bins[:, :k] == 0)
    assert rng is not None


def test_background_removal_takes_out_what_every_bearing_shares():
    rng = np.random.default_rng(5)
    b = np.tile(np.linspace(50, 10, 60, dtype=np.float32), (40, 1))  # a floor band, the same on every bearing
    b[7, 30] += 80.0  # one real target
    b += rng.uniform(0, 1, b.shape).astype(np.float32)
    p = pings_at(np.arange(40) * STEP, nb=60, bins=b)
    f, _ = filter_pings(p, SonarConfig(blanking="off", smooth_sigma_m=0.0, background_pings=40, min_intensity=5.0))
    assert np.count_nonzero(f.bins) <= 3 and f.bins[7, 30] > 70


def test_principal_return_keeps_one_echo_per_beam():
    b = np.zeros((2, 80), dtype=np.float32)
    b[:, 20] = 50
    b[:, 60] = 100
    p = pings_at(np.arange(2) * STEP, nb=80, bins=b)
    f, _ = filter_pings(
        p, SonarConfig(principal_return=True, threshold_fraction=0.1, blanking="off", background_pings=0)
    )
    assert np.all(f.bins[:, :50] == 0) and np.all(f.bins[:, 60] > 0)


def test_cartesian_image_places_a_point_target():
    b = np.zeros((200, 100), dtype=np.float32)
    b[50, 40] = 1.0  # bearing 50 * 1.8 deg = 90 deg (starboard), range 4 m
    p = pings_at(np.arange(200) * STEP, nb=100, bins=b)
    (scan,) = build_scans(p)
    img = scan_cartesian(scan, n=201, cell=0.1)
    i, j = np.unravel_index(np.argmax(img), img.shape)
    assert (i - 100, j - 100) == (0, 40)  # x = 0, y = +4 m
    assert img.sum() == pytest.approx(1.0)


def test_footprint_is_the_swept_annular_sector():
    """scan_footprint of a still head: the wedge from the first non-empty bin to the last, over the bearings."""
    step = math.radians(1.8)
    n = 76
    ang = -0.5 * (n - 1) * step + step * np.arange(n)  # 135 deg centred ahead
    bins = np.zeros((n, 200), dtype=np.float32)
    bins[:, 30:] = 1.0  # the first 30 bins (3 m) blanked
    scans = build_scans(SonarPings(np.arange(n) * 0.1, ang, bins, None, 0.0, 0.1), SonarConfig(max_gap_s=5.0))
    cell = 0.05
    m = scan_footprint(scans[0], n=820, cell=cell)
    r0, r1 = 3.0, 19.9
    area = 0.5 * (r1**2 - r0**2) * n * step
    assert m.sum() * cell**2 == pytest.approx(area, rel=0.03)
    c = (820 - 1) / 2
    assert m[int(round(c + 10 / cell)), int(round(c))]  # 10 m ahead: inside
    assert not m[int(round(c + 2 / cell)), int(round(c))]  # 2 m ahead: blanked
    assert not m[int(round(c - 10 / cell)), int(round(c))]  # behind: outside the sector


def test_ringing_ends_at_the_valley_before_a_band_every_bearing_shares():
    """A ring over the first metre and, farther out, a floor band on every bearing (as on the second Micron bag):
    the ring's end is measured from the valley between them, not from the raised far half."""
    rng = np.random.default_rng(3)
    r = np.arange(200) * 0.05
    prof = 90.0 * np.exp(-r / 0.25) * (r < 1.2) + 40.0 * np.exp(-0.5 * ((r - 7.5) / 1.5) ** 2)
    b = (prof[None, :] + rng.uniform(0, 1, (400, 200))).astype(np.float32)
    k = estimate_ringing(b, max_fraction=0.15)
    # the ring falls to 10 % of its peak at 0.25 ln 10 = 0.58 m; with the far-half median as the floor (29, a
    # third of the peak) it ended at 0.3 m
    assert 0.5 <= k * 0.05 <= 0.7, k


def test_persistent_returns_fixed_to_the_head_are_blanked_unless_the_scene_is_still():
    """Returns at one bearing and range on every pass (the vehicle's own structure) are blanked when the rest
    of the scene changes; a still head (everything persistent) keeps everything."""
    nb, turns = 60, 8
    ang = np.mod(np.arange(200 * turns) * STEP, 2 * math.pi)
    rng = np.random.default_rng(4)
    moving = np.zeros((ang.size, nb), dtype=np.float32)
    for i in range(ang.size):  # a world target wandering in range and bearing from pass to pass
        if (i % 200) in range(40 + 7 * (i // 200), 44 + 7 * (i // 200)):
            moving[i, 20 + 3 * (i // 200)] = 100.0
    moving[np.flatnonzero(np.isin(np.arange(ang.size) % 200, [100, 101])), 12] = 80.0  # head-fixed
    moving += rng.uniform(0, 1, moving.shape).astype(np.float32)
    cfg = SonarConfig(blanking="off", smooth_sigma_m=0.0, background_pings=0, min_intensity=5.0)
    f0, _ = filter_pings(pings_at(ang, nb=nb, bins=moving), cfg)
    assert np.count_nonzero(f0.bins[:, 12]) == 2 * turns
    on = cfg.model_copy(update={"persistent_fraction": 0.8, "persistent_max_share": 0.5})
    f1, rep = filter_pings(pings_at(ang, nb=nb, bins=moving), on)
    assert rep.persistent_cells[0] == 2 and np.count_nonzero(f1.bins[:, 12]) == 0
    assert np.count_nonzero(f1.bins) == np.count_nonzero(f0.bins) - 2 * turns
    still = np.tile(moving[:200], (turns, 1))  # the same pass again and again: a still head
    f2, rep2 = filter_pings(pings_at(ang, nb=nb, bins=still), on)
    assert rep2.persistent_cells[0] == 0 and np.count_nonzero(f2.bins) > 0


def test_constant_bottom_band_is_detected_from_the_data_and_blanked():
    """A planted bottom return at 6.0-6.6 m on every bearing among pool targets (a moving head, so the targets'
    ranges change from ping to ping): the band is found from the pings' return profile, blanked, and the targets
    outside it are kept; the same scene without the band has none."""
    from auvnav.sonar import estimate_bands

    scene = pool_scene(rng=2)
    n = 600
    ang = np.mod(np.arange(n) * STEP, 2 * math.pi)
    t = np.arange(n) * 0.05
    poses = (np.array([0.0, t[-1]]), np.array([[-3.0, 0.0, 0.0], [3.0, 1.0, 0.5]]))
    p = render_pings(t, ang, poses, scene, n_bins=150, bin_size=0.1, rng=4)
    cfg = SonarConfig(band_blanking="auto", background_pings=0, smooth_sigma_m=0.0)
    assert estimate_bands(p.bins) == []
    _, rep0 = filter_pings(p, cfg)
    assert rep0.bands_m == [[]]
    banded = np.asarray(p.bins, dtype=np.float32).copy()
    level = np.percentile(banded.max(axis=1), 50)
    banded[:, 60:66] = np.maximum(banded[:, 60:66], 0.9 * level)  # bins 60-65: 6.0-6.6 m
    pb = SonarPings(p.t, p.angle, banded, None, 0.0, 0.1)
    bands = estimate_bands(pb.bins)
    assert len(bands) == 1 and bands[0][0] in (58, 59, 60) and bands[0][1] in (66, 67, 68), bands
    f, rep = filter_pings(pb, cfg)
    ((r_lo, r_hi),) = rep.bands_m[0]
    assert 5.8 <= r_lo <= 6.0 and 6.6 <= r_hi <= 6.8
    assert np.all(f.bins[:, 60:66] == 0)
    f0, _ = filter_pings(pb, cfg.model_copy(update={"band_blanking": "off"}))
    outside = np.r_[0:55, 70:150]
    kept0 = np.count_nonzero(f0.bins[:, outside])
    assert np.count_nonzero(f.bins[:, outside]) >= 0.9 * kept0 > 0  # the targets elsewhere survive


def _inside_convex(px, py, xs, ys, margin):
    """Whether points lie inside the convex quadrilateral (xs, ys) by more than ``margin`` (m) from every edge."""
    x0, y0, x1, y1 = xs, ys, np.roll(xs, -1), np.roll(ys, -1)
    ex, ey = x1 - x0, y1 - y0
    ln = np.hypot(ex, ey)
    ok = ln > 1e-12  # a degenerate edge (r_lo = 0) bounds nothing
    # signed distance to each edge's line, positive on the interior side (the corners' winding sign)
    sign = np.sign(np.sum(x0 * np.roll(ys, -1) - np.roll(xs, -1) * y0))
    d = (
        sign
        * (ex[ok, None] * (py[None, :] - y0[ok, None]) - ey[ok, None] * (px[None, :] - x0[ok, None]))
        / ln[ok, None]
    )
    return (d > margin).all(axis=0)


def _planted_union(xs, ys, n, cell, margin):
    """Cells whose centre lies inside some wedge by more than ``margin`` (must be filled) and cells whose centre is
    more than ``margin`` outside every wedge (must be empty), by a point-in-polygon test on the grid."""
    cc = (n - 1) / 2.0
    gx, gy = np.meshgrid((np.arange(n) - cc) * cell, (np.arange(n) - cc) * cell, indexing="ij")  # mask[i, j] at x, y
    px, py = gx.ravel(), gy.ravel()
    inside = np.zeros(px.size, bool)
    near = np.zeros(px.size, bool)
    for wx, wy in zip(xs, ys, strict=True):
        box = (px > wx.min() - 2 * margin) & (px < wx.max() + 2 * margin)
        box &= (py > wy.min() - 2 * margin) & (py < wy.max() + 2 * margin)
        k = np.flatnonzero(box)
        inside[k] |= _inside_convex(px[k], py[k], wx, wy, margin)
        near[k] |= _inside_convex(px[k], py[k], wx, wy, -margin)
    return inside.reshape(n, n), ~near.reshape(n, n)


def test_footprint_of_overlapping_wedges_is_their_union():
    """Two wedges that overlap by half (a head yawing with the beam) and the seam of a full circle placed with a
    yawing head: every cell whose centre is inside some wedge by more than a cell is filled (one even-odd fill of
    all wedges left the overlaps empty: 1,257 and 1,381 such cells here), none more than a cell outside every
    wedge is (a point-in-polygon test per wedge on the grid)."""
    from scipy.spatial.transform import Rotation

    from auvnav.sonar.scans import fill_footprint, footprint_wedges
    from auvnav.types import Trajectory

    n, cell = 401, 0.1
    cc = (n - 1) / 2.0

    # two 10 deg wedges 3-18 m, the second turned by 5 deg: the 5 deg between them is in both
    phi = np.radians([[-5.0, -5.0, 5.0, 5.0], [0.0, 0.0, 10.0, 10.0]])
    rr = np.array([3.0, 18.0, 18.0, 3.0])
    xs, ys = rr * np.cos(phi), rr * np.sin(phi)
    m = fill_footprint(xs, ys, n=n, cell=cell)
    filled, empty = _planted_union(xs, ys, n, cell, margin=cell)
    gx, gy = np.meshgrid((np.arange(n) - cc) * cell, (np.arange(n) - cc) * cell, indexing="ij")
    px, py = gx.ravel(), gy.ravel()
    overlap = _inside_convex(px, py, xs[0], ys[0], cell) & _inside_convex(px, py, xs[1], ys[1], cell)
    assert overlap.sum() > 500  # the planted overlap is there
    assert m[filled].all(), f"{int((filled & ~m).sum())} cells inside a wedge left empty"
    assert not m[empty].any()

    # a full circle (200 pings over 8 s) placed with a head yawing at +2 deg/s: the first and last pings overlap
    # by 16 deg at the seam, behind the head
    nb, dt = 180, 0.04
    bins = np.zeros((200, nb), dtype=np.float32)
    bins[:, 20:] = 1.0  # 2 m blanked
    (scan,) = build_scans(SonarPings(np.arange(200) * dt, np.arange(200) * STEP, bins, None, 0.0, 0.1))
    tt = np.array([-1.0, 10.0])
    yaw = np.radians(2.0) * tt
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, 0 * tt, 0 * tt]))
    traj = Trajectory(tt, np.zeros((2, 3)), att=att, name="yawing")
    xs, ys = footprint_wedges(scan, trajectory=traj)
    swept = np.degrees(np.arctan2(ys[-1, 2], xs[-1, 2]) - np.arctan2(ys[0, 0], xs[0, 0])) % 360.0
    assert 10.0 < swept < 20.0  # the placed last wedge ends past the first one's start: a seam overlap
    m = scan_footprint(scan, n=n, cell=cell, trajectory=traj)
    filled, empty = _planted_union(xs, ys, n, cell, margin=cell)
    assert m[filled].all(), f"{int((filled & ~m).sum())} cells inside a wedge left empty"
    assert not m[empty].any()


def _cv2_fill_union(pts, n):
    """The union of ``cv2.fillConvexPoly(mask, poly, 1, cv2.LINE_8, 4)`` over int32 polygons ``pts`` (K, V, 2)."""
    import cv2

    mask = np.zeros((n, n), np.uint8)
    for poly in pts:
        cv2.fillConvexPoly(mask, poly, 1, cv2.LINE_8, 4)
    return mask


def test_compiled_convex_fill_is_opencvs_bit_for_bit():
    """_kernels.fill_convex_polys against cv2.fillConvexPoly (LINE_8, 4 fractional bits), one OpenCV call per
    polygon: 3,000 random convex polygons of 3-6 vertices, many reaching beyond the image on any side (clipped
    outlines), slivers and single-cell ones; and fill_footprint against the per-wedge OpenCV loop it replaced on a
    yawing full circle and a sector at four grids."""
    from scipy.spatial.transform import Rotation

    from auvnav.sonar._kernels import fill_convex_polys
    from auvnav.sonar.scans import fill_footprint, footprint_wedges
    from auvnav.types import Trajectory

    rng = np.random.default_rng(17)
    for trial in range(3000):
        n = int(rng.integers(3, 48))
        k = int(rng.integers(3, 7))
        centre = rng.uniform(-8, n + 8, 2)
        radius = rng.uniform(0.05, 0.8 * n) * (rng.uniform(0.3, 1.0, k) if trial % 2 else 1.0)
        ang = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
        poly = np.stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], axis=-1)
        pts = np.round(poly * 16)[None].astype(np.int32)
        if trial % 3 == 0:
            pts = pts[:, ::-1].copy()  # the other orientation
        got = fill_convex_polys(pts[..., 0].astype(np.int64), pts[..., 1].astype(np.int64), n, 4)
        np.testing.assert_array_equal(got, _cv2_fill_union(pts, n), err_msg=f"polygon {pts[0].tolist()}, n {n}")
    # the footprint of a full circle placed with a yawing head (its seam overlaps) and of a 90 deg sector
    bins = np.zeros((200, 180), dtype=np.float32)
    bins[:, 20:] = 1.0
    (full,) = build_scans(SonarPings(np.arange(200) * 0.04, np.arange(200) * STEP, bins, None, 0.0, 0.1))
    tt = np.array([-1.0, 10.0])
    att = Rotation.from_euler("ZYX", np.column_stack([np.radians(2.0) * tt, 0 * tt, 0 * tt]))
    traj = Trajectory(tt, np.array([[0.0, 0.0, 0.0], [1.0, -0.5, 0.0]]), att=att, name="yawing")
    sector = SonarPings(np.arange(50) * 0.04, np.arange(50) * STEP - np.radians(45.0), bins[:50], None, 0.0, 0.1)
    (sec,) = build_scans(sector)
    for scan in (full, sec):
        xs, ys = footprint_wedges(scan, trajectory=traj)
        for n, cell, rot in ((401, 0.1, 0.0), (200, 0.2, 0.3), (96, 0.4, -1.0), (40, 0.25, 2.0)):
            c, s = math.cos(rot), math.sin(rot)
            rx, ry = (c * xs - s * ys, s * xs + c * ys) if rot else (xs, ys)
            cc = (n - 1) / 2.0
            pts = np.round(np.stack([ry / cell + cc, rx / cell + cc], axis=-1) * 16).astype(np.int32)
            want = _cv2_fill_union(pts, n).view(bool)
            np.testing.assert_array_equal(fill_footprint(xs, ys, n=n, cell=cell, rotation=rot), want)


def test_convex_fill_without_outline_is_the_polygons_interior():
    """fill_convex_polys(outline=False), the crop's footprint since the ninth session: within OpenCV's fill (which
    adds the outline), every cell whose centre lies more than one cell inside the polygon set and none more than one
    cell outside it (600 random convex polygons, clipped ones among them); the 200-wedge full circle, 400-wedge
    circle and 76-wedge sector footprints have no hole more than two cells inside their annulus or sector."""
    from auvnav.sonar._kernels import fill_convex_polys
    from auvnav.sonar.scans import fill_footprint

    rng = np.random.default_rng(29)
    tested = 0
    for _ in range(600):
        n = int(rng.integers(6, 48))
        k = int(rng.integers(3, 7))
        centre = rng.uniform(-4, n + 4, 2)
        radius = rng.uniform(1.0, 0.8 * n)
        ang = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
        poly = np.stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], axis=-1)
        pts = np.round(poly * 16)[None].astype(np.int32)
        got = fill_convex_polys(pts[..., 0].astype(np.int64), pts[..., 1].astype(np.int64), n, 4, False)
        assert not (got.astype(bool) & ~_cv2_fill_union(pts, n).astype(bool)).any()
        v = pts[0] / 16.0  # (column, row) vertices
        rows, cols = np.mgrid[0:n, 0:n]
        # signed distance of each cell centre to each side's line, positive inside; only polygons that stay
        # strictly convex after the vertices' rounding (OpenCV's fill, outline or not, assumes it)
        e = np.roll(v, -1, axis=0) - v
        turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        if np.hypot(*e.T).min() < 0.5 or not (np.all(turn > 0) or np.all(turn < 0)):
            continue
        orient = np.sign(turn[0])
        dist = np.min(
            [orient * (e[i, 0] * (rows - v[i, 1]) - e[i, 1] * (cols - v[i, 0])) / np.hypot(*e[i]) for i in range(k)],
            axis=0,
        )
        assert got.astype(bool)[dist > 1.0].all()
        assert not got.astype(bool)[dist < -1.0].any()
        tested += 1
    assert tested > 400, tested
    n, cell = 400, 0.05
    cc = (n - 1) / 2
    ii, jj = np.mgrid[0:n, 0:n]
    r, a = np.hypot((ii - cc) * cell, (jj - cc) * cell), np.arctan2((jj - cc) * cell, (ii - cc) * cell)
    for angles in (
        np.arange(200) * 2 * np.pi / 200,
        np.arange(400) * 2 * np.pi / 400,
        np.radians(np.arange(-67.5, 67.6, 1.8)),
    ):
        half = 0.5 * (angles[1] - angles[0])
        phi = angles[:, None] + np.array([-half, -half, half, half])[None, :]
        rr = np.array([0.3, 9.9, 9.9, 0.3])[None, :]
        m = fill_footprint(rr * np.cos(phi), rr * np.sin(phi), n=n, cell=cell, outline=False)
        inside = (r > 0.3 + 2 * cell) & (r < 9.9 * np.cos(half) - 2 * cell)
        if angles.size == 76:
            margin = 2 * cell / np.maximum(r, 1e-9)
            inside &= (a > angles[0] - half + margin) & (a < angles[-1] + half - margin)
        assert m[inside].all()
        assert not (m & ~fill_footprint(rr * np.cos(phi), rr * np.sin(phi), n=n, cell=cell)).any()


def _f32_bincount(idx, w, size):
    """Weights summed per cell in float32, point after point (each sum rounded to float32), as the compiled
    binning kernels accumulate."""
    acc = np.zeros(size, np.float32)
    for i, v in zip(idx.tolist(), w.tolist(), strict=True):
        acc[i] = np.float32(float(acc[i]) + v)
    return acc


def test_grid_bin_equals_numpy_bincount_bit_for_bit():
    """_kernels.grid_bin (blocked: the cells vectorised, then the sums) against a float32 accumulation in the
    points' order (bit for bit; within float32 rounding of the float64 np.bincount it replaced), and grid_bin_kept
    against it on the kept points, with points on cell edges, off the grid and more than one block, rotated and
    not. The kernels accumulate in float32 since the ninth session (half the memory to zero and to scatter into)."""
    from auvnav.sonar._kernels import grid_bin, grid_bin_kept

    rng = np.random.default_rng(5)
    x = np.r_[rng.uniform(-6, 6, 3000), 0.05 * np.arange(150)]
    y = np.r_[rng.uniform(-6, 6, 3000), np.zeros(150)]
    w = rng.uniform(0, 2, x.size)
    cell = 0.1
    for th, n in ((0.0, 96), (0.37, 96), (-2.0, 95)):
        c, s = math.cos(th), math.sin(th)
        xr, yr = (c * x - s * y, s * x + c * y) if th else (x, y)
        cc = (n - 1) / 2.0
        i = np.rint(xr / cell + cc).astype(np.int64)
        j = np.rint(yr / cell + cc).astype(np.int64)
        ok = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        want = _f32_bincount(i[ok] * n + j[ok], w[ok], n * n).reshape(n, n)
        got = grid_bin(x, y, w, c, s, bool(th), n, cell)
        assert 0 < ok.sum() < x.size and got.dtype == np.float32
        np.testing.assert_array_equal(got, want)
        f64 = np.bincount(i[ok] * n + j[ok], weights=w[ok], minlength=n * n).reshape(n, n)
        np.testing.assert_allclose(got, f64, rtol=1e-6, atol=0)
        keep = rng.random(x.size) > 0.3
        np.testing.assert_array_equal(
            grid_bin_kept(x, y, w, keep, c, s, bool(th), n, cell, np.full(n * n + 3, 9.0, np.float32)),
            grid_bin(x[keep], y[keep], w[keep], c, s, bool(th), n, cell),
        )


def test_rasterize_into_a_scratch_array_is_rasterize():
    """The correlation's b image bins into a per-thread scratch array (scans._rasterize with a buffer holding an
    earlier pair's values): the same image as rasterize, blurred or not; blurred in place there (the result a view
    of the scratch array), unblurred copied out of it."""
    from auvnav.sonar.scans import _rasterize, rasterize

    rng = np.random.default_rng(8)
    x, y, w = rng.uniform(-4, 4, 2000), rng.uniform(-4, 4, 2000), rng.uniform(0, 2, 2000)
    keep = rng.random(x.size) > 0.4
    buf = np.full(64 * 64 + 11, 5.0, np.float32)
    for blur, kp in ((0.0, None), (1.0, keep), (0.0, keep), (1.0, None)):
        got = _rasterize(x, y, w, 64, 0.1, 0.3, blur, kp, buf)
        np.testing.assert_array_equal(got, rasterize(x, y, w, n=64, cell=0.1, rotation=0.3, blur_cells=blur, keep=kp))
        assert np.shares_memory(got, buf) == (blur > 0)


def test_circle_pair_plants_its_motion():
    """The two-scan scene of tests and benchmarks: two full circles, and a trajectory whose motion from the first
    scan to the second is the planted ``d_s``; the second scan is the scene rendered from the first pose moved by
    ``d_s`` in its own frame."""
    from auvnav.geometry import se2_between, se2_compose
    from auvnav.sonar.scans import planar_poses
    from auvnav.sonar.synthetic import circle_pair

    d_s = np.array([0.5, -0.3, math.radians(8.0)])
    pings, truth = circle_pair(d_s, n_beams=50, n_bins=80)
    assert len(pings) == 100 and pings.bins.shape[1] == 80
    np.testing.assert_allclose(np.diff(pings.t), 0.04, atol=1e-12)
    pp = planar_poses(truth, np.array([pings.t[10], pings.t[60]]))
    np.testing.assert_allclose(se2_between(pp[0], pp[1]), d_s, atol=1e-12)
    p1 = se2_compose(np.array([-2.0, 1.0, 0.3]), d_s)
    scene = pool_scene(rng=0, size_m=(30.0, 24.0), n_objects=70)
    b = render_pings(pings.t[50:], pings.angle[50:], (np.array([0.0]), p1[None]), scene, n_bins=80, bin_size=0.05)
    np.testing.assert_allclose(pings.bins[50:], b.bins, rtol=1e-5, atol=1e-5)
