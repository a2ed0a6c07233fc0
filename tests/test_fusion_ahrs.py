"""Attitude-only AHRS for an IMU without aiding, on a simulated bundle stripped to its IMU (truth known)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion import FusionConfig, InitialState, build_problem, estimate, initial_state
from auvnav.fusion.ahrs import accelerometer_tilt
from auvnav.geometry import interp_rotations


@pytest.fixture(scope="module")
def imu_only():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=180.0)
    b = simulate(cfg, seed=5).bundle
    return dataclasses.replace(b, dvl=None, depth=None, heading=None, attitude=None, altimeter=None)


def _tilt_err_deg(traj, truth):
    R = interp_rotations(truth.t, truth.att, traj.t)
    e = (traj.att * R.inv()).as_rotvec()  # small rotation in n
    return np.degrees(np.hypot(e[:, 0], e[:, 1]))


def test_accelerometer_tilt_is_the_truths_roll_and_pitch(imu_only):
    tilt = accelerometer_tilt(imu_only.imu, imu_only.meta.imu)
    R = interp_rotations(imu_only.truth.t, imu_only.truth.att, tilt.t)
    rpy = R.as_euler("ZYX")[:, ::-1]
    assert np.all(np.isnan(tilt.rpy[:, 2])) and len(tilt) > 100
    err = np.degrees(np.abs(tilt.rpy[:, :2] - rpy[:, :2]))
    # a tilt sensor only while the vehicle does not accelerate: the turns and the start tilt it by about a / g
    assert np.percentile(err, 90) < 0.7 and err.max() < 2.5


def test_ahrs_levels_a_wrong_start_that_free_inertial_keeps(imu_only):
    b = imu_only
    init = initial_state(b)
    wrong = InitialState(init.t, init.pos_n, init.vel_n, Rotation.from_euler("x", 3.0, degrees=True) * init.att, "x")
    cfg = FusionConfig(init_tilt_sigma_deg=5.0)
    prob = build_problem(b, cfg, sensors=["imu"], initial=wrong)
    ahrs = estimate(prob, backend="ahrs")
    free = estimate(prob, backend="eskf")  # no aiding at all: free inertial from the same start
    e_ahrs = _tilt_err_deg(ahrs.trajectory, b.truth)
    e_free = _tilt_err_deg(free.trajectory, b.truth)
    n = len(e_ahrs)
    assert e_ahrs[n // 2 :].max() < 0.5
    assert np.median(e_free[n // 2 :]) > 2.0
    assert ahrs.diagnostics["attitude_tilt"].accepted > 100
    # the position is not estimated: held at the start
    assert np.all(ahrs.trajectory.pos_n == ahrs.trajectory.pos_n[0])
