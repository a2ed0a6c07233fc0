"""Real scans with the default matcher (wide yaw): consecutive pairs and cycle consistency (skip when absent).

A cycle k -> k+1 -> k+2 against k -> k+2 closes when the error lies inside the 95 % chi-square bound of the
composed covariance (3 dof; 2 on the translation when a match of the cycle holds its rotation at the prior's).
A rejected k -> k+2 counts as a cycle that does not close. The thresholds are what the code measures on these
logs (docs/benchmarks.md), a little below, so that a regression shows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.io.micron import read_micron_bag
from auvnav.io.ping360 import read_ping360
from auvnav.sonar import SonarConfig, build_scans, filter_pings, make_matcher
from auvnav.sonar.scanmatch import cycle_chi2
from conftest import shared_data

CHI2_95 = {2: 5.991, 3: 7.815}


def _pairs_and_cycles(pings, settings_id=None, n_scans=12, config=None):
    cfg = config or SonarConfig()
    matcher = make_matcher(cfg)
    f, _ = filter_pings(pings, cfg)
    scans = build_scans(f, cfg, settings_id=settings_id)[:n_scans]
    m = [matcher.match_scans(a, b) for a, b in zip(scans[:-1], scans[1:], strict=True)]
    closes = []
    for k in range(len(scans) - 2):
        if m[k] and m[k + 1]:
            m02 = matcher.match_scans(scans[k], scans[k + 2])
            if not m02:
                closes.append(False)
                continue
            _, chi2, dof = cycle_chi2(m[k], m[k + 1], m02)
            closes.append(chi2 < CHI2_95[dof])
    return m, closes


def test_second_micron_bag_yawing_platform_registers_with_wide_yaw():
    """The platform yaws 3-16 deg between turns: the +-10 deg window registered 5 of 10 pairs and closed none of
    3 cycles; the whole circle with the prior's tie-break registers 9 of 10 and closes 4 of 7."""
    pings, _ = read_micron_bag(shared_data("micron_bags") / "2014-07-18-21-02-59.bag")
    m, closes = _pairs_and_cycles(pings)
    assert sum(bool(x) for x in m) >= 8
    rot = [abs(math.degrees(x.delta_s[2])) for x in m if x and x.rotation_observed]
    assert max(rot) > 10.0  # rotations beyond the old window are measured
    assert len(closes) >= 6 and np.mean(closes) >= 0.5


@pytest.mark.slow
def test_second_micron_bag_wide_yaw_beats_the_window():
    pings, _ = read_micron_bag(shared_data("micron_bags") / "2014-07-18-21-02-59.bag")
    m, closes = _pairs_and_cycles(pings)
    window, closes_w = _pairs_and_cycles(pings, config=SonarConfig(rotation_range="window"))
    assert sum(bool(x) for x in m) > sum(bool(x) for x in window)
    assert sum(closes) > sum(closes_w)


@pytest.mark.slow
def test_ping360_sector_scans_cycles_close():
    """Rotationally ambiguous pool scenes: rotations are held where the tie-break cannot decide (translation
    only) and the cycles close (5 of 6 measured)."""
    path = shared_data("ping360") / "20210829-002738420-11.bin"
    pings, rep = read_ping360(path)
    m, closes = _pairs_and_cycles(pings, rep.settings.settings_id(), n_scans=11)
    assert sum(bool(x) for x in m) >= 6
    assert sum(1 for x in m if x and x.rotation_observed) >= 1  # at least one rigid match
    assert len(closes) >= 4 and np.mean(closes) >= 0.8


@pytest.mark.slow
def test_ping360_self_compensation_does_not_claim_wide_rotations_on_sector_scans():
    """Without navigation the sonar compensates its own 90 deg sector sweeps with the twist of the previous pair.
    With the wide range about that twist the pool's rotationally ambiguous scenes claimed 15-55 deg between
    consecutive sweeps of a slow ROV (median 39 deg, no cycle closing); about the twist the window serves on
    sector scans now, so the rotations stay small or are held (translation only)."""
    from auvnav.sonar import sonar_relative_motions

    pings, rep = read_ping360(shared_data("ping360") / "20210829-002738420-11.bin")
    sid = rep.settings.settings_id()
    scans = build_scans(filter_pings(pings)[0], settings_id=sid)[:11]
    stop = scans[-1].stop
    _, r = sonar_relative_motions(pings.select(slice(0, stop)), None, settings_id=sid[:stop])
    ok = [m for m in r.matches if m]
    assert len(ok) >= 5
    rot = [abs(math.degrees(m.delta_s[2])) for m in ok if m.rotation_observed]
    assert all(x < 12.0 for x in rot), rot


@pytest.mark.slow
def test_ping360_points_self_compensation_does_not_claim_wide_rotations_on_sector_scans():
    """With the point matcher the unaided pass of sector scans took the start that associated most: 70-76 deg
    between consecutive sweeps, which the twist then followed (median 77.8 deg). Its unaided pass is the window
    now and a solution beyond the window is refused, as the correlation's search limit is."""
    from auvnav.sonar import sonar_relative_motions

    pings, rep = read_ping360(shared_data("ping360") / "20210829-002738420-11.bin")
    sid = rep.settings.settings_id()
    cfg = SonarConfig(matcher="points")
    scans = build_scans(filter_pings(pings, cfg)[0], cfg, settings_id=sid)[:11]
    stop = scans[-1].stop
    _, r = sonar_relative_motions(pings.select(slice(0, stop)), None, cfg, settings_id=sid[:stop])
    ok = [m for m in r.matches if m]
    assert len(ok) >= 5
    rot = [abs(math.degrees(m.delta_s[2])) for m in ok]
    assert all(x < 12.0 for x in rot), rot


def test_second_micron_bag_sonar_only_self_compensated_pairs_and_cycles():
    """What a sonar-only log gets (no IMU/DVL: the sonar's own constant twist compensates the sweeps): 9 of 10
    pairs and 7 of 8 cycles closing (each k -> k+2 through the same self-compensated registration, seeded with
    its two pairs' mean twist); about the previous pair's twist alone, 5 of 10 pairs and 2 of 3 cycles."""
    from auvnav.sonar import sonar_relative_motions
    from auvnav.sonar.odometry import _register_self_compensated, _self_compensation_matchers

    pings, _ = read_micron_bag(shared_data("micron_bags") / "2014-07-18-21-02-59.bag")
    cfg = SonarConfig()
    _, rep = sonar_relative_motions(pings, None, cfg)
    m, sc = rep.matches, rep.scans
    assert sum(bool(x) for x in m) >= 8, rep.rejections
    full, sector = _self_compensation_matchers(cfg)
    closes = []
    for k in range(len(m) - 1):
        if m[k] and m[k + 1]:
            rate = 0.5 * (m[k].delta_s / (m[k].t1 - m[k].t0) + m[k + 1].delta_s / (m[k + 1].t1 - m[k + 1].t0))
            m02 = _register_self_compensated(sc[k], sc[k + 2], full, None, None, rate, 2)
            closes.append(bool(m02) and (lambda r: r[1] < CHI2_95[r[2]])(cycle_chi2(m[k], m[k + 1], m02)))
    assert len(closes) >= 7 and np.mean(closes) >= 0.75
