"""The zigzag of a back-and-forth sector's opposite passes (``odometry.alternating_pairs``): planted on a
simulated sector scan of a vehicle at constant velocity, and measured on the Ping360 pool log (skip if absent)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from auvnav.geometry import se2_between
from auvnav.sonar import SonarConfig, sonar_relative_motions
from auvnav.sonar.odometry import (
    SonarOdometryReport,
    alternating_pairs,
    alternation_offset,
    constant_rate_trajectory,
    twist_of_motion,
)
from auvnav.sonar.scanmatch import ScanMatch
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
    # the planted cause is a sweep distortion: one per-direction offset explains nearly all of the zigzag
    e_off, res, _, total = rep_none.alternation_offset
    assert res < 0.05 * total and abs(e_off[1]) > 0.3, rep_none.alternation_offset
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


def _pair(i, t0, t1, d, sigma=0.05):
    return ScanMatch(
        True,
        "",
        i,
        i + 1,
        t0,
        t1,
        np.array([d[0], d[1], 0.0]),
        np.diag([sigma**2, sigma**2, 0.01]),
        1.0,
        10.0,
        0.5,
        "cartesian",
    )


def test_one_per_direction_offset_explains_a_sweep_distortion_not_a_motion_change():
    """Closed form: scans swept alternately, each shifted by ``+-e`` with its direction (a sweep distortion) on
    a constant motion, give pairs whose zigzag one offset explains wholly, and the fit returns ``e``; the same
    zigzag's size made of a path that swings every two sweeps is not explained at all, and the note says how
    much."""
    dt, v = 8.0, np.array([0.1, 0.02])
    e = np.array([0.05, 0.4])
    n = 7
    scans = [SimpleNamespace(index=k, direction=1 if k % 2 == 0 else -1) for k in range(n)]
    pos = [v * dt * k + scans[k].direction * e for k in range(n)]
    ms = [_pair(k, k * dt, (k + 1) * dt, pos[k + 1] - pos[k]) for k in range(n - 1)]
    fit = alternation_offset(ms, scans)
    assert fit is not None
    np.testing.assert_allclose(fit[0], e, atol=1e-9)
    assert fit[1] < 1e-9 and fit[2] == 2 * (n - 4) and fit[3] > 100
    # a path that swings by as much, but every two sweeps (+, +, -, -), not with the sweep direction: its pairs
    # zigzag (named), and no per-direction offset explains any of it
    swing = np.array([0.0, 0.8])
    ms2 = [_pair(k, k * dt, (k + 1) * dt, v * dt + swing * (1 if k % 4 < 2 else -1)) for k in range(n - 1)]
    fit2 = alternation_offset(ms2, scans)
    assert alternating_pairs(ms2, scans)
    assert fit2 is not None and np.allclose(fit2[0], 0.0, atol=1e-9) and abs(fit2[1] - fit2[3]) < 1e-6, fit2
    rep = SonarOdometryReport(
        n_pings=0, n_scans=n, n_pairs=n - 1, n_accepted=n - 1, rejections=[], matches=ms, scans=scans,
        filter=None, alternation=alternating_pairs(ms, scans), alternation_offset=fit,
    )  # fmt: skip
    assert rep.alternation and "explains 100 % of the pairs' chi-square" in rep.summary(), rep.summary()


def test_ping360_zigzag_is_not_one_per_direction_offset():
    """Ping360 `-11` (skip if absent): the named pairs' zigzag is not a per-direction offset; one offset
    explains under half of their chi-square (48 % uncompensated when measured, residual far beyond its
    bound)."""
    from scipy.stats import chi2

    from auvnav.io.ping360 import read_ping360

    f = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ping360" / "20210829-002738420-11.bin"
    if not f.exists():
        pytest.skip("Ping360 -11 log absent")
    pings, rep = read_ping360(f)
    _, orep = sonar_relative_motions(
        pings, None, SonarConfig(motion_compensation=False), settings_id=rep.settings.settings_id()
    )
    assert orep.alternation
    e, res, dof, total = orep.alternation_offset
    assert res > chi2.ppf(0.95, dof) and res > 0.5 * total, orep.alternation_offset
    assert "per-direction offset" in orep.summary()
