"""Camera: exact floor homography between frames (checked with OpenCV's KLT tracker), mounting, radiometry."""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import pytest

from auvnav.sim import (
    CameraSimConfig,
    camera_intrinsics,
    camera_mount,
    floor_homography,
    floor_homography_from_truth,
    make_sim_config,
    simulate,
)


@functools.lru_cache(maxsize=4)
def _mission(**camera):
    cfg = make_sim_config(
        {"camera": {"noiseless": True, "fps": 10.0, **camera}, "sonar": {"enabled": False}}, duration_s=6.0
    )
    return simulate(cfg, seed=5)


def _track(img1, img2):
    g1, g2 = (cv2.cvtColor(i, cv2.COLOR_RGB2GRAY) for i in (img1, img2))
    p1 = cv2.goodFeaturesToTrack(g1, 300, 0.01, 10, blockSize=7)
    p2, st, err = cv2.calcOpticalFlowPyrLK(
        g1,
        g2,
        p1,
        None,
        winSize=(31, 31),
        maxLevel=3,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3),
    )
    p2r, st2, _ = cv2.calcOpticalFlowPyrLK(g2, g1, p2, None, winSize=(31, 31), maxLevel=3)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(p2r - p1, axis=2)[:, 0] < 0.2)
    return p1[ok], p2[ok]


@pytest.mark.parametrize("dist", [(0.0, 0.0, 0.0, 0.0, 0.0), (-0.08, 0.01, 0.0, 0.0, 0.0)])
def test_two_frames_relate_by_the_analytic_homography(dist):
    res = _mission(dist=dist)
    cam, meta = res.bundle.camera, res.bundle.meta.camera
    K, D = meta.K, np.array(meta.dist)
    i, j = 20, 21  # 0.1 s apart: about 20 px of flow (less than the 60 px tile period, so KLT cannot alias)
    H = floor_homography_from_truth(res.bundle.truth, cam.t[i], cam.t[j], meta, res.world.flat_floor_down)
    p1, p2 = _track(cam.images[i], cam.images[j])
    assert len(p1) > 40
    u1 = cv2.undistortPoints(p1, K, D, P=K).reshape(-1, 2)
    u2 = cv2.undistortPoints(p2, K, D, P=K).reshape(-1, 2)
    pred = cv2.perspectiveTransform(u1.reshape(-1, 1, 2), H).reshape(-1, 2)
    err = np.linalg.norm(pred - u2, axis=1)
    assert np.median(err) < 0.5
    assert np.percentile(err, 90) < 1.0
    # the motion is real: the identity would be far off
    assert np.median(np.linalg.norm(u1 - u2, axis=1)) > 10.0


