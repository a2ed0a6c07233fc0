"""Truth trajectory: closed forms and internal consistency (specific force, angular rate, derivatives)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.geometry import rotation_from_rpy
from auvnav.sim import CircleCurve, TrajectoryConfig, TruthTrajectory, plan_path
from auvnav.units import G0


def test_constant_turn_closed_form_coordinated():
    # circle of radius R at speed v = R w, coordinated turn (roll_gain = 1): bank tan(phi) = v w / g
    R, w = 10.0, 0.05
    tr = TruthTrajectory(CircleCurve((0.0, 0.0, 5.0), R, w, t1=200.0), roll_gain=1.0)
    t = np.linspace(0.0, 200.0, 57)
    s = tr.state(t)
    v = R * w
    phi = math.atan(v * w / G0)
    np.testing.assert_allclose(s.rpy[:, 0], phi, atol=1e-12)
    np.testing.assert_allclose(s.rpy[:, 1], 0.0, atol=1e-12)
    # yaw = course = w t + pi/2 (tangent of a clockwise circle starting north of... phase 0)
    yaw = (w * t + math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(np.angle(np.exp(1j * (s.rpy[:, 2] - yaw))), 0.0, atol=1e-12)
    # angular rate: (0, w sin phi, w cos phi); specific force: (0, 0, -sqrt(g^2 + (v w)^2))
    np.testing.assert_allclose(s.omega_b, np.tile([0.0, w * math.sin(phi), w * math.cos(phi)], (t.size, 1)), atol=1e-13)
    f = math.hypot(G0, v * w)
    np.testing.assert_allclose(s.accel_b, np.tile([0.0, 0.0, -f], (t.size, 1)), atol=1e-12)


def test_constant_turn_closed_form_level():
    # level turn (no roll): centripetal acceleration v w to starboard, gravity on z, yaw rate w on z
    R, w = 8.0, -0.1  # anticlockwise: centre to port
    tr = TruthTrajectory(CircleCurve((1.0, 2.0, 3.0), R, w, t1=100.0), roll_gain=0.0)
    s = tr.state(np.linspace(0, 100, 33))
    np.testing.assert_allclose(s.omega_b, np.tile([0.0, 0.0, w], (33, 1)), atol=1e-13)
    np.testing.assert_allclose(s.accel_b, np.tile([0.0, R * w * w * np.sign(w), -G0], (33, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(s.vel_n, axis=1), abs(R * w), rtol=1e-12)


@pytest.mark.parametrize("pattern", ["lawnmower", "loops", "figure8"])
def test_planned_path_is_dynamically_consistent(pattern):
    cfg = TrajectoryConfig(pattern=pattern)
    tr = plan_path((4.0, 46.0, 4.0, 16.0), cfg, duration_s=240.0, floor_down=3.5)
    t = np.linspace(5.0, 235.0, 400)
    h = 1e-4
    s, sp, sm = tr.state(t), tr.state(t + h), tr.state(t - h)
    # velocity and acceleration are the derivatives of position and velocity
    np.testing.assert_allclose((sp.pos_n - sm.pos_n) / (2 * h), s.vel_n, atol=1e-6)
    np.testing.assert_allclose((sp.vel_n - sm.vel_n) / (2 * h), s.acc_n, atol=1e-6)
    # angular rate equals the attitude derivative: R(t+h) = R(t) exp(omega h)
    rotvec = (sm.att.inv() * sp.att).as_rotvec() / (2 * h)
    np.testing.assert_allclose(rotvec, s.omega_b, atol=1e-7)
    # specific force = R_bn (a - g)
    f = s.att.inv().apply(s.acc_n - [0.0, 0.0, G0])
    np.testing.assert_allclose(f, s.accel_b, atol=1e-12)
    speed = np.linalg.norm(s.vel_n[:, :2], axis=1)
    assert speed.min() > 0.3 and speed.max() < 0.85
    assert np.all(s.pos_n[:, 0] > 3.5) and np.all(s.pos_n[:, 0] < 46.5)
    assert np.all(s.pos_n[:, 1] > 3.5) and np.all(s.pos_n[:, 1] < 16.5)
    # depth changes and turns
    assert np.ptp(s.pos_n[:, 2]) > 0.5
    assert np.abs(s.omega_b[:, 2]).max() > 0.1


def test_euler_convention_matches_geometry():
    tr = plan_path((0.0, 40.0, 0.0, 20.0), TrajectoryConfig(pattern="figure8"), duration_s=60.0, floor_down=5.0)
    s = tr.state(np.array([3.0, 17.0]))
    np.testing.assert_allclose(rotation_from_rpy(s.rpy).as_matrix(), s.att.as_matrix(), atol=1e-14)


def test_sample_gives_types_trajectory():
    tr = TruthTrajectory(CircleCurve((0.0, 0.0, 5.0), 5.0, 0.1, t1=10.0))
    traj = tr.sample(10.0)
    assert len(traj) == 101 and traj.t[-1] == pytest.approx(10.0)
    np.testing.assert_allclose(traj.vel_n, tr.state(traj.t).vel_n)


def test_noiseless_imu_integrates_back_to_the_truth():
    # strapdown integration (attitude by the rotation vector of the mean rate, velocity and position by the
    # trapezoid rule) of exact 200 Hz rate samples stays on the truth: the IMU is dynamically consistent
    from scipy.spatial.transform import Rotation

    tr = plan_path((4.0, 46.0, 4.0, 16.0), TrajectoryConfig(pattern="loops"), duration_s=60.0, floor_down=3.5)
    dt = 0.005
    t = np.arange(0.0, 60.0 + dt / 2, dt)
    s = tr.state(t)
    att = s.att[0]
    vel = s.vel_n[0].copy()
    pos = s.pos_n[0].copy()
    g = np.array([0.0, 0.0, G0])
    f_prev = att.apply(s.accel_b[0]) + g
    for k in range(1, t.size):
        att = att * Rotation.from_rotvec(0.5 * (s.omega_b[k - 1] + s.omega_b[k]) * dt)
        f = att.apply(s.accel_b[k]) + g
        vel_new = vel + 0.5 * (f_prev + f) * dt
        pos = pos + 0.5 * (vel + vel_new) * dt
        vel, f_prev = vel_new, f
    assert np.linalg.norm(pos - s.pos_n[-1]) < 0.02
    assert np.linalg.norm(vel - s.vel_n[-1]) < 1e-3
    assert (att.inv() * s.att[-1]).magnitude() < 1e-5
