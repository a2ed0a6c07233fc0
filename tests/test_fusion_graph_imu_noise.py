"""The graph's inertial noise model against the simulator's IMU draws (issue 15): is the IMU's information honest?

Planted truth: a fixed trajectory (a descending turn that speeds up, with sideslip and bank). Many IMU draws from
``sim.nav.simulate_imu`` (the simulator's own model: white noise of root-PSD ARW / VRW, output quantisation; the
turn-on biases, bias instability and scale factors set to zero so that only the white noise is left), each fed to
GTSAM's combined preintegration exactly as the graph feeds it (midpoint samples, ``imu_noise`` + ``_imu_params``).
Each draw's ``CombinedImuFactor`` error at the true poses and velocities, minus the noiseless IMU's (which removes
the deterministic discretisation error), whitened by the factor's own noise model (the [rot, pos, vel] block of its
covariance), must have mean z^2 of 1 within its 99.9 % chi-square bound: a sqrt(2) in a density, a rate mix-up
(per-sample sigma taken as a density) or a missing noise term would put it at 2 or 0.5, or 1e-4 or 1e4. Over a chain
of intervals the whitened errors of consecutive factors must also be uncorrelated. Long intervals that turn 1.3 and
2.7 rad (a ``keyframe_s`` of 10-20 s on a fast turn) are honest too: the factor's noise model is not
``preintMeasCov()`` (the tangent-coordinate covariance, which read 1.39-4.9x too tight there) but that covariance
mapped through the Jacobian of ``Exp`` at the turn (closed form checked below).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, V, X
from scipy.stats import chi2

from auvnav.fusion.config import FusionConfig
from auvnav.fusion.graph.smoother import _imu_params, imu_noise
from auvnav.ins import imu_in_body
from auvnav.sim.config import ImuSimConfig
from auvnav.sim.nav import simulate_imu
from auvnav.sim.trajectory import SplineCurve, TruthTrajectory

G = 9.80665
QUIET = dict(
    gyro_bias_instability_deg_h=0.0,
    gyro_turn_on_bias_deg_h=0.0,
    gyro_scale_ppm=0.0,
    accel_bias_instability_mg=0.0,
    accel_turn_on_bias_mg=0.0,
    accel_scale_ppm=0.0,
)


def _truth(t1: float) -> TruthTrajectory:
    t = np.linspace(0.0, t1, int(t1 * 50) + 1)
    th = 0.08 * t + 0.5 * 0.01 * t**2  # turn rate 0.08 rad/s rising by 0.01 rad/s^2: the speed rises too
    r = 4.0
    pos = np.stack([r * np.sin(th), r * (1.0 - np.cos(th)), 0.05 * t + 0.002 * t**2], axis=-1)
    curve = SplineCurve.fit(t, pos, knot_interval_s=0.5)
    return TruthTrajectory(curve, sideslip_rad=0.05, sideslip_period_s=7.0, roll_gain=0.5, gravity=G)


def _preintegrate(imu, params, k: np.ndarray) -> list:
    """One ``PreintegratedCombinedMeasurements`` per interval ``[k[j], k[j+1]]`` of IMU sample indices, from the
    midpoint samples as ``smoother._run`` builds its IMU factors."""
    gyro_b, accel_b = imu_in_body(imu)
    am = 0.5 * (accel_b[1:] + accel_b[:-1])
    wm = 0.5 * (gyro_b[1:] + gyro_b[:-1])
    dts = np.diff(imu.t)
    out = []
    for i0, i1 in zip(k[:-1], k[1:], strict=True):
        pim = gtsam.PreintegratedCombinedMeasurements(params, gtsam.imuBias.ConstantBias())
        for i in range(i0, i1):
            pim.integrateMeasurement(am[i], wm[i], float(dts[i]))
        out.append(pim)
    return out


def _noise_cov(pim) -> np.ndarray:
    """The (15, 15) covariance of the ``CombinedImuFactor`` noise model GTSAM builds from ``pim``: what the factor
    (and ``smoother.scaled_imu_factor``, through ``whitenedError``) whitens its error with. Not
    ``pim.preintMeasCov()``: GTSAM 4.3 preintegrates in the tangent coordinates of the rotation increment and maps
    that covariance through the Jacobian of ``Exp`` to the residual's (``residualCovariance``)."""
    f = gtsam.CombinedImuFactor(X(0), V(0), X(1), V(1), B(0), B(1), pim)
    R = f.noiseModel().R()
    return np.linalg.inv(R.T @ R)


