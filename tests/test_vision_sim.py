"""The camera pipeline on the project simulator's pool (auvnav.sim): exact floor homography and truth motion.

Slow (a simulation with rendering): ``pytest -m slow tests/test_vision_sim.py``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.vision import VisionConfig, apply_homography, camera_relative_motions, register_images

sim = pytest.importorskip("auvnav.sim")
sim_camera = pytest.importorskip("auvnav.sim.camera", reason="the simulator has no camera module yet")

BOX = np.array([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])


@pytest.fixture(scope="module")
def pool():
    res = sim.simulate(sim.make_sim_config(scenario="pool", duration_s=2.0), seed=3)
    if res.bundle.camera is None or res.bundle.camera.images is None or res.world.flat_floor_down is None:
        pytest.skip("the simulator gave no in-memory camera frames over a flat floor")
    return res


def corner_err(H, Ht):
    return float(np.linalg.norm(apply_homography(H, BOX) - apply_homography(Ht, BOX), axis=1).mean())


@pytest.mark.slow
def test_sim_pool_homographies_beat_half_a_pixel_and_orb(pool):
    b = pool.bundle
    spec = b.meta.camera
    floor = pool.world.flat_floor_down
    orb = cv2.ORB_create(500)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    ours, peer = [], []
    for k in range(0, len(b.camera) - 2, 3):
        im1, im2 = b.camera.images[k], b.camera.images[k + 2]
        Ht = sim_camera.floor_homography_from_truth(b.truth, b.camera.t[k], b.camera.t[k + 2], spec, floor)
        reg = register_images(im1, im2, VisionConfig(), camera=spec)  # matches undistorted before the fit
        assert reg, reg.fit.reason
        ours.append(corner_err(reg.H_21, Ht))
        g1, g2 = (cv2.undistort(cv2.cvtColor(x, cv2.COLOR_RGB2GRAY), spec.K, np.array(spec.dist)) for x in (im1, im2))
        k1, d1 = orb.detectAndCompute(g1, None)
        k2, d2 = orb.detectAndCompute(g2, None)
        mm = bf.match(d1, d2)
        H, _ = cv2.findHomography(
            np.float32([k1[m.queryIdx].pt for m in mm]), np.float32([k2[m.trainIdx].pt for m in mm]), cv2.RANSAC, 3.0
        )
        peer.append(corner_err(H, Ht))
    assert np.median(ours) < 0.5
    assert np.median(ours) <= np.median(peer)


@pytest.mark.slow
def test_sim_pool_camera_relative_motions_match_the_truth(pool):
    b = pool.bundle
    rel, rep = camera_relative_motions(
        b.camera,
        b.meta.camera,
        altimeter=b.altimeter,
        attitude=b.attitude,
        altimeter_mount=b.meta.altimeter.mount if b.meta.altimeter is not None else None,
        every=5,
        attitude_sigma_rad=np.radians(b.meta.attitude.sigma_deg),
    )
    assert rep.n_ok == rep.n_pairs and len(rel) >= 5
    tr = b.truth
    nees = []
    for t0, t1, d, c in zip(rel.t0, rel.t1, rel.delta, rel.cov, strict=True):
        i0, i1 = int(np.argmin(np.abs(tr.t - t0))), int(np.argmin(np.abs(tr.t - t1)))
        yaw0, yaw1 = tr.rpy[i0, 2], tr.rpy[i1, 2]
        want = Rotation.from_euler("z", yaw0).inv().apply(tr.pos_n[i1] - tr.pos_n[i0])[:2]
        dist = float(np.linalg.norm(want))
        assert np.linalg.norm(d[:2] - want) < 0.05 * dist + 0.01  # altimeter and AHRS noise limit it
        assert abs(d[2] - (yaw1 - yaw0)) < 0.01
        e = d - np.r_[want, yaw1 - yaw0]
        nees.append(float(e @ np.linalg.solve(c, e)))
    # covariance roughly consistent: mean NEES of 3-dof errors within a factor ~3 of 3 (few samples, real noise)
    assert 0.3 < np.mean(nees) < 10.0
