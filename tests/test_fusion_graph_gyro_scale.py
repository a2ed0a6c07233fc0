"""The graph's gyro scale-factor variable (:func:`auvnav.fusion.graph.smoother.scaled_imu_factor`).

* Jacobian: the factor's analytic Jacobians (GTSAM's, and the scale's from the gyro-bias columns times the
  interval's mean rate) against central differences of the factor itself on every variable, and the scale's
  against central differences of GTSAM's own ``CombinedImuFactor`` re-preintegrated from the gyro samples
  calibrated with the perturbed scale (the physical model, not the factor's first-order form of it).
* Planted truth: a simulated mission with a planted z gyro scale error; the graph, started from the filter's
  estimate, recovers it within three of its marginal sigmas, and its sigma is well inside the prior.
"""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from auvnav.fusion.graph.smoother import GYRO_SCALE_STEP, scaled_imu_factor

G = np.array([0.0, 0.0, 9.81])
KS = [gtsam.symbol("x", 0), gtsam.symbol("v", 0), gtsam.symbol("x", 1), gtsam.symbol("v", 1)]
KB = [gtsam.symbol("b", 0), gtsam.symbol("b", 1)]
KG = gtsam.symbol("g", 0)


def _samples(n=100, dt=0.01):
    t = np.arange(n) * dt
    gyro = np.column_stack([0.05 * np.sin(3 * t), -0.08 * np.cos(2 * t), 0.4 + 0.3 * np.sin(1.5 * t)])
    accel = np.column_stack([0.2 * np.cos(t), 0.1 * np.sin(2 * t), -9.81 + 0.05 * t])
    return gyro, accel, dt


def _imu(gyro, accel, dt):
    p = gtsam.PreintegrationCombinedParams(G)
    p.setGyroscopeCovariance(np.eye(3) * 1e-8)
    p.setAccelerometerCovariance(np.eye(3) * 1e-6)
    p.setIntegrationCovariance(np.eye(3) * 1e-10)
    p.setBiasAccCovariance(np.eye(3) * 1e-8)
    p.setBiasOmegaCovariance(np.eye(3) * 1e-10)
    pim = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    for a, w in zip(accel, gyro, strict=True):
        pim.integrateMeasurement(a, w, dt)
    return gtsam.CombinedImuFactor(*KS, *KB, pim)


def _values(s):
    """Keyframe variables near the motion of ``_samples`` (state j predicted from state i, then moved a little)."""
    rng = np.random.default_rng(3)
    gyro, accel, dt = _samples()
    ba, bg = rng.normal(0, 0.01, 3), rng.normal(0, 1e-3, 3)
    x0 = gtsam.NavState(
        gtsam.Rot3(Rotation.from_euler("ZYX", [0.7, 0.05, -0.03]).as_matrix()), rng.normal(0, 2, 3), [0.5, 0.1, 0]
    )
    x1 = _imu(gyro, accel, dt).preintegratedMeasurements().predict(x0, gtsam.imuBias.ConstantBias(ba, bg))
    v = gtsam.Values()
    v.insert(KS[0], x0.pose())
    v.insert(KS[1], x0.velocity())
    v.insert(KS[2], x1.pose().retract(rng.normal(0, 1e-3, 6)))
    v.insert(KS[3], x1.velocity() + rng.normal(0, 1e-3, 3))
    v.insert(KB[0], gtsam.imuBias.ConstantBias(ba, bg))
    v.insert(KB[1], gtsam.imuBias.ConstantBias(ba + rng.normal(0, 1e-4, 3), bg + rng.normal(0, 1e-5, 3)))
    v.insert(KG, np.asarray(s, np.float64))
    return v


def _perturbed(values, key, i, h):
    """``values`` with tangent coordinate ``i`` of ``key`` moved by ``h`` (GTSAM's charts)."""
    out = gtsam.Values(values)
    if key in (KS[0], KS[2]):
        d = np.zeros(6)
        d[i] = h
        out.update(key, values.atPose3(key).retract(d))
    elif key in KB:
        d = np.zeros(6)
        d[i] = h
        x = values.atConstantBias(key).vector() + d
        out.update(key, gtsam.imuBias.ConstantBias(x[:3], x[3:]))
    else:
        x = values.atVector(key).copy()
        x[i] += h
        out.update(key, x)
    return out


