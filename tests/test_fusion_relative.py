"""Relative-motion (sonar/camera) updates by stochastic cloning, and Monte-Carlo filter consistency (NEES)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from auvnav.fusion import FusionConfig, InitialState, ins_only, run_filter
from auvnav.geometry import interp_rotations, interp_vectors
from auvnav.types import RelativeMotions
from test_fusion_truth import make_bundle


def _relative_from_truth(truth, t0, t1, sig, rng, source):
    p0 = interp_vectors(truth.t, truth.pos_n, t0)
    p1 = interp_vectors(truth.t, truth.pos_n, t1)
    y0 = interp_rotations(truth.t, truth.att, t0).as_euler("ZYX")[:, 0]
    y1 = interp_rotations(truth.t, truth.att, t1).as_euler("ZYX")[:, 0]
    d = p1[:, :2] - p0[:, :2]
    c, s = np.cos(y0), np.sin(y0)
    delta = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], np.angle(np.exp(1j * (y1 - y0)))], 1)
    delta = delta + rng.normal(0, 1, delta.shape) * sig
    cov = np.tile(np.diag(np.asarray(sig) ** 2), (t0.size, 1, 1))
    return RelativeMotions(t0, t1, delta, cov, source)


def _herr(est, truth):
    pt = interp_vectors(truth.t, truth.pos_n, est.t)
    return np.linalg.norm(est.pos_n[:, :2] - pt[:, :2], axis=1)


@pytest.fixture(scope="module")
def mission():
    b = make_bundle(180.0, seed=4)
    rng = np.random.default_rng(4)
    t = np.arange(0.5, 179.0, 2.0)
    sonar = _relative_from_truth(b.truth, t[:-1], t[1:], [0.02, 0.02, np.deg2rad(0.3)], rng, "sonar")
    tc = np.arange(0.3, 179.0, 1.0)
    camera = _relative_from_truth(b.truth, tc[:-3], tc[3:], [0.01, 0.01, np.deg2rad(0.2)], rng, "camera")
    return b, sonar, camera


def test_relative_motions_replace_the_dvl(mission):
    """Without DVL, chained sonar displacements (delayed-state updates) hold the position far better than INS."""
    b, sonar, _ = mission
    r = run_filter(b, FusionConfig(), relative=[sonar], sensors={"depth", "heading", "sonar"})
    assert r.accepted["sonar"] >= len(sonar) - 2
    e = _herr(r.trajectory, b.truth)
    assert e[-1] < 0.01 * b.truth.distance
    assert _herr(ins_only(b), b.truth)[-1] > 20 * e[-1]
    # chained sonar rows share their clones: never more than two alive, all dropped at the end
    assert "no_clone" not in r.reasons.get("sonar", {})


def test_overlapping_camera_and_sonar_rows_are_never_worse(mission):
    b, sonar, camera = mission
    base = run_filter(b, FusionConfig())
    both = run_filter(b, FusionConfig(), relative=[sonar, camera])
    assert both.accepted["camera"] >= len(camera) - 2
    assert _herr(both.trajectory, b.truth).mean() <= _herr(base.trajectory, b.truth).mean()
    # relative rows are consistent: NIS mean near its dof
    assert 2.0 < both.nis["sonar"].mean() < 4.5
    assert np.all(both.nis_dof["camera"] == 3)


def test_loop_closures_across_a_long_gap_bound_the_drift(mission):
    """Rows between times 90 s apart (loop closures: 15 clones alive at once) pull the late track back to the
    early one: smaller error over the closures' span than without, consistent NIS, every row served by a clone."""
    b, _, _ = mission
    rng = np.random.default_rng(11)
    t0 = np.arange(5.0, 80.0, 5.0)
    loops = _relative_from_truth(b.truth, t0, t0 + 90.0, [0.005, 0.005, np.deg2rad(0.05)], rng, "camera_loop")
    base = run_filter(b, FusionConfig(), sensors={"dvl", "depth", "heading"})
    r = run_filter(b, FusionConfig(), relative=[loops], sensors={"dvl", "depth", "heading", "camera_loop"})
    assert r.accepted["camera_loop"] == len(loops) == 15
    assert not r.reasons.get("camera_loop")
    assert 1.0 < r.nis["camera_loop"].mean() < 6.0

    def span(t):  # the loop rows' epochs are the base run's plus their own times
        return (t >= 95.0) & (t <= 165.0)

    e_loop = _herr(r.trajectory, b.truth)[span(r.trajectory.t)]
    e_base = _herr(base.trajectory, b.truth)[span(base.trajectory.t)]
    assert e_loop.mean() < 0.85 * e_base.mean()  # 0.056 against 0.074 m
    # the state grew by 6 per clone and came back: the covariance stayed symmetric positive definite
    P = r.trajectory.pos_cov_n
    assert np.all(np.linalg.eigvalsh(P[:, :2, :2]) > 0)


