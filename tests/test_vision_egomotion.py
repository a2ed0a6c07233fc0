"""Ego-motion from the floor homography: planted camera poses over a textured floor (exact truth)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.geometry import rotation_from_rpy
from auvnav.types import AltimeterSamples, AttitudeSamples, CameraFrames, CameraSpec, Mount
from auvnav.vision import VisionConfig, apply_homography, register_images
from auvnav.vision.egomotion import (
    camera_pair_frames,
    camera_relative_motions,
    floor_height_cov,
    image_motion,
    merge_camera_motions,
    metric_motion,
    robust_floor_fit,
    robust_floor_height,
)
from auvnav.vision.synthetic import camera_pose, floor_homography, make_texture, render_view

FLOOR = 10.0
CORNERS = np.array([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])


@pytest.fixture(scope="module")
def tex():
    return make_texture((1600, 1600), res_m=0.004, floor_down_m=FLOOR, rng=1)


def true_delta(p0, rpy0, p1, rpy1):
    R0 = Rotation.from_euler("z", rpy0[2]).as_matrix()
    return np.r_[(R0.T @ (p1 - p0))[:2], rpy1[2] - rpy0[2]]


@pytest.mark.parametrize("mount_rpy_deg", [(0.0, 0.0, 90.0), (0.0, -25.0, 90.0)])
def test_metric_motion_of_a_planted_pose_pair(tex, mount_rpy_deg):
    spec = CameraSpec(mount=Mount(lever_arm_m=(0.5, 0.1, 0.3), rotation_rpy_deg=mount_rpy_deg))
    p0, rpy0 = np.array([0.0, 0.0, 7.0]), np.array([0.05, -0.03, 0.3])
    p1, rpy1 = np.array([0.3, 0.12, 7.05]), np.array([0.02, 0.01, 0.36])
    c0 = camera_pose(p0, rotation_from_rpy(rpy0), spec.mount.R_bs, spec.mount.r_b)
    c1 = camera_pose(p1, rotation_from_rpy(rpy1), spec.mount.R_bs, spec.mount.r_b)
    im0, im1 = render_view(tex, spec.K, *c0), render_view(tex, spec.K, *c1)
    reg = register_images(im0, im1, VisionConfig())
    assert reg
    H_true = floor_homography(tex, spec.K, c0, c1)
    assert np.abs(apply_homography(reg.H_21, CORNERS) - apply_homography(H_true, CORNERS)).max() < 0.3
    inl = reg.fit.inliers
    mm = metric_motion(
        reg.matches.xy1[inl],
        reg.matches.xy2[inl],
        spec,
        rp1=(rpy0[0], rpy0[1]),
        rp2=(rpy1[0], rpy1[1]),
        height1_m=FLOOR - c0[0][2],
        height2_m=FLOOR - c1[0][2],
    )
    want = true_delta(p0, rpy0, p1, rpy1)
    np.testing.assert_allclose(mm.delta[:2], want[:2], atol=2e-3)  # 2 mm over 0.32 m at 3 m altitude
    assert abs(mm.delta[2] - want[2]) < 2e-4
    assert mm.scale == pytest.approx(1.0, abs=2e-3)
    sd = np.sqrt(np.diag(mm.cov))
    assert np.all(np.abs(mm.delta - want) < 4 * sd + 1e-4)  # consistent covariance


@pytest.fixture(scope="module")
def tilted_pair(tex):
    """A registered pair from a pitched, tilted camera (lever arm, -25 deg mount) over the floor: the two frames'
    roll/pitch, their heights above the floor, the matches' inlier points and the spec."""
    spec = CameraSpec(mount=Mount(lever_arm_m=(0.5, 0.1, 0.3), rotation_rpy_deg=(0.0, -25.0, 90.0)))
    p0, rpy0 = np.array([0.0, 0.0, 7.0]), np.array([0.05, -0.03, 0.3])
    p1, rpy1 = np.array([0.3, 0.12, 7.05]), np.array([0.02, 0.01, 0.36])
    c0 = camera_pose(p0, rotation_from_rpy(rpy0), spec.mount.R_bs, spec.mount.r_b)
    c1 = camera_pose(p1, rotation_from_rpy(rpy1), spec.mount.R_bs, spec.mount.r_b)
    reg = register_images(render_view(tex, spec.K, *c0), render_view(tex, spec.K, *c1), VisionConfig())
    inl = reg.fit.inliers
    return SimpleNamespace(
        spec=spec, rpy0=rpy0, rpy1=rpy1, h1=FLOOR - c0[0][2], h2=FLOOR - c1[0][2],
        xy1=reg.matches.xy1[inl], xy2=reg.matches.xy2[inl],
    )  # fmt: skip


