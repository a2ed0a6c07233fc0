"""Dead-reckoning sensors: IMU, DVL, depth, compass heading, MRU roll/pitch, altimeter.

Each function takes the :class:`~auvnav.sim.trajectory.TruthTrajectory`, its config section and a seeded
``numpy.random.Generator`` and returns the typed stream plus the mission-file spec that carries the true mounting
and noise figures. The ideal measurements come from :mod:`auvnav.sensors` (the models the filter uses).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from ..geometry import rotation_from_rpy, wrap_angle
from ..sensors import depth_of_sensor, dvl_velocity
from ..sensors.position import position_model
from ..types import (
    AltimeterSamples,
    AltimeterSpec,
    AttitudeSamples,
    AttitudeSpec,
    DepthSamples,
    DepthSpec,
    DvlSamples,
    DvlSpec,
    HeadingSamples,
    HeadingSpec,
    ImuSamples,
    ImuSpec,
    Mount,
    PositionFixes,
    PositionSpec,
)
from ..units import DEG, DEG_PER_HOUR, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, MG
from .config import (
    AltimeterSimConfig,
    DepthSimConfig,
    DvlSimConfig,
    HeadingSimConfig,
    ImuSimConfig,
    MruSimConfig,
    UsblSimConfig,
)
from .trajectory import TruthState, TruthTrajectory, sample_times
from .world import World

__all__ = [
    "ImuErrors",
    "compass_deviation",
    "gauss_markov",
    "simulate_altimeter",
    "simulate_usbl",
    "simulate_depth",
    "simulate_dvl",
    "simulate_heading",
    "simulate_imu",
    "simulate_mru",
]

F64 = NDArray[np.float64]


def gauss_markov(n: int, dt: float, sigma: float, tau: float, rng: np.random.Generator, dim: int = 3) -> F64:
    """First-order Gauss-Markov process, stationary from the start (Gelb, *Applied Optimal Estimation*, Table 3.8-1).

    ``b[k+1] = phi b[k] + sigma sqrt(1 - phi^2) w[k]`` with ``phi = exp(-dt / tau)``, ``w ~ N(0, 1)``.

    Returns
    -------
    ndarray, shape (n, dim)
        Samples with steady-state standard deviation ``sigma``.
    """
    if sigma == 0 or n == 0:
        return np.zeros((n, dim))
    phi = math.exp(-dt / tau)
    w = rng.standard_normal((n, dim)) * sigma * math.sqrt(1.0 - phi * phi)
    b0 = rng.standard_normal(dim) * sigma
    w[0] = b0
    return lfilter([1.0], [1.0, -phi], w, axis=0)


class ImuErrors:
    """The realised IMU errors (for tests and for the truth of a filter's bias states).

    Attributes: ``gyro_bias_b`` / ``accel_bias_b`` (N, 3) total bias (turn-on + Gauss-Markov), rad/s and m/s^2;
    ``gyro_scale`` / ``accel_scale`` (3,) scale-factor errors (fraction).
    """

    def __init__(self, gyro_bias_b: F64, accel_bias_b: F64, gyro_scale: F64, accel_scale: F64) -> None:
        self.gyro_bias_b = gyro_bias_b
        self.accel_bias_b = accel_bias_b
        self.gyro_scale = gyro_scale
        self.accel_scale = accel_scale


def simulate_imu(
    truth: TruthTrajectory, cfg: ImuSimConfig, rng: np.random.Generator
) -> tuple[ImuSamples, ImuSpec, ImuErrors]:
    """Strapdown IMU at the body origin, axes = ``b``.

    ``gyro = (1 + s_g) omega_b + b_g + n_g``, ``accel = (1 + s_a) f_b + b_a + n_a``, each then quantised, with
    ``n`` white of root-PSD ARW / VRW (discrete sigma = density * sqrt(rate)), ``b`` = turn-on constant plus a
    first-order Gauss-Markov bias of steady-state sigma = the bias-instability figure and the configured correlation
    time. (A Gauss-Markov of sigma B shows an Allan-deviation bump of about 0.62 B near ``tau = 1.9 T``; datasheet
    bias instability is the Allan floor, so the simulated floor sits slightly below the nominal figure.)
    Instantaneous samples, no coning/sculling integration.
    """
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    s = truth.state(t)
    n, dt = t.size, 1.0 / cfg.rate_hz
    arw = cfg.figure("gyro_arw_deg_sqrt_h") * DEG_PER_SQRT_H
    vrw = cfg.figure("accel_vrw_m_s_sqrt_h") * M_PER_S_PER_SQRT_H
    gbi = cfg.figure("gyro_bias_instability_deg_h") * DEG_PER_HOUR
    abi = cfg.figure("accel_bias_instability_mg") * MG
    gon = cfg.figure("gyro_turn_on_bias_deg_h") * DEG_PER_HOUR
    aon = cfg.figure("accel_turn_on_bias_mg") * MG
    gsf = cfg.figure("gyro_scale_ppm") * 1e-6
    asf = cfg.figure("accel_scale_ppm") * 1e-6
    tau = cfg.bias_correlation_time_s
    if cfg.noiseless:
        gyro, accel = s.omega_b.copy(), s.accel_b.copy()
        errs = ImuErrors(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(3), np.zeros(3))
    else:
        g_on, a_on = rng.standard_normal(3) * gon, rng.standard_normal(3) * aon
        g_sc, a_sc = rng.standard_normal(3) * gsf, rng.standard_normal(3) * asf
        g_b = g_on + gauss_markov(n, dt, gbi, tau, rng)
        a_b = a_on + gauss_markov(n, dt, abi, tau, rng)
        gyro = (1.0 + g_sc) * s.omega_b + g_b + rng.standard_normal((n, 3)) * arw * math.sqrt(cfg.rate_hz)
        accel = (1.0 + a_sc) * s.accel_b + a_b + rng.standard_normal((n, 3)) * vrw * math.sqrt(cfg.rate_hz)
        qg, qa = cfg.figure("gyro_quantum_rad_s"), cfg.figure("accel_quantum_m_s2")
        if qg > 0:
            gyro = np.round(gyro / qg) * qg
        if qa > 0:
            accel = np.round(accel / qa) * qa
        errs = ImuErrors(g_b, a_b, g_sc, a_sc)
    spec = ImuSpec(
        file="imu.csv",
        rate_hz=cfg.rate_hz,
        gyro_arw_deg_sqrt_h=0.0 if cfg.noiseless else cfg.figure("gyro_arw_deg_sqrt_h"),
        accel_vrw_m_s_sqrt_h=0.0 if cfg.noiseless else cfg.figure("accel_vrw_m_s_sqrt_h"),
        gyro_bias_instability_deg_h=0.0 if cfg.noiseless else cfg.figure("gyro_bias_instability_deg_h"),
        accel_bias_instability_mg=0.0 if cfg.noiseless else cfg.figure("accel_bias_instability_mg"),
        bias_correlation_time_s=tau,
        gyro_turn_on_bias_deg_h=0.0 if cfg.noiseless else cfg.figure("gyro_turn_on_bias_deg_h"),
        accel_turn_on_bias_mg=0.0 if cfg.noiseless else cfg.figure("accel_turn_on_bias_mg"),
        gyro_scale_ppm=0.0 if cfg.noiseless else cfg.figure("gyro_scale_ppm"),
        accel_scale_ppm=0.0 if cfg.noiseless else cfg.figure("accel_scale_ppm"),
    )
    return ImuSamples(t, gyro, accel), spec, errs


def _dropouts(t: F64, rate_hz: float, mean_s: float, rng: np.random.Generator) -> NDArray[np.bool_]:
    """True where a random loss of lock is active (Poisson starts, exponential durations)."""
    lost = np.zeros(t.size, dtype=bool)
    if rate_hz <= 0 or t.size == 0:
        return lost
    span = t[-1] - t[0]
    k = rng.poisson(rate_hz * span)
    starts = t[0] + rng.uniform(0.0, span, k)
    durs = rng.exponential(mean_s, k)
    for a, d in zip(starts, durs, strict=True):
        lost[(t >= a) & (t < a + d)] = True
    return lost


def _sensor_pos(s: TruthState, lever: F64) -> F64:
    return s.pos_n + s.att.apply(lever)


def simulate_dvl(
    truth: TruthTrajectory, world: World, cfg: DvlSimConfig, rng: np.random.Generator
) -> tuple[DvlSamples, DvlSpec]:
    """Bottom-track DVL: ``v_d = R_db (R_bn v_n + omega_b x r_bd_b)`` (:func:`auvnav.sensors.dvl_velocity`).

    Noise per axis has sigma ``sigma_m_s + sigma_per_speed * |v|``; a fixed scale error multiplies the velocity,
    and mission.toml declares its size as the one-sigma ``dvl.scale_sigma`` (as the compass deviation is declared
    by its size), so the estimators model it: undeclared, a 0.2 % scale at 0.5 m/s is a 1 mm/s bias along the
    track that a smoothed velocity of 1.5 mm/s one-sigma does not allow for.
    Bottom lock is lost (all axes invalid, NaN) when the vertical altitude of the DVL over the floor is outside
    ``[min_altitude_m, max_altitude_m]`` or during random dropouts.
    """
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    s = truth.state(t)
    r = np.array(cfg.lever_arm_m)
    R_bd = rotation_from_rpy(np.array(cfg.rotation_rpy_deg) * DEG)
    v = dvl_velocity(s.vel_n, s.att, s.omega_b, r, R_bd)
    p = _sensor_pos(s, r)
    alt = world.floor_at(p[:, 0], p[:, 1]) - p[:, 2]
    valid = (alt <= cfg.max_altitude_m) & (alt >= cfg.min_altitude_m)
    if not cfg.noiseless:
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        v = v * (1.0 + cfg.scale_error) + rng.standard_normal(v.shape) * (cfg.sigma_m_s + cfg.sigma_per_speed * speed)
        valid &= ~_dropouts(t, cfg.dropout_rate_hz, cfg.dropout_mean_s, rng)
    v = np.where(valid[:, None], v, np.nan)
    spec = DvlSpec(
        file="dvl.csv",
        mount=Mount(lever_arm_m=cfg.lever_arm_m, rotation_rpy_deg=cfg.rotation_rpy_deg),
        rate_hz=cfg.rate_hz,
        sigma_m_s=max(cfg.sigma_m_s, 1e-6),
        sigma_per_speed=cfg.sigma_per_speed,
        scale_sigma=0.0 if cfg.noiseless else cfg.scale_error,
        max_altitude_m=cfg.max_altitude_m,
    )
    return DvlSamples(t, v, np.repeat(valid[:, None], 3, axis=1)), spec


def simulate_depth(
    truth: TruthTrajectory, cfg: DepthSimConfig, rng: np.random.Generator
) -> tuple[DepthSamples, DepthSpec]:
    """Pressure depth of the sensor at its lever arm: ``down + (R_nb r)_z`` + bias + white noise."""
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    s = truth.state(t)
    d = depth_of_sensor(s.pos_n, s.att, np.array(cfg.lever_arm_m))
    if not cfg.noiseless:
        d = d + cfg.bias_m + rng.standard_normal(t.size) * cfg.sigma_m
    spec = DepthSpec(
        file="depth.csv",
        mount=Mount(lever_arm_m=cfg.lever_arm_m),
        rate_hz=cfg.rate_hz,
        sigma_m=max(cfg.sigma_m, 1e-6),
    )
    return DepthSamples(t, d), spec


def compass_deviation(yaw: F64, coeffs_deg: tuple[float, float, float, float]) -> F64:
    """Heading-dependent compass deviation, rad: ``B sin h + C cos h + D sin 2h + E cos 2h``.

    The classical semicircular (B, C) and quadrantal (D, E) deviation of a magnetic compass on a vehicle with hard-
    and soft-iron (Bowditch, *The American Practical Navigator*, 2002, ch. 6, the coefficients A-E).
    """
    b, c, d, e = (x * DEG for x in coeffs_deg)
    return b * np.sin(yaw) + c * np.cos(yaw) + d * np.sin(2 * yaw) + e * np.cos(2 * yaw)


def simulate_heading(
    truth: TruthTrajectory, cfg: HeadingSimConfig, rng: np.random.Generator
) -> tuple[HeadingSamples, HeadingSpec]:
    """Compass heading = yaw + deviation(yaw) + white noise, wrapped to [-pi, pi)."""
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    yaw = truth.state(t).rpy[:, 2]
    if not cfg.noiseless:
        yaw = yaw + compass_deviation(yaw, cfg.deviation_deg) + rng.standard_normal(t.size) * cfg.sigma_deg * DEG
    # the deviation is declared by its size (the largest coefficient) as the one-sigma of an uncalibrated compass
    dev = 0.0 if cfg.noiseless else float(np.max(np.abs(cfg.deviation_deg)))
    spec = HeadingSpec(
        file="heading.csv", rate_hz=cfg.rate_hz, sigma_deg=max(cfg.sigma_deg, 1e-6), deviation_sigma_deg=dev
    )
    return HeadingSamples(t, wrap_angle(yaw)), spec


def simulate_mru(
    truth: TruthTrajectory, cfg: MruSimConfig, rng: np.random.Generator
) -> tuple[AttitudeSamples, AttitudeSpec]:
    """MRU roll and pitch with white noise; yaw is NaN (an MRU gives no heading)."""
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    rpy = truth.state(t).rpy.copy()
    if not cfg.noiseless:
        rpy[:, :2] += rng.standard_normal((t.size, 2)) * cfg.sigma_deg * DEG
    rpy[:, 2] = np.nan
    spec = AttitudeSpec(file="attitude.csv", rate_hz=cfg.rate_hz, sigma_deg=max(cfg.sigma_deg, 1e-6))
    return AttitudeSamples(t, rpy), spec


def altimeter_range(world: World, pos_n: F64, att, lever: F64, *, iterations: int = 4) -> F64:
    """Exact range (m) along the body +z axis from the transducer at ``lever`` to the floor height field.

    For a plane the first step is exact; on relief a fixed-point iteration on the height along the ray converges
    for slopes well below the ray's inclination.
    """
    p = pos_n + att.apply(lever)
    z_n = att.apply(np.array([0.0, 0.0, 1.0]))
    cz = np.maximum(z_n[:, 2], 1e-3)
    r = (world.floor_at(p[:, 0], p[:, 1]) - p[:, 2]) / cz
    for _ in range(iterations):
        q = p + r[:, None] * z_n
        r = (world.floor_at(q[:, 0], q[:, 1]) - p[:, 2]) / cz
    return r


def simulate_altimeter(
    truth: TruthTrajectory, world: World, cfg: AltimeterSimConfig, rng: np.random.Generator
) -> tuple[AltimeterSamples, AltimeterSpec]:
    """Altimeter range along body +z to the floor (objects included) + white noise; invalid beyond max range."""
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    s = truth.state(t)
    r = altimeter_range(world, s.pos_n, s.att, np.array(cfg.lever_arm_m))
    if not cfg.noiseless:
        r = r + rng.standard_normal(t.size) * cfg.sigma_m
    valid = (r > 0) & (r <= cfg.max_range_m)
    r = np.where(valid, r, np.nan)
    spec = AltimeterSpec(
        file="altimeter.csv",
        mount=Mount(lever_arm_m=cfg.lever_arm_m),
        rate_hz=cfg.rate_hz,
        sigma_m=max(cfg.sigma_m, 1e-6),
    )
    return AltimeterSamples(t, r, valid), spec


def simulate_usbl(
    truth: TruthTrajectory, cfg: UsblSimConfig, rng: np.random.Generator
) -> tuple[PositionFixes, PositionSpec, NDArray[np.bool_]]:
    """USBL fixes of the transponder at its lever arm (:func:`auvnav.sensors.position.position_model`).

    Each fix has isotropic noise of sigma ``sigma_m + sigma_per_range * range`` (slant range from the surface
    transceiver), and reports that covariance; with probability ``outlier_probability`` a fix is moved by an extra
    ``outlier_sigma_m`` per axis (its reported covariance unchanged: the filter must gate it), and with
    ``dropout_probability`` it is lost. Returns the fixes, their ``[position]`` spec and which fixes are outliers.
    """
    t = sample_times(truth.t0, truth.t1, cfg.rate_hz)
    s = truth.state(t)
    r = np.array(cfg.lever_arm_m, dtype=np.float64)
    R = s.att.as_matrix()
    p = np.array([position_model(s.pos_n[i], R[i], r)[0] for i in range(t.size)]).reshape(-1, 3)
    rng_m = np.linalg.norm(p - np.array(cfg.transceiver_n_m), axis=1)
    sig = np.full(t.size, max(cfg.sigma_m, 1e-3)) if cfg.noiseless else cfg.sigma_m + cfg.sigma_per_range * rng_m
    sig = np.maximum(sig, 1e-3)
    outlier = np.zeros(t.size, dtype=bool)
    keep = np.ones(t.size, dtype=bool)
    if not cfg.noiseless:
        p = p + rng.standard_normal(p.shape) * sig[:, None]
        outlier = rng.random(t.size) < cfg.outlier_probability
        p = p + outlier[:, None] * rng.standard_normal(p.shape) * cfg.outlier_sigma_m
        keep = rng.random(t.size) >= cfg.dropout_probability
    cov = np.eye(3)[None] * (sig**2)[:, None, None]
    spec = PositionSpec(
        file="position.csv",
        mount=Mount(lever_arm_m=cfg.lever_arm_m, time_offset_s=-cfg.latency_s),
        kind="usbl",
        rate_hz=cfg.rate_hz,
    )
    return PositionFixes(t[keep], p[keep], cov[keep]), spec, outlier[keep]
