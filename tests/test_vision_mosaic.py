"""Mosaic from chained homographies (paper Section II-D) on a planted floor sequence."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.geometry import rotation_from_rpy
from auvnav.types import CameraSpec, Mount
from auvnav.vision import apply_homography
from auvnav.vision.mosaic import build_mosaic, chain_homographies
from auvnav.vision.synthetic import camera_pose, floor_homography, floor_to_image, make_texture, render_view


@pytest.fixture(scope="module")
def sequence():
    tex = make_texture((1400, 1400), res_m=0.004, floor_down_m=10.0, rng=2)
    spec = CameraSpec(mount=Mount(rotation_rpy_deg=(0.0, 0.0, 90.0)))
    poses = []
    for k in range(8):
        p = np.array([-0.8 + 0.2 * k, 0.25 * np.sin(k / 3), 7.0])
        poses.append(camera_pose(p, rotation_from_rpy([0.0, 0.0, 0.04 * k]), spec.mount.R_bs, spec.mount.r_b))
    ims = [render_view(tex, spec.K, *c) for c in poses]
    H_true = np.array([floor_homography(tex, spec.K, poses[k], poses[k + 1]) for k in range(7)])
    return tex, spec, poses, ims, H_true


def test_chain_of_true_pair_homographies_is_the_direct_one(sequence):
    tex, spec, poses, _, H_true = sequence
    T = chain_homographies(H_true)
    direct = floor_homography(tex, spec.K, poses[7], poses[0])  # frame 7 -> frame 0
    np.testing.assert_allclose(T[7], direct, rtol=1e-8, atol=1e-8)
    np.testing.assert_array_equal(T[0], np.eye(3))


def test_estimated_mosaic_matches_the_planted_floor(sequence):
    tex, spec, poses, ims, H_true = sequence
    m = build_mosaic(ims)
    assert m.failed_pairs == 0 and m.scale == 1.0 and len(m.frames) == 8
    truth = build_mosaic(ims, H_true)
    # chained estimate vs truth: the last frame lands within a pixel after 7 pairs
    box = np.array([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])
    est = apply_homography(m.canvas_from_frame[7], box) - m.canvas_from_frame[0][:2, 2]
    ref = apply_homography(truth.canvas_from_frame[7], box) - truth.canvas_from_frame[0][:2, 2]
    assert np.abs(est - ref).max() < 1.0
    # the blended truth mosaic is the floor texture seen from frame 0, pixel for pixel (up to resampling)
    G0 = floor_to_image(tex, spec.K, *poses[0])
    canvas_from_tex = truth.canvas_from_frame[0] @ G0
    h, w = truth.image.shape
    direct = cv2.warpPerspective(tex.image, canvas_from_tex, (w, h), flags=cv2.INTER_LINEAR)
    inner = cv2.erode(truth.coverage.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    assert np.abs(truth.image.astype(float) - direct)[inner].mean() < 6.0
    assert truth.coverage.mean() > 0.5


def test_canvas_is_bounded_for_long_sequences(sequence):
    *_, ims, H_true = sequence
    m = build_mosaic(ims, H_true, max_size_px=300)
    assert max(m.image.shape) <= 300 and m.scale < 1.0
    c = m.centres((480, 640))
    assert c.shape == (8, 2) and np.all(c >= 0) and np.all(c <= 300)


def test_bad_homography_array_is_rejected(sequence):
    *_, ims, H_true = sequence
    with pytest.raises(DataError, match=r"homographies shape \(6, 3, 3\), expected \(7, 3, 3\)"):
        build_mosaic(ims, H_true[:6])
    with pytest.raises(DataError, match="no frames"):
        build_mosaic([])


def test_mosaic_reads_frames_from_files(sequence, tmp_path):
    from auvnav.types import CameraFrames

    *_, ims, H_true = sequence
    names = []
    for k, im in enumerate(ims[:4]):
        names.append(f"{k:06d}.png")
        cv2.imwrite(str(tmp_path / names[-1]), im)
    frames = CameraFrames(t=np.arange(4.0), files=tuple(names), root=tmp_path)
    m = build_mosaic(frames, H_true[:3])
    ref = build_mosaic(ims[:4], H_true[:3])
    assert m.image.ndim == 3  # files are read in colour
    np.testing.assert_allclose(m.canvas_from_frame, ref.canvas_from_frame)
    assert np.abs(m.image[..., 0].astype(float) - ref.image)[ref.coverage].mean() < 1.0


def test_plot_mosaic_writes_a_png(sequence, tmp_path):
    from auvnav.plot.vision import plot_mosaic

    *_, ims, H_true = sequence
    m = build_mosaic(ims[:3], H_true[:2], max_size_px=400)
    out = plot_mosaic(tmp_path / "mosaic.png", m.image, centres=m.centres((480, 640)), title="planted")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cv2.imread(str(out)) is not None


def test_top_down_mosaic_puts_frame_centres_at_the_true_camera_track(sequence):
    from auvnav.vision import floor_rectification
    from auvnav.vision.egomotion import floor_points

    tex, spec, poses, ims, H_true = sequence
    h0 = tex.floor_down_m - poses[0][0][2]
    ref = floor_rectification(spec, height_m=h0)
    # the rectification is the back-projection of floor_points as one homography (forward up, starboard right)
    rng = np.random.default_rng(0)
    xy = rng.uniform([0, 0], [640, 480], (20, 2))
    g = floor_points(xy, spec.K, spec.mount.R_bs, h0)
    s = spec.fx / h0
    np.testing.assert_allclose(apply_homography(ref, xy), np.column_stack([s * g[:, 1], -s * g[:, 0]]), atol=1e-6)
    m = build_mosaic(ims, H_true, reference=ref, max_size_px=4000)
    assert m.scale == 1.0
    c = m.centres((480, 640))
    # nadir camera, level: the image centre is the floor point below the camera, frame 0 had yaw 0 (l0 = n)
    d_n = np.array([p[0] - poses[0][0] for p in poses])
    want = c[0] + s * np.column_stack([d_n[:, 1], -d_n[:, 0]])
    np.testing.assert_allclose(c, want, atol=0.5)


def test_floor_roi_keeps_the_near_floor_of_an_oblique_camera():
    from auvnav.vision import floor_roi

    nadir = CameraSpec(mount=Mount(rotation_rpy_deg=(0.0, 0.0, 90.0)))
    assert floor_roi(nadir) == (0, 0, 640, 480)
    # optical axis 30 deg below the horizon (OpenCV camera: z forward, y down, x starboard)
    from scipy.spatial.transform import Rotation

    z_c = np.array([np.cos(np.radians(30)), 0.0, np.sin(np.radians(30))])
    x_c = np.array([0.0, 1.0, 0.0])
    R_bc = Rotation.from_matrix(np.stack([x_c, np.cross(z_c, x_c), z_c], axis=1))
    rpy = R_bc.as_euler("ZYX", degrees=True)[::-1]
    oblique = CameraSpec(mount=Mount(rotation_rpy_deg=tuple(float(v) for v in rpy)))
    x0, y0, x1, y1 = floor_roi(oblique, max_range_factor=4.0)
    assert (x0, x1, y1) == (0, 640, 480) and 0 < y0 < 240
    # the first kept row looks down at atan(1/4) = 14 deg, i.e. 16 deg above the optical axis
    assert abs(np.degrees(np.arctan((240 - y0) / 500.0)) - (30.0 - np.degrees(np.arctan(0.25)))) < 0.3
    up = CameraSpec(mount=Mount(rotation_rpy_deg=(180.0, 0.0, 0.0)))  # optical axis straight up (-z_b)
    with pytest.raises(DataError, match="no image row sees the floor"):
        floor_roi(up)


def test_pose_placed_mosaic_drops_frames_at_the_horizon_instead_of_failing(sequence):
    """Frames placed by their own floor homographies (no chain); one looking past the horizon is left out."""
    from auvnav.vision.mosaic import pose_floor_homographies

    tex, spec, poses, ims, H_true = sequence
    # body poses of the planted frames (nadir camera at the body origin, level, yaw 0.04 k)
    pos = np.array([p[0] for p in poses])
    att = rotation_from_rpy(np.column_stack([np.zeros(8), np.zeros(8), 0.04 * np.arange(8)]))
    h = tex.floor_down_m - pos[:, 2]
    G = pose_floor_homographies(spec, pos, att, h)
    # the placements imply the true pair homographies (G_(k+1)^-1 G_k)
    for k in range(7):
        Hk = np.linalg.solve(G[k + 1], G[k])
        np.testing.assert_allclose(Hk / Hk[2, 2], H_true[k], atol=1e-6)
    ppm = spec.fx / h[0]
    M = np.array([[0.0, ppm, 0.0], [-ppm, 0.0, 0.0], [0.0, 0.0, 1.0]])  # (north, east) m -> canvas, north up
    m = build_mosaic(ims, placements=G, reference=M, max_size_px=4000)
    assert m.dropped == 0 and len(m.frames) == 8
    # a frame whose placement sends part of it to infinity (pitched 80 deg: it sees the horizon) is dropped
    att_bad = rotation_from_rpy(np.column_stack([np.zeros(8), np.r_[np.zeros(5), 1.4, 0.0, 0.0], 0.04 * np.arange(8)]))
    G_bad = pose_floor_homographies(spec, pos, att_bad, h)
    m2 = build_mosaic(ims, placements=G_bad, reference=M, max_size_px=4000)
    assert m2.dropped == 1 and 5 not in m2.frames.tolist()
    c, c2 = m.centres((480, 640))[np.r_[0:5, 6:8]], m2.centres((480, 640))
    np.testing.assert_allclose(c2 - c2[0], c - c[0], atol=1e-6)
    with pytest.raises(DataError, match="placements shape"):
        build_mosaic(ims, H_true, placements=G)