def test_metric_motion_propagates_a_joint_height_covariance(tilted_pair):
    # the height term is G_h S_h G_h^T with G_h the derivative of the motion by the two heights: planted S_h of a
    # purely common error (the pair's scale) and of a purely differential one (its zoom), against central differences
    tp = tilted_pair

    def mm(dh1=0.0, dh2=0.0, drp=(0.0, 0.0), **kw):
        return metric_motion(
            tp.xy1, tp.xy2, tp.spec, rp1=tuple(tp.rpy0[:2] + drp), rp2=tuple(tp.rpy1[:2] + drp),
            height1_m=tp.h1 + dh1, height2_m=tp.h2 + dh2, **kw,
        )  # fmt: skip

    base = mm(height_cov=np.zeros((2, 2))).cov
    eps, s = 1e-4, 0.03
    for u in (np.array([1.0, 1.0]), np.array([1.0, -1.0])):
        g = (mm(*(eps * u)).delta - mm(*(-eps * u)).delta) / (2 * eps)
        got = mm(height_cov=s**2 * np.outer(u, u) / 2).cov - base
        np.testing.assert_allclose(got, s**2 / 2 * np.outer(g, g), rtol=1e-3, atol=1e-12)
    # a vehicle taken as level: one roll and one pitch error common to both frames, sigma^2 G_c G_c^T
    lvl = np.radians(2.0)
    Gc = np.column_stack(
        [(mm(drp=eps * u).delta - mm(drp=-eps * u).delta) / (2 * eps) for u in (np.array([1.0, 0]), np.array([0, 1.0]))]
    )
    got = mm(height_cov=np.zeros((2, 2)), level_sigma_rad=lvl).cov - base
    np.testing.assert_allclose(got, lvl**2 * Gc @ Gc.T, rtol=1e-3, atol=1e-12)
    # without height_cov: independent heights of altitude_sigma_m, as before
    np.testing.assert_allclose(mm(altitude_sigma_m=s).cov, mm(height_cov=s**2 * np.eye(2)).cov, rtol=1e-9)


def test_robust_floor_fit_variance_and_shared_sample_covariance_match_monte_carlo():
    # each height is a line fit, linear in its samples: var = s^2 |w|^2, and two fits 0.5 s apart in a 5 s window
    # share most samples, cov = s^2 w_a . w_b -- against 1500 noise draws of a planted sloping floor
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 20.0, 0.2)
    truth = 2.0 + 0.05 * t
    ta, tb, sig = 10.0, 10.5, 0.02
    hs, pred = [], []
    for _ in range(1500):
        h = truth + rng.normal(scale=sig, size=t.size)
        fa = robust_floor_fit(t, h, ta, window_s=5.0, sigma_m=sig)
        fb = robust_floor_fit(t, h, tb, window_s=5.0, sigma_m=sig)
        assert fa.height == pytest.approx(float(fa.weight @ h[fa.index]), abs=1e-12)
        assert fa.height == pytest.approx(robust_floor_height(t, h, ta, window_s=5.0, sigma_m=sig), abs=1e-12)
        hs.append((fa.height, fb.height))
        pred.append(floor_height_cov(fa, fb))
    emp = np.cov(np.array(hs).T)
    want = np.mean(pred, axis=0)
    assert np.all(np.linalg.eigvalsh(want) >= -1e-15)
    assert 0.8 < emp[0, 0] / want[0, 0] < 1.3 and 0.8 < emp[1, 1] / want[1, 1] < 1.3
    assert 0.75 < emp[0, 1] / want[0, 1] < 1.3
    assert want[0, 1] / np.sqrt(want[0, 0] * want[1, 1]) > 0.8  # strongly correlated, as the samples are shared
    assert np.sqrt(want[0, 0]) < 0.3 * sig  # 25 samples: far below one sample's noise
    # interpolation fallback (window 0): the two neighbours' weights
    f = robust_floor_fit(t, truth, 10.1, window_s=0.0, sigma_m=sig)
    np.testing.assert_allclose(f.weight, [0.5, 0.5])
    assert f.variance == pytest.approx(sig**2 / 2)


