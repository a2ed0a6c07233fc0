"""The planted-scale observability test of the DVL scale: recovered when a tactical IMU sees the vehicle manoeuvre,
prior-bound on a gentle track or when the declared accelerometer noise leaves the filter nothing to compare the DVL's
velocity changes with."""

from __future__ import annotations

import dataclasses

import pytest

from auvnav.errors import EstimationError
from auvnav.fusion.observability import dvl_scale_observability, dvl_yaw_observability
from test_fusion_truth import make_bundle


@pytest.fixture(scope="module")
def bundle():
    return make_bundle(120.0, seed=4, wobble=3.0)


def test_tactical_imu_observes_the_scale(bundle):
    o = dvl_scale_observability(bundle)
    assert o.observable and o.gain > 0.5
    assert o.s_plus > o.s_minus
    assert o.to_dict()["delta"] == 0.02


def test_gentle_track_does_not(bundle):
    o = dvl_scale_observability(make_bundle(120.0, seed=4, wobble=1.0))
    assert not o.observable
    assert o.gain < dvl_scale_observability(bundle).gain


def test_blind_accelerometer_leaves_the_prior(bundle):
    imu = bundle.meta.imu.model_copy(update={"accel_vrw_m_s_sqrt_h": 300.0, "accel_bias_instability_mg": 500.0})
    blind = dataclasses.replace(bundle, meta=bundle.meta.model_copy(update={"imu": imu}))
    o = dvl_scale_observability(blind)
    assert not o.observable and o.gain < 0.5


def test_bad_input(bundle):
    with pytest.raises(EstimationError, match="delta"):
        dvl_scale_observability(bundle, delta=0.7)
    with pytest.raises(EstimationError, match="no DVL"):
        dvl_scale_observability(dataclasses.replace(bundle, dvl=None))


def test_dvl_yaw_follows_the_same_rule(bundle):
    o = dvl_yaw_observability(bundle)
    assert o.observable and o.gain > 0.8 and o.s_plus > 0 > o.s_minus
    imu = bundle.meta.imu.model_copy(update={"accel_vrw_m_s_sqrt_h": 300.0, "accel_bias_instability_mg": 500.0})
    blind = dataclasses.replace(bundle, meta=bundle.meta.model_copy(update={"imu": imu}))
    assert not dvl_yaw_observability(blind).observable
    with pytest.raises(EstimationError, match="delta_deg"):
        dvl_yaw_observability(bundle, delta_deg=0.0)
