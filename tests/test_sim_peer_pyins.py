"""Agreement with a peer: pyins (nmayorov/pyins) synthesises the IMU of the same truth within its Earth model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.sim import TrajectoryConfig, plan_path

pyins_sim = pytest.importorskip("pyins.sim")
pyins_transform = pytest.importorskip("pyins.transform")

EARTH_RATE = 7.292115e-5  # rad/s (WGS84)


def test_imu_matches_pyins_generate_imu():
    tr = plan_path((4.0, 46.0, 4.0, 16.0), TrajectoryConfig(pattern="figure8"), duration_s=60.0, floor_down=3.5)
    t = np.arange(0.0, 60.0, 0.01)
    s = tr.state(t)
    lat0 = 43.0
    lla = pyins_transform.perturb_lla(np.tile([lat0, 5.0, 0.0], (t.size, 1)), s.pos_n)
    rph = np.degrees(s.rpy)
    rph[:, 2] = np.degrees(np.unwrap(s.rpy[:, 2])) % 360.0
    _, imu = pyins_sim.generate_imu(t, lla, rph, s.vel_n, sensor_type="rate")
    gyro = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    accel = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()
    inner = slice(100, -100)  # pyins differentiates splines: skip a second at each end
    # pyins measures rotation relative to inertial space: remove the Earth rate seen in the body
    lat = math.radians(lat0)
    w_ie_b = s.att.inv().apply([EARTH_RATE * math.cos(lat), 0.0, -EARTH_RATE * math.sin(lat)])
    dg = np.linalg.norm(gyro - w_ie_b - s.omega_b, axis=1)[inner]
    assert np.max(dg) < 0.05 * math.pi / 180 / 3600  # 0.05 deg/h: transport rate and spline error
    # specific force: equal up to the constant difference of the gravity models (standard g vs WGS84 normal gravity)
    da = (accel - s.accel_b)[inner]
    offset = np.median(da, axis=0)
    assert abs(offset[0]) < 1e-3 and abs(offset[1]) < 1e-3 and 0.0 < offset[2] < 5e-3
    assert np.max(np.linalg.norm(da - offset, axis=1)) < 5e-3
