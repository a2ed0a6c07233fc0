"""Camera loop closure: candidate pairs from a trajectory, and registration of explicit frame pairs (planted truth)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.geometry import rotation_from_rpy
from auvnav.types import AltimeterSamples, AttitudeSamples, CameraFrames, CameraSpec, Mount, Trajectory
from auvnav.vision import VisionConfig
from auvnav.vision.egomotion import camera_pair_frames, camera_relative_motions
from auvnav.vision.loops import camera_loop_pairs
from auvnav.vision.synthetic import camera_pose, make_texture, render_view

FLOOR = 10.0


@pytest.fixture(scope="module")
def tex():
    return make_texture((1600, 1600), res_m=0.004, floor_down_m=FLOOR, rng=1)


def _traj(t, pos, yaw, name="planted"):
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, np.zeros_like(yaw), np.zeros_like(yaw)]))
    return Trajectory(t=np.asarray(t, float), pos_n=np.asarray(pos, float), att=att, name=name)


def _revisit(tex):
    """Four frames along a line, then (60 s later) four more over the same floor, offset by a few cm."""
    spec = CameraSpec(mount=Mount(lever_arm_m=(0.6, 0.0, 0.2), rotation_rpy_deg=(0.0, 0.0, 90.0)))
    t = np.r_[np.arange(4) * 0.5, 60.0 + np.arange(4) * 0.5]
    x = np.r_[0.3 * np.arange(4), 0.06 + 0.3 * np.arange(4)]
    pos = np.column_stack([x, np.r_[np.zeros(4), np.full(4, 0.04)], np.full(8, 7.0)])
    rpy = np.column_stack([np.zeros(8), np.zeros(8), np.r_[np.full(4, 0.1), np.full(4, 0.12)]])
    att = rotation_from_rpy(rpy)
    images = []
    for k in range(8):
        pc, Rnc = camera_pose(pos[k], att[k], spec.mount.R_bs, spec.mount.r_b)
        images.append(render_view(tex, spec.K, pc, Rnc, noise_sigma=1.0, rng=k))
    alt = AltimeterSamples(t=t, altitude=np.full(8, FLOOR - 7.0))
    return spec, CameraFrames(t=t, images=np.stack(images)), alt, AttitudeSamples(t=t, rpy=rpy), pos, rpy


def test_camera_loop_pairs_pick_the_best_frame_of_the_earliest_visit_at_any_heading():
    spec = CameraSpec()  # 640 x 480, f = 500: at 2 m the narrower side of the footprint is 1.92 m
    t = np.arange(0.0, 300.0, 1.0)
    # three passes along north at 0.5 m/s, 100 s apart; the third pass 0.2 m to the east
    along = 0.5 * (t % 100.0)
    pos = np.column_stack([along, np.where(t >= 200, 0.2, 0.0), np.zeros_like(t)])
    traj = _traj(t, pos, np.zeros_like(t))
    alt = AltimeterSamples(t=t, altitude=np.full(t.size, 2.0))
    cfg = VisionConfig(loop_spacing_s=10.0, loop_min_gap_s=30.0)
    pf = camera_loop_pairs(t, traj, spec, altimeter=alt, config=cfg)
    j, i = pf[:, 0], pf[:, 1]
    assert len(pf) > 10
    assert np.all(t[i] - t[j] >= 30.0)
    assert np.all(j < 100), "every closure goes back to the first pass (earliest visit)"
    np.testing.assert_array_equal(j, i % 100)  # the same place on the first pass
    assert np.all(np.diff(t[i]) >= 10.0)  # spacing
    assert np.all(np.diff(i) > 0)
    # a third pass 1.3 m away shares less than loop_min_overlap (0.6) of the 2.56 x 1.92 m footprint: no closure
    far = np.column_stack([along, np.where(t >= 200, 1.3, 0.0), np.zeros_like(t)])
    pf_far = camera_loop_pairs(t, _traj(t, far, np.zeros_like(t)), spec, altimeter=alt, config=cfg)
    assert np.all(pf_far[:, 1] < 200) and np.all(pf_far[:, 0] < 100)
    # the old centre-distance rule (loop_min_overlap = 0): 0.6 m is beyond 0.25 of the narrower side (0.48 m)
    old = cfg.model_copy(update={"loop_min_overlap": 0.0})
    np.testing.assert_array_equal(camera_loop_pairs(t, traj, spec, altimeter=alt, config=old), pf)
    far = np.column_stack([along, np.where(t >= 200, 0.6, 0.0), np.zeros_like(t)])
    pf_far = camera_loop_pairs(t, _traj(t, far, np.zeros_like(t)), spec, altimeter=alt, config=old)
    assert np.all(pf_far[:, 1] < 200) and np.all(pf_far[:, 0] < 100)
    # any heading: passes turned by 30 deg, and by 180 deg (the opposite lane), still close on the first pass
    for turn in (30.0, 180.0):
        turned = _traj(t, pos, np.where(t >= 100, np.radians(turn), 0.0))
        pf_t = camera_loop_pairs(t, turned, spec, altimeter=alt, config=cfg)
        assert len(pf_t) > 10 and np.all(pf_t[:, 0] < 100), turn
    # a heading gate (loop_max_yaw_deg) restricts them again
    gated = cfg.model_copy(update={"loop_max_yaw_deg": 15.0})
    turned = _traj(t, pos, np.where(t >= 100, np.radians(30.0), 0.0))
    pf_t = camera_loop_pairs(t, turned, spec, altimeter=alt, config=gated)
    assert np.all(pf_t[:, 0] >= 100), "the turned passes only match each other"
    turned_all = _traj(t, pos, np.radians(30.0) * (t // 100))
    assert len(camera_loop_pairs(t, turned_all, spec, altimeter=alt, config=gated)) == 0
    off = VisionConfig(loop_closure=False)
    assert camera_loop_pairs(t, traj, spec, altimeter=alt, config=off).shape == (0, 2)
    dead = AltimeterSamples(t=t, altitude=np.full(t.size, 2.0), valid=np.zeros(t.size, bool))
    assert camera_loop_pairs(t, traj, spec, altimeter=dead, config=cfg).shape == (0, 2)


def test_loop_pairs_register_to_the_planted_motion(tex):
    spec, frames, alt, ahrs, pos, rpy = _revisit(tex)
    # the trajectory the search uses has drifted by 9 cm and 0.5 deg between the visits
    drift = np.r_[np.zeros((4, 3)), np.tile([-0.05, -0.08, 0.0], (4, 1))]
    traj = _traj(frames.t, pos + drift, rpy[:, 2] + np.r_[np.zeros(4), np.full(4, np.radians(0.5))])
    cfg = VisionConfig(loop_spacing_s=0.0, loop_min_gap_s=30.0)
    pf = camera_loop_pairs(frames.t, traj, spec, altimeter=alt, config=cfg)
    np.testing.assert_array_equal(pf, [[0, 4], [1, 5], [2, 6], [3, 7]])
    rel, rep = camera_relative_motions(
        frames, spec, altimeter=alt, attitude=ahrs, pair_frames=pf, source="camera_loop", config=cfg
    )
    assert rel.source == "camera_loop" and rep.n_ok == 4
    np.testing.assert_allclose(rel.t0, frames.t[:4])
    np.testing.assert_allclose(rel.t1, frames.t[4:])
    for r, (j, i) in enumerate(pf):
        R0 = Rotation.from_euler("z", rpy[j, 2]).as_matrix()
        want = np.r_[(R0.T @ (pos[i] - pos[j]))[:2], rpy[i, 2] - rpy[j, 2]]
        np.testing.assert_allclose(rel.delta[r, :2], want[:2], atol=3e-3)
        assert abs(rel.delta[r, 2] - want[2]) < 1e-3


def test_explicit_consecutive_pairs_equal_the_sequence(tex):
    spec, frames, alt, ahrs, _, _ = _revisit(tex)
    seq, rep = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, every=1)
    pf = camera_pair_frames(len(frames), 1)
    exp, rep2 = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, pair_frames=pf)
    np.testing.assert_array_equal(exp.delta, seq.delta)
    np.testing.assert_array_equal(exp.cov, seq.cov)
    np.testing.assert_array_equal(rep2.ok, rep.ok)


def test_pair_frames_are_checked():
    spec = CameraSpec()
    t = np.arange(4) * 0.5
    frames = CameraFrames(t=t, images=np.zeros((4, 480, 640), np.uint8))
    alt = AltimeterSamples(t=t, altitude=np.full(4, 2.0))
    with pytest.raises(DataError, match=r"pair_frames row 1 = \[2, 2\] is not \(j, i\) with 0 <= j < i < 4"):
        camera_relative_motions(frames, spec, altimeter=alt, pair_frames=np.array([[0, 1], [2, 2]]))
    with pytest.raises(DataError, match="pair_frames row 0 = \\[0, 9\\]"):
        camera_relative_motions(frames, spec, altimeter=alt, pair_frames=np.array([[0, 9]]))
    with pytest.raises(DataError, match="sorted by their second frame"):
        camera_relative_motions(frames, spec, altimeter=alt, pair_frames=np.array([[0, 3], [1, 2]]))


def _opposite_revisit(tex, other=None):
    """Four frames heading north, then (60 s later) four heading south over the same floor (the opposite lane),
    and two more frames (of the texture ``other`` when given: a floor never seen before)."""
    spec = CameraSpec(mount=Mount(lever_arm_m=(0.6, 0.0, 0.2), rotation_rpy_deg=(0.0, 0.0, 90.0)))
    t = np.r_[np.arange(4) * 0.5, 60.0 + np.arange(4) * 0.5, 120.0, 120.5]
    x = np.r_[0.3 * np.arange(4), 0.95 - 0.3 * np.arange(4), 0.3, 0.6]
    pos = np.column_stack([x, np.r_[np.zeros(4), np.full(4, 0.05), np.full(2, 3.0)], np.full(10, 7.0)])
    yaw = np.r_[np.full(4, 0.1), np.full(4, 0.1 + np.pi - 0.05), np.full(2, 0.1)]
    rpy = np.column_stack([np.zeros(10), np.zeros(10), yaw])
    att = rotation_from_rpy(rpy)
    images = []
    for k in range(10):
        pc, Rnc = camera_pose(pos[k], att[k], spec.mount.R_bs, spec.mount.r_b)
        floor = other if (other is not None and k >= 8) else tex
        images.append(render_view(floor, spec.K, pc, Rnc, noise_sigma=1.0, rng=k))
    alt = AltimeterSamples(t=t, altitude=np.full(10, FLOOR - 7.0))
    return spec, CameraFrames(t=t, images=np.stack(images)), alt, AttitudeSamples(t=t, rpy=rpy), pos, rpy


def test_opposite_lane_loops_are_found_and_registered_with_the_invariant_path(tex):
    from auvnav.vision.loops import loop_prior_motion

    spec, frames, alt, ahrs, pos, rpy = _opposite_revisit(tex)
    traj = _traj(frames.t, pos + np.r_[np.zeros(4), np.full(6, 0.04)][:, None] * [1, 1, 0], rpy[:, 2])
    cfg = VisionConfig(loop_spacing_s=0.0, loop_min_gap_s=30.0)
    pf = camera_loop_pairs(frames.t, traj, spec, altimeter=alt, config=cfg)
    assert len(pf) >= 3 and np.all(pf[:, 0] < 4) and np.all((pf[:, 1] >= 4) & (pf[:, 1] < 8))
    pm = loop_prior_motion(frames.t, traj, pf)
    assert np.all(np.abs(np.abs(pm[:, 2]) - (np.pi - 0.05)) < 1e-6)
    rel, rep = camera_relative_motions(
        frames, spec, altimeter=alt, attitude=ahrs, pair_frames=pf, source="camera_loop", config=cfg,
        prior_rotation_rad=pm[:, 2], prior_motion=pm,
    )  # fmt: skip
    assert rep.n_ok == len(pf) and set(rep.path) == {"invariant"}
    assert rep.path_counts() == {"invariant": len(pf)}
    for r, (j, i) in enumerate(pf):
        R0 = Rotation.from_euler("z", rpy[j, 2]).as_matrix()
        want = np.r_[(R0.T @ (pos[i] - pos[j]))[:2], rpy[i, 2] - rpy[j, 2]]
        np.testing.assert_allclose(rel.delta[r, :2], want[:2], atol=3e-3)
        assert abs(np.angle(np.exp(1j * (rel.delta[r, 2] - want[2])))) < 1e-3
    # the paper path alone cannot register a half turn
    paper = cfg.model_copy(update={"matcher": "paper"})
    _, rep_p = camera_relative_motions(frames, spec, altimeter=alt, attitude=ahrs, pair_frames=pf, config=paper)
    assert rep_p.n_ok == 0


def test_planted_wrong_loop_candidates_are_rejected(tex):
    other = make_texture((1600, 1600), res_m=0.004, floor_down_m=FLOOR, rng=99)
    spec, frames, alt, ahrs, pos, rpy = _opposite_revisit(tex, other)
    cfg = VisionConfig()
    # (a) frames of two different places (another floor): no homography
    _, rep = camera_relative_motions(
        frames, spec, altimeter=alt, attitude=ahrs, pair_frames=np.array([[1, 8], [2, 9]]), config=cfg
    )
    assert rep.n_ok == 0
    # (b) a pair that registers, but a prior that puts it 1.5 m elsewhere: the geometric check refuses it
    pf = np.array([[1, 6], [0, 7]])
    R0 = Rotation.from_euler("z", rpy[0, 2]).as_matrix()
    true0 = np.r_[(R0.T @ (pos[7] - pos[0]))[:2], rpy[7, 2] - rpy[0, 2]]
    R1 = Rotation.from_euler("z", rpy[1, 2]).as_matrix()
    true1 = np.r_[(R1.T @ (pos[6] - pos[1]))[:2], rpy[6, 2] - rpy[1, 2]]
    prior = np.array([true1 + [1.5, 0.0, 0.0], true0])
    rel, rep = camera_relative_motions(
        frames, spec, altimeter=alt, attitude=ahrs, pair_frames=pf, config=cfg,
        prior_rotation_rad=prior[:, 2], prior_motion=prior,
    )  # fmt: skip
    assert rep.ok.tolist() == [False, True]
    assert "disagrees with the prior" in rep.reasons[0]
    assert len(rel) == 1


def _sim_lawnmower(scenario: str, duration_s: float = 600.0, fps: float = 2.0):
    """The simulator's truth path (no rendering), the camera times, its CameraSpec and the floor distance."""
    from auvnav.geometry import rpy_from_rotation
    from auvnav.sim import make_sim_config
    from auvnav.sim.camera import camera_intrinsics, camera_mount
    from auvnav.sim.trajectory import plan_path, sample_times

    cfg = make_sim_config({}, scenario=scenario, duration_s=duration_s)
    m = cfg.trajectory.margin_m
    if scenario == "pool":
        area, floor = (m, cfg.pool.length_m - m, m, cfg.pool.width_m - m), cfg.pool.depth_m
    else:
        area, floor = (m, cfg.survey.size_m - m, m, cfg.survey.size_m - m), cfg.survey.depth_m
    truth = plan_path(area, cfg.trajectory, duration_s=duration_s, floor_down=floor)
    t = sample_times(truth.t0, truth.t1, fps)
    s = truth.state(t)
    traj = Trajectory(t=t, pos_n=s.pos_n, att=s.att, name="truth")
    _, R_bc = camera_mount(cfg.camera)
    K = camera_intrinsics(cfg.camera)
    rpy = tuple(float(x) for x in np.degrees(rpy_from_rotation(R_bc)))
    c = cfg.camera
    spec = CameraSpec(
        mount=Mount(lever_arm_m=c.lever_arm_m, rotation_rpy_deg=rpy), width=c.width, height=c.height, fx=c.fx,
        fy=c.fy, cx=float(K[0, 2]), cy=float(K[1, 2]), dist=c.dist,
    )  # fmt: skip
    return t, traj, spec, AltimeterSamples(t=t, altitude=floor - s.pos_n[:, 2])


def test_the_simulated_lawnmower_closes_loops_across_opposite_lanes():
    from auvnav.vision.loops import loop_prior_motion

    t, traj, spec, alt = _sim_lawnmower("pool")
    pf = camera_loop_pairs(t, traj, spec, altimeter=alt, config=VisionConfig())
    dyaw = np.abs(loop_prior_motion(t, traj, pf)[:, 2])
    assert len(pf) >= 20 and np.sum(dyaw > np.pi / 2) >= 10  # the legs flown the other way on the second cycle
    old = VisionConfig(loop_max_yaw_deg=15.0, loop_min_overlap=0.0)
    pf_old = camera_loop_pairs(t, traj, spec, altimeter=alt, config=old)
    assert len(pf_old) and np.all(np.abs(loop_prior_motion(t, traj, pf_old)[:, 2]) < np.radians(15.0))
    # the open-seabed survey (140 m): 600 s fly four of its 14 legs, 10 m apart with a 3 m footprint: no revisit
    t, traj, spec, alt = _sim_lawnmower("survey")
    assert len(camera_loop_pairs(t, traj, spec, altimeter=alt, config=VisionConfig())) == 0