def test_image_motion_of_a_pure_similarity():
    a, s = 0.1, 1.05
    H = np.array([[s * np.cos(a), -s * np.sin(a), 12.0], [s * np.sin(a), s * np.cos(a), -5.0], [0, 0, 1]])
    m = image_motion(H, (480, 640))
    assert (m.tx, m.ty, m.angle, m.scale) == pytest.approx((12.0, -5.0, a, s), abs=1e-9)


def test_metric_motion_rejects_bad_heights():
    spec = CameraSpec()
    with pytest.raises(DataError, match="camera heights must be > 0 m"):
        metric_motion(np.zeros((5, 2)), np.zeros((5, 2)), spec, rp1=(0, 0), rp2=(0, 0), height1_m=0, height2_m=2)


def planted_sequence(tex, n=8):
    spec = CameraSpec(mount=Mount(lever_arm_m=(0.6, 0.0, 0.2), rotation_rpy_deg=(0.0, 0.0, 90.0)))
    t = np.arange(n) * 0.5
    pos = np.column_stack([0.2 * t, 0.05 * t, 7.0 + 0.02 * np.sin(t)])
    rpy = np.column_stack([0.03 * np.sin(t), 0.02 * np.cos(t), 0.1 + 0.04 * t])
    att = rotation_from_rpy(rpy)
    images, rng_alt = [], []
    for k in range(len(t)):
        pc, Rnc = camera_pose(pos[k], att[k], spec.mount.R_bs, spec.mount.r_b)
        images.append(render_view(tex, spec.K, pc, Rnc, noise_sigma=1.0, rng=k))
        rng_alt.append((FLOOR - pos[k, 2]) / att[k].apply([0, 0, 1.0])[2])  # altimeter at the body origin
    frames = CameraFrames(t=t, images=np.stack(images))
    return spec, frames, AltimeterSamples(t=t, altitude=np.array(rng_alt)), AttitudeSamples(t=t, rpy=rpy)


def test_camera_pair_frames_lists_the_pairs():
    np.testing.assert_array_equal(camera_pair_frames(8, 3), [[0, 3], [3, 6]])
    assert camera_pair_frames(1, 1).shape == (0, 2)
    with pytest.raises(DataError, match="every must be >= 1"):
        camera_pair_frames(5, 0)


def test_camera_relative_motions_on_slices_merge_into_the_whole(tex):
    spec, frames, alt, ahrs = planted_sequence(tex, n=6)
    whole, rep = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=1)
    parts = [
        camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=1, pairs=sl)
        for sl in (slice(0, 2), slice(2, 4), slice(4, None))
    ]
    assert [p[1].n_pairs for p in parts] == [2, 2, 1]
    np.testing.assert_allclose(parts[1][1].t0, frames.t[[2, 3]])
    rel, mrep = merge_camera_motions(parts)
    assert rep.n_ok == 5 and mrep.n_ok == 5 and len(rel) == len(whole) == 5
    np.testing.assert_array_equal(rel.t0, whole.t0)
    np.testing.assert_array_equal(rel.t1, whole.t1)
    np.testing.assert_array_equal(mrep.inliers[:2], rep.inliers[:2])  # no join before pair 2: identical
    np.testing.assert_array_equal(rel.delta[:2], whole.delta[:2])
    np.testing.assert_allclose(rel.delta, whole.delta, atol=1e-3)  # joins: only the disparity prior differs
    assert mrep.H_21.shape == (5, 3, 3) and len(mrep.reasons) == 5
    with pytest.raises(DataError, match="pairs must be a slice with step 1"):
        camera_relative_motions(frames, spec, altimeter=alt, every=1, pairs=slice(0, 4, 2))
    with pytest.raises(DataError, match="no parts to merge"):
        merge_camera_motions([])