def test_warped_frame_matches_the_next():
    res = _mission(dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    cam, meta = res.bundle.camera, res.bundle.meta.camera
    H = floor_homography_from_truth(res.bundle.truth, cam.t[30], cam.t[33], meta, res.world.flat_floor_down)
    g1, g2 = (cv2.cvtColor(cam.images[k], cv2.COLOR_RGB2GRAY).astype(np.float32) for k in (30, 33))
    warped = cv2.warpPerspective(g1, H, (meta.width, meta.height), flags=cv2.INTER_LINEAR, borderValue=-1)
    m = warped >= 0
    m = cv2.erode(m.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert m.mean() > 0.5
    r_warp = np.corrcoef(warped[m], g2[m])[0, 1]
    r_raw = np.corrcoef(g1[m], g2[m])[0, 1]
    assert r_warp > 0.97 and r_raw < r_warp - 0.1


def test_homography_closed_form_pure_translation():
    # downward camera over a level floor, moved by (dn, de) at constant height: a pure image translation of
    # f * (de, -dn) / h pixels (image right = east for a north-facing vehicle, image up = north)
    cfg = CameraSimConfig(tilt_deg=90.0, dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    K = camera_intrinsics(cfg)
    _, R_bc = camera_mount(cfg)
    h = 2.0
    H = floor_homography(R_bc, np.array([0.0, 0.0, 1.0]), R_bc, np.array([0.3, -0.2, 1.0]), K, 1.0 + h)
    np.testing.assert_allclose(H, [[1, 0, -500 * -0.2 / h], [0, 1, 500 * 0.3 / h], [0, 0, 1]], atol=1e-12)


def test_mounting_in_mission_file_matches_the_config():
    cfg = CameraSimConfig(tilt_deg=70.0)
    _, R_bc = camera_mount(cfg)
    res = _mission(dist=(-0.08, 0.01, 0.0, 0.0, 0.0))  # the default tilt of 70 deg
    meta = res.bundle.meta.camera
    np.testing.assert_allclose(meta.mount.R_bs.as_matrix(), R_bc.as_matrix(), atol=1e-12)
    # optical axis 70 deg below the bow, image right = starboard
    np.testing.assert_allclose(
        R_bc.apply([0, 0, 1]), [math.cos(math.radians(70)), 0, math.sin(math.radians(70))], atol=1e-12
    )
    np.testing.assert_allclose(R_bc.apply([1, 0, 0]), [0, 1, 0], atol=1e-12)
    assert (meta.width, meta.height, meta.fx, meta.cx, meta.fps) == (640, 480, 500.0, 320.0, 10.0)


def test_murky_water_attenuates_red_and_adds_noise():
    cfg = make_sim_config(
        {"sonar": {"enabled": False}, "camera": {"fps": 2.0}, "pool": {"texture_res_m": 0.02}}, duration_s=4.0
    )
    a = simulate(cfg, seed=1).bundle.camera.images
    b = simulate(cfg, seed=1).bundle.camera.images
    np.testing.assert_array_equal(a, b)
    quiet = simulate(
        make_sim_config(
            {"sonar": {"enabled": False}, "camera": {"fps": 2.0, "noiseless": True}, "pool": {"texture_res_m": 0.02}},
            duration_s=4.0,
        ),
        seed=1,
    ).bundle.camera.images
    red_ratio = a[..., 0].mean() / max(quiet[..., 0].mean(), 1e-9)
    blue_ratio = a[..., 2].mean() / max(quiet[..., 2].mean(), 1e-9)
    assert red_ratio < blue_ratio  # red is absorbed fastest (images are RGB in memory)
    # more light at the centre than in the corners (lamp cone and 1/r^2)
    g = a.mean(axis=(0, 3))
    assert g[200:280, 280:360].mean() > g[:60, :80].mean()


def test_frames_written_to_a_folder(tmp_path):
    cfg = make_sim_config(
        {"sonar": {"enabled": False}, "camera": {"fps": 5.0}, "pool": {"texture_res_m": 0.05}}, duration_s=2.0
    )
    res = simulate(cfg, seed=0, camera_dir=tmp_path / "camera")
    cam = res.bundle.camera
    assert cam.files == tuple(f"{k:06d}.jpg" for k in range(11))
    img = cv2.imread(str(cam.path(3)))
    assert img.shape == (480, 640, 3)


@pytest.mark.slow
def test_parallel_workers_write_the_same_images(tmp_path):
    # 400 small frames = 4 blocks: rendered by 2 spawned processes, or by this one; the files are identical
    cam = {"fps": 20.0, "width": 160, "height": 120, "fx": 125.0, "fy": 125.0}
    base = {"sonar": {"enabled": False}}
    one = simulate(
        make_sim_config(base | {"camera": cam | {"workers": 1}}, duration_s=19.96), seed=4, camera_dir=tmp_path / "one"
    )
    two = simulate(
        make_sim_config(base | {"camera": cam | {"workers": 2}}, duration_s=19.96), seed=4, camera_dir=tmp_path / "two"
    )
    assert len(one.bundle.camera) == 400
    for k in (0, 150, 399):
        assert (tmp_path / "one" / one.bundle.camera.files[k]).read_bytes() == (
            tmp_path / "two" / two.bundle.camera.files[k]
        ).read_bytes()


def test_coarse_grid_upsampling_interpolates_between_the_nodes():
    """The renderer's coarse grid (nodes at pixels 0, 8, ..., w - 1) is interpolated between the nodes' own pixels.

    A field linear in the pixel coordinates, sampled at the nodes, must come back exactly at every pixel
    (cv2.resize would treat the nodes as pixel-centred samples and shift the map by up to 4 px).
    """
    from auvnav.sim.camera import _Renderer
    from auvnav.sim.world import make_pool

    cfg = make_sim_config({"camera": {"noiseless": True}}, duration_s=6.0)
    world = make_pool(cfg.pool, np.random.default_rng(0))
    ren = _Renderer(world, cfg.camera, np.random.default_rng(0))
    h, w = cfg.camera.height, cfg.camera.width
    gu = np.r_[np.arange(0, w, ren.gs), w - 1]
    gv = np.r_[np.arange(0, h, ren.gs), h - 1]
    gx, gy = np.meshgrid(gu, gv)
    coarse = (0.37 * gx + 1.9 * gy + 5.0).astype(np.float32)
    fine = ren._upsample(coarse)
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    assert fine.shape == (h, w)
    np.testing.assert_allclose(fine, 0.37 * u + 1.9 * v + 5.0, atol=2e-3)


def test_fast_uint8_upsampling_matches_the_node_interpolation():
    """The radiometric fields' fast path (warpAffine up to the last regular node) is the same interpolation.

    A uint8 field linear in the pixel coordinates, sampled at the nodes (including the last ones at w - 1, h - 1),
    comes back within one grey level of the exact plane at every pixel, and within one of the float-map path.
    """
    from auvnav.sim.camera import _Renderer
    from auvnav.sim.world import make_pool

    cfg = make_sim_config({"camera": {"noiseless": True}}, duration_s=6.0)
    world = make_pool(cfg.pool, np.random.default_rng(0))
    ren = _Renderer(world, cfg.camera, np.random.default_rng(0))
    h, w = cfg.camera.height, cfg.camera.width
    gu = np.r_[np.arange(0, w, ren.gs), w - 1]
    gv = np.r_[np.arange(0, h, ren.gs), h - 1]
    gx, gy = np.meshgrid(gu, gv)
    planes = [(0.15, 0.25, 10.0), (0.35, 0.05, 4.0), (0.01, 0.4, 30.0)]  # all within 0-255
    coarse = np.stack([a * gx + b * gy + c for a, b, c in planes], axis=-1).round().astype(np.uint8)
    fine = ren._upsample8(coarse).astype(float)
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    exact = np.stack([a * u + b * v + c for a, b, c in planes], axis=-1)
    assert fine.shape == (h, w, 3)
    assert np.abs(fine - exact).max() <= 1.0
    assert np.abs(fine - ren._upsample(coarse).astype(float)).max() <= 1.0
