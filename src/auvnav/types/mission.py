"""The vehicle description of a mission bundle (``mission.toml``) and the bundle itself.

Every section is a frozen pydantic model that forbids unknown keys, so a misspelt key is an error, not a silent
default, and refuses NaN and infinite numbers (lever arms, rotations, rates, origins, start times, every float).
Angles are given in degrees in the file (fields named ``*_deg``) and exposed in radians by properties.
See ``docs/mission-format.md`` for the file, field by field.

Values that are valid but physically implausible (a 25 m lever arm, a mounting rotation that looks like radians,
a gyro at 20 rad/s, a depth that jumps at 100 m/s) are not errors: :meth:`MissionMeta.plausibility_warnings` and
:meth:`MissionBundle.plausibility_warnings` return one line per suspicious field, naming it, for ``validate`` and
``run`` to show.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..units import DEG
from .streams import (
    AltimeterSamples,
    AttitudeSamples,
    CameraFrames,
    DepthSamples,
    DvlSamples,
    HeadingSamples,
    ImuSamples,
    PositionFixes,
    SonarPings,
    Trajectory,
)

__all__ = [
    "SensorSpec",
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
    "PositionSpec",
    "SonarSpec",
]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Mount(_Model):
    """Where a sensor sits on the vehicle and how its clock relates to the vehicle clock.

    ``lever_arm_m`` is ``r_bs_b`` (sensor origin relative to the body origin, in ``b``); ``rotation_rpy_deg`` gives
    ``R_bs`` (sensor axes into body axes) as roll, pitch, yaw in degrees; ``time_offset_s`` is added to the
    sensor's time stamps to put them on the vehicle clock.
    """

    lever_arm_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="lever arm r_bs_b: sensor origin relative to the body origin, in b (x fwd, y stbd, z down), m",
    )
    rotation_rpy_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="R_bs (sensor axes into body axes) as roll, pitch, yaw, deg; R = Rz(yaw) Ry(pitch) Rx(roll)",
    )
    time_offset_s: float = Field(
        0.0, description="added to the sensor's file time stamps to put them on the vehicle clock, s"
    )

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
    """The keys every stream section of ``mission.toml`` has: its file and its mounting.

    A sensor kind's section model (:class:`ImuSpec`, ...; a kind registered in :mod:`auvnav.sensors` names its
    model) subclasses it and adds its noise figures, each a field with its unit in the description.
    """

    file: str | None = Field(None, description="stream file relative to the bundle folder (default: the standard name)")
    mount: Mount = Field(Mount(), description="mounting and clock offset of the sensor")


SensorSpec = _Sensor
"""Public name of the base of every stream section (subclass it for the section of a new sensor kind)."""


class ImuSpec(_Sensor):
    """IMU noise figures (datasheet units) and mounting. The IMU frame defines ``b`` unless rotated."""

    rate_hz: float = Field(100.0, gt=0, description="nominal sample rate, Hz")
    gyro_arw_deg_sqrt_h: float = Field(0.1, ge=0, description="angle random walk, deg/sqrt(h)")
    accel_vrw_m_s_sqrt_h: float = Field(0.05, ge=0, description="velocity random walk, m/s/sqrt(h)")
    gyro_bias_instability_deg_h: float = Field(1.0, ge=0, description="gyro bias instability, deg/h")
    accel_bias_instability_mg: float = Field(0.05, ge=0, description="accelerometer bias instability, mg")
    bias_correlation_time_s: float = Field(300.0, gt=0, description="Gauss-Markov bias correlation time, s")
    gyro_turn_on_bias_deg_h: float = Field(0.0, ge=0, description="one-sigma turn-on gyro bias, deg/h")
    gyro_scale_ppm: float = Field(
        0.0, ge=0, description="one-sigma gyro scale-factor error, ppm (0: calibrated, no scale states by default)"
    )
    accel_turn_on_bias_mg: float = Field(0.0, ge=0, description="one-sigma turn-on accelerometer bias, mg")
    accel_scale_ppm: float | None = Field(
        None,
        ge=0,
        description="one-sigma accelerometer scale-factor error, ppm (absent: not declared, the accelerometer "
        "scale taken as exact; 0: calibrated; > 0: the graph backend estimates an x/y accelerometer scale variable "
        "with this prior unless [fusion.graph] says otherwise; the ESKF does not model it)",
    )


class DvlSpec(_Sensor):
    """DVL noise and limits."""

    rate_hz: float = Field(5.0, gt=0, description="nominal sample rate, Hz")
    sigma_m_s: float = Field(0.01, gt=0, description="one-sigma velocity noise per axis at low speed, m/s")
    sigma_per_speed: float = Field(0.002, ge=0, description="noise growth per m/s of speed (fraction)")
    scale_sigma: float = Field(
        0.0,
        ge=0,
        description="one-sigma scale-factor error of the velocity (fraction, e.g. 0.002 for a datasheet's "
        "0.2 % of the speed: the sound-speed and calibration error, constant over a mission; 0: calibrated; "
        "> 0 turns on the filter's DVL scale state unless [fusion] estimate_dvl_scale says otherwise)",
    )
    max_altitude_m: float = Field(30.0, gt=0, description="bottom lock is lost above this altitude, m")


class DepthSpec(_Sensor):
    """Pressure depth sensor."""

    rate_hz: float = Field(10.0, gt=0, description="nominal sample rate, Hz")
    sigma_m: float = Field(0.02, gt=0, description="one-sigma depth noise, m")


class HeadingSpec(_Sensor):
    """Compass heading."""

    rate_hz: float = Field(10.0, gt=0, description="nominal sample rate, Hz")
    sigma_deg: float = Field(1.0, gt=0, description="one-sigma heading noise, deg")
    deviation_sigma_deg: float = Field(
        0.0,
        ge=0,
        description="one-sigma of each uncalibrated compass deviation coefficient B, C, D, E (a heading-dependent "
        "error), deg (0: calibrated, no deviation states by default)",
    )
    offset_sigma_deg: float = Field(
        0.0,
        ge=0,
        description="one-sigma of the compass's constant offset from true north (declination, calibration, the "
        "vehicle's own field) that no aid on board observes, deg (0: none; > 0: without position fixes the filter's "
        "position and yaw covariances include it as a consider parameter)",
    )
    offset_rw_deg_sqrt_h: float = Field(
        0.0,
        ge=0,
        description="random walk of the compass offset (magnetic disturbance near structures, normal in harbours), "
        "deg/sqrt(h) (0: none; > 0: the filter keeps a heading-offset state driven by it)",
    )


class AttitudeSpec(_Sensor):
    """AHRS / MRU attitude (roll, pitch, optionally yaw)."""

    rate_hz: float = Field(10.0, gt=0, description="nominal sample rate, Hz")
    sigma_deg: float = Field(0.2, gt=0, description="roll/pitch one-sigma, deg")
    yaw_sigma_deg: float = Field(1.0, gt=0, description="yaw one-sigma when the AHRS gives yaw, deg")


class AltimeterSpec(_Sensor):
    """Altimeter (range to the sea floor)."""

    rate_hz: float = Field(5.0, gt=0, description="nominal sample rate, Hz")
    sigma_m: float = Field(0.05, gt=0, description="one-sigma range noise, m")


class PositionSpec(_Sensor):
    """Absolute position fixes (USBL, GPS at the surface, NavSatFix) of ``position.csv``.

    Each fix carries its own covariance; ``mount.lever_arm_m`` is the transponder/antenna position in ``b`` and
    ``mount.time_offset_s`` compensates the latency (a fix stamped ``L`` seconds late has ``time_offset_s = -L``).
    """

    kind: str = Field("usbl", description="what gives the fixes (usbl, gps, navsatfix, ...): a label for reports")
    rate_hz: float = Field(0.1, gt=0, description="nominal fix rate, Hz")


class SonarSpec(_Sensor):
    """Mechanically scanned imaging sonar geometry (paper Section V-B)."""

    frequency_hz: float = Field(675e3, gt=0, description="acoustic frequency, Hz")
    beam_width_h_deg: float = Field(3.0, gt=0, le=90, description="horizontal (along-scan) beam width, deg")
    beam_width_v_deg: float = Field(40.0, gt=0, le=180, description="vertical beam width, deg")
    tilt_deg: float = Field(10.0, ge=-90, le=90, description="down-tilt of the beam axis, deg")
    max_range_m: float = Field(20.0, gt=0, description="nominal maximum range, m (per-ping geometry is in sonar.npz)")
    n_bins: int = Field(200, ge=1, description="nominal number of range bins per ping")
    sector_deg: float = Field(135.0, gt=0, le=360, description="scanned sector width, deg (360 = continuous rotation)")
    step_deg: float = Field(1.8, gt=0, description="head step between pings, deg")
    sound_speed_m_s: float = Field(1500.0, gt=1300, lt=1700, description="speed of sound used for ranges, m/s")


class CameraSpec(_Sensor):
    """Pinhole camera with OpenCV radial-tangential distortion (k1, k2, p1, p2, k3)."""

    width: int = Field(640, ge=8, description="image width, pixels")
    height: int = Field(480, ge=8, description="image height, pixels")
    fx: float = Field(500.0, gt=0, description="focal length along x (columns), pixels")
    fy: float = Field(500.0, gt=0, description="focal length along y (rows), pixels")
    cx: float = Field(320.0, description="principal point x (column), pixels")
    cy: float = Field(240.0, description="principal point y (row), pixels")
    dist: tuple[float, float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0), description="OpenCV distortion coefficients (k1, k2, p1, p2, k3)"
    )
    fps: float = Field(20.0, gt=0, description="nominal frame rate, frames/s")

    @property
    def K(self) -> NDArray[np.float64]:
        """Intrinsic matrix (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


class MissionInfo(_Model):
    """Free description plus the geodetic origin of ``n`` when known."""

    name: str = Field("mission", description="short name of the mission (non-empty)")
    description: str = Field("", description="free text")
    origin_lat_deg: float | None = Field(None, ge=-90, le=90, description="geodetic latitude of the origin of n, deg")
    origin_lon_deg: float | None = Field(
        None, ge=-180, le=180, description="geodetic longitude of the origin of n, deg"
    )
    origin_alt_m: float = Field(0.0, description="altitude of the origin of n above the ellipsoid, m")
    start_unix_s: float | None = Field(None, description="wall-clock time of t = 0, when known")
    source: str = Field("", description="where the data came from (simulator, importer and source log)")

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("must not be empty")
        return v


class MissionMeta(_Model):
    """Contents of ``mission.toml``: one optional section per sensor; a section present means the stream exists."""

    format_version: int = Field(1, ge=1, le=1, description="bundle format version (1)")
    mission: MissionInfo = Field(MissionInfo(), description="description and geodetic origin")
    imu: ImuSpec | None = Field(None, description="IMU stream imu.csv")
    dvl: DvlSpec | None = Field(None, description="DVL stream dvl.csv")
    depth: DepthSpec | None = Field(None, description="depth stream depth.csv")
    heading: HeadingSpec | None = Field(None, description="compass stream heading.csv")
    attitude: AttitudeSpec | None = Field(None, description="AHRS stream attitude.csv")
    altimeter: AltimeterSpec | None = Field(None, description="altimeter stream altimeter.csv")
    position: PositionSpec | None = Field(None, description="position-fix stream position.csv (USBL, GPS)")
    sonar: SonarSpec | None = Field(None, description="imaging sonar stream sonar.npz")
    camera: CameraSpec | None = Field(None, description="camera stream camera.csv + camera/")
    truth: _Sensor | None = Field(None, description="ground-truth trajectory truth.csv")
    reference: _Sensor | None = Field(None, description="reference trajectory reference.csv (e.g. GPS)")
    _other: dict[str, _Sensor] = PrivateAttr(default_factory=dict)

    @property
    def other_sections(self) -> Mapping[str, _Sensor]:
        """Sections of stream kinds registered beyond the fields above (:func:`auvnav.sensors.register`), by name.

        In ``mission.toml`` each is a top-level section like the others; :mod:`auvnav.io` validates it with the
        section model its stream declares. Not a field: set it with :meth:`with_sections` or
        :meth:`with_other_sections`.
        """
        return MappingProxyType(self._other)

    def with_other_sections(self, sections: Mapping[str, _Sensor]) -> MissionMeta:
        """A copy whose :attr:`other_sections` are ``sections``."""
        for k, v in sections.items():
            if k in type(self).model_fields or not isinstance(v, _Sensor):
                raise DataError(f"other section {k!r}: expected a new name and a SensorSpec, got {type(v).__name__}")
        new = self.model_copy()
        new._other = dict(sections)
        return new

    @classmethod
    def with_sections(cls, sections: Mapping[str, _Sensor | Mapping[str, object] | None], **kw: object) -> MissionMeta:
        """A description from stream sections by name: each goes to its field, or to :attr:`other_sections`."""
        fields = {k: v for k, v in sections.items() if k in cls.model_fields and v is not None}
        other = {k: v for k, v in sections.items() if k not in cls.model_fields and v is not None}
        meta = cls(**kw, **fields)  # type: ignore[arg-type]
        return meta.with_other_sections(other) if other else meta  # type: ignore[arg-type]

    def section(self, name: str) -> _Sensor | None:
        """The section of stream ``name`` (a field or one of :attr:`other_sections`), None when absent."""
        if name in type(self).model_fields:
            sec = getattr(self, name)
            return sec if isinstance(sec, _Sensor) else None
        return self._other.get(name)

    def sections(self) -> dict[str, _Sensor]:
        """Every stream section present, by name (the fields first, in their order, then the others)."""
        out = {k: v for k in type(self).model_fields if isinstance(v := getattr(self, k), _Sensor)}
        out.update(self._other)
        return out

    def plausibility_warnings(self) -> list[str]:
        """One line per valid but physically implausible value, naming its dotted key (empty when none)."""
        return _meta_warnings(self)


_NOT_STREAMS = frozenset({"meta", "root", "other_streams"})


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
    position: PositionFixes | None = None
    sonar: SonarPings | None = None
    camera: CameraFrames | None = None
    truth: Trajectory | None = None
    reference: Trajectory | None = None
    root: Path | None = None
    other_streams: Mapping[str, object] = field(default_factory=dict)
    """Streams of kinds registered beyond the typed attributes above (:mod:`auvnav.sensors`), by name."""

    @classmethod
    def with_streams(
        cls, meta: MissionMeta, streams: Mapping[str, object | None], *, root: Path | None = None
    ) -> MissionBundle:
        """A bundle from streams by name: each goes to its attribute, or to :attr:`other_streams`."""
        typed = {f.name for f in fields(cls)} - _NOT_STREAMS
        kw = {k: v for k, v in streams.items() if k in typed}
        other = {k: v for k, v in streams.items() if k not in typed and v is not None}
        return cls(meta=meta, root=root, other_streams=other, **kw)  # type: ignore[arg-type]

    def stream(self, name: str) -> object | None:
        """The stream called ``name`` (an attribute or one of :attr:`other_streams`), None when absent."""
        if name in _NOT_STREAMS:
            return None
        return getattr(self, name) if name in self.__dataclass_fields__ else self.other_streams.get(name)

    def replace_streams(self, streams: Mapping[str, object | None]) -> MissionBundle:
        """A copy with the given streams replaced (None removes one), attributes and others alike."""
        typed = {k: v for k, v in streams.items() if k in self.__dataclass_fields__ and k not in _NOT_STREAMS}
        other = dict(self.other_streams)
        for k, v in streams.items():
            if k not in typed:
                if v is None:
                    other.pop(k, None)
                else:
                    other[k] = v
        return dataclasses.replace(self, other_streams=other, **typed)  # type: ignore[arg-type]

    def streams(self) -> dict[str, object]:
        """The streams present, by name: the typed attributes in their order, then :attr:`other_streams`.

        :mod:`auvnav.io` and ``validate`` iterate the stream registry (:data:`auvnav.sensors.STREAMS`) instead,
        which sits above this layer; this order is the attributes' own.
        """
        out = {
            f.name: v for f in fields(self) if f.name not in _NOT_STREAMS and (v := getattr(self, f.name)) is not None
        }
        out.update({k: v for k, v in self.other_streams.items() if v is not None})
        return out

    def plausibility_warnings(self) -> list[str]:
        """:meth:`MissionMeta.plausibility_warnings` plus one line per implausible stream magnitude."""
        return _meta_warnings(self.meta) + _stream_warnings(self)


# ----------------------------------------------------------------------------------------- plausibility checks
# Soft limits for an AUV: beyond them a value is legal but most likely in the wrong unit. Hard limits (errors)
# live in the stream classes (e.g. |gyro| <= 35 rad/s, depth <= 11000 m).
LEVER_ARM_MAX_M = 20.0
TIME_OFFSET_MAX_S = 3600.0
RATE_MAX_HZ = 10_000.0
GYRO_P99_MAX_RAD_S = 5.0
DEPTH_RATE_P99_MAX_M_S = 5.0
DEPTH_SPIKE_M = 10.0
DVL_SPEED_P99_MAX_M_S = 5.0
YAW_RATE_P99_MAX_RAD_S = 3.0
START_UNIX_RANGE_S = (0.0, 4_102_444_800.0)  # 1970 .. 2100


def _looks_like_radians(deg: tuple[float, ...]) -> bool:
    """Non-zero angles that are all multiples of pi/4 in radians (e.g. 1.5708 for a 90 deg turn)."""
    nz = [abs(v) for v in deg if v != 0.0]
    return bool(nz) and all(v < 6.3 and min(abs(v - k * math.pi / 4) for k in range(1, 9)) < 2e-3 for v in nz)


def _meta_warnings(meta: MissionMeta) -> list[str]:
    out: list[str] = []
    for name, sec in meta.sections().items():
        m = sec.mount
        far = [v for v in m.lever_arm_m if abs(v) > LEVER_ARM_MAX_M]
        if far:
            out.append(
                f"{name}.mount.lever_arm_m: {far[0]:g} m is more than {LEVER_ARM_MAX_M:g} m from the body origin "
                "(expected metres; is it mm or cm?)"
            )
        if any(abs(v) > 360.0 for v in m.rotation_rpy_deg):
            out.append(f"{name}.mount.rotation_rpy_deg: {list(m.rotation_rpy_deg)} has an angle beyond one turn")
        elif _looks_like_radians(m.rotation_rpy_deg):
            out.append(
                f"{name}.mount.rotation_rpy_deg: {list(m.rotation_rpy_deg)} look like radians; the field is in degrees"
            )
        if abs(m.time_offset_s) > TIME_OFFSET_MAX_S:
            out.append(f"{name}.mount.time_offset_s: {m.time_offset_s:g} s is more than an hour (expected seconds)")
        for key in ("rate_hz", "fps"):
            rate = getattr(sec, key, None)
            if rate is not None and rate > RATE_MAX_HZ:
                out.append(f"{name}.{key}: {rate:g} is above {RATE_MAX_HZ:g} Hz (expected Hz)")
    info = meta.mission
    if info.start_unix_s is not None and not START_UNIX_RANGE_S[0] <= info.start_unix_s <= START_UNIX_RANGE_S[1]:
        hint = " (milliseconds?)" if info.start_unix_s > 1e11 else ""
        out.append(f"mission.start_unix_s: {info.start_unix_s:g} is not a time between 1970 and 2100{hint}")
    if info.origin_lat_deg == 0.0 and info.origin_lon_deg == 0.0:
        out.append("mission.origin_lat_deg/origin_lon_deg: 0, 0 is in the Gulf of Guinea; leave them out if unknown")
    if not -11_000.0 <= info.origin_alt_m <= 9_000.0:
        out.append(f"mission.origin_alt_m: {info.origin_alt_m:g} m is not an altitude on Earth (expected metres)")
    cam = meta.camera
    if cam is not None:
        if max(cam.fx, cam.fy) > 50 * max(cam.width, cam.height):
            out.append(f"camera.fx/fy: {max(cam.fx, cam.fy):g} px for a {cam.width}x{cam.height} image (< 1 deg view)")
        if not (0 <= cam.cx <= cam.width and 0 <= cam.cy <= cam.height):
            out.append(f"camera.cx/cy: ({cam.cx:g}, {cam.cy:g}) lies outside the {cam.width}x{cam.height} image")
    return out


def _p99(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, 99)) if x.size else 0.0


