"""``[sonar] point_elevation`` acts on the point matcher's returns alone: a run whose pairs the correlation served
says that the option was not used (it said nothing, so a user could not tell that it did nothing)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from auvnav.sonar import SonarConfig, sonar_relative_motions
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import Mount, SonarSpec, Trajectory


def _planted():
    """Three 135-degree sweeps of a simulated pool with the head moving 0.3 m/s ahead, and its true track."""
    spec = SonarSpec(mount=Mount(lever_arm_m=(0.5, 0.0, 0.0)), max_range_m=20.0, n_bins=200)
    scene = pool_scene(rng=3, size_m=(30.0, 24.0), n_objects=40)
    n = 76 * 3
    t = np.arange(n) * 0.1
    ang = sweep_angles(n, step=math.radians(1.8), sector=math.radians(135), center=0.0)
    tt = np.linspace(-1.0, t[-1] + 1.0, 200)
    body = np.column_stack([-4.0 + 0.3 * (tt + 1.0), -1.0 + 0.0 * tt, 0.0 * tt])
    pings = render_pings(t, ang, (tt, body + np.array([0.5, 0.0, 0.0])), scene, n_bins=200, bin_size=0.1, rng=4)
    att = Rotation.from_euler("ZYX", np.zeros((tt.size, 3)))
    truth = Trajectory(tt, np.column_stack([body[:, :2], np.zeros(tt.size)]), att=att, name="truth")
    return pings, spec, truth


def test_point_elevation_with_the_correlation_matcher_says_it_was_not_used():
    pings, spec, truth = _planted()
    base = SonarConfig(matcher="correlation", slant_height_m=2.0)
    rm0, rep0 = sonar_relative_motions(pings, spec, base, trajectory=truth)
    on = base.model_copy(update={"point_elevation": "mean"})
    rm1, rep1 = sonar_relative_motions(pings, spec, on, trajectory=truth)
    assert len(rm0) >= 1 and rep0.elevation_note == ""
    np.testing.assert_array_equal(rm1.delta, rm0.delta)  # the option does nothing here ...
    assert rep1.elevation_note.startswith("point elevation model 'mean' not used")  # ... and the run says so
    assert "matcher is 'correlation'" in rep1.summary()


def test_point_elevation_with_auto_counts_the_pairs_the_point_matcher_served():
    pings, spec, truth = _planted()
    cfg = SonarConfig(matcher="auto", auto_first="points", slant_height_m=2.0, point_elevation="both")
    rm, rep = sonar_relative_motions(pings, spec, cfg, trajectory=truth)
    n = rep.served_by()["points"]
    assert n == len(rm) >= 1
    assert rep.elevation_note == f"point elevation model 'both' on {n} of {n} pairs the point matcher served"
    corr_first = cfg.model_copy(update={"auto_first": "correlation"})
    rm, rep = sonar_relative_motions(pings, spec, corr_first, trajectory=truth)
    assert "points" not in rep.served_by() and len(rm) >= 1  # the correlation served every pair
    assert rep.elevation_note.startswith("point elevation model 'both' not used: the correlation served every")
