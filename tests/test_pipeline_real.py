"""The whole chain on real recorded data (St Pere Pescador marina, DGPS reference): slow, skipped without the data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvnav.io.stpere import read_stpere
from auvnav.pipeline import run_mission
from conftest import shared_data


@pytest.mark.slow
def test_stpere_run_against_the_dgps_reference():
    bundle, _ = read_stpere(shared_data("stpere_marina"))
    res = run_mission(bundle)
    assert res.reference_kind == "reference"  # GPS fixes, no attitude: position-only metrics
    m = {x.name: x for x in res.evaluation.metrics}
    assert set(m) == {"fused", "smoothed", "ins_only", "constant_velocity", "dead_reckoning"}  # smoothed: default
    assert res.main is res.estimates["smoothed"]
    assert 250 < m["fused"].distance_m < 350  # the reference path of the 25-minute mission, m
    assert m["fused"].yaw_rmse_deg is None
    for k in ("fused", "smoothed", "constant_velocity", "dead_reckoning"):
        assert math.isfinite(m[k].ate_m) and m[k].ate_m < 20.0  # the buoy GPS is good to a few metres
    # free inertial navigation on the 10 Hz MEMS unit is useless; any aiding is orders of magnitude better
    assert m["fused"].ate_m < 1e-3 * m["ins_only"].ate_m
    # the output track's times rise strictly, a millisecond apart at least (the logs' resolution): the regular
    # max_segment_s grid of the filter put 108 samples under 0.1 ms from another (0.541992 / 0.542), which evo
    # and other tools mis-pair
    assert np.diff(res.main.t).min() >= 1e-3 - 1e-9