def _stream_warnings(b: MissionBundle) -> list[str]:
    out: list[str] = []
    if b.imu is not None and len(b.imu) > 0:
        w = _p99(np.linalg.norm(b.imu.gyro_b, axis=1))
        if w > GYRO_P99_MAX_RAD_S:
            out.append(f"imu gyro: 99% of |omega| up to {w:.3g} rad/s, implausible for an AUV (expected rad/s; deg/s?)")
    if b.depth is not None and len(b.depth) >= 5:
        d = b.depth.depth
        med = np.median(np.lib.stride_tricks.sliding_window_view(d, 5), axis=1)
        jump = np.abs(d[2:-2] - med)
        if np.nanmax(jump) > DEPTH_SPIKE_M:
            i = int(np.nanargmax(jump)) + 2
            out.append(
                f"depth depth: sample {i} (line {i + 2} of the file) is {d[i]:.4g} m, {jump[i - 2]:.4g} m away "
                "from its neighbours (a spike, or a wrong unit?)"
            )
    if b.depth is not None and len(b.depth) > 2:
        rate = _p99(np.abs(np.diff(b.depth.depth)) / np.diff(b.depth.t))
        if rate > DEPTH_RATE_P99_MAX_M_S:
            out.append(
                f"depth depth: changes at up to {rate:.3g} m/s between samples, faster than a vehicle dives "
                "(expected metres; spikes or a unit change?)"
            )
    if b.dvl is not None and len(b.dvl) > 0:
        v = np.linalg.norm(np.where(b.dvl.valid, b.dvl.vel_d, 0.0), axis=1)
        sp = _p99(v)
        if sp > DVL_SPEED_P99_MAX_M_S:
            out.append(f"dvl velocity: 99% of speeds up to {sp:.3g} m/s, implausible for an AUV (expected m/s)")
    if b.heading is not None and len(b.heading) > 2:
        d = np.angle(np.exp(1j * np.diff(b.heading.yaw)))
        r = _p99(np.abs(d) / np.diff(b.heading.t))
        if r > YAW_RATE_P99_MAX_RAD_S:
            out.append(f"heading yaw: turns at up to {r:.3g} rad/s between samples (expected radians)")
    return out
