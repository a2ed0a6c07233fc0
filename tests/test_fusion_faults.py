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


# ---- gate lock-out after a fault (issue 16): detect, recover or drop, and never do worse than dead reckoning ----


@pytest.fixture(scope="module")
def short():
    return make_bundle(120.0, seed=3)


def _ate(traj, truth):
    from auvnav.eval import evaluate

    return evaluate(traj, truth, align="none").to_dict()["ate_m"]


def _check_not_worse_than_dr(b, r):
    from auvnav.fusion import dead_reckoning

    dr = _ate(dead_reckoning(b), b.truth)
    assert _ate(r.trajectory, b.truth) <= dr
    assert _ate(r.smoothed, b.truth) <= dr


def test_one_gyro_sample_of_30_rad_s_is_recovered_from_the_aids(short):
    b = short
    g = np.array(b.imu.gyro_b)
    g[int(np.searchsorted(b.imu.t, 60.0)), 2] = 30.0  # 0.15 rad of yaw in one 5 ms sample
    bad = dataclasses.replace(b, imu=ImuSamples(b.imu.t, g, b.imu.accel_b))
    r = run_filter(bad, FusionConfig(), smooth=True)
    acts = [(lk.sensor, lk.action) for lk in r.lockouts]
    assert acts and acts[0][1] == "recovered_attitude_velocity"
    assert 60.0 < r.lockouts[0].t < 63.0  # within seconds
    assert sum(v.get("recovered", 0) for v in r.reasons.values()) >= 1
    # after the recovery the filter takes the aids again: hardly any refusals beyond the lock-out run
    assert r.rejected.get("dvl", 0) <= 20 and r.rejected.get("heading", 0) <= 20
    e = _herr(r.trajectory, b.truth)
    assert e[r.trajectory.t > 70.0].max() < 0.5
    _check_not_worse_than_dr(bad, r)


def test_thirty_second_imu_gap_is_bridged_by_the_aids(short):
    b = short
    keep = (b.imu.t < 45.0) | (b.imu.t > 75.0)
    bad = dataclasses.replace(b, imu=ImuSamples(b.imu.t[keep], b.imu.gyro_b[keep], b.imu.accel_b[keep]))
    r = run_filter(bad, FusionConfig(), smooth=True)
    assert r.rejected.get("dvl", 0) <= 5 and r.rejected.get("heading", 0) <= 5
    _check_not_worse_than_dr(bad, r)


def test_compass_flipped_by_180_deg_is_dropped_not_followed(short):
    b = short
    yaw = np.array(b.heading.yaw)
    flip = (b.heading.t > 60.0) & (b.heading.t < 70.0)
    yaw[flip] = np.angle(np.exp(1j * (yaw[flip] + np.pi)))
    bad = dataclasses.replace(b, heading=HeadingSamples(b.heading.t, yaw))
    r = run_filter(bad, FusionConfig(), smooth=True)
    acts = [lk.action for lk in r.lockouts if lk.sensor == "heading"]
    assert acts == ["dropped_inconsistent", "accepted_again"]
    # exactly the flipped samples are refused (the planted truth), the DVL is never refused for it
    got = r.rejected_t["heading"]
    assert got.size == int(flip.sum()) and np.allclose(got, b.heading.t[flip], atol=1e-5)
    assert r.rejected.get("dvl", 0) <= 2
    _check_not_worse_than_dr(bad, r)


def test_fusion_verdict_says_first_when_fusion_loses_and_why():
    from types import SimpleNamespace as NS

    from auvnav.fusion import Lockout
    from auvnav.pipeline import fusion_verdict

    def m(name, ate):
        return NS(name=name, ate_m=ate)

    fres = NS(lockouts=(), accepted={"heading": 100, "dvl": 50}, rejected={"heading": 20, "dvl": 0}, nis={})
    v = fusion_verdict([m("fused", 0.5), m("smoothed", 0.4), m("dead_reckoning", 0.3)], fres, "truth")
    assert v.startswith("FUSION LOSES to dead reckoning against the truth")
    assert "fused 0.500 m" in v and "dead reckoning 0.300 m" in v and "heading: 20 of 120 refused" in v
    assert "dvl" not in v.split("likely cause:")[1]
    assert fusion_verdict([m("fused", 0.2), m("smoothed", 0.2), m("dead_reckoning", 0.3)], fres, "truth") is None
    quiet = NS(lockouts=(Lockout(61.0, "heading", "dropped_inconsistent"),), accepted={}, rejected={}, nis={})
    v = fusion_verdict([m("fused", 0.5), m("dead_reckoning", 0.3)], quiet, "reference")
    assert "1 gate lock-out(s), first heading at 61.0 s (dropped_inconsistent)" in v
    agree = NS(lockouts=(), accepted={"heading": 10}, rejected={}, nis={"heading": np.ones(10)})
    assert "heading source" in fusion_verdict([m("smoothed", 0.5), m("dead_reckoning", 0.3)], agree, "truth")
