"""The zigzag of a back-and-forth sector's opposite passes (``odometry.alternating_pairs``): planted on a
simulated sector scan of a vehicle at constant velocity, and measured on the Ping360 pool log (skip if absent)."""

from __future__ import annotations

import math

import numpy as np

from auvnav.geometry import se2_between
from auvnav.sonar import SonarConfig, sonar_relative_motions
from auvnav.sonar.odometry import constant_rate_trajectory, twist_of_motion
from auvnav.sonar.scans import planar_poses
from test_sonar_odometry import moving_mission


def _errors(rm, truth):
    out = []
    for k in range(len(rm)):
        pp = planar_poses(truth, np.array([rm.t0[k], rm.t1[k]]))
        out.append(rm.delta[k, :2] - se2_between(pp[0], pp[1])[:2])
    return np.array(out)


def test_uncompensated_opposite_passes_zigzag_and_the_constant_twist_removes_it():
    """Planted truth: a 135 deg back-and-forth sector (7.6 s passes) on a vehicle at a constant 0.3 m/s and
    2 deg/s. Uncompensated, consecutive pairs' errors alternate in sign (about +-1.5 m to starboard, far beyond
    their 0.05-0.4 m sigma) and the zigzag test names them; the sonar's own constant-twist compensation takes the
    error to below 0.1 m and nothing is named. (With the twist taken as the displacement over the time, not the
    SE(2) logarithm, the compensated pairs still alternated by about 0.1 m forward against a 0.03 m sigma,
    chi-square 14-19, named by the test, with 1, 2 or 5 iterations alike.)"""
    pings, spec, truth = moving_mission(v=0.3, yaw_rate_deg=2.0, n_scans=6)
    none, rep_none = sonar_relative_motions(pings, spec, SonarConfig(motion_compensation=False))
    own, rep_own = sonar_relative_motions(pings, spec, SonarConfig())
    e = _errors(none, truth)
    # the planted bias: consecutive errors flip sign, each beyond 1 m
    assert len(e) >= 3
    lateral = e[:, 1]
    assert np.all(np.abs(lateral[:3]) > 1.0) and np.all(lateral[:2] * lateral[1:3] < 0), lateral
    assert rep_none.alternation, rep_none.summary()
    assert all(chi > 5.991 for _, _, chi in rep_none.alternation)
    assert "zigzag beyond their covariance" in rep_none.summary()
    # compensated: the bias is gone and so is the note
    e_own = np.hypot(*_errors(own, truth).T)
    assert np.median(e_own) < 0.1, e_own
    assert rep_own.alternation == [], rep_own.alternation
    assert "zigzag" not in rep_own.summary()
    # with an outside trajectory the test is not run
    _, rep_truth = sonar_relative_motions(pings, spec, SonarConfig(), trajectory=truth)
    assert rep_truth.alternation == []


def test_twist_of_motion_inverts_the_constant_rate_trajectory():
    """Closed form: the constant twist's SE(2) exponential (``constant_rate_trajectory``) over ``dt`` gives a
    motion whose ``twist_of_motion`` is that twist again; the displacement over the time is not (its chord
    turns by half the yaw: a lateral velocity of ``v sin(dyaw / 2)``)."""
    for rate, dt in (((0.3, 0.0, math.radians(2.0)), 7.5), ((0.2, -0.05, -0.04), 8.6), ((0.1, 0.02, 0.0), 8.0)):
        traj = constant_rate_trajectory(np.array(rate), 0.0, 0.0, dt)
        p = planar_poses(traj, np.array([0.0, dt]))
        d = se2_between(p[0], p[1])
        np.testing.assert_allclose(twist_of_motion(d, dt), rate, atol=1e-6)
    d = se2_between(*planar_poses(constant_rate_trajectory(np.array([0.3, 0.0, 0.035]), 0, 0, 7.5), np.array([0, 7.5])))
    assert abs(d[1] / 7.5 - 0.3 * math.sin(0.035 * 7.5 / 2)) < 2e-3  # the chord's lateral "velocity"
