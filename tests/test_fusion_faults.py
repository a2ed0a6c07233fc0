"""Sensor faults are normal: planted outliers are gated (and only they), a 60 s DVL dropout and a 5 s IMU time gap
are survived with growing, honest covariance."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.fusion import FusionConfig, run_filter
from auvnav.geometry import interp_vectors
from auvnav.types import DepthSamples, DvlSamples, HeadingSamples, ImuSamples
from test_fusion_truth import make_bundle


def _herr(est, truth):
    pt = interp_vectors(truth.t, truth.pos_n, est.t)
    return np.linalg.norm(est.pos_n[:, :2] - pt[:, :2], axis=1)


def _sd_at(traj, t):
    k = int(np.argmin(np.abs(traj.t - t)))
    return float(np.sqrt(np.trace(traj.pos_cov_n[k, :2, :2])))


@pytest.fixture(scope="module")
def base():
    return make_bundle(240.0, seed=7)


@pytest.fixture(scope="module")
def clean(base):
    return run_filter(base, FusionConfig())


def test_planted_outliers_are_rejected_and_clean_data_kept(base, clean):
    rng = np.random.default_rng(11)
    b = base
    dv = np.array(b.dvl.vel_d)
    i_dvl = np.sort(rng.choice(np.arange(20, len(b.dvl) - 5), 8, replace=False))
    dv[i_dvl] += [0.5, -0.4, 0.3]
    dz = np.array(b.depth.depth)
    i_dep = np.sort(rng.choice(np.arange(20, len(b.depth) - 5), 8, replace=False))
    dz[i_dep] += 1.5
    yaw = np.array(b.heading.yaw)
    i_hdg = np.sort(rng.choice(np.arange(20, len(b.heading) - 5), 8, replace=False))
    yaw[i_hdg] = np.angle(np.exp(1j * (yaw[i_hdg] + np.deg2rad(25.0))))
    bad = dataclasses.replace(
        b,
        dvl=DvlSamples(b.dvl.t, dv, b.dvl.valid),
        depth=DepthSamples(b.depth.t, dz),
        heading=HeadingSamples(b.heading.t, yaw),
    )
    r = run_filter(bad, FusionConfig())
    for sensor, idx, t in (("dvl", i_dvl, b.dvl.t), ("depth", i_dep, b.depth.t), ("heading", i_hdg, b.heading.t)):
        planted = t[idx]
        got = r.rejected_t.get(sensor, np.zeros(0))
        # every planted outlier is refused by the gate ...
        assert np.all(np.min(np.abs(got[None, :] - planted[:, None]), axis=1) < 1e-5), sensor
        # ... and hardly anything else: what the clean run refuses (a 1e-4 gate on ~2400 samples) plus at most one
        assert r.rejected[sensor] <= len(idx) + clean.rejected.get(sensor, 0) + 1
        assert r.reasons[sensor].get("gate", 0) == r.rejected[sensor]
    # and the estimate is as good as without the outliers
    assert _herr(r.trajectory, b.truth)[-1] < _herr(clean.trajectory, b.truth)[-1] + 0.05
    # the gate only sees the clean data's expected false alarms
    for sensor in ("dvl", "depth", "heading"):
        assert clean.rejected.get(sensor, 0) <= 3


def test_gating_off_takes_the_outliers(base):
    b = base
    dv = np.array(b.dvl.vel_d)
    dv[100:110] += [0.5, -0.4, 0.3]
    r = run_filter(dataclasses.replace(b, dvl=DvlSamples(b.dvl.t, dv, b.dvl.valid)), FusionConfig(gate=False))
    assert r.rejected.get("dvl", 0) == 0 and r.accepted["dvl"] == len(b.dvl)


def test_sixty_second_dvl_dropout_is_survived_with_growing_covariance(base, clean):
    b = base
    valid = np.array(b.dvl.valid)
    drop = (b.dvl.t > 90.0) & (b.dvl.t < 150.0)
    valid[drop] = False
    vel = np.where(valid, b.dvl.vel_d, np.nan)
    r = run_filter(dataclasses.replace(b, dvl=DvlSamples(b.dvl.t, vel, valid)), FusionConfig())
    tr = r.trajectory
    assert r.reasons["dvl"]["no_lock"] == int(drop.sum())
    sd_in, sd_out = _sd_at(tr, 90.0), _sd_at(tr, 150.0)
    assert sd_out > 3 * sd_in  # uncertainty grows while there is no DVL ...
    assert _sd_at(tr, 200.0) < sd_out  # ... and shrinks again once it is back? (position is not observable:
    # it stays about constant; velocity and attitude come back)
    e = _herr(tr, b.truth)
    k = int(np.argmin(np.abs(tr.t - 150.0)))
    # honest: the error at the end of the dropout is inside 3 sigma
    assert e[k] < 3 * sd_out
    assert e[-1] < 0.02 * b.truth.distance
    assert r.rejected.get("dvl", 0) <= 3


def test_five_second_imu_gap_is_survived_with_growing_covariance(base, clean):
    b = base
    keep = (b.imu.t < 100.0) | (b.imu.t > 105.0)
    imu = ImuSamples(b.imu.t[keep], b.imu.gyro_b[keep], b.imu.accel_b[keep])
    r = run_filter(dataclasses.replace(b, imu=imu), FusionConfig())
    tr = r.trajectory
    k0 = int(np.argmin(np.abs(tr.t - 100.0)))
    k1 = int(np.argmin(np.abs(tr.t - 104.99)))
    vs0 = np.sqrt(np.trace(tr.vel_cov_n[k0]))
    vs1 = np.sqrt(np.trace(clean.trajectory.vel_cov_n[k1]))
    assert np.sqrt(np.trace(tr.vel_cov_n[k1])) > vs1  # more uncertain than with the IMU
    assert np.isfinite(tr.pos_n).all()
    assert vs0 > 0
    e = _herr(tr, b.truth)
    assert e.max() < 0.5
    assert e[-1] < 0.02 * b.truth.distance