def test_clones_are_taken_at_the_exact_row_times_between_imu_samples():
    """Rows between off-grid times (never on the 200 Hz IMU samples) from the closed-form motion, noiseless IMU and
    a 0.5 mm sigma: the filter predicts them exactly (NIS about 1e-12), so the clone holds the state at t0 itself
    (interpolated between IMU samples), not at the nearest IMU epoch; the same rows with t0 2.5 ms late (half an
    IMU interval: 2.5 mm at 1 m/s) give a NIS about 1e10 times larger."""
    from test_fusion_truth import kinematics

    b = make_bundle(60.0, noise=False)
    t0 = np.arange(2.0013, 55.0, 1.7)
    t1 = t0 + 1.2031
    p0, _, _, a0, _ = kinematics(t0)
    p1, _, _, a1, _ = kinematics(t1)
    y0, y1 = a0.as_euler("ZYX")[:, 0], a1.as_euler("ZYX")[:, 0]
    d = p1[:, :2] - p0[:, :2]
    c, s = np.cos(y0), np.sin(y0)
    delta = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], np.angle(np.exp(1j * (y1 - y0)))], 1)
    sig = np.array([5e-4, 5e-4, 1e-4])
    rm = RelativeMotions(t0, t1, delta, np.tile(np.diag(sig**2), (t0.size, 1, 1)), "sonar")
    r = run_filter(b, FusionConfig(), relative=[rm], sensors={"dvl", "depth", "heading", "sonar"})
    assert r.accepted["sonar"] == t0.size
    assert r.nis["sonar"].max() < 1e-6, r.nis["sonar"].max()
    late = RelativeMotions(t0 + 0.0025, t1, delta, rm.cov, "sonar")  # the same rows with t0 half a sample late
    r2 = run_filter(b, FusionConfig(gate=False), relative=[late], sensors={"dvl", "depth", "heading", "sonar"})
    assert r2.nis["sonar"].mean() > 1e6 * r.nis["sonar"].mean()


def test_gate_refusals_in_a_row_are_counted_per_relative_source(mission):
    """Twenty camera rows in a row 0.1 m off (10 sigma), sonar rows (clean, every 2 s) in between: with
    gate_max_consecutive = 5 the camera's own streak forces its sixth row through; the sonar's acceptances (at most
    two camera rows apart) do not reset the camera's count (one counter per source), and every sonar row is used."""
    b, sonar, camera = mission
    d = np.array(camera.delta)
    bad = (camera.t1 > 60.0) & (camera.t1 < 81.0)
    d[bad, 0] += 0.1
    cam = RelativeMotions(camera.t0, camera.t1, d, camera.cov, "camera")
    r = run_filter(b, FusionConfig(gate_max_consecutive=5), relative=[sonar, cam])
    assert r.reasons["camera"].get("forced", 0) >= 1
    assert r.reasons["camera"]["gate"] >= 5
    assert r.accepted["sonar"] == len(sonar) and "gate" not in r.reasons.get("sonar", {})


def test_rows_outside_the_imu_span_are_counted(mission):
    b, sonar, _ = mission
    late = RelativeMotions(
        np.array([170.0, 179.5]), np.array([175.0, 181.0]), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), "camera"
    )
    r = run_filter(b, FusionConfig(), relative=[late], sensors={"dvl", "camera"})
    assert r.reasons["camera"]["outside_imu"] == 1
    assert r.rejected["camera"] >= 1


def test_selected_sensors_only(mission):
    b, sonar, _ = mission
    r = run_filter(b, FusionConfig(), relative=[sonar], sensors={"dvl"})
    assert set(r.accepted) == {"dvl"}


def test_relative_scale_error_is_estimated(mission):
    """Sonar displacements 4 % too long: the per-source scale state finds it, and the fused track is not hurt."""
    b, sonar, _ = mission
    long = RelativeMotions(sonar.t0, sonar.t1, sonar.delta * [1.04, 1.04, 1.0], sonar.cov, "sonar")
    base = run_filter(b, FusionConfig())
    r = run_filter(b, FusionConfig(), relative=[long])
    assert r.options["sonar_scale"][-1] == pytest.approx(0.04, abs=0.01)
    assert _herr(r.trajectory, b.truth).mean() <= _herr(base.trajectory, b.truth).mean() + 0.01
    off = run_filter(b, FusionConfig(estimate_relative_scale=False), relative=[long])
    assert "sonar_scale" not in off.options
    assert off.rejected.get("sonar", 0) >= r.rejected.get("sonar", 0)