def test_camera_relative_motions_on_a_planted_sequence(tex):
    spec = CameraSpec(mount=Mount(lever_arm_m=(0.6, 0.0, 0.2), rotation_rpy_deg=(0.0, 0.0, 90.0)))
    t = np.arange(8) * 0.5
    pos = np.column_stack([0.2 * t, 0.05 * t, 7.0 + 0.02 * np.sin(t)])
    rpy = np.column_stack([0.03 * np.sin(t), 0.02 * np.cos(t), 0.1 + 0.04 * t])
    att = rotation_from_rpy(rpy)
    images, rng_alt = [], []
    for k in range(len(t)):
        pc, Rnc = camera_pose(pos[k], att[k], spec.mount.R_bs, spec.mount.r_b)
        images.append(render_view(tex, spec.K, pc, Rnc, noise_sigma=1.0, rng=k))
        rng_alt.append((FLOOR - pos[k, 2]) / att[k].apply([0, 0, 1.0])[2])  # altimeter at the body origin
    frames = CameraFrames(t=t, images=np.stack(images))
    alt = AltimeterSamples(t=t, altitude=np.array(rng_alt))
    ahrs = AttitudeSamples(t=t, rpy=rpy)
    rel, rep = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=2)
    assert rel.source == "camera" and len(rel) == 3 and rep.n_ok == 3
    np.testing.assert_allclose(rel.t0, t[[0, 2, 4]])
    np.testing.assert_allclose(rel.t1, t[[2, 4, 6]])
    for r in range(3):
        i, j = 2 * r, 2 * r + 2
        want = true_delta(pos[i], rpy[i], pos[j], rpy[j])
        np.testing.assert_allclose(rel.delta[r, :2], want[:2], atol=5e-3)
        assert abs(rel.delta[r, 2] - want[2]) < 1e-3
    assert np.all(rep.inliers > 50)


def test_camera_relative_motions_skips_pairs_without_texture():
    spec = CameraSpec()
    t = np.arange(3.0)
    frames = CameraFrames(t=t, images=np.full((3, 480, 640), 100, np.uint8))
    alt = AltimeterSamples(t=t, altitude=np.full(3, 3.0))
    rel, rep = camera_relative_motions(frames, spec, altimeter=alt, every=1)
    assert len(rel) == 0 and rep.n_pairs == 2 and rep.n_ok == 0
    assert rep.reasons[0].startswith("no putative matches")


def test_undistort_points_inverts_opencv_projection():
    from auvnav.vision import undistort_points

    spec = CameraSpec(dist=(-0.08, 0.01, 0.001, -0.0005, 0.0))
    rng = np.random.default_rng(3)
    ideal = rng.uniform([5, 5], [635, 475], (50, 2))
    rays = np.column_stack([(ideal - [spec.cx, spec.cy]) / [spec.fx, spec.fy], np.ones(50)])
    import cv2

    raw, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), spec.K, np.array(spec.dist))
    np.testing.assert_allclose(undistort_points(raw.reshape(-1, 2), spec), ideal, atol=1e-4)


