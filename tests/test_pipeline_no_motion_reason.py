"""A sonar-only run whose sonar gives no motion fails in one line that says why the sonar gave none (each refusal,
counted, with the times of its first scan pair), not only that there is nothing to chain."""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.errors import EstimationError
from auvnav.pipeline import run_mission
from auvnav.types import MissionBundle, MissionMeta, SonarPings, SonarSpec

STEP_DEG = 1.8
PER_TURN = int(round(360 / STEP_DEG))


def _sonar_only(turns: int, *, bin_sizes: tuple[float, ...]) -> MissionBundle:
    """A continuously rotating head, ``turns`` full turns of speckle, 10 pings/s; turn ``k`` at ``bin_sizes[k]``
    (a settings change between turns: scans of different geometry, which are never registered)."""
    rng = np.random.default_rng(3)
    n, nb = turns * PER_TURN, 64
    t = 0.1 * np.arange(n) + 0.05
    angle = np.deg2rad(STEP_DEG * np.arange(n)) % (2 * np.pi)
    size = np.repeat(np.asarray(bin_sizes[:turns], dtype=np.float64), PER_TURN)
    bins = rng.integers(0, 60, (n, nb)).astype(np.float32)
    pings = SonarPings(t, angle, bins, np.full(n, nb), np.zeros(n), size)
    spec = SonarSpec(n_bins=nb, sector_deg=360.0, step_deg=STEP_DEG, max_range_m=nb * max(bin_sizes))
    return MissionBundle(MissionMeta(sonar=spec), sonar=pings)


def test_every_pair_refused_is_named_in_the_error():
    b = _sonar_only(2, bin_sizes=(0.1, 0.2))
    with pytest.raises(EstimationError) as err:
        run_mission(b)
    msg = str(err.value)
    assert msg.startswith("relative chain: no relative motions (sonar or camera odometry) to chain; sonar: ")
    assert "none of 1 scan pairs registered (400 pings, 2 scans): scans have different geometry" in msg
    assert "(1 pair, first at 10.0 -> 30.0 s)" in msg
    assert len(msg) <= 400  # the CLI shows 400 characters of a one-line error whole


def test_a_log_of_one_scan_says_a_pair_needs_two():
    with pytest.raises(EstimationError, match=r"; sonar: no scan pair to register \(200 pings made 1 scan; a pair"):
        run_mission(_sonar_only(1, bin_sizes=(0.1,)))