def test_streams_are_merged_in_time_order_whatever_order_they_arrive(mission):
    """Relative motions handed over in any order (and overlapping in time) are buffered and applied at their times:
    the estimate does not depend on the order of the lists."""
    b, sonar, camera = mission
    a = run_filter(b, FusionConfig(), relative=[sonar, camera])
    c = run_filter(b, FusionConfig(), relative=[camera, sonar])
    assert np.array_equal(a.trajectory.pos_n, c.trajectory.pos_n)
    assert a.accepted == c.accepted


def test_optional_states_move_towards_planted_errors():
    """DVL 1.5 % fast, mounted 1 deg off in yaw, compass reading 2 deg high: the optional states estimate part of
    each error with the right sign (they are only weakly observable without position fixes)."""
    import dataclasses

    from auvnav.types import DvlSamples, HeadingSamples

    b = make_bundle(300.0, seed=3)
    Rm = Rotation.from_euler("z", 1.0, degrees=True).as_matrix()
    bad = dataclasses.replace(
        b,
        dvl=DvlSamples(b.dvl.t, (b.dvl.vel_d @ Rm) * 1.015, b.dvl.valid),
        heading=HeadingSamples(b.heading.t, np.angle(np.exp(1j * (b.heading.yaw + np.deg2rad(2.0))))),
    )
    cfg = FusionConfig(estimate_dvl_scale=True, estimate_dvl_misalignment=True, estimate_heading_offset=True)
    r = run_filter(bad, cfg)
    assert 0.003 < r.options["dvl_scale"][-1] < 0.02
    assert 0.2 < np.rad2deg(r.options["dvl_misalignment"][-1, 2]) < 1.5
    assert 0.3 < np.rad2deg(r.options["heading_offset"][-1]) < 2.5
    plain = run_filter(bad, FusionConfig())
    assert _herr(r.trajectory, b.truth)[-1] < _herr(plain.trajectory, b.truth)[-1]


@pytest.mark.slow
def test_monte_carlo_nees_inside_the_95_percent_bounds():
    """40 seeded runs, each started from the truth perturbed by a draw of the initial covariance: the average
    position+velocity+attitude NEES (9 dof) lies inside the two-sided 95 % chi-square interval for at least
    90 % of the epochs (Bar-Shalom, Li, Kirubarajan 2001, Section 5.4.2)."""
    M, dof = 40, 9
    tq = np.arange(5.0, 90.0, 1.0)
    # the generator's depth sensor has no offset: the matched model has no depth-bias state
    cfg = FusionConfig(
        init_pos_sigma_m=0.05,
        init_vel_sigma_m_s=0.02,
        init_tilt_sigma_deg=0.1,
        init_yaw_sigma_deg=0.5,
        estimate_depth_bias=False,
    )

    rng = np.random.default_rng(42)
    nees = np.zeros((M, tq.size))
    for m in range(M):
        b = make_bundle(95.0, seed=200 + m)
        tr = b.truth
        sig_att = np.deg2rad([cfg.init_tilt_sigma_deg, cfg.init_tilt_sigma_deg, cfg.init_yaw_sigma_deg])
        init = InitialState(
            float(b.imu.t[0]),
            tr.pos_n[0] + rng.normal(0, cfg.init_pos_sigma_m, 3),
            tr.vel_n[0] + rng.normal(0, cfg.init_vel_sigma_m_s, 3),
            Rotation.from_rotvec(rng.normal(0, 1, 3) * sig_att) * tr.att[0],
            "perturbed truth",
        )
        out = run_filter(b, cfg, initial=init).at(tq)
        ep = out.pos_n - interp_vectors(tr.t, tr.pos_n, tq)
        ev = out.vel_n - interp_vectors(tr.t, tr.vel_n, tq)
        ea = (interp_rotations(tr.t, tr.att, tq) * out.att.inv()).as_rotvec()
        e = np.concatenate([ep, ev, ea], axis=1)
        C = np.zeros((tq.size, 9, 9))
        C[:, :3, :3] = out.pos_cov_n
        C[:, 3:6, 3:6] = out.vel_cov_n
        C[:, 6:, 6:] = out.att_cov
        nees[m] = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
    avg = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], M * dof) / M
    inside = (avg > lo) & (avg < hi)
    assert inside.mean() >= 0.9, (inside.mean(), avg.min(), avg.max(), lo, hi)
