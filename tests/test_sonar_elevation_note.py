"""``[sonar] point_elevation`` acts on the point matcher's returns alone: a run whose pairs the correlation served
says that the option was not used (it said nothing, so a user could not tell that it did nothing)."""

from __future__ import annotations

import numpy as np

from auvnav.sonar import SonarConfig, sonar_relative_motions
from test_sonar_points import moving_sector_mission


def test_point_elevation_with_the_correlation_matcher_says_it_was_not_used():
    pings, spec, truth = moving_sector_mission()
    base = SonarConfig(matcher="correlation", slant_height_m=2.0)
    rm0, rep0 = sonar_relative_motions(pings, spec, base, trajectory=truth)
    on = base.model_copy(update={"point_elevation": "mean"})
    rm1, rep1 = sonar_relative_motions(pings, spec, on, trajectory=truth)
    assert len(rm0) >= 1 and rep0.elevation_note == ""
    np.testing.assert_array_equal(rm1.delta, rm0.delta)  # the option does nothing here ...
    assert rep1.elevation_note.startswith("point elevation model 'mean' not used")  # ... and the run says so
    assert "matcher is 'correlation'" in rep1.summary()


def test_point_elevation_with_auto_counts_the_pairs_the_point_matcher_served():
    pings, spec, truth = moving_sector_mission()
    cfg = SonarConfig(matcher="auto", auto_first="points", slant_height_m=2.0, point_elevation="both")
    rm, rep = sonar_relative_motions(pings, spec, cfg, trajectory=truth)
    n = rep.served_by()["points"]
    assert n == len(rm) >= 1
    assert rep.elevation_note == f"point elevation model 'both' on {n} of {n} pairs the point matcher served"
    corr_first = cfg.model_copy(update={"auto_first": "correlation"})
    rm, rep = sonar_relative_motions(pings, spec, corr_first, trajectory=truth)
    assert "points" not in rep.served_by() and len(rm) >= 1  # the correlation served every pair
    assert rep.elevation_note.startswith("point elevation model 'both' not used: the correlation served every")
