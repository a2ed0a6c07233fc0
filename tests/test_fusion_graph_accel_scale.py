"""The graph's accelerometer scale-factor variable (:func:`auvnav.fusion.graph.smoother.imu_scale_factor`,
``GraphConfig.accel_scale_sigma_ppm``; the declared figure's wiring: ``test_fusion_graph_accel_scale_declared.py``).

* With one gyro group the factor is :func:`scaled_imu_factor` with ``at`` (residual and Jacobians).
* The accelerometer's scale: the factor's residual at a moved scale against GTSAM's ``CombinedImuFactor``
  re-preintegrated from ``accel / (1 + s)`` at that very scale (the physical model, not the factor's first-order
  form of it), and its Jacobians on every variable against central differences of the factor itself.
* The graph: on a simulated mission the option adds the variable with its prior, reports its estimate and marginal
  sigma, and leaves the path within its sigmas of the graph without it (no accelerometer scale simulated there).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from auvnav.fusion.graph.smoother import ACCEL_SCALE_STEP, GYRO_SCALE_STEP, imu_scale_factor, scaled_imu_factor
from test_fusion_graph_gyro_scale import (
    KB,
    KG,
    KS,
    _check_jacobians,
    _check_scale_columns,
    _imu,
    _perturbed,
    _samples,
    _values,
)

KA = gtsam.symbol("n", 0)


def _with_accel(values, s_a):
    out = gtsam.Values(values)
    out.insert(KA, np.asarray(s_a, np.float64))
    return out


def _accel_factor(gyro, accel, dt, at):
    """The factor as ``run_graph`` builds it with the accelerometer scale only (calibration point 0)."""
    moved = [_imu(gyro, accel / (1.0 + ACCEL_SCALE_STEP * e), dt) for e in np.eye(3)]
    return imu_scale_factor(_imu(gyro, accel, dt), [(KA, np.zeros(3), ACCEL_SCALE_STEP, moved)], at)


def test_one_gyro_group_is_scaled_imu_factor():
    gyro, accel, dt = _samples()
    s0 = np.array([300e-6, -150e-6, 800e-6])
    imus = [_imu(gyro / (1.0 + s0 + GYRO_SCALE_STEP * e), accel, dt) for e in (np.zeros(3), *np.eye(3))]
    at = _values(s0 + np.array([-200e-6, 100e-6, 400e-6]))
    old = scaled_imu_factor(imus, s0, GYRO_SCALE_STEP, KG, at=at)
    new = imu_scale_factor(imus[0], [(KG, s0, GYRO_SCALE_STEP, imus[1:])], at)
    moved = _perturbed(_perturbed(at, KS[2], 4, 0.005), KG, 1, 300e-6)
    for v in (at, moved):
        Ao, bo = old.linearize(v).jacobian()
        An, bn = new.linearize(v).jacobian()
        np.testing.assert_allclose(bn, bo, rtol=0, atol=1e-12 * max(np.abs(bo).max(), 1.0))
        np.testing.assert_allclose(An, Ao, rtol=0, atol=1e-12 * np.abs(Ao).max())


def test_residual_at_a_moved_accel_scale_against_repreintegration():
    """Scales of 1000-2000 ppm (a MEMS accelerometer's): the factor's first-order residual against the
    re-preintegrated factor at that scale (the same whitening), and its scale Jacobian against central differences
    of the re-preintegration. The preintegrated velocity and position are linear in the samples; the whitening is
    not (the covariance's rotation-to-velocity terms carry the specific force), hence second order."""
    gyro, accel, dt = _samples()
    base = _values(np.zeros(3))
    fac = _accel_factor(gyro, accel, dt, _with_accel(base, np.zeros(3)))
    ref0 = _imu(gyro, accel, dt)
    R0 = ref0.noiseModel().R()
    for s in (np.array([-1500e-6, 1000e-6, 2000e-6]), np.array([2000e-6, -1500e-6, -1000e-6])):
        values = _with_accel(base, s)
        want = R0 @ _imu(gyro, accel / (1.0 + s), dt).unwhitenedError(values)
        moved = np.abs(want - R0 @ ref0.unwhitenedError(values)).max()
        assert moved > 1.0  # the scale change moves the whitened residual by more than a sigma
        np.testing.assert_allclose(fac.whitenedError(values), want, rtol=0, atol=2e-3 * moved)  # second order
        _check_scale_columns(fac, values, s, R0, lambda sa: _imu(gyro, accel / (1.0 + sa), dt))


def test_jacobians_against_central_differences():
    """Both groups (gyro and accelerometer scales), away from the point the derivatives were taken at."""
    gyro, accel, dt = _samples()
    s0 = np.array([300e-6, -150e-6, 800e-6])
    imus = [_imu(gyro / (1.0 + s0 + GYRO_SCALE_STEP * e), accel, dt) for e in (np.zeros(3), *np.eye(3))]
    acc = [_imu(gyro / (1.0 + s0), accel / (1.0 + ACCEL_SCALE_STEP * e), dt) for e in np.eye(3)]
    at = _with_accel(_values(s0), np.zeros(3))
    fac = imu_scale_factor(imus[0], [(KG, s0, GYRO_SCALE_STEP, imus[1:]), (KA, np.zeros(3), ACCEL_SCALE_STEP, acc)], at)
    values = _perturbed(_with_accel(_values(s0 + np.array([-200e-6, 100e-6, 400e-6])), [500e-6, -300e-6, 100e-6]),
                        KS[2], 3, 0.004)  # fmt: skip
    _check_jacobians(fac, values, [*KS, *KB, KG, KA], [6, 3, 6, 3, 6, 6, 3, 3])


@pytest.fixture(scope="module")
def short_mission():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"sonar": {"enabled": False}, "camera": {"enabled": False}}, duration_s=60.0)
    return simulate(cfg, seed=3).bundle


def test_graph_option_adds_the_variable(short_mission):
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph

    b = short_mission
    cfg = FusionConfig()
    off = run_graph(b, cfg, graph=GraphConfig(estimate_accel_scale=False))  # the simulator declares 300 ppm
    on = run_graph(b, cfg, graph=GraphConfig(accel_scale_sigma_ppm=300.0))
    assert "accel_scale" not in off.options and "accel_scale" not in off.report.constants_sigma
    sig = on.report.constants_sigma["accel_scale"]
    assert sig.shape == (2,) and np.all(sig > 0) and np.all(sig <= 300e-6 * (1 + 1e-6))  # never wider than its prior
    assert np.all(np.abs(on.options["accel_scale"][0]) < 4 * sig)  # the simulator's draw of 300 ppm: within 4 sigma
    d = on.trajectory.pos_n - off.trajectory.pos_n
    assert np.abs(d).max() < 3 * np.sqrt(on.trajectory.pos_cov_n[:, [0, 1, 2], [0, 1, 2]]).max()
    # honest: the marginals with the extra variable are no tighter than without it (information only added to a
    # constant the graph no longer takes as exact)
    assert np.all(
        on.trajectory.pos_cov_n[:, [0, 1, 2], [0, 1, 2]]
        >= off.trajectory.pos_cov_n[:, [0, 1, 2], [0, 1, 2]] * (1 - 1e-6)
    )
