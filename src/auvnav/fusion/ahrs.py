"""Attitude-only estimation (AHRS) for a log with an IMU and no aiding: backend ``"ahrs"``.

The accelerometer is a tilt sensor when the vehicle does not accelerate: over windows of ``window_s`` the mean
specific force ``f`` gives ``roll = atan2(-f_y, -f_z)``, ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))`` (Groves 2013,
eq. 5.101), kept when ``| |f| - g |`` is below ``tolerance_m_s2`` (a window with a manoeuvre is skipped). These
roll/pitch pseudo-measurements (no yaw) feed the ESKF (:func:`~auvnav.fusion.run_filter`) as an AHRS stream, so
the gyro propagates the attitude and the accelerometer levels it; yaw is the integrated gyro from the initial
heading (no magnetometer stream exists in a bundle) and drifts with the gyro bias. Position and velocity are not
observable: the output holds the start position (its covariance is the filter's, growing without bound) and the
result is meant to be judged on its attitude.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from ..errors import EstimationError
from ..ins import imu_in_body
from ..types import AttitudeSamples, AttitudeSpec, ImuSamples, ImuSpec, Trajectory
from .backends import register_backend
from .filter import FusionResult, run_filter
from .problem import EstimationProblem

__all__ = ["accelerometer_tilt", "ahrs_backend"]

F64 = NDArray[np.float64]


def accelerometer_tilt(
    imu: ImuSamples,
    spec: ImuSpec | None = None,
    *,
    window_s: float = 1.0,
    g: float = 9.80665,
    tolerance_m_s2: float = 0.05,
) -> AttitudeSamples:
    """Roll and pitch (NaN yaw) from the mean specific force of each window (module docstring)."""
    spec = spec or ImuSpec()
    _, f = imu_in_body(imu, spec.mount.R_bs, spec.mount.r_b)
    edges = np.arange(imu.t[0], imu.t[-1], window_s)
    if edges.size < 2:
        raise EstimationError("ahrs: the IMU stream is shorter than one levelling window")
    b = np.searchsorted(edges, imu.t, side="right") - 1
    nb = edges.size
    cnt = np.bincount(b, minlength=nb).astype(np.float64)
    mean = np.stack([np.bincount(b, weights=f[:, a], minlength=nb) for a in range(3)], axis=1)
    ok = cnt > 0
    mean[ok] /= cnt[ok, None]
    ok &= np.abs(np.linalg.norm(mean, axis=1) - g) < tolerance_m_s2
    t = edges + 0.5 * window_s
    ok &= t <= imu.t[-1]
    m = mean[ok]
    roll = np.arctan2(-m[:, 1], -m[:, 2])
    pitch = np.arctan2(m[:, 0], np.hypot(m[:, 1], m[:, 2]))
    return AttitudeSamples(t[ok], np.column_stack([roll, pitch, np.full(roll.size, np.nan)]))


def ahrs_backend(problem: EstimationProblem) -> FusionResult:
    """IMU-only attitude: the ESKF levelled by accelerometer tilt pseudo-measurements (module docstring)."""
    b, cfg = problem.bundle, problem.config
    if b.imu is None or len(b.imu) < 2:
        raise EstimationError("ahrs: the problem has no IMU stream")
    ispec = b.meta.imu or ImuSpec()
    tilt = accelerometer_tilt(b.imu, ispec)
    # the tilt noise: accelerations of a few cm/s^2 over a window tilt the specific force by about a / g
    meta = b.meta.model_copy(update={"attitude": AttitudeSpec(sigma_deg=math.degrees(0.05 / 9.80665) + 0.1)})
    pseudo = dataclasses.replace(b, meta=meta, attitude=tilt)
    res = run_filter(
        pseudo, cfg, sensors={"attitude"}, smooth=problem.smooth, initial=problem.initial, name=problem.name
    )
    acc = {("attitude_tilt" if k == "attitude" else k): v for k, v in res.accepted.items()}

    def held(tr: Trajectory | None) -> Trajectory | None:
        if tr is None:
            return None
        pos = np.repeat(tr.pos_n[:1], len(tr), axis=0)
        return dataclasses.replace(tr, pos_n=pos, vel_n=np.zeros_like(pos))

    rename = {"attitude": "attitude_tilt"}
    return dataclasses.replace(
        res,
        trajectory=held(res.trajectory),
        smoothed=held(res.smoothed),
        accepted=acc,
        rejected={rename.get(k, k): v for k, v in res.rejected.items()},
        reasons={rename.get(k, k): v for k, v in res.reasons.items()},
        nis={rename.get(k, k): v for k, v in res.nis.items()},
        nis_t={rename.get(k, k): v for k, v in res.nis_t.items()},
        nis_dof={rename.get(k, k): v for k, v in res.nis_dof.items()},
        rejected_t={rename.get(k, k): v for k, v in res.rejected_t.items()},
    )


register_backend("ahrs", ahrs_backend)
