"""The vehicle description of a mission bundle (``mission.toml``) and the bundle itself.

Every section is a frozen pydantic model that forbids unknown keys, so a misspelt key is an error, not a silent
default. Angles are given in degrees in the file (fields named ``*_deg``) and exposed in radians by properties.
See ``docs/mission-format.md`` for the file, field by field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy.spatial.transform import Rotation

from ..units import DEG
from .streams import (
    AltimeterSamples,
    AttitudeSamples,
    CameraFrames,
    DepthSamples,
    DvlSamples,
    HeadingSamples,
    ImuSamples,
    SonarPings,
    Trajectory,
)

__all__ = [
    "AltimeterSpec",
    "AttitudeSpec",
    "CameraSpec",
    "DepthSpec",
    "DvlSpec",
    "HeadingSpec",
    "ImuSpec",
    "MissionBundle",
    "MissionInfo",
    "MissionMeta",
    "Mount",
    "SonarSpec",
]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Mount(_Model):
    """Where a sensor sits on the vehicle and how its clock relates to the vehicle clock.

    ``lever_arm_m`` is ``r_bs_b`` (sensor origin relative to the body origin, in ``b``); ``rotation_rpy_deg`` gives
    ``R_bs`` (sensor axes into body axes) as roll, pitch, yaw in degrees; ``time_offset_s`` is added to the
    sensor's time stamps to put them on the vehicle clock.
    """

    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    time_offset_s: float = 0.0

    @property
    def r_b(self) -> NDArray[np.float64]:
        """Lever arm ``r_bs_b`` (3,), m."""
        return np.array(self.lever_arm_m, dtype=np.float64)

    @property
    def R_bs(self) -> Rotation:
        """Rotation from the sensor frame into the body frame."""
        r, p, y = (v * DEG for v in self.rotation_rpy_deg)
        return Rotation.from_euler("ZYX", [y, p, r])


class _Sensor(_Model):
    file: str | None = None
    mount: Mount = Mount()


class ImuSpec(_Sensor):
    """IMU noise figures (datasheet units) and mounting. The IMU frame defines ``b`` unless rotated."""

    rate_hz: float = Field(100.0, gt=0)
    gyro_arw_deg_sqrt_h: float = Field(0.1, ge=0, description="angle random walk, deg/sqrt(h)")
    accel_vrw_m_s_sqrt_h: float = Field(0.05, ge=0, description="velocity random walk, m/s/sqrt(h)")
    gyro_bias_instability_deg_h: float = Field(1.0, ge=0, description="gyro bias instability, deg/h")
    accel_bias_instability_mg: float = Field(0.05, ge=0, description="accelerometer bias instability, mg")
    bias_correlation_time_s: float = Field(300.0, gt=0, description="Gauss-Markov bias correlation time, s")
    gyro_turn_on_bias_deg_h: float = Field(0.0, ge=0, description="one-sigma turn-on gyro bias, deg/h")
    accel_turn_on_bias_mg: float = Field(0.0, ge=0, description="one-sigma turn-on accelerometer bias, mg")


class DvlSpec(_Sensor):
    """DVL noise and limits."""

    rate_hz: float = Field(5.0, gt=0)
    sigma_m_s: float = Field(0.01, gt=0, description="one-sigma velocity noise per axis at low speed, m/s")
    sigma_per_speed: float = Field(0.002, ge=0, description="noise growth per m/s of speed (fraction)")
    max_altitude_m: float = Field(30.0, gt=0, description="bottom lock is lost above this altitude, m")


class DepthSpec(_Sensor):
    rate_hz: float = Field(10.0, gt=0)
    sigma_m: float = Field(0.02, gt=0)


class HeadingSpec(_Sensor):
    rate_hz: float = Field(10.0, gt=0)
    sigma_deg: float = Field(1.0, gt=0)


class AttitudeSpec(_Sensor):
    rate_hz: float = Field(10.0, gt=0)
    sigma_deg: float = Field(0.2, gt=0, description="roll/pitch one-sigma, deg")
    yaw_sigma_deg: float = Field(1.0, gt=0, description="yaw one-sigma when the AHRS gives yaw, deg")


class AltimeterSpec(_Sensor):
    rate_hz: float = Field(5.0, gt=0)
    sigma_m: float = Field(0.05, gt=0)


class SonarSpec(_Sensor):
    """Mechanically scanned imaging sonar geometry (paper Section V-B)."""

    frequency_hz: float = Field(675e3, gt=0)
    beam_width_h_deg: float = Field(3.0, gt=0, le=90)
    beam_width_v_deg: float = Field(40.0, gt=0, le=180)
    tilt_deg: float = Field(10.0, ge=-90, le=90, description="down-tilt of the beam axis, deg")
    max_range_m: float = Field(20.0, gt=0)
    n_bins: int = Field(200, ge=1)
    sector_deg: float = Field(135.0, gt=0, le=360)
    step_deg: float = Field(1.8, gt=0)
    sound_speed_m_s: float = Field(1500.0, gt=1300, lt=1700)


class CameraSpec(_Sensor):
    """Pinhole camera with OpenCV radial-tangential distortion (k1, k2, p1, p2, k3)."""

    width: int = Field(640, ge=8)
    height: int = Field(480, ge=8)
    fx: float = Field(500.0, gt=0)
    fy: float = Field(500.0, gt=0)
    cx: float = 320.0
    cy: float = 240.0
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    fps: float = Field(20.0, gt=0)

    @property
    def K(self) -> NDArray[np.float64]:
        """Intrinsic matrix (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


class MissionInfo(_Model):
    """Free description plus the geodetic origin of ``n`` when known."""

    name: str = "mission"
    description: str = ""
    origin_lat_deg: float | None = Field(None, ge=-90, le=90)
    origin_lon_deg: float | None = Field(None, ge=-180, le=180)
    origin_alt_m: float = 0.0
    start_unix_s: float | None = Field(None, description="wall-clock time of t = 0, when known")
    source: str = ""

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("must not be empty")
        return v


class MissionMeta(_Model):
    """Contents of ``mission.toml``: one optional section per sensor; a section present means the stream exists."""

    format_version: int = Field(1, ge=1, le=1)
    mission: MissionInfo = MissionInfo()
    imu: ImuSpec | None = None
    dvl: DvlSpec | None = None
    depth: DepthSpec | None = None
    heading: HeadingSpec | None = None
    attitude: AttitudeSpec | None = None
    altimeter: AltimeterSpec | None = None
    sonar: SonarSpec | None = None
    camera: CameraSpec | None = None
    truth: _Sensor | None = None
    reference: _Sensor | None = None


@dataclass(frozen=True, eq=False)
class MissionBundle:
    """Everything one mission holds: the vehicle description and each stream that exists (None otherwise)."""

    meta: MissionMeta
    imu: ImuSamples | None = None
    dvl: DvlSamples | None = None
    depth: DepthSamples | None = None
    heading: HeadingSamples | None = None
    attitude: AttitudeSamples | None = None
    altimeter: AltimeterSamples | None = None
    sonar: SonarPings | None = None
    camera: CameraFrames | None = None
    truth: Trajectory | None = None
    reference: Trajectory | None = None
    root: Path | None = None

    STREAMS = (
        "imu",
        "dvl",
        "depth",
        "heading",
        "attitude",
        "altimeter",
        "sonar",
        "camera",
        "truth",
        "reference",
    )

    def streams(self) -> dict[str, object]:
        """The streams present, by name, in a fixed order."""
        return {k: getattr(self, k) for k in self.STREAMS if getattr(self, k) is not None}
