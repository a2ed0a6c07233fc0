"""Eval: closed-form alignment recovery, known ATE/RPE/drift, association by interpolation, NEES, TUM files."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.eval import (
    align_points,
    associate,
    consistency,
    evaluate,
    format_tum,
    position_errors,
    read_tum,
    rpe,
    umeyama,
    write_tum,
)
from auvnav.types import Trajectory


def lawnmower(n: int = 400, seed: int = 0) -> Trajectory:
    """A non-degenerate 3-D truth trajectory (spiral with depth change) with attitudes."""
    t = np.linspace(0.0, 200.0, n)
    pos = np.column_stack([10 * np.cos(t / 20) + 0.2 * t, 8 * np.sin(t / 15), 2 + 0.01 * t + np.sin(t / 30)])
    yaw = np.unwrap(np.arctan2(np.gradient(pos[:, 1]), np.gradient(pos[:, 0])))
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, 0.05 * np.sin(t / 7), 0.03 * np.cos(t / 9)]))
    return Trajectory(t, pos, att, name="truth")


def transformed(tr: Trajectory, R: Rotation, tvec, s: float = 1.0, name: str = "est") -> Trajectory:
    return Trajectory(tr.t, s * R.apply(np.array(tr.pos_n)) + tvec, R * tr.att, name=name)


@pytest.mark.parametrize("mode", ["se3", "sim3"])
def test_planted_rigid_and_similarity_transform_is_recovered_exactly(mode):
    truth = lawnmower()
    R = Rotation.from_euler("ZYX", [0.7, -0.2, 0.3])
    s = 1.7 if mode == "sim3" else 1.0
    est = transformed(truth, R, [5.0, -3.0, 1.0], s)
    res = align_points(est.pos_n, truth.pos_n, mode=mode)
    # est = s R p + t  =>  p = (1/s) R^T (est - t)
    np.testing.assert_allclose(res.R, R.as_matrix().T, atol=1e-12)
    assert res.scale == pytest.approx(1.0 / s, rel=1e-12)
    m = evaluate(est, truth, align=mode)
    assert m.ate_m < 1e-9 and m.final_error_m < 1e-9
    assert all(seg.trans_rmse_m < 1e-9 and seg.rot_rmse_deg < 1e-6 for seg in m.rpe)


@pytest.mark.parametrize("mode", ["se2", "posyaw"])
def test_planted_yaw_transform_is_recovered_exactly(mode):
    truth = lawnmower()
    dz = 0.0 if mode == "se2" else 2.5
    est = transformed(truth, Rotation.from_euler("z", -1.1), [4.0, 7.0, dz])
    res = align_points(est.pos_n, truth.pos_n, mode=mode)
    assert res.yaw == pytest.approx(1.1, abs=1e-12)
    np.testing.assert_allclose(res.apply(est.pos_n), truth.pos_n, atol=1e-9)
    assert evaluate(est, truth, align=mode).ate_m < 1e-9


def test_se2_leaves_a_depth_offset_and_posyaw_removes_it():
    truth = lawnmower()
    est = transformed(truth, Rotation.identity(), [0.0, 0.0, 0.3])
    assert evaluate(est, truth, align="se2").ate_m == pytest.approx(0.3, abs=1e-12)
    assert evaluate(est, truth, align="posyaw").ate_m == pytest.approx(0.0, abs=1e-12)
    # the yaw-only alignment keeps the down axis: horizontal error is nil
    assert evaluate(est, truth, align="se2").ate_horizontal_m == pytest.approx(0.0, abs=1e-12)


def test_known_constant_offset_gives_known_ate_drift_and_cep_without_alignment():
    truth = lawnmower()
    est = Trajectory(truth.t, truth.pos_n + [3.0, 4.0, 0.0], truth.att, name="est")
    m = evaluate(est, truth, align="none")
    assert m.ate_m == pytest.approx(5.0) and m.ate_mean_m == pytest.approx(5.0) and m.ate_max_m == pytest.approx(5.0)
    assert m.cep50_m == pytest.approx(5.0) and m.cep95_m == pytest.approx(5.0)
    path = np.linalg.norm(np.diff(truth.pos_n, axis=0), axis=1).sum()
    assert m.distance_m == pytest.approx(path)
    assert m.final_drift_pct == pytest.approx(500.0 / path)
    # a constant offset has no relative error
    assert all(seg.trans_rmse_m == pytest.approx(0.0, abs=1e-9) for seg in m.rpe)
    assert m.yaw_rmse_deg == pytest.approx(0.0, abs=1e-9)


def test_rpe_of_a_scale_error_on_a_straight_line_is_the_scale_fraction():
    t = np.arange(0.0, 101.0)
    truth = Trajectory(t, np.column_stack([t, 0 * t, 0 * t]), name="truth")
    est = Trajectory(t, np.column_stack([1.02 * t, 0 * t, 0 * t]), name="est")
    (seg10,) = rpe(est.pos_n, truth.pos_n, [10.0])
    assert seg10.n == 91
    assert seg10.trans_rmse_m == pytest.approx(0.2)
    assert seg10.trans_rmse_pct == pytest.approx(2.0)
    assert seg10.rot_rmse_deg is None
    # segments longer than the path are left out
    assert rpe(est.pos_n, truth.pos_n, [10.0, 500.0])[-1].length_m == 10.0


def test_rpe_rotation_error_of_a_constant_yaw_rate_bias():
    t = np.arange(0.0, 51.0)
    truth = Trajectory(t, np.column_stack([t, 0 * t, 0 * t]), Rotation.identity(len(t)), name="truth")
    bias = np.radians(0.1)
    att = Rotation.from_euler("z", (bias * t)[:, None])
    est = Trajectory(t, truth.pos_n, att, name="est")
    (seg,) = rpe(est.pos_n, truth.pos_n, [10.0], est_att=est.att, ref_att=truth.att)
    assert seg.rot_rmse_deg == pytest.approx(1.0, rel=1e-9)


def test_association_interpolates_and_never_needs_equal_times():
    truth = lawnmower(n=2001)
    # estimate at shifted, irregular times: interpolating a linear-in-time offset recovers it
    t_est = np.sort(np.random.default_rng(3).uniform(10.0, 190.0, 300))
    pos = np.column_stack([np.interp(t_est, truth.t, truth.pos_n[:, k]) for k in range(3)]) + [1.0, 0.0, 0.0]
    est = Trajectory(t_est, pos, name="est")
    a = associate(est, truth)
    assert len(a) == 300  # the sparser stream gives the times
    np.testing.assert_allclose(a.est_pos_n - a.ref_pos_n, np.tile([1.0, 0.0, 0.0], (300, 1)), atol=1e-9)
    assert evaluate(est, truth, align="none").ate_m == pytest.approx(1.0, abs=1e-9)


def test_association_does_not_bridge_reference_gaps():
    t = np.concatenate([np.arange(0.0, 50.0), np.arange(80.0, 100.0)])
    ref = Trajectory(t, np.column_stack([t, 0 * t, 0 * t]), name="gps")
    te = np.arange(0.0, 99.0, 0.1)
    est = Trajectory(te, np.column_stack([te, 0 * te, 0 * te]), name="est")
    a = associate(est, ref, at="estimate")
    assert not np.any((a.t > 49.0) & (a.t < 80.0))


def test_association_errors_are_one_line_and_name_both():
    a = Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], name="est")
    b = Trajectory([5.0, 6.0], [[0, 0, 0], [1, 0, 0]], name="truth")
    with pytest.raises(DataError, match=r"^est \[0.000, 1.000\] s and truth \[5.000, 6.000\] s do not overlap"):
        evaluate(a, b)
    with pytest.raises(DataError, match="unknown alignment 'foo'; expected one of none, se2, posyaw, se3, sim3"):
        evaluate(a, a, align="foo")


def test_nees_of_a_correct_covariance_is_chi_square_3():
    rng = np.random.default_rng(0)
    truth = lawnmower(n=4000)
    sig = np.array([0.5, 1.0, 0.2])
    est = Trajectory(
        truth.t,
        truth.pos_n + rng.normal(size=(len(truth), 3)) * sig,
        pos_cov_n=np.tile(np.diag(sig**2), (len(truth), 1, 1)),
        name="est",
    )
    m = evaluate(est, truth, align="none")
    assert m.nees.dof == 3 and m.nees.n == 4000
    assert m.nees.mean_bounds[0] < m.nees.mean < m.nees.mean_bounds[1]
    assert m.nees.frac_inside_95 == pytest.approx(0.95, abs=0.015)
    # an over-confident covariance (sigma / 3) is flagged: mean NEES ~ 27
    est2 = Trajectory(est.t, est.pos_n, pos_cov_n=est.pos_cov_n / 9.0, name="est2")
    assert evaluate(est2, truth, align="none").nees.mean == pytest.approx(27.0, rel=0.1)
    errs = position_errors(est, truth)
    np.testing.assert_allclose(errs.sigma_n, np.tile(sig, (len(truth), 1)))


def test_consistency_bounds_match_chi_square_tables():
    c = consistency(np.full(1, 2.0), 2)
    # chi2(2) 2.5 % and 97.5 % points: 0.0506, 7.378 (Bar-Shalom et al. 2001, Table 1.5.4-1)
    assert c.mean_bounds == pytest.approx((0.0506, 7.378), abs=1e-3)
    assert consistency([], 3) is None


def test_tum_round_trip_and_errors(tmp_path):
    truth = lawnmower(n=50)
    p = write_tum(truth, tmp_path / "truth.tum")
    back = read_tum(p)
    np.testing.assert_allclose(back.t, truth.t, atol=1e-9)
    np.testing.assert_allclose(back.pos_n, truth.pos_n, rtol=1e-8)
    assert (back.att.inv() * truth.att).magnitude().max() < 1e-7
    assert format_tum(truth).splitlines()[1].count(" ") == 7
    bad = tmp_path / "bad.tum"
    bad.write_text("# c\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"bad.tum:3: expected 8 numbers 't x y z qx qy qz qw', got 7$"):
        read_tum(bad)
    bad.write_text("0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"bad.tum:2: time 0.0 s is not after 0.0 s"):
        read_tum(bad)
    with pytest.raises(DataError, match="TUM file not found"):
        read_tum(tmp_path / "none.tum")
    # a huge quaternion is a rotation (its norm overflowed into "zero norm quaternions", an internal error)
    bad.write_text("0 0 0 0 1e300 1e300 0 0\n1 0 0 0 0 0 0 1e-320\n")
    with pytest.raises(DataError, match=r"bad.tum:2: zero quaternion"):
        read_tum(bad)
    bad.write_text("0 0 0 0 1e300 1e300 0 0\n1 0 0 0 0 0 0 1\n")
    q = read_tum(bad).att.as_quat()
    np.testing.assert_allclose(np.abs(q[0]), [0.5**0.5, 0.5**0.5, 0.0, 0.0], atol=1e-15)


def test_umeyama_rejects_mismatched_shapes():
    with pytest.raises(DataError, match=r"umeyama: src \(3, 3\) and dst \(2, 3\)"):
        umeyama(np.zeros((3, 3)), np.zeros((2, 3)))


def test_nis_summary_splits_mixed_dimensions():
    from auvnav.eval import nis_summary

    rng = np.random.default_rng(5)
    v = np.r_[rng.chisquare(1, 4000), rng.chisquare(3, 4000)]
    d = np.r_[np.ones(4000, int), np.full(4000, 3)]
    s = nis_summary({"dvl": rng.chisquare(3, 4000), "relative": v}, {"dvl": np.full(4000, 3), "relative": d})
    assert set(s) == {"dvl", "relative/dof1", "relative/dof3"}
    for k, dof in (("dvl", 3), ("relative/dof1", 1), ("relative/dof3", 3)):
        assert s[k].dof == dof and s[k].n == 4000
        assert s[k].mean_bounds[0] < s[k].mean < s[k].mean_bounds[1]


def test_state_nees_is_the_planted_squared_error_over_the_variance():
    from auvnav.eval import state_nees

    n = 5
    t = np.arange(n, dtype=float)
    truth = Trajectory(t, np.zeros((n, 3)), Rotation.identity(n), vel_n=np.zeros((n, 3)), name="truth")
    eye = np.tile(np.eye(3), (n, 1, 1))
    est = Trajectory(
        t,
        np.tile([0.3, 0.4, 0.0], (n, 1)),
        Rotation.from_rotvec(np.tile([0.0, 0.0, -0.02], (n, 1))),
        vel_n=np.tile([0.0, 0.0, 0.1], (n, 1)),
        pos_cov_n=0.25 * eye,
        vel_cov_n=0.01 * eye,
        att_cov=1e-4 * eye,
        name="est",
    )
    nees = state_nees(est, truth)
    # position 0.5^2 / 0.25, velocity 0.1^2 / 0.01, no tilt error, yaw 0.02^2 / 1e-4
    np.testing.assert_allclose(nees, np.tile([1.0, 1.0, 0.0, 4.0], (n, 1)), atol=1e-9)
    with pytest.raises(DataError, match="state_nees: the estimate has no"):
        state_nees(truth, truth)


def test_a_tum_file_of_identity_quaternions_has_no_attitude(tmp_path):
    """A position-only trajectory (a GPS reference) is written with identity quaternions; read back, it has no
    attitude, so eval computes no yaw error against it (it was a yaw error against a north-pointing fake)."""
    truth = lawnmower(n=50)
    gps = Trajectory(truth.t, truth.pos_n, None, name="gps")
    back = read_tum(write_tum(gps, tmp_path / "gps.tum"))
    assert back.att is None
    np.testing.assert_allclose(back.pos_n, truth.pos_n, rtol=1e-8)
    m = evaluate(read_tum(write_tum(truth, tmp_path / "est.tum")), back, align="se2")
    assert m.yaw_rmse_deg is None and m.ate_m < 1e-6
    assert read_tum(write_tum(truth, tmp_path / "t.tum")).att is not None  # real attitudes are kept
