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


@pytest.fixture(scope="module")
def imu_bundle():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=8.0)
    return simulate(cfg, seed=6).bundle


def test_a_track_without_any_absolute_heading_says_its_north_is_the_start_heading(imu_bundle):
    """EVA's log (IMU, DVL, pressure; no magnetometer) gave north/east on an arbitrary start yaw of 0 and said
    nothing. The note comes exactly when nothing fixes the heading: not with a compass, an AHRS yaw, position
    fixes, a start from the truth or one given by the caller."""
    from auvnav.config import load_config
    from auvnav.pipeline.stages import NO_HEADING_NOTE, _no_heading_note, select

    no_truth = load_config(overrides=["fusion.init_from_truth=false"])
    sel = select(imu_bundle, no_truth, ("imu", "dvl", "depth"), False)
    assert _no_heading_note(sel, no_truth, None) == NO_HEADING_NOTE
    compass = select(imu_bundle, no_truth, ("imu", "dvl", "depth", "heading"), False)
    assert _no_heading_note(compass, no_truth, None) is None
    assert _no_heading_note(sel, load_config(), None) is None  # started from the truth's attitude
    res = run_mission(imu_bundle, no_truth, sensors=("imu", "dvl", "depth"), smooth=False)
    assert NO_HEADING_NOTE in res.notes
    assert abs(res.fusion.initial.att.as_euler("ZYX")[0]) < 1e-12  # the yaw the note says it took
    with_compass = run_mission(imu_bundle, no_truth, sensors=("imu", "dvl", "depth", "heading"), smooth=False)
    assert NO_HEADING_NOTE not in with_compass.notes
