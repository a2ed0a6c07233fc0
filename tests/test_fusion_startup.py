"""Coarse alignment from the sensors: the start yaw is the gyro-compensated circular mean of the first second of
compass headings, so its error is the compass noise over sqrt(n), also while the vehicle turns."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from auvnav.fusion import initial_state
from auvnav.geometry import interp_rotations
from auvnav.types import HeadingSamples
from test_fusion_truth import make_bundle


def _yaw0_err(b) -> tuple[float, float]:
    init = initial_state(b, use_truth=False)
    ty = interp_rotations(b.truth.t, b.truth.att, [init.t]).as_euler("ZYX")[0, 0]
    first = b.heading.yaw[0] - interp_rotations(b.truth.t, b.truth.att, b.heading.t[:1]).as_euler("ZYX")[0, 0]
    e = init.att.as_euler("ZYX")[0]
    return math.remainder(e - ty, 2 * math.pi), math.remainder(first, 2 * math.pi)


def test_start_yaw_averages_the_compass():
    errs, firsts = [], []
    for seed in range(12):
        e, f = _yaw0_err(make_bundle(5.0, seed=seed))
        errs.append(e)
        firsts.append(f)
    rms, rms1 = np.sqrt(np.mean(np.square(errs))), np.sqrt(np.mean(np.square(firsts)))
    # 1 deg compass noise at 10 Hz: 11 samples in the first second -> 0.30 deg; one sample -> 1 deg
    assert rms < 0.6 * rms1
    assert rms < math.radians(0.6)


def test_turning_start_is_compensated_by_the_gyro():
    b = make_bundle(5.0, seed=0, noise=False)
    imu, h = b.imu, b.heading
    w = 0.2  # rad/s: a turn planted on both the gyro (body z) and the compass, the truth's start unchanged
    gyro = np.array(imu.gyro_b)
    gyro[:, 2] += w
    att0 = interp_rotations(b.truth.t, b.truth.att, h.t[:1]).as_euler("ZYX")[0]
    eff = w * math.cos(att0[2]) / math.cos(att0[1])  # the yaw rate that body z rate makes (Euler kinematics)
    yaw = np.mod(np.asarray(h.yaw) + eff * (h.t - imu.t[0]), 2 * math.pi)
    turned = dataclasses.replace(b, imu=dataclasses.replace(imu, gyro_b=gyro), heading=HeadingSamples(h.t, yaw))
    e, _ = _yaw0_err(turned)
    # a plain mean of the first second would be w * 0.5 s = 5.7 deg late; the gyro turns each sample back
    assert abs(e) < math.radians(0.1)
