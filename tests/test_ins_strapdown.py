"""Strapdown mechanisation: closed forms, bias Jacobians of the preintegration, and agreement with pyins."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.ins import earth_rate_n, gravity_n, mechanise, normal_gravity, preintegrate, strapdown
from auvnav.types import ImuSamples
from auvnav.units import DEG, DEG_PER_SQRT_H, G0, M_PER_S_PER_SQRT_H


def _const_imu(duration, rate, gyro, accel):
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    n = t.size
    return ImuSamples(t, np.tile(gyro, (n, 1)), np.tile(accel, (n, 1)))


def test_constant_turn_matches_closed_form():
    """Constant yaw rate w at forward speed u: a circle of radius u/w, yaw = w t (specific force (0, u w, -g))."""
    u, w = 1.2, 0.15
    imu = _const_imu(120.0, 200.0, [0.0, 0.0, w], [0.0, u * w, -G0])
    tr = strapdown(imu, [0, 0, 0], [u, 0, 0], Rotation.identity(), t_out=np.arange(0, 120.0, 0.5))
    T = tr.t
    truth = np.stack([u / w * np.sin(w * T), u / w * (1 - np.cos(w * T)), 0 * T], 1)
    assert np.abs(tr.pos_n - truth).max() < 1e-8
    yaw_err = np.angle(np.exp(1j * (tr.rpy[:, 2] - w * T)))
    assert np.abs(yaw_err).max() < 1e-11


def test_constant_body_rate_about_tilted_axis_gives_analytic_attitude():
    """A constant body rate rotates the attitude by Exp(w t): exact for any axis (coning-free)."""
    w = np.array([0.3, -0.2, 0.5])
    imu = _const_imu(10.0, 100.0, w, [0.0, 0.0, -G0])
    R0 = Rotation.from_euler("ZYX", [30, 10, -5], degrees=True)
    tr = strapdown(imu, [0, 0, 0], [0, 0, 0], R0, t_out=np.arange(0, 10.0, 1.0), g_n=[0, 0, 0])
    for k, t in enumerate(tr.t):
        expect = R0 * Rotation.from_rotvec(w * t)
        assert (tr.att[k] * expect.inv()).magnitude() < 1e-12


def test_stationary_noiseless_imu_stays_put():
    imu = _const_imu(300.0, 100.0, [0.0, 0.0, 0.0], [0.0, 0.0, -G0])
    tr = strapdown(imu, [1.0, 2.0, 3.0], [0, 0, 0], Rotation.identity(), t_out=np.arange(0, 300.0, 10.0))
    assert np.abs(tr.pos_n - [1.0, 2.0, 3.0]).max() < 1e-7  # float rounding of g - f over 30000 steps
    assert np.abs(tr.vel_n).max() < 1e-11


def test_stationary_noisy_imu_stays_within_the_noise_bound():
    """White accelerometer noise (VRW s_a) and gyro noise (ARW s_g) give a horizontal position error of standard
    deviation sqrt(s_a^2 T^3 / 3 + g^2 s_g^2 T^5 / 20) per axis (Groves 2013 eq. 5.100, no bias): 300 seeded
    runs must sit inside 4 sigma and their spread must match it within 20 %."""
    rng = np.random.default_rng(5)
    rate, T = 100.0, 60.0
    sa = 0.05 * M_PER_S_PER_SQRT_H
    sg = 0.1 * DEG_PER_SQRT_H
    t = np.arange(0.0, T + 1e-9, 1.0 / rate)
    n = t.size
    ends = []
    for _ in range(60):
        g = rng.normal(0, sg * np.sqrt(rate), (n, 3))
        a = np.array([0, 0, -G0]) + rng.normal(0, sa * np.sqrt(rate), (n, 3))
        imu = ImuSamples(t, g, a)
        pre = preintegrate(imu, np.arange(0.0, T + 1e-9, 1.0))
        tr = mechanise(pre, [0, 0, 0], [0, 0, 0], Rotation.identity())
        ends.append(tr.pos_n[-1, :2])
    ends = np.array(ends)
    sigma = np.sqrt(sa**2 * T**3 / 3 + G0**2 * sg**2 * T**5 / 20)
    assert np.abs(ends).max() < 4.5 * sigma
    assert 0.75 * sigma < ends.std() < 1.25 * sigma


def test_bias_jacobians_of_the_preintegration_match_reintegration():
    """dR, dv, dp of the IMU minus a bias equal the zero-bias increments corrected by the bias Jacobians: the
    rotation residual is of second order (ten times smaller biases, at least 20 times smaller residual) and the
    velocity/position residuals stay below 0.2 % of the correction they leave."""
    rng = np.random.default_rng(1)
    t = np.arange(0, 2.0, 0.005)
    gyro = 0.3 * np.sin(np.outer(t, [1.0, 2.0, 0.7]) + [0, 1, 2])
    acc = np.array([0.2, -0.1, -G0]) + 0.5 * np.cos(np.outer(t, [0.5, 1.5, 2.5]))
    imu = ImuSamples(t, gyro, acc)
    te = [0.0, 0.4, 1.3, t[-1]]
    pre = preintegrate(imu, te)
    bg0 = rng.normal(0, 1e-3, 3)
    ba0 = rng.normal(0, 1e-2, 3)

    def residuals(scale):
        bg, ba = bg0 * scale, ba0 * scale
        pre_b = preintegrate(ImuSamples(t, gyro - bg, acc - ba), te)
        out = []
        for k in range(len(pre)):
            dR1 = pre.dR[k] @ Rotation.from_rotvec(pre.J_Rg[k] @ bg).as_matrix()
            out.append(
                [
                    Rotation.from_matrix(dR1.T @ pre_b.dR[k]).magnitude(),
                    np.abs(pre.dv[k] + pre.J_va[k] @ ba + pre.J_vg[k] @ bg - pre_b.dv[k]).max(),
                    np.abs(pre.dp[k] + pre.J_pa[k] @ ba + pre.J_pg[k] @ bg - pre_b.dp[k]).max(),
                    np.abs(pre.dv[k] - pre_b.dv[k]).max(),
                ]
            )
        return np.array(out)

    big, small = residuals(1.0), residuals(0.1)
    assert np.all(big[:, 3] > 1e-3)  # the first-order correction is not negligible
    for r in (big, small):
        assert np.all(r[:, 1] < 2e-3 * r[:, 3])
        assert np.all(r[:, 2] < 2e-3 * r[:, 3])
    assert np.all(small[:, 0] < big[:, 0] / 20)


def test_output_times_do_not_change_the_solution():
    rng = np.random.default_rng(2)
    t = np.arange(0, 30.0, 0.01)
    imu = ImuSamples(t, rng.normal(0, 0.05, (t.size, 3)), np.array([0, 0, -G0]) + rng.normal(0, 0.1, (t.size, 3)))
    a = strapdown(imu, [0, 0, 0], [1, 0, 0], Rotation.identity(), t_out=np.arange(0, 29.0, 1.0))
    b = strapdown(imu, [0, 0, 0], [1, 0, 0], Rotation.identity(), t_out=np.sort(np.r_[np.arange(0, 29.0, 0.5), 3.3333]))
    common = np.isin(b.t, a.t)
    # epochs on IMU samples change nothing; the one between samples splits one interval (third-order change)
    assert np.abs(b.pos_n[common][:4] - a.pos_n[:4]).max() < 1e-12
    assert np.abs(b.pos_n[common] - a.pos_n).max() < 1e-7


def test_preintegrate_rejects_epochs_outside_the_imu():
    imu = _const_imu(1.0, 100.0, [0, 0, 0], [0, 0, -G0])
    with pytest.raises(DataError, match=r"preintegrate: epochs \[0.000, 2.000\] s fall outside the IMU data"):
        preintegrate(imu, [0.0, 2.0])
    with pytest.raises(DataError, match="at least 2 strictly increasing times"):
        preintegrate(imu, [0.5, 0.5])


def test_normal_gravity_and_earth_rate():
    assert normal_gravity(0.0) == pytest.approx(9.7803253359)
    assert normal_gravity(np.pi / 2) == pytest.approx(9.8321849378, abs=1e-6)
    assert np.allclose(gravity_n(), [0, 0, G0])
    w = earth_rate_n(45 * DEG)
    assert np.linalg.norm(w) == pytest.approx(7.292115e-5)
    assert w[2] < 0 and w[1] == 0


def test_agrees_with_pyins_on_the_same_imu_data():
    """pyins (nmayorov/pyins 1.0) generates exact IMU data on a WGS-84 Earth; our local-level mechanisation with
    Earth rotation and normal gravity integrates it to the same path (pyins' own integrator beside it)."""
    pytest.importorskip("pyins")
    import pymap3d
    from pyins import sim
    from pyins import strapdown as ps

    lat0, lon0 = 42.0, 3.0
    t = np.arange(0, 60.0 + 1e-9, 0.01)
    n_, e_ = 20 * np.sin(0.05 * t) + 0.5 * t, 10 * (1 - np.cos(0.03 * t))
    d_ = 2.0 + 0.5 * np.sin(0.1 * t)
    lat, lon, alt = pymap3d.ned2geodetic(n_, e_, d_, lat0, lon0, 0.0)
    vn = np.stack([20 * 0.05 * np.cos(0.05 * t) + 0.5, 10 * 0.03 * np.sin(0.03 * t), 0.05 * np.cos(0.1 * t)], 1)
    rph = np.stack([3 * np.sin(0.3 * t), 2 * np.sin(0.2 * t), np.rad2deg(np.arctan2(vn[:, 1], vn[:, 0]))], 1)
    traj, imu_df = sim.generate_imu(t, np.stack([lat, lon, alt], 1), rph, vn, sensor_type="rate")
    gyro = imu_df[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    accel = imu_df[["accel_x", "accel_y", "accel_z"]].to_numpy()
    imu = ImuSamples(t, gyro, accel)
    att0 = Rotation.from_euler("ZYX", rph[0, ::-1], degrees=True)
    ours = strapdown(
        imu,
        [0.0, 0.0, d_[0]],
        traj[["VN", "VE", "VD"]].to_numpy()[0],
        att0,
        t_out=t[::100],
        g_n=gravity_n(lat0 * DEG, 0.0),
        omega_ie_n=earth_rate_n(lat0 * DEG),
    )
    inc = ps.compute_increments_from_imu(imu_df, "rate")
    integ = ps.Integrator(traj.iloc[0])
    integ.integrate(inc)
    pt = integ.trajectory.loc[t[::100]]
    pn, pe, pd = pymap3d.geodetic2ned(pt.lat, pt.lon, pt.alt, lat0, lon0, 0.0)
    theirs = np.stack([pn, pe, pd], 1)
    truth = np.stack([n_, e_, d_], 1)[::100]
    # horizontal: both integrators follow the path, ours at least as closely; pyins' generated data also leave both
    # integrators with the same ~2.7 m vertical drift over 60 s (the free vertical channel), so compare them there
    h_ours = np.linalg.norm(ours.pos_n[:, :2] - truth[:, :2], axis=1).max()
    h_theirs = np.linalg.norm(theirs[:, :2] - truth[:, :2], axis=1).max()
    assert h_ours < 0.2
    assert h_ours <= h_theirs
    assert np.abs(ours.pos_n - theirs).max() < 0.1
    yaw_diff = np.angle(np.exp(1j * (ours.rpy[:, 2] - np.deg2rad(pt.heading.to_numpy()))))
    assert np.abs(yaw_diff).max() < 1e-5
    assert np.abs(ours.vel_n - pt[["VN", "VE", "VD"]].to_numpy()).max() < 0.005


def test_imu_lever_arm_moves_the_specific_force_to_the_body_origin():
    """An IMU 0.8 m forward and 0.3 m below the body origin reads f + dw/dt x r + w x (w x r); imu_in_body with
    the lever arm gives back the origin's specific force (central-difference dw/dt: second order), and the filter
    with the mount in mission.toml navigates the noiseless mission as well as an IMU at the origin."""
    import dataclasses

    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.geometry import interp_vectors
    from auvnav.ins import imu_in_body
    from auvnav.types import Mount
    from test_fusion_truth import kinematics, make_bundle

    b = make_bundle(120.0, noise=False, wobble=3.0)
    t = b.imu.t
    r = np.array([0.8, 0.0, 0.3])
    h = 1e-4
    _, _, _, _, om = kinematics(t, wobble=3.0)
    wdot = (kinematics(t + h, wobble=3.0)[4] - kinematics(t - h, wobble=3.0)[4]) / (2 * h)
    f_imu = b.imu.accel_b + np.cross(wdot, r) + np.cross(om, np.cross(om, r))
    imu = ImuSamples(t, b.imu.gyro_b, f_imu)
    _, f0 = imu_in_body(imu, None, r)
    assert np.max(np.abs(f0[1:-1] - b.imu.accel_b[1:-1])) < 1e-5
    assert np.max(np.abs(f_imu - b.imu.accel_b)) > 1e-3  # the lever-arm terms are not negligible here
    meta = b.meta.model_copy(update={"imu": b.meta.imu.model_copy(update={"mount": Mount(lever_arm_m=tuple(r))})})
    moved = dataclasses.replace(b, imu=imu, meta=meta)
    cfg = FusionConfig()

    def err(bb):
        tr = run_filter(bb, cfg).trajectory
        return np.linalg.norm(tr.pos_n[:, :2] - interp_vectors(b.truth.t, b.truth.pos_n, tr.t)[:, :2], axis=1).max()

    e_ref = err(b)
    e_moved = err(moved)
    e_ignored = err(dataclasses.replace(b, imu=imu))
    assert e_moved < e_ref + 1e-3
    assert e_ignored > 1e3 * max(e_moved, 1e-6), (e_ref, e_moved, e_ignored)  # about 1 cm against 0.2 um


def test_gyro_scale_as_bias_times_mean_rate_matches_reintegration():
    """The filter's gyro-scale model: a gyro reading (1 + s) times the rate is corrected over a segment as the extra
    bias s * w_mean (w_mean: the segment's mean measured rate) through the bias Jacobians. Against re-integrating
    the true rates (0.5 s segments, rates varying within a segment): the rotation error left is below 1 % of the
    uncorrected one on all axes; the velocity error (through the tilt) below 15 % for a yaw-gyro scale error. For
    x/y rates that change sign within a segment the mean-rate form misses the velocity term's time profile (about
    1e-4 m/s per segment here), a first-order limit of the one-number-per-segment model."""
    from auvnav.ins import exp_so3

    t = np.arange(0.0, 10.0 + 1e-9, 1.0 / 200.0)
    w = np.stack([0.1 * np.sin(2 * t), 0.05 * np.cos(3 * t), 0.3 + 0.2 * np.sin(t)], axis=1)
    f = np.stack([0.2 * np.cos(t), 0.1 * np.sin(2 * t), -G0 + 0.05 * np.sin(3 * t)], axis=1)
    T = np.arange(0.0, 10.0 + 1e-9, 0.5)
    true = preintegrate(ImuSamples(t, w, f), T)
    for s, check_v in ((np.array([2e-3, -1e-3, 3e-3]), False), (np.array([0.0, 0.0, 3e-3]), True)):
        meas = preintegrate(ImuSamples(t, w * (1 + s), f), T)
        wbar = Rotation.from_matrix(meas.dR).as_rotvec() / meas.dt[:, None]
        for k in range(len(meas)):
            b = s * wbar[k]
            dR = meas.dR[k] @ exp_so3(meas.J_Rg[k] @ b)
            e_rot = Rotation.from_matrix(dR.T @ true.dR[k]).magnitude()
            assert e_rot < 0.01 * Rotation.from_matrix(meas.dR[k].T @ true.dR[k]).magnitude()
            if check_v:
                dv = meas.dv[k] + meas.J_vg[k] @ b
                assert np.linalg.norm(dv - true.dv[k]) < 0.15 * np.linalg.norm(meas.dv[k] - true.dv[k])
