"""The error-state filter end to end on the analytic truth generator."""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.errors import EstimationError
from auvnav.fusion import FusionConfig, constant_velocity, dead_reckoning, ins_only, run_filter
from auvnav.geometry import interp_vectors
from auvnav.types import MissionBundle, MissionMeta
from test_fusion_truth import make_bundle


def _herr(est, truth):
    pt = interp_vectors(truth.t, truth.pos_n, est.t)
    return np.linalg.norm(est.pos_n[:, :2] - pt[:, :2], axis=1)


@pytest.fixture(scope="module")
def noisy():
    b = make_bundle(180.0, seed=2)
    return b, run_filter(b, FusionConfig(), smooth=True)


def test_noiseless_simulation_gives_near_zero_error():
    b = make_bundle(60.0, noise=False)
    r = run_filter(b, FusionConfig())
    e = _herr(r.trajectory, b.truth)
    assert e.max() < 2e-3
    dang = (r.trajectory.att * interp_rot(b.truth, r.trajectory.t).inv()).magnitude().max()
    assert dang < 1e-4


def interp_rot(truth, t):
    from auvnav.geometry import interp_rotations

    return interp_rotations(truth.t, truth.att, t)


def test_dvl_depth_heading_beats_one_percent_and_baselines(noisy):
    b, r = noisy
    dist = b.truth.distance
    e = _herr(r.trajectory, b.truth)
    assert e[-1] < 0.01 * dist
    assert _herr(ins_only(b), b.truth)[-1] > 10 * e[-1]
    assert _herr(dead_reckoning(b), b.truth)[-1] < 0.02 * dist
    assert _herr(constant_velocity(b), b.truth)[-1] < 0.02 * dist
    assert r.accepted["dvl"] == len(b.dvl)
    assert r.accepted["depth"] + r.rejected.get("depth", 0) == len(b.depth)


def test_covariance_is_symmetric_positive_definite(noisy):
    _, r = noisy
    for c in (r.trajectory.pos_cov_n, r.trajectory.vel_cov_n, r.trajectory.att_cov):
        assert np.allclose(c, np.swapaxes(c, 1, 2))
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_smoother_never_worse_than_filter(noisy):
    b, r = noisy
    ef = _herr(r.trajectory, b.truth)
    es = _herr(r.smoothed, b.truth)
    assert np.sqrt(np.mean(es**2)) <= np.sqrt(np.mean(ef**2))
    assert np.all(
        r.smoothed.pos_cov_n.diagonal(axis1=1, axis2=2) <= r.trajectory.pos_cov_n.diagonal(axis1=1, axis2=2) + 1e-12
    )


def test_output_at_extra_times_does_not_change_estimate(noisy):
    b, r = noisy
    tq = np.linspace(b.imu.t[0] + 0.01, b.imu.t[-1] - 0.01, 777)
    out = r.at(tq)
    assert out.t.shape == (777,)
    # the interpolated track lies between its neighbours and the filter itself is untouched
    r2 = run_filter(b, FusionConfig())
    assert np.array_equal(r2.trajectory.pos_n, r.trajectory.pos_n)
    assert np.allclose(out.pos_n, interp_vectors(r.trajectory.t, r.trajectory.pos_n, tq))


def test_no_imu_is_an_estimation_error():
    with pytest.raises(EstimationError, match="run_filter: the bundle has no IMU stream"):
        run_filter(MissionBundle(meta=MissionMeta()), FusionConfig())


def test_heading_crossing_plus_minus_pi_is_wrapped():
    """The same mission turned by 180 deg about down (heading crossing +-pi all the time) gives the same error."""
    import dataclasses

    from scipy.spatial.transform import Rotation

    from auvnav.types import HeadingSamples, Trajectory

    b = make_bundle(120.0, seed=9)
    Rz = Rotation.from_euler("z", np.pi)
    tr = b.truth
    M = Rz.as_matrix()
    truth = Trajectory(tr.t, tr.pos_n @ M.T, Rz * tr.att, vel_n=tr.vel_n @ M.T, name="truth")
    yaw = np.angle(np.exp(1j * (b.heading.yaw + np.pi)))
    assert np.any(np.abs(np.diff(yaw)) > np.pi)  # the compass wraps during the mission
    turned = dataclasses.replace(b, truth=truth, heading=HeadingSamples(b.heading.t, yaw))
    e0 = _herr(run_filter(b, FusionConfig()).trajectory, b.truth)
    r = run_filter(turned, FusionConfig())
    e1 = _herr(r.trajectory, truth)
    assert r.rejected.get("heading", 0) <= 3
    assert abs(e1[-1] - e0[-1]) < 0.02
    assert e1.max() < 2 * e0.max() + 0.05