def test_robust_floor_height_rejects_an_object_under_the_altimeter():
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 20.0, 0.2)  # 5 Hz
    truth = 2.0 + 0.05 * t - 0.002 * (t - 10.0) ** 2
    h = truth + rng.normal(scale=0.02, size=t.size)
    box = (t >= 9.4) & (t <= 10.6)  # 7 samples on a 0.5 m box (shorter ranges) around the query time
    h[box] -= 0.5
    want = 2.5
    assert abs(robust_floor_height(t, h, 10.0, window_s=5.0, sigma_m=0.02) - want) < 0.02
    assert abs(robust_floor_height(t, h, 10.0, window_s=0.0, sigma_m=0.02) - want) > 0.4  # plain interpolation
    # the local line follows a trend without outliers, and averages the noise
    errs = [robust_floor_height(t, h, tq, window_s=5.0, sigma_m=0.02) - np.interp(tq, t, truth) for tq in (3.0, 16.0)]
    assert np.max(np.abs(errs)) < 0.015
    # few samples: interpolation; outside the samples by more than 1 s: NaN
    assert robust_floor_height(t[:2], h[:2], 0.1, window_s=5.0, sigma_m=0.02) == pytest.approx(
        np.interp(0.1, t[:2], h[:2])
    )
    assert np.isnan(robust_floor_height(t, h, 25.0, window_s=5.0, sigma_m=0.02))


def test_camera_relative_motions_ignore_an_altimeter_return_from_an_object(tex):
    spec, frames, alt, ahrs = planted_sequence(tex, n=5)
    t = np.arange(0.0, 2.01, 0.1)  # 10 Hz altimeter
    rng_m = np.interp(t, alt.t, alt.altitude)
    box = np.abs(t - 1.0) <= 0.25  # a 0.5 m tall object under the transducer around frame 2
    rng_m[box] -= 0.5
    dense = AltimeterSamples(t=t, altitude=rng_m)
    ref, _ = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=1)
    rel, rep = camera_relative_motions(frames, spec, altimeter=dense, attitude=ahrs, every=1)
    assert rep.n_ok == 4
    np.testing.assert_allclose(rel.delta[:, :2], ref.delta[:, :2], atol=3e-3)
    plain = VisionConfig(altitude_window_s=0.0)
    bad, _ = camera_relative_motions(frames, spec, altimeter=dense, attitude=ahrs, every=1, config=plain)
    assert np.abs(bad.delta[:, :2] - ref.delta[:, :2]).max() > 0.01  # interpolating the short ranges shrinks them


def test_the_pipeline_says_when_the_camera_takes_the_vehicle_as_level():
    from auvnav.config import AuvnavConfig
    from auvnav.pipeline.frontends import camera_job
    from auvnav.pipeline.stages import select
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config(
        {"camera": {"fps": 2.0}, "sonar": {"enabled": False}, "pool": {"texture_res_m": 0.2, "height_res_m": 1.0}},
        duration_s=2.0,
    )
    b = simulate(cfg, seed=1).bundle
    acfg = AuvnavConfig()
    level = select(b, acfg, ["imu", "dvl", "altimeter", "camera"], None)
    assert level.camera and any("takes the vehicle as level" in n for n in level.notes)
    assert camera_job(level.bundle, acfg).attitude_sigma_rad is None  # no AHRS: the level term, not its sigma
    ahrs = select(b, acfg, ["imu", "dvl", "attitude", "altimeter", "camera"], None)
    assert not any("takes the vehicle as level" in n for n in ahrs.notes)
    job = camera_job(ahrs.bundle, acfg)  # the bundle's declared sigmas reach the camera rows' covariance
    assert job.attitude_sigma_rad == pytest.approx(np.radians(b.meta.attitude.sigma_deg))
    assert job.altitude_sigma_m == pytest.approx(b.meta.altimeter.sigma_m)