def _check_scale_columns(fac, values, s, R0, factor_at, h=1e-5):
    """The last three columns of ``fac``'s whitened Jacobian at ``values`` (a three-axis scale variable at ``s``)
    against central differences of the error of ``factor_at(scale)`` (the interval re-preintegrated at that
    scale) whitened by ``R0``, within 5e-3 of each column's largest entry (second order in the scale change)."""
    A, _ = fac.linearize(values).jacobian()
    for a in range(3):
        e = []
        for sgn in (1, -1):
            sa = s.copy()
            sa[a] += sgn * h
            e.append(R0 @ factor_at(sa).unwhitenedError(values))
        num = (e[0] - e[1]) / (2 * h)
        np.testing.assert_allclose(A[:, -3 + a], num, rtol=0, atol=5e-3 * np.abs(num).max(), err_msg=f"axis {a}")


def _check_jacobians(fac, values, keys, dims, h=1e-6):
    """``fac``'s whitened Jacobian at ``values`` against central differences of its whitened error, column by
    column over ``keys`` (each of tangent dimension ``dims``), and its right-hand side against the error."""
    A, b = fac.linearize(values).jacobian()
    np.testing.assert_allclose(-b, fac.whitenedError(values), rtol=1e-12, atol=1e-12)
    col = 0
    for key, dim in zip(keys, dims, strict=True):
        for i in range(dim):
            num = (
                fac.whitenedError(_perturbed(values, key, i, h)) - fac.whitenedError(_perturbed(values, key, i, -h))
            ) / (2 * h)
            scale = max(np.abs(A[:, col]).max(), 1.0)
            np.testing.assert_allclose(A[:, col], num, rtol=0, atol=2e-5 * scale, err_msg=f"key {key} column {i}")
            col += 1


def _factor(gyro, accel, dt, s0):
    """The scaled factor as the graph builds it: the samples calibrated with ``s0``, and each axis moved a step."""
    cal = [gyro / (1.0 + s0 + GYRO_SCALE_STEP * e) for e in (np.zeros(3), *np.eye(3))]
    return scaled_imu_factor([_imu(c, accel, dt) for c in cal], s0, GYRO_SCALE_STEP, KG)


def test_jacobians_against_central_differences():
    gyro, accel, dt = _samples()
    s0 = np.array([300e-6, -150e-6, 800e-6])
    fac = _factor(gyro, accel, dt, s0)
    values = _values(s0 + np.array([-200e-6, 100e-6, 400e-6]))
    _check_jacobians(fac, values, [*KS, *KB, KG], [6, 3, 6, 3, 6, 6, 3])


def test_residual_at_a_moved_scale_against_repreintegration():
    """The factor at scales 800-2000 ppm (a MEMS gyro's) from its calibration against GTSAM's IMU factor
    preintegrated from ``gyro / (1 + s)`` at that very scale: the first-order model's residual and its scale
    Jacobian."""
    gyro, accel, dt = _samples()
    s0 = np.array([300e-6, -150e-6, 800e-6])
    fac = _factor(gyro, accel, dt, s0)
    ref0 = _imu(gyro / (1.0 + s0), accel, dt)
    R0 = ref0.noiseModel().R()
    for ds in (np.array([-1500e-6, 800e-6, 2000e-6]), np.array([1000e-6, -2000e-6, -800e-6])):
        s = s0 + ds
        values = _values(s)
        ref = _imu(gyro / (1.0 + s), accel, dt)
        want = R0 @ ref.unwhitenedError(values)  # the same whitening as the factor's
        got = fac.whitenedError(values)
        moved = np.abs(want - R0 @ ref0.unwhitenedError(values)).max()
        assert moved > 1.0  # the scale change moves the whitened residual by more than a sigma
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-3 * moved)  # second order in a 2000 ppm change
        # the derivative at s0 against the one at s: second order again
        _check_scale_columns(fac, values, s, R0, lambda sa: _imu(gyro / (1.0 + sa), accel, dt))