def _factor_errors(pims, truth, t) -> np.ndarray:
    """The unwhitened [rot, pos, vel] error (n, 9) of each interval's ``CombinedImuFactor``, as the graph builds it,
    at the true poses and velocities of its keyframes ``t`` (n + 1,) and zero biases."""
    s = truth.state(t)
    R = s.att.as_matrix()
    out = np.empty((len(pims), 9))
    for j, pim in enumerate(pims):
        f = gtsam.CombinedImuFactor(X(0), V(0), X(1), V(1), B(0), B(1), pim)
        v = gtsam.Values()
        for a, i in ((0, j), (1, j + 1)):
            v.insert(X(a), gtsam.Pose3(gtsam.Rot3(R[i]), s.pos_n[i]))
            v.insert(V(a), s.vel_n[i])
            v.insert(B(a), gtsam.imuBias.ConstantBias())
        out[j] = f.unwhitenedError(v)[:9]
    return out


def _z2(grade: str, t1: float, n_int: int, draws: int, seed: int):
    """Per draw and interval the factor's error (draws, n_int, 9) minus the noiseless IMU's, whitened by the
    [rot, pos, vel] block of the factor's noise model (``_noise_cov``)."""
    truth = _truth(t1)
    cfg = ImuSimConfig(grade=grade, **QUIET)
    clean, _, _ = simulate_imu(truth, ImuSimConfig(grade=grade, noiseless=True), np.random.default_rng(0))
    _, spec, _ = simulate_imu(truth, cfg, np.random.default_rng(0))  # the declaration the mission.toml carries
    sg, sa, q_bg, q_ba = imu_noise(spec, FusionConfig())
    params = _imu_params(sg, sa, q_ba, q_bg, np.array([0.0, 0.0, G]), None)
    k = np.linspace(0, clean.t.size - 1, n_int + 1).round().astype(int)
    ref = _preintegrate(clean, params, k)
    e0 = _factor_errors(ref, truth, clean.t[k])
    # the covariance is the same for every draw (it depends on the rotations only, which the noise moves by
    # micro-radians)
    L = [np.linalg.cholesky(np.linalg.inv(_noise_cov(p)[:9, :9])) for p in ref]
    rng = np.random.default_rng(seed)
    z = np.empty((draws, n_int, 9))
    for d in range(draws):
        imu, _, _ = simulate_imu(truth, cfg, rng)
        e = _factor_errors(_preintegrate(imu, params, k), truth, clean.t[k]) - e0
        for j in range(n_int):
            z[d, j] = L[j].T @ e[j]
    return truth, clean, ref, k, z


def _check_mean_z2(z: np.ndarray, what: str) -> None:
    """Mean z^2 of each block (dR, dp, dv) and of all of them inside its two-sided 99.9 % chi-square bound."""
    flat = z.reshape(-1, 9)
    for name, sl in (("dR", slice(0, 3)), ("dp", slice(3, 6)), ("dv", slice(6, 9)), ("all", slice(0, 9))):
        q = flat[:, sl] ** 2
        n = q.size
        lo, hi = chi2.ppf(0.0005, n) / n, chi2.ppf(0.9995, n) / n
        m = float(q.mean())
        assert lo < m < hi, f"{what} {name}: mean z^2 {m:.3f} outside [{lo:.3f}, {hi:.3f}] over {n} terms"


def test_noiseless_preintegration_converges_to_truth():
    """Planted truth for the reference itself: the noiseless IMU's preintegrated deltas, fed as the graph feeds them,
    equal the trajectory's closed form up to a discretisation error of first order in the sample interval (the
    midpoint sample is rotated with the step's starting attitude): under 1e-3 at 100 Hz, a quarter of it at 400 Hz."""
    truth = _truth(2.0)
    g = np.array([0.0, 0.0, G])
    params = _imu_params(1e-4, 1e-3, 1e-6, 1e-8, g, None)
    errs = []
    for rate in (100.0, 400.0):
        clean, _, _ = simulate_imu(truth, ImuSimConfig(rate_hz=rate, noiseless=True), np.random.default_rng(0))
        (p,) = _preintegrate(clean, params, np.array([0, clean.t.size - 1]))
        s = truth.state(clean.t[[0, -1]])
        Ri, Rj = s.att.as_matrix()
        T = clean.t[-1] - clean.t[0]
        dv = Ri.T @ (s.vel_n[1] - s.vel_n[0] - g * T)
        dp = Ri.T @ (s.pos_n[1] - s.pos_n[0] - s.vel_n[0] * T - 0.5 * g * T**2)
        ang = np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(Ri.T @ Rj).between(p.deltaRij())))
        errs.append((np.abs(p.deltaVij() - dv).max(), np.abs(p.deltaPij() - dp).max(), ang))
    (v1, p1, a1), (v4, p4, a4) = errs
    assert v1 < 1e-3 and p1 < 1e-3 and a1 < 1e-5
    assert 0.2 < v4 / v1 < 0.3 and 0.2 < p4 / p1 < 0.3 and a4 < 1e-5