def test_metric_motion_roll_pitch_terms(tilted_pair):
    # rp_jacobian: the motion's derivative by each frame's roll and pitch, against central differences of the whole
    # solution; cov_given_rp: cov without the AHRS (sigma^2 G G^T) and level-vehicle terms, the heights kept
    tp = tilted_pair
    S_h = np.array([[4e-4, 3.5e-4], [3.5e-4, 4e-4]])

    def mm(d=np.zeros(4), **kw):
        return metric_motion(
            tp.xy1, tp.xy2, tp.spec, rp1=(tp.rpy0[0] + d[0], tp.rpy0[1] + d[1]),
            rp2=(tp.rpy1[0] + d[2], tp.rpy1[1] + d[3]), height1_m=tp.h1, height2_m=tp.h2, height_cov=S_h, **kw,
        )  # fmt: skip

    eps, sa = 1e-6, np.radians(0.3)
    G = np.column_stack([(mm(eps * e).delta - mm(-eps * e).delta) / (2 * eps) for e in np.eye(4)])
    m = mm(attitude_sigma_rad=sa)
    np.testing.assert_allclose(m.rp_jacobian, G, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(m.cov - m.cov_given_rp, sa**2 * m.rp_jacobian @ m.rp_jacobian.T, rtol=1e-9, atol=1e-15)
    # the heights stay in: the same as the covariance without any attitude term
    np.testing.assert_allclose(m.cov_given_rp, mm().cov, rtol=1e-12)
    lv = mm(level_sigma_rad=np.radians(2.0))
    np.testing.assert_allclose(lv.cov_given_rp, mm().cov, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(lv.cov - lv.cov_given_rp) > -1e-15)


def test_metric_motion_roll_pitch_terms_carry_the_heights_made_with_them(tilted_pair):
    # camera_relative_motions makes each camera height as H - (R_lb(rp) r_bc)_z (the body origin's height less the
    # lever arm), so an error of the assumed roll/pitch also moves the heights: rp_jacobian is then the total
    # derivative of the whole chain (heights, then motion) by the four angles -- against central differences of it
    from auvnav.vision.egomotion import _height_rp_jacobian, _R_lb_matrix

    tp = tilted_pair
    r_bc = np.asarray(tp.spec.mount.r_b, dtype=np.float64)
    H1, H2 = tp.h1 + (_R_lb_matrix(*tp.rpy0[:2]) @ r_bc)[2], tp.h2 + (_R_lb_matrix(*tp.rpy1[:2]) @ r_bc)[2]

    def chain(d=np.zeros(4), **kw):
        rp1, rp2 = (tp.rpy0[0] + d[0], tp.rpy0[1] + d[1]), (tp.rpy1[0] + d[2], tp.rpy1[1] + d[3])
        h1, h2 = H1 - (_R_lb_matrix(*rp1) @ r_bc)[2], H2 - (_R_lb_matrix(*rp2) @ r_bc)[2]
        return metric_motion(
            tp.xy1, tp.xy2, tp.spec, rp1=rp1, rp2=rp2, height1_m=h1, height2_m=h2,
            height_cov=np.zeros((2, 2)), height_rp_jacobian=_height_rp_jacobian(rp1, rp2, r_bc), **kw,
        )  # fmt: skip

    eps = 1e-6
    # the heights' own derivative (closed form) against central differences
    hs = [lambda d, i=i: H1 - (_R_lb_matrix(tp.rpy0[0] + d[0], tp.rpy0[1] + d[1]) @ r_bc)[2] if i == 0 else
          H2 - (_R_lb_matrix(tp.rpy1[0] + d[2], tp.rpy1[1] + d[3]) @ r_bc)[2] for i in range(2)]  # fmt: skip
    Jn = np.array([[(h(eps * e) - h(-eps * e)) / (2 * eps) for e in np.eye(4)] for h in hs])
    Jh = _height_rp_jacobian(tuple(tp.rpy0[:2]), tuple(tp.rpy1[:2]), r_bc)
    np.testing.assert_allclose(Jh, Jn, rtol=1e-6, atol=1e-9)
    assert np.abs(Jh).max() > 0.3  # the 0.5 m lever arm: a pitch error moves the height by about 0.5 m/rad
    G = np.column_stack([(chain(eps * e).delta - chain(-eps * e).delta) / (2 * eps) for e in np.eye(4)])
    m = chain(attitude_sigma_rad=np.radians(0.3))
    np.testing.assert_allclose(m.rp_jacobian, G, rtol=1e-4, atol=1e-7)
    # and it differs from the derivative with the heights held (the path through the heights is not negligible)
    held = metric_motion(tp.xy1, tp.xy2, tp.spec, rp1=tuple(tp.rpy0[:2]), rp2=tuple(tp.rpy1[:2]),
                         height1_m=tp.h1, height2_m=tp.h2, height_cov=np.zeros((2, 2)))  # fmt: skip
    assert np.abs(held.rp_jacobian - G).max() > 0.02 * np.abs(G).max()
    np.testing.assert_allclose(m.cov - m.cov_given_rp, np.radians(0.3) ** 2 * G @ G.T, rtol=1e-4, atol=1e-15)


def _floor_z(t, h, tqs, truth, degree, draws, rng, sig=0.02):
    """z = (fit - truth) / declared sigma of robust_floor_fit at each query time, over ``draws`` noise draws."""
    z = np.empty((draws, len(tqs)))
    for d in range(draws):
        hn = h + rng.normal(scale=sig, size=h.size)
        for k, tq in enumerate(tqs):
            f = robust_floor_fit(t, hn, tq, window_s=5.0, sigma_m=sig, degree=degree)
            z[d, k] = (f.height - np.interp(tq, t, truth)) / np.sqrt(f.variance)
    return z


def test_robust_floor_fit_planted_bending_floor_and_a_box_wider_than_half_the_window():
    # planted truth: a floor distance that bends (the vehicle changing depth over the relief: 0.1 m of 20 s
    # period) and a 0.4 m box under the transducer for 2.8 s (more than half of the 5 s window: the median of the
    # old Theil-Sen start took the box's top for the floor); at every query time, over 300 noise draws, the fitted
    # distance minus the true floor's, in units of the fit's declared sigma, is chi-square with one degree of freedom
    from scipy.stats import chi2

    rng = np.random.default_rng(3)
    t = np.arange(0.0, 40.0, 0.2)  # 5 Hz
    truth = 2.0 + 0.03 * t + 0.1 * np.sin(2 * np.pi * t / 20.0)
    h = truth.copy()
    h[(t >= 14.2) & (t <= 17.0)] -= 0.4
    tqs = np.array([10.0, 13.0, 14.5, 15.5, 16.5, 18.0, 25.0])
    draws = 300
    lo, hi = chi2.ppf([0.0005, 0.9995], draws) / draws
    z2 = _floor_z(t, h, tqs, truth, 2, draws, rng)
    for k, tq in enumerate(tqs):
        assert lo < np.mean(z2[:, k] ** 2) < hi, (tq, np.mean(z2[:, k] ** 2))
    # the line cannot follow the bend: its error exceeds its sigma where the floor distance curves most
    z1 = _floor_z(t, h, np.array([5.0, 15.0, 25.0]), truth, 1, 100, rng)
    assert np.mean(z1**2) > 1.5
    # the line on a floor distance that does not bend: honest, the box rejected as well (where the floor's samples
    # lie on both sides of the query; extrapolated from one side, 14.5 and 16.5 s, its chi-square is 1.1-1.3)
    lin = 2.0 + 0.03 * t
    h1 = lin.copy()
    h1[(t >= 14.2) & (t <= 17.0)] -= 0.4
    tq1 = np.array([10.0, 13.0, 15.5, 18.0, 25.0])
    z1 = _floor_z(t, h1, tq1, lin, 1, draws, rng)
    for k, tq in enumerate(tq1):
        assert lo < np.mean(z1[:, k] ** 2) < hi, (tq, np.mean(z1[:, k] ** 2))


def test_robust_floor_fit_ignores_sparse_long_ranges():
    # missed echoes / multipath (ranges far too long, sparse) have no support: the floor is still the fit
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 20.0, 0.2)
    truth = 2.0 + 0.02 * t
    h = truth + rng.normal(scale=0.02, size=t.size)
    h[::9] += 3.0
    for tq in (5.0, 10.0, 15.0):
        f = robust_floor_fit(t, h, tq, window_s=5.0, sigma_m=0.02)
        assert abs(f.height - np.interp(tq, t, truth)) < 4 * np.sqrt(f.variance)
        assert f.sigma_m < 0.03


