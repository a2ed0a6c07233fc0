"""A wandering compass offset (heading.offset_rw_deg_sqrt_h): planted random walk tracked by the heading-offset
state against the gyro, and the St Pere variogram estimate of the walk on a planted series."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auvnav.fusion import FusionConfig, eskf_layout, run_filter
from auvnav.geometry import interp_rotations
from auvnav.io.stpere import _offset_random_walk
from auvnav.types import HeadingSamples
from test_fusion_truth import make_bundle

RW = 30.0  # deg/sqrt(h): 7.7 deg of wander over 240 s, far above the 1 deg compass noise


def _yaw_err(traj, truth):
    ty = interp_rotations(truth.t, truth.att, traj.t).as_euler("ZYX")[:, 0]
    return np.angle(np.exp(1j * (traj.att.as_euler("ZYX")[:, 0] - ty)))


@pytest.fixture(scope="module")
def walk():
    b = make_bundle(240.0, seed=3)
    rng = np.random.default_rng(5)
    h = b.heading
    dt = np.diff(h.t, prepend=h.t[0])
    off = np.cumsum(rng.standard_normal(h.t.size) * np.sqrt(dt / 3600.0)) * math.radians(RW)
    planted = dataclasses.replace(b, heading=HeadingSamples(h.t, np.mod(h.yaw + off, 2 * math.pi)))
    hs = b.meta.heading.model_copy(update={"offset_rw_deg_sqrt_h": RW})
    declared = dataclasses.replace(planted, meta=b.meta.model_copy(update={"heading": hs}))
    return planted, declared, off


def test_declared_walk_adds_the_state_and_tracks_the_planted_offset(walk):
    planted, declared, off = walk
    assert "heading_offset" in eskf_layout(declared.meta, FusionConfig(), depth=True, heading=True).names
    assert "heading_offset" not in eskf_layout(planted.meta, FusionConfig(), depth=True, heading=True).names
    r0 = run_filter(planted, FusionConfig())
    r1 = run_filter(declared, FusionConfig())
    e0 = _yaw_err(r0.trajectory, planted.truth)
    e1 = _yaw_err(r1.trajectory, declared.truth)
    late = r1.trajectory.t > 60.0
    # the gyro holds yaw, so the compass's wander goes into the offset state instead of the heading (the split of
    # the constant part between yaw and offset is not observable: it stays at the priors' share of the first fixes)
    assert np.sqrt(np.mean(e1[late] ** 2)) < 0.5 * np.sqrt(np.mean(e0[late] ** 2))
    assert np.std(e1[late]) < 0.2 * np.std(e0[late])
    est = np.interp(declared.heading.t, r1.trajectory.t, r1.options["heading_offset"])
    lateh = declared.heading.t > 60.0
    assert np.std((est - off)[lateh]) < 0.2 * np.std(off[lateh])
    # honest: the final yaw error inside 3 sigma of the filter's own yaw variance
    assert abs(e1[-1]) < 3.0 * math.sqrt(r1.trajectory.att_cov[-1, 2, 2])


def test_variogram_recovers_a_planted_walk():
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 1500.0, 0.5)
    q_each = 4.0  # deg/sqrt(h), each compass: the difference walks with 2 q^2
    walk = np.cumsum(rng.standard_normal(t.size) * math.sqrt(0.5 / 3600.0) * math.sqrt(2.0) * q_each)
    r = np.radians(walk + rng.standard_normal(t.size) * 0.5)
    est = _offset_random_walk(t, r)
    assert est == pytest.approx(q_each, rel=0.25)
    assert _offset_random_walk(t, np.radians(rng.standard_normal(t.size) * 0.5)) < 1.0  # white noise only
    assert _offset_random_walk(t[:100], r[:100]) == 0.0  # under 200 s: not estimated