def test_derivative_taken_once_at_the_initial_values():
    """``scaled_imu_factor(at=...)``: at the values it was built at, the same residual and Jacobians as the factor
    that re-linearises all four preintegrations; elsewhere exactly ``e_0 + D (s - s0)`` with the kept ``D``, and
    within second order of the full factor."""
    gyro, accel, dt = _samples()
    s0 = np.array([300e-6, -150e-6, 800e-6])
    cal = [gyro / (1.0 + s0 + GYRO_SCALE_STEP * e) for e in (np.zeros(3), *np.eye(3))]
    imus = [_imu(c, accel, dt) for c in cal]
    at = _values(s0 + np.array([-200e-6, 100e-6, 400e-6]))
    full = scaled_imu_factor(imus, s0, GYRO_SCALE_STEP, KG)
    once = scaled_imu_factor(imus, s0, GYRO_SCALE_STEP, KG, at=at)
    Af, bf = full.linearize(at).jacobian()
    Ao, bo = once.linearize(at).jacobian()
    scale = np.abs(Af).max()
    np.testing.assert_allclose(bo, bf, rtol=0, atol=1e-6 * max(np.abs(bf).max(), 1.0))
    np.testing.assert_allclose(Ao[:, -3:], Af[:, -3:], rtol=0, atol=1e-9 * scale)  # the scale's D, same point
    # the keyframe columns: imus[0]'s, against the full factor's blend, which differs by (s - s0) / step of
    # the moved preintegrations' Jacobian differences (O(step) each)
    np.testing.assert_allclose(Ao[:, :-3], Af[:, :-3], rtol=0, atol=1e-3 * scale)
    D = Ao[:, -3:]
    moved = _perturbed(_perturbed(at, KS[2], 4, 0.005), KS[3], 0, 0.002)  # 5 mm and 2 mm/s off
    for s in (s0, s0 + np.array([500e-6, -300e-6, 900e-6])):
        moved.update(KG, s)
        e0 = imus[0].whitenedError(moved)
        np.testing.assert_allclose(once.whitenedError(moved), e0 + D @ (s - s0), rtol=0, atol=1e-12 * np.abs(e0).max())
        ef = full.whitenedError(moved)
        np.testing.assert_allclose(once.whitenedError(moved), ef, rtol=0, atol=1e-3 * np.abs(ef - e0).max() + 1e-9)


def test_graph_recovers_a_planted_gyro_scale():
    """A 300 s pool mission (IMU, DVL, depth, compass with deviation, AHRS) whose gyro z axis reads 1500 ppm too
    much (planted on scale-free samples): the graph's scale is within three marginal sigmas of the truth on every
    axis, and on z (the axis the turns show) its sigma is under a tenth of the 1000 ppm prior."""
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph
    from auvnav.sim import make_sim_config, simulate

    over = {"imu": {"gyro_scale_ppm": 0.0}, "camera": {"enabled": False}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=300.0), seed=2).bundle
    s_true = np.array([0.0, 0.0, 1500e-6])
    b = dataclasses.replace(b, imu=dataclasses.replace(b.imu, gyro_b=b.imu.gyro_b * (1.0 + s_true)))
    cfg = FusionConfig(estimate_gyro_scale=True, gyro_scale_sigma_ppm=1000.0, estimate_compass_deviation=True)
    g = run_graph(b, cfg, sensors={"dvl", "depth", "heading", "attitude"})
    s = g.options["gyro_scale"][-1]
    sig = g.report.constants_sigma["gyro_scale"]
    assert np.all(np.abs(s - s_true) < 3.0 * sig), (s * 1e6, sig * 1e6)
    assert sig[2] < 100e-6
    assert np.all(sig < 1000e-6)  # every axis learnt something
    # switched off, the graph holds the filter pass's estimate (no variable, nothing reported for it)
    off = run_graph(
        b, cfg, sensors={"dvl", "depth", "heading", "attitude"}, graph=GraphConfig(estimate_gyro_scale=False)
    )
    assert "gyro_scale" not in off.options and "gyro_scale" not in off.report.constants_sigma
    assert off.report.variables == g.report.variables - 1
