"""Real data: St Pere marina (Ictineu AUV, Ribas et al., J. Field Robotics 2008): the MTi mounting found from the
data, and MTi + DVL + depth fusion against the DGPS reference."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.fusion import FusionConfig, dead_reckoning, run_filter
from auvnav.fusion.mounting import ahrs_yaw_mounting, remount_ahrs
from conftest import shared_data


@pytest.fixture(scope="module")
def marina():
    from auvnav.io.stpere import read_stpere

    raw, _ = read_stpere(shared_data("stpere_marina"), estimate_dvl_mount=False)  # raw frames, DVL compass
    return raw


def test_mti_mounting_yaw_and_sign_from_the_data(marina):
    m = ahrs_yaw_mounting(marina)
    assert np.rad2deg(m.yaw_rad) == pytest.approx(-25.4, abs=0.5)
    assert np.rad2deg(m.spread_rad) < 6.0
    # the MTi z-rate turned into the vehicle frame follows the compass heading rate with the same sign
    assert 0.7 < m.rate_gain < 1.2
    veh = remount_ahrs(marina, m)
    # in the vehicle frame the MTi yaw and the DVL compass agree on average
    d = np.angle(
        np.exp(1j * (np.interp(marina.heading.t, veh.heading.t, np.unwrap(veh.heading.yaw)) - marina.heading.yaw))
    )
    assert abs(np.angle(np.mean(np.exp(1j * d)))) < 1e-3
    assert veh.meta.imu.mount.rotation_rpy_deg[2] == pytest.approx(25.4, abs=0.5)


def test_mti_dvl_depth_fusion_against_the_dgps(marina):
    from auvnav.eval import evaluate

    ref = marina.reference
    veh = remount_ahrs(marina, ahrs_yaw_mounting(marina), heading_sigma_deg=1.0)
    r = run_filter(veh, FusionConfig(init_from_truth=False, estimate_dvl_scale=True))
    ate = evaluate(r.trajectory, ref, align="se2").ate_m
    assert ate <= 3.0
    assert evaluate(r.trajectory, ref, align="none").ate_m < 8.0
    # the raw DVL compass is the worse heading (magnetic disturbance near the marina walls)
    dr_raw = evaluate(dead_reckoning(dataclasses.replace(marina, attitude=None)), ref, align="se2").ate_m
    assert dr_raw > 2 * ate
    assert r.reasons["dvl"]["no_lock"] == 45


def test_mounting_needs_both_streams(marina):
    with pytest.raises(DataError, match="needs both an attitude stream"):
        ahrs_yaw_mounting(dataclasses.replace(marina, attitude=None))