def test_sequence_gate_rejects_a_pair_locked_one_tile_off():
    # a vehicle speeding up smoothly (0.2 -> 0.4 m/s over 60 s, turning) with 2 mm of registration noise, pairs of
    # 0.5 s; two pairs registered one 0.25 m tile off along x (an alias on a periodic floor): exactly those go
    from auvnav.vision.egomotion import _continuity_outliers

    rng = np.random.default_rng(2)
    t0 = np.arange(0.0, 60.0, 0.5)
    t1 = t0 + 0.5
    speed = 0.2 + 0.2 * t0 / 60.0
    delta = [np.array([0.5 * v + rng.normal(0, 0.002), rng.normal(0, 0.002), 0.01]) for v in speed]
    cov = [np.diag([0.002**2, 0.002**2, 1e-6])] * len(t0)
    cfg = VisionConfig()
    assert _continuity_outliers(t0, t1, delta, cov, cfg) == {}
    for r in (40, 42):
        delta[r] = delta[r] - np.array([0.25, 0.0, 0.0])
    out = _continuity_outliers(t0, t1, delta, cov, cfg)
    assert sorted(out) == [40, 42] and "periodic floor" in out[40]
    # a jerky platform (velocity scatter 0.1 m/s between pairs): the gate scales with the scatter, nothing goes
    jerky = [np.array([0.5 * (0.3 + rng.normal(0, 0.1)), 0.5 * rng.normal(0, 0.1), 0.0]) for _ in t0]
    assert _continuity_outliers(t0, t1, jerky, cov, cfg) == {}