def test_zero_velocity_updates_hold_a_stationary_vehicle():
    """A still vehicle with a noisy tactical IMU and no DVL: ZUPTs keep the position within centimetres."""
    from auvnav.types import ImuSamples, ImuSpec, Trajectory
    from auvnav.units import DEG_PER_SQRT_H, G0, M_PER_S_PER_SQRT_H

    rng = np.random.default_rng(0)
    spec = ImuSpec(rate_hz=100.0, gyro_arw_deg_sqrt_h=0.05, accel_vrw_m_s_sqrt_h=0.03)
    t = np.arange(0.0, 120.0, 0.01)
    g = rng.normal(0, 0.05 * DEG_PER_SQRT_H * 10, (t.size, 3))
    a = np.array([0, 0, -G0]) + rng.normal(0, 0.03 * M_PER_S_PER_SQRT_H * 10, (t.size, 3))
    from scipy.spatial.transform import Rotation

    truth = Trajectory(t[[0, -1]], np.zeros((2, 3)), Rotation.identity(2), vel_n=np.zeros((2, 3)), name="truth")
    b = MissionBundle(meta=MissionMeta(imu=spec), imu=ImuSamples(t, g, a), truth=truth)
    free = run_filter(b, FusionConfig())
    r = run_filter(b, FusionConfig(zupt=True))
    assert r.accepted["zupt"] >= 100
    assert np.abs(r.trajectory.pos_n).max() < 0.05
    assert np.abs(free.trajectory.pos_n).max() > 5 * np.abs(r.trajectory.pos_n).max()


def test_earth_rotation_needs_the_origin_latitude():
    b = make_bundle(5.0)
    with pytest.raises(EstimationError, match=r"fusion.earth_rotation needs mission.origin_lat_deg"):
        run_filter(b, FusionConfig(earth_rotation=True))


def test_output_times_have_no_near_duplicates_when_the_imu_starts_off_the_sensor_clocks():
    """The epochs were the measurement times plus a regular ``max_segment_s`` grid from the first IMU sample; a
    grid point drifted against the sensors' clocks and landed microseconds from a measurement (St Pere: 108 pairs
    under 0.1 ms, e.g. 0.541992 / 0.542, which evo mis-pairs). Planted: IMU from 0.015 s, aids on 0.1 s."""
    import dataclasses

    from auvnav.types import ImuSamples

    b = make_bundle(60.0, noise=False)
    k = 3  # first IMU sample at 0.015 s: the old grid's step was 59.985 / 120 = 0.499875 s
    b = dataclasses.replace(b, imu=ImuSamples(t=b.imu.t[k:], gyro_b=b.imu.gyro_b[k:], accel_b=b.imu.accel_b[k:]))
    r = run_filter(b, FusionConfig())
    t = r.trajectory.t
    aids = np.unique(np.concatenate([b.dvl.t, b.depth.t, b.heading.t, b.imu.t[[0, -1]]]))
    aids = aids[(aids >= b.imu.t[0]) & (aids <= b.imu.t[-1])]
    assert np.diff(t).min() >= 1e-3  # strictly increasing, at least a millisecond apart (the aids' own spacing)
    # the aids leave no gap over max_segment_s: the epochs are the measurement times, each once
    np.testing.assert_array_equal(t, aids)
    assert _herr(r.trajectory, b.truth).max() < 2e-3


def test_segment_grid_splits_only_the_long_gaps_into_equal_parts():
    from auvnav.fusion.filter import _segment_grid

    t = np.array([0.015, 0.1, 0.2, 2.3, 2.4, 2.9, 3.5])
    g = _segment_grid(t, 0.5)
    # 0.2 -> 2.3 (2.1 s) in 5 parts of 0.42 s; 2.9 -> 3.5 (0.6 s) in 2 of 0.3 s; 2.4 -> 2.9 (exactly 0.5) untouched
    np.testing.assert_allclose(g, [0.62, 1.04, 1.46, 1.88, 3.2], rtol=0, atol=1e-12)
    T = np.union1d(t, g)
    assert np.diff(T).max() <= 0.5 + 1e-12 and np.diff(T).min() >= np.diff(t).min()
    assert _segment_grid(np.array([0.0, 0.4]), 0.5).size == 0
    # IMU alone (no aids): the one gap is split as the former regular grid split it
    np.testing.assert_allclose(_segment_grid(np.array([0.0, 10.0]), 0.5), np.linspace(0, 10, 21)[1:-1], atol=1e-12)
