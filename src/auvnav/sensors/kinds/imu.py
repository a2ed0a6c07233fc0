"""The IMU (gyro + accelerometer) as a sensor kind: its bundle stream ``imu.csv`` and simulator hook, declared.

The IMU propagates the state (role ``inertial``); its error model (noise densities, biases, scale factors) is the
``[imu]`` section of ``mission.toml`` (:class:`auvnav.types.ImuSpec`), used by :mod:`auvnav.ins` and
:mod:`auvnav.fusion`.
"""

from __future__ import annotations

from ...types import ImuSamples, ImuSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "imu",
    "imu",
    "inertial",
    "strapdown IMU (gyro + accelerometer), imu.csv",
    schema=StreamSchema(
        "imu",
        "imu.csv",
        "table",
        ImuSamples,
        ImuSpec,
        columns=(
            TableColumn("t_s", "s", "t"),
            *(TableColumn(f"gyro_{a}_rad_s", "rad/s", "gyro_b", i) for i, a in enumerate("xyz")),
            *(TableColumn(f"accel_{a}_m_s2", "m/s^2", "accel_b", i) for i, a in enumerate("xyz")),
        ),
        joinable=True,
        description="body rates omega_b and specific force f_b, in b",
    ),
    sim=SimHook("simulate_imu", "imu", seed_slot=1, stage="imu", extra="imu_errors"),
)