def test_camera_rows_carry_the_heights_they_assumed(tex):
    """``RelativeMotions.height``: each row's two camera heights are the front end's altimeter fits less the
    camera's lever arm, which ``camera_heights`` recomputes exactly from the same streams; on this planted floor
    (exact ranges at the body origin) they are the true camera heights, and a merge of slices keeps them."""
    from auvnav.vision.egomotion import camera_heights

    spec, frames, alt, ahrs = planted_sequence(tex, n=6)
    rel, rep = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=1)
    assert rep.n_ok == 5 and rel.height.shape == (5, 2)
    kw = dict(altimeter=alt, attitude=ahrs, altimeter_mount=None, r_bc=spec.mount.r_b)
    np.testing.assert_array_equal(rel.height[:, 0], camera_heights(rel.t0, **kw))
    np.testing.assert_array_equal(rel.height[:, 1], camera_heights(rel.t1, **kw))
    t = frames.t
    pos = np.column_stack([0.2 * t, 0.05 * t, 7.0 + 0.02 * np.sin(t)])  # planted_sequence's path
    att = rotation_from_rpy(np.column_stack([0.03 * np.sin(t), 0.02 * np.cos(t), 0.1 + 0.04 * t]))
    h_true = FLOOR - (pos + att.apply(spec.mount.r_b))[:, 2]
    np.testing.assert_allclose(rel.height[:, 0], h_true[:-1], atol=0.02)  # the fit through a bending height
    parts = [camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=1, pairs=sl)
             for sl in (slice(0, 2), slice(2, None))]  # fmt: skip
    merged, _ = merge_camera_motions(parts)
    np.testing.assert_array_equal(merged.height, rel.height)


def test_relative_motions_height_needs_the_heights_terms_and_is_positive():
    from auvnav.types import RelativeMotions
    from auvnav.types.streams import pad_height_terms

    z = np.zeros
    base = dict(t0=np.array([0.0]), t1=np.array([1.0]), delta=z((1, 3)), cov=np.eye(3)[None] * 1e-4,
                rp_assumed=z((1, 4)), rp_jacobian=z((1, 3, 4)), cov_given_rp=np.eye(3)[None] * 1e-4)  # fmt: skip
    with pytest.raises(DataError, match="height needs height_jacobian"):
        RelativeMotions(**base, height=np.array([[2.0, 2.0]]))
    hj, ht, hw = pad_height_terms([z((3, 2))], [([1.0], [2.0])], [([0.1], [0.3])])
    with pytest.raises(DataError, match="must be > 0 m"):
        RelativeMotions(**base, height_jacobian=hj, height_t=ht, height_w=hw, height=np.array([[2.0, -1.0]]))
    r = RelativeMotions(**base, height_jacobian=hj, height_t=ht, height_w=hw, height=[[2.0, 2.1]])
    assert r.height.shape == (1, 2)
