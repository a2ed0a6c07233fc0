"""A small analytic truth generator for the INS/fusion tests (exact IMU from closed-form derivatives), and its
own checks. Other ``test_fusion_*`` / ``test_ins_*`` files import :func:`make_bundle` from here."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from auvnav.sensors import depth_of_sensor, dvl_velocity, heading_of
from auvnav.types import (
    DepthSamples,
    DepthSpec,
    DvlSamples,
    DvlSpec,
    HeadingSamples,
    HeadingSpec,
    ImuSamples,
    ImuSpec,
    MissionBundle,
    MissionMeta,
    Mount,
    Trajectory,
)
from auvnav.units import DEG, DEG_PER_HOUR, DEG_PER_SQRT_H, G0, M_PER_S_PER_SQRT_H, MG

G_N = np.array([0.0, 0.0, G0])


def kinematics(t: np.ndarray, *, speed: float = 1.0, wobble: float = 1.0):
    """Closed-form smooth path: position, velocity, acceleration in n, attitude, body rate."""
    a1, w1 = 4.0 * wobble, 0.05
    a2, w2, c2 = 20.0 * wobble, 0.02, 0.3
    a3, w3, d0 = 1.0 * wobble, 0.03, 5.0
    b1 = speed
    p = np.stack([a1 * np.sin(w1 * t) + b1 * t, a2 * np.sin(w2 * t + c2), a3 * np.sin(w3 * t) + d0], axis=1)
    v = np.stack([a1 * w1 * np.cos(w1 * t) + b1, a2 * w2 * np.cos(w2 * t + c2), a3 * w3 * np.cos(w3 * t)], axis=1)
    a = np.stack(
        [-a1 * w1**2 * np.sin(w1 * t), -a2 * w2**2 * np.sin(w2 * t + c2), -a3 * w3**2 * np.sin(w3 * t)], axis=1
    )
    yaw = np.arctan2(v[:, 1], v[:, 0])
    yaw_d = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / (v[:, 0] ** 2 + v[:, 1] ** 2)
    r0, wr, q0, wq = 3.0 * DEG * wobble, 0.3, 2.0 * DEG * wobble, 0.2
    roll, roll_d = r0 * np.sin(wr * t), r0 * wr * np.cos(wr * t)
    pitch, pitch_d = q0 * np.sin(wq * t) + 1.0 * DEG, q0 * wq * np.cos(wq * t)
    att = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1))
    om = np.stack(
        [
            roll_d - np.sin(pitch) * yaw_d,
            np.cos(roll) * pitch_d + np.sin(roll) * np.cos(pitch) * yaw_d,
            -np.sin(roll) * pitch_d + np.cos(roll) * np.cos(pitch) * yaw_d,
        ],
        axis=1,
    )
    return p, v, a, att, om


def make_bundle(
    duration: float = 120.0,
    *,
    seed: int | None = 0,
    noise: bool = True,
    imu_rate: float = 200.0,
    dvl_rate: float = 5.0,
    depth_rate: float = 10.0,
    heading_rate: float = 10.0,
    imu_spec: ImuSpec | None = None,
    dvl_mount: Mount | None = None,
    speed: float = 1.0,
    wobble: float = 1.0,
) -> MissionBundle:
    """A mission with exact truth; noise (when ``noise``) drawn exactly as the filter models it."""
    rng = np.random.default_rng(seed)
    ispec = imu_spec or ImuSpec(
        rate_hz=imu_rate,
        gyro_arw_deg_sqrt_h=0.05,
        accel_vrw_m_s_sqrt_h=0.03,
        gyro_bias_instability_deg_h=0.5,
        accel_bias_instability_mg=0.05,
        bias_correlation_time_s=300.0,
        gyro_turn_on_bias_deg_h=1.0,
        accel_turn_on_bias_mg=0.2,
    )
    dmount = dvl_mount or Mount(lever_arm_m=(0.3, 0.0, 0.2), rotation_rpy_deg=(0.0, 0.0, 45.0))
    dspec = DvlSpec(rate_hz=dvl_rate, sigma_m_s=0.01, sigma_per_speed=0.0, mount=dmount)
    pspec = DepthSpec(rate_hz=depth_rate, sigma_m=0.02, mount=Mount(lever_arm_m=(-0.2, 0.0, -0.1)))
    hspec = HeadingSpec(rate_hz=heading_rate, sigma_deg=1.0)
    meta = MissionMeta(imu=ispec, dvl=dspec, depth=pspec, heading=hspec)
    ti = np.arange(0.0, duration + 1e-9, 1.0 / imu_rate)
    p, v, a, att, om = kinematics(ti, speed=speed, wobble=wobble)
    f_b = att.inv().apply(a - G_N)
    gyro, acc = om.copy(), f_b.copy()
    if noise:
        dt = 1.0 / imu_rate
        sg = ispec.gyro_arw_deg_sqrt_h * DEG_PER_SQRT_H
        sa = ispec.accel_vrw_m_s_sqrt_h * M_PER_S_PER_SQRT_H
        sbg, sba = ispec.gyro_bias_instability_deg_h * DEG_PER_HOUR, ispec.accel_bias_instability_mg * MG
        e = np.exp(-dt / ispec.bias_correlation_time_s)
        n = ti.size
        bg = np.empty((n, 3))
        ba = np.empty((n, 3))
        bg[0] = rng.normal(0, max(ispec.gyro_turn_on_bias_deg_h * DEG_PER_HOUR, sbg), 3)
        ba[0] = rng.normal(0, max(ispec.accel_turn_on_bias_mg * MG, sba), 3)
        wg = rng.normal(0, sbg * np.sqrt(1 - e * e), (n, 3))
        wa = rng.normal(0, sba * np.sqrt(1 - e * e), (n, 3))
        for k in range(1, n):
            bg[k] = e * bg[k - 1] + wg[k]
            ba[k] = e * ba[k - 1] + wa[k]
        gyro = gyro + bg + rng.normal(0, sg / np.sqrt(dt), (n, 3))
        acc = acc + ba + rng.normal(0, sa / np.sqrt(dt), (n, 3))
    imu = ImuSamples(ti, gyro, acc)
    truth = Trajectory(ti, p, att, vel_n=v, name="truth")

    def sub(rate: float, phase: float) -> np.ndarray:
        return np.arange(phase, duration - 1e-6, 1.0 / rate)

    td = sub(dvl_rate, 0.013)
    pd, vd, ad, attd, omd = kinematics(td, speed=speed, wobble=wobble)
    vel_d = dvl_velocity(vd, attd, omd, dmount.r_b, dmount.R_bs)
    if noise:
        vel_d = vel_d + rng.normal(0, dspec.sigma_m_s, vel_d.shape)
    dvl = DvlSamples(td, vel_d, np.ones((td.size, 3), bool))
    tz = sub(depth_rate, 0.021)
    pz, _, _, attz, _ = kinematics(tz, speed=speed, wobble=wobble)
    z = depth_of_sensor(pz, attz, pspec.mount.r_b)
    if noise:
        z = z + rng.normal(0, pspec.sigma_m, z.shape)
    depth = DepthSamples(tz, z)
    th = sub(heading_rate, 0.037)
    _, _, _, atth, _ = kinematics(th, speed=speed, wobble=wobble)
    yaw = np.asarray(heading_of(atth))
    if noise:
        yaw = np.angle(np.exp(1j * (yaw + rng.normal(0, hspec.sigma_deg * DEG, yaw.shape))))
    heading = HeadingSamples(th, yaw)
    return MissionBundle(meta=meta, imu=imu, dvl=dvl, depth=depth, heading=heading, truth=truth)


def speed_noise_dvl(b: MissionBundle, rng: np.random.Generator, sig0: float, sigk: float, *, speed: float):
    """``b``'s DVL times read with a speed-dependent noise: the exact DVL velocity at them (``kinematics`` at
    ``speed``, wobble 1) and ``N(0, sig0 + sigk |v|)`` per axis drawn from ``rng``; returns ``(exact, noise,
    sigma)``, ``sigma`` of shape (N, 1) (the DVL noise-at-speed tests of the ESKF side and the graph)."""
    _, vd, _, attd, omd = kinematics(b.dvl.t, speed=speed, wobble=1.0)
    mount = b.meta.dvl.mount
    exact = dvl_velocity(vd, attd, omd, mount.r_b, mount.R_bs)
    sig = sig0 + sigk * np.linalg.norm(exact, axis=1, keepdims=True)
    return exact, rng.standard_normal(exact.shape) * sig, sig


def test_generator_specific_force_is_consistent():
    """Integrating the generated IMU exactly (fine strapdown) reproduces the closed-form path."""
    from auvnav.ins import strapdown

    b = make_bundle(30.0, noise=False)
    tr = b.truth
    est = strapdown(b.imu, tr.pos_n[0], tr.vel_n[0], tr.att[0], t_out=tr.t[::200])
    err = np.linalg.norm(est.pos_n - tr.pos_n[::200], axis=1).max()
    assert err < 1e-4
    dang = (est.att * tr.att[::200].inv()).magnitude().max()
    assert dang < 1e-7


def test_generator_noise_is_seeded():
    a = make_bundle(5.0, seed=3)
    b = make_bundle(5.0, seed=3)
    c = make_bundle(5.0, seed=4)
    assert np.array_equal(a.imu.gyro_b, b.imu.gyro_b)
    assert not np.array_equal(a.imu.gyro_b, c.imu.gyro_b)