@pytest.mark.parametrize("grade", ["tactical", "mems"])
def test_one_interval_spread_matches_declared_covariance(grade):
    """One 1 s interval (the pool's keyframe spacing order), 300 draws: mean z^2 of dR, dp, dv about 1."""
    *_, z = _z2(grade, 1.0, 1, 300, 11)
    _check_mean_z2(z, f"{grade} 1 s")


def test_chain_of_intervals_spread_and_independence():
    """Five 2 s intervals, 60 draws: each interval's spread as declared, and consecutive intervals' whitened errors
    uncorrelated (the midpoint samples share one sample at each keyframe; the graph treats factors as independent)."""
    *_, z = _z2("tactical", 10.0, 5, 60, 12)
    _check_mean_z2(z, "tactical chain")
    # correlation of the same component between consecutive intervals, pooled: 4 pairs x 60 draws x 9 components
    a, b = z[:, :-1, :].reshape(-1), z[:, 1:, :].reshape(-1)
    rho = float(np.mean(a * b))
    assert abs(rho) < 3.3 / np.sqrt(a.size), f"consecutive intervals correlated: {rho:.3f}"


@pytest.mark.parametrize(("t1", "draws"), [(10.0, 300), (20.0, 150)])
def test_long_turning_interval_spread_matches_noise_model(t1, draws):
    """One interval of 10 s (1.3 rad turned) and of 20 s (3.6 rad turned, 2.7 rad net): the draws' spread as the
    factor's noise model declares, in dR too (a ``keyframe_s`` up to 10 s is allowed; nothing splits the interval)."""
    *_, z = _z2("tactical", t1, 1, draws, 13)
    _check_mean_z2(z, f"tactical {t1:.0f} s")


def test_noise_model_is_tangent_covariance_mapped_through_exp():
    """Closed form for the rotation block: GTSAM's factor covariance is ``J_r(theta) P J_r(theta)^T`` of the
    preintegration's tangent covariance ``P = preintMeasCov()`` at ``theta = Log(dR)`` (``Rot3.ExpmapDerivative``
    is the right Jacobian of ``Exp``), so the two differ by the Jacobian's shrink across the turn axis,
    ``2 sin(theta / 2) / theta`` (0.93 at 1.3 rad): whitening with ``P`` reads the draws as too wide there."""
    truth = _truth(10.0)
    clean, _, _ = simulate_imu(truth, ImuSimConfig(noiseless=True), np.random.default_rng(0))
    params = _imu_params(1e-4, 1e-3, 1e-6, 1e-8, np.array([0.0, 0.0, G]), None)
    (p,) = _preintegrate(clean, params, np.array([0, clean.t.size - 1]))
    theta = gtsam.Rot3.Logmap(p.deltaRij())
    assert 1.2 < np.linalg.norm(theta) < 1.4
    J = np.asarray(gtsam.Rot3.ExpmapDerivative(theta))
    P = np.asarray(p.preintMeasCov())[:3, :3]
    N = _noise_cov(p)[:3, :3]
    np.testing.assert_allclose(N, J @ P @ J.T, rtol=1e-7, atol=1e-9 * np.abs(N).max())
    assert np.abs(N - P).max() > 0.1 * np.abs(N).max()  # at 1.3 rad they are not the same matrix
    # across the turn axis the tangent covariance is wider by 1 / shrink^2 than the residual's
    a = theta / np.linalg.norm(theta)
    u = np.cross(a, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    shrink = 2 * np.sin(np.linalg.norm(theta) / 2) / np.linalg.norm(theta)
    assert np.linalg.norm(J @ u) == pytest.approx(shrink, rel=1e-9)
