"""Configuration of the simulator: one frozen pydantic section per sensor, every figure configurable.

Angles are in degrees in the file (fields named ``*_deg``); noise figures are in datasheet units stated in each
field's description. Cross-field checks (beam wider than the sector, camera that cannot see the floor, a pattern
that does not fit in the pool) raise :class:`~auvnav.errors.ConfigError` from :func:`check_config`.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import ConfigError

__all__ = [
    "IMU_GRADES",
    "AltimeterSimConfig",
    "CameraSimConfig",
    "DepthSimConfig",
    "DvlSimConfig",
    "HeadingSimConfig",
    "ImuGrade",
    "ImuSimConfig",
    "MruSimConfig",
    "PoolConfig",
    "SimConfig",
    "SonarSimConfig",
    "SurveyConfig",
    "TrajectoryConfig",
    "check_config",
    "make_sim_config",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Vec3 = tuple[float, float, float]


class TrajectoryConfig(_Section):
    """Truth motion: pattern, speed, depth changes, attitude behaviour."""

    pattern: Literal["lawnmower", "loops", "figure8"] = Field("lawnmower", description="path pattern")
    speed_m_s: float = Field(0.8, ge=0.2, le=1.5, description="cruise speed over ground on straight legs, m/s")
    turn_speed_m_s: float = Field(0.4, ge=0.2, le=1.5, description="speed in the tightest turns, m/s")
    turn_radius_m: float = Field(2.5, gt=0.5, le=50, description="radius of the turns of lawnmower and loops, m")
    leg_spacing_m: float = Field(10.0, gt=0.5, le=100, description="lawnmower track spacing (at least 4 turn radii), m")
    margin_m: float = Field(4.0, ge=0.5, le=50, description="closest approach of the path to the area edge, m")
    altitude_m: float = Field(2.0, gt=0.3, le=50, description="mean height of the vehicle above the floor, m")
    depth_amplitude_m: float = Field(0.4, ge=0, le=20, description="amplitude of the slow depth changes, m")
    depth_period_m: float = Field(60.0, gt=1, description="path length of one depth oscillation, m")
    sideslip_deg: float = Field(2.0, ge=0, le=20, description="amplitude of the slowly varying sideslip, deg")
    sideslip_period_s: float = Field(45.0, gt=1, description="period of the sideslip oscillation, s")
    roll_gain: float = Field(0.3, ge=0, le=1, description="roll as a fraction of the coordinated-turn bank angle")
    pitch_trim_deg: float = Field(0.0, ge=-20, le=20, description="constant pitch added to the flight-path pitch")
    knot_interval_s: float = Field(1.0, gt=0.05, le=20, description="knot spacing of the quintic truth spline, s")
    truth_rate_hz: float = Field(100.0, gt=0, le=2000, description="rate at which truth is written to the bundle, Hz")


class PoolConfig(_Section):
    """The ``pool`` scenario: a rectangular pool with vertical walls and objects on a textured floor."""

    length_m: float = Field(50.0, gt=5, le=500, description="extent along north, m")
    width_m: float = Field(20.0, gt=5, le=500, description="extent along east, m")
    depth_m: float = Field(3.5, gt=1, le=50, description="water depth (floor below the surface), m")
    n_boxes: int = Field(3, ge=0, le=50, description="boxes on the floor")
    n_cylinders: int = Field(2, ge=0, le=50, description="upright cylinders on the floor")
    pipe: bool = Field(True, description="lay a pipe across the floor")
    texture_res_m: float = Field(0.01, gt=0.002, le=0.2, description="floor texture resolution, m per texel")
    height_res_m: float = Field(0.05, gt=0.005, le=1, description="height-field resolution (sonar), m per cell")
    tile_m: float = Field(0.25, gt=0.02, le=5, description="floor tile size, m")


class SurveyConfig(_Section):
    """The ``survey`` scenario: open seabed with relief, rocks and man-made targets on sand."""

    size_m: float = Field(140.0, gt=10, le=1000, description="side of the square area, m")
    depth_m: float = Field(20.0, gt=3, le=6000, description="mean water depth, m")
    relief_m: float = Field(0.8, ge=0, le=20, description="one-sigma height of the seabed relief, m")
    relief_scale_m: float = Field(12.0, gt=0.5, description="horizontal scale of the relief, m")
    n_rocks: int = Field(40, ge=0, le=2000, description="scattered rocks")
    n_targets: int = Field(6, ge=0, le=200, description="man-made targets (boxes, cylinders)")
    texture_res_m: float = Field(0.04, gt=0.002, le=0.5, description="seabed texture resolution, m per texel")
    height_res_m: float = Field(0.1, gt=0.01, le=2, description="height-field resolution, m per cell")


ImuGrade = Literal["mems", "tactical", "navigation"]

IMU_GRADES: dict[str, dict[str, float]] = {
    # Figures typical of datasheets of each class (e.g. MEMS: ADIS16470/STIM300 class; tactical: HG1700/FOG class;
    # navigation: ring-laser PHINS/HG9900 class). Units: deg/sqrt(h), deg/h, m/s/sqrt(h), mg, ppm; output LSB in
    # rad/s and m/s^2 (a 16-bit MEMS output: 0.01 deg/s and 0.25 mg).
    "mems": dict(
        gyro_arw_deg_sqrt_h=0.3,
        gyro_bias_instability_deg_h=8.0,
        gyro_turn_on_bias_deg_h=50.0,
        gyro_scale_ppm=1000.0,
        accel_vrw_m_s_sqrt_h=0.06,
        accel_bias_instability_mg=0.05,
        accel_turn_on_bias_mg=2.0,
        accel_scale_ppm=1000.0,
        gyro_quantum_rad_s=1.7e-4,
        accel_quantum_m_s2=2.4e-3,
    ),
    "tactical": dict(
        gyro_arw_deg_sqrt_h=0.05,
        gyro_bias_instability_deg_h=0.5,
        gyro_turn_on_bias_deg_h=1.0,
        gyro_scale_ppm=150.0,
        accel_vrw_m_s_sqrt_h=0.03,
        accel_bias_instability_mg=0.02,
        accel_turn_on_bias_mg=0.5,
        accel_scale_ppm=300.0,
        gyro_quantum_rad_s=1e-6,
        accel_quantum_m_s2=1e-4,
    ),
    "navigation": dict(
        gyro_arw_deg_sqrt_h=0.002,
        gyro_bias_instability_deg_h=0.005,
        gyro_turn_on_bias_deg_h=0.01,
        gyro_scale_ppm=5.0,
        accel_vrw_m_s_sqrt_h=0.005,
        accel_bias_instability_mg=0.005,
        accel_turn_on_bias_mg=0.025,
        accel_scale_ppm=20.0,
        gyro_quantum_rad_s=1e-7,
        accel_quantum_m_s2=1e-5,
    ),
}


class ImuSimConfig(_Section):
    """Strapdown IMU: grade presets; any figure given explicitly overrides the grade's value."""

    enabled: bool = Field(True, description="simulate the IMU")
    grade: ImuGrade = Field("tactical", description="preset of noise figures: mems, tactical or navigation")
    rate_hz: float = Field(100.0, gt=0, le=2000, description="sample rate, Hz")
    gyro_arw_deg_sqrt_h: float | None = Field(None, ge=0, description="angle random walk, deg/sqrt(h)")
    gyro_bias_instability_deg_h: float | None = Field(None, ge=0, description="gyro Gauss-Markov bias sigma, deg/h")
    gyro_turn_on_bias_deg_h: float | None = Field(None, ge=0, description="one-sigma gyro turn-on bias, deg/h")
    gyro_scale_ppm: float | None = Field(None, ge=0, description="one-sigma gyro scale-factor error, ppm")
    accel_vrw_m_s_sqrt_h: float | None = Field(None, ge=0, description="velocity random walk, m/s/sqrt(h)")
    accel_bias_instability_mg: float | None = Field(None, ge=0, description="accel Gauss-Markov bias sigma, mg")
    accel_turn_on_bias_mg: float | None = Field(None, ge=0, description="one-sigma accel turn-on bias, mg")
    accel_scale_ppm: float | None = Field(None, ge=0, description="one-sigma accel scale-factor error, ppm")
    bias_correlation_time_s: float = Field(300.0, gt=0, description="Gauss-Markov bias correlation time, s")
    gyro_quantum_rad_s: float | None = Field(None, ge=0, description="gyro output resolution (LSB), rad/s; 0 = none")
    accel_quantum_m_s2: float | None = Field(None, ge=0, description="accel output resolution (LSB), m/s^2; 0 = none")
    noiseless: bool = Field(False, description="output the exact angular rate and specific force")

    def figure(self, name: str) -> float:
        """The effective value of a noise figure (explicit value, else the grade's), in its datasheet unit."""
        v = getattr(self, name)
        return float(IMU_GRADES[self.grade][name] if v is None else v)


class DvlSimConfig(_Section):
    """Doppler velocity log (bottom track)."""

    enabled: bool = Field(True, description="simulate the DVL")
    rate_hz: float = Field(5.0, gt=0, le=100, description="sample rate, Hz")
    lever_arm_m: Vec3 = Field((0.2, 0.0, 0.25), description="r_bd_b, DVL position in the body frame, m")
    rotation_rpy_deg: Vec3 = Field((0.0, 0.0, 45.0), description="R_bd as roll, pitch, yaw, deg")
    sigma_m_s: float = Field(0.005, ge=0, description="one-sigma noise per axis at zero speed, m/s")
    sigma_per_speed: float = Field(0.01, ge=0, description="added one-sigma noise per m/s of speed, (m/s)/(m/s)")
    scale_error: float = Field(
        0.002,
        ge=0,
        le=0.1,
        description="fixed scale-factor error (fraction); mission.toml declares it as dvl.scale_sigma",
    )
    max_altitude_m: float = Field(30.0, gt=0, description="bottom lock is lost above this altitude, m")
    min_altitude_m: float = Field(0.3, ge=0, description="bottom lock is lost below this altitude, m")
    dropout_rate_hz: float = Field(0.005, ge=0, description="rate at which random losses of lock start, 1/s")
    dropout_mean_s: float = Field(3.0, gt=0, description="mean duration of a random loss of lock, s")
    noiseless: bool = Field(False, description="no noise, scale error or random dropouts")


class DepthSimConfig(_Section):
    """Pressure depth sensor."""

    enabled: bool = Field(True, description="simulate the depth sensor")
    rate_hz: float = Field(10.0, gt=0, le=1000, description="sample rate, Hz")
    lever_arm_m: Vec3 = Field((-0.3, 0.0, 0.0), description="r_bp_b, sensor position in the body frame, m")
    sigma_m: float = Field(0.01, ge=0, description="one-sigma white noise, m")
    bias_m: float = Field(0.02, description="constant offset (atmospheric pressure error), m")
    noiseless: bool = Field(False, description="exact depth of the sensor")


class HeadingSimConfig(_Section):
    """Magnetic compass / AHRS heading with a heading-dependent deviation."""

    enabled: bool = Field(True, description="simulate the compass")
    rate_hz: float = Field(10.0, gt=0, le=1000, description="sample rate, Hz")
    sigma_deg: float = Field(0.5, ge=0, description="one-sigma white noise, deg")
    deviation_deg: tuple[float, float, float, float] = Field(
        (1.0, 0.5, 0.3, 0.0),
        description="deviation coefficients B, C, D, E, deg: B sin(h) + C cos(h) + D sin(2h) + E cos(2h)",
    )
    noiseless: bool = Field(False, description="exact heading, no deviation")


class MruSimConfig(_Section):
    """Motion reference unit: roll and pitch (no yaw)."""

    enabled: bool = Field(True, description="simulate the MRU")
    rate_hz: float = Field(10.0, gt=0, le=1000, description="sample rate, Hz")
    sigma_deg: float = Field(0.1, ge=0, description="one-sigma roll and pitch noise, deg")
    noiseless: bool = Field(False, description="exact roll and pitch")


class AltimeterSimConfig(_Section):
    """Echo-sounder altimeter along the body z axis."""

    enabled: bool = Field(True, description="simulate the altimeter")
    rate_hz: float = Field(5.0, gt=0, le=100, description="sample rate, Hz")
    lever_arm_m: Vec3 = Field((0.4, 0.0, 0.25), description="r_ba_b, transducer position in the body frame, m")
    sigma_m: float = Field(0.02, ge=0, description="one-sigma noise, m")
    max_range_m: float = Field(50.0, gt=0, description="no echo beyond this range (invalid), m")
    noiseless: bool = Field(False, description="exact range")


class UsblSimConfig(_Section):
    """USBL position fixes from a surface transceiver: range-dependent noise, outliers, dropouts, latency."""

    enabled: bool = Field(False, description="simulate USBL position fixes (position.csv)")
    rate_hz: float = Field(0.1, gt=0, le=10, description="fix rate, Hz (0.1: one fix every 10 s)")
    lever_arm_m: Vec3 = Field((0.0, 0.0, -0.2), description="r_bt_b, transponder position in the body frame, m")
    transceiver_n_m: Vec3 = Field(
        (0.0, 0.0, 0.0), description="position of the surface transceiver in n (north, east, down), m"
    )
    sigma_m: float = Field(0.05, ge=0, description="one-sigma noise per axis at zero range, m")
    sigma_per_range: float = Field(
        0.005, ge=0, description="noise growth per metre of slant range (fraction: 0.005 = 0.5 % of range)"
    )
    outlier_probability: float = Field(
        0.05, ge=0, lt=1, description="chance that a fix is an outlier (multipath: offset by outlier_sigma_m)"
    )
    outlier_sigma_m: float = Field(5.0, ge=0, description="one-sigma offset of an outlier per axis, m")
    dropout_probability: float = Field(0.1, ge=0, lt=1, description="chance that a fix is lost")
    latency_s: float = Field(
        0.0, ge=0, description="fixes are stamped this late (mission.toml gets time_offset_s = -latency_s), s"
    )
    noiseless: bool = Field(False, description="exact transponder positions, no outliers or dropouts")


class SonarSimConfig(_Section):
    """Mechanically scanned imaging sonar (paper Section V-B)."""

    enabled: bool = Field(True, description="simulate the imaging sonar")
    lever_arm_m: Vec3 = Field((0.6, 0.0, -0.15), description="r_bs_b, head position in the body frame, m")
    rotation_rpy_deg: Vec3 = Field((0.0, 0.0, 0.0), description="R_bs as roll, pitch, yaw, deg")
    frequency_hz: float = Field(675e3, gt=0, description="carrier frequency, Hz")
    max_range_m: float = Field(20.0, gt=0.5, le=300, description="range of the last bin, m")
    n_bins: int = Field(200, ge=8, le=4000, description="range bins per ping")
    sector_deg: float = Field(135.0, gt=0, le=360, description="scanned sector centred ahead; 360 = full turn")
    step_deg: float = Field(1.8, gt=0, le=45, description="head step between pings, deg")
    beam_width_h_deg: float = Field(3.0, gt=0, le=90, description="horizontal -3 dB beam width, deg")
    beam_width_v_deg: float = Field(40.0, gt=0, le=180, description="vertical -3 dB beam width, deg")
    tilt_deg: float = Field(10.0, ge=-90, le=90, description="down-tilt of the beam axis, deg")
    sound_speed_m_s: float = Field(1500.0, gt=1300, lt=1700, description="speed of sound, m/s")
    ping_overhead_s: float = Field(0.02, ge=0, description="head step and processing time added per ping, s")
    absorption_db_m: float = Field(0.2, ge=0, description="absorption at the carrier (675 kHz sea water), dB/m")
    tvg_log_coeff: float = Field(30.0, ge=0, le=60, description="time-varying gain, dB per decade of range")
    floor_strength_db: float = Field(-27.0, description="floor backscatter strength at normal incidence, dB")
    wall_strength_db: float = Field(-10.0, description="wall/object echo strength at normal incidence, dB")
    object_threshold_m: float = Field(0.08, ge=0, description="height above the bare floor treated as object, m")
    speckle_looks: float = Field(2.0, gt=0, description="looks of the Gamma speckle (1 = Rayleigh), dimensionless")
    noise_floor_db: float = Field(-88.0, description="receiver noise level after TVG, dB")
    crosstalk_db: float = Field(-45.0, description="near-range crosstalk level at 0 m, dB (paper Fig. 6)")
    crosstalk_range_m: float = Field(0.5, gt=0, description="e-folding range of the crosstalk, m")
    multipath_db: float = Field(-8.0, description="surface-bounce ghost level relative to the direct echo, dB")
    sidelobe_db: float = Field(-25.0, description="side-lobe level relative to the main lobe, dB")
    sidelobe_offset_deg: float = Field(12.0, gt=0, le=90, description="angular offset of the side lobes, deg")
    horizontal_rays: int = Field(3, ge=1, le=15, description="rays across the main lobe")
    range_oversample: int = Field(2, ge=1, le=8, description="floor samples per range bin")
    display_min_db: float = Field(-90.0, description="level mapped to intensity 0, dB")
    display_max_db: float = Field(-30.0, description="level mapped to intensity 255, dB")
    noiseless: bool = Field(False, description="no speckle, noise, crosstalk, ghosts or side lobes")


class CameraSimConfig(_Section):
    """Monocular colour camera looking at the floor."""

    enabled: bool = Field(True, description="simulate the camera")
    fps: float = Field(20.0, gt=0, le=120, description="frame rate, frames/s")
    width: int = Field(640, ge=16, le=4096, description="image width, px")
    height: int = Field(480, ge=16, le=4096, description="image height, px")
    fx: float = Field(500.0, gt=0, description="focal length along x, px")
    fy: float = Field(500.0, gt=0, description="focal length along y, px")
    cx: float | None = Field(None, description="principal point x, px (default: image centre)")
    cy: float | None = Field(None, description="principal point y, px (default: image centre)")
    dist: tuple[float, float, float, float, float] = Field(
        (-0.08, 0.01, 0.0, 0.0, 0.0), description="OpenCV distortion k1, k2, p1, p2, k3"
    )
    lever_arm_m: Vec3 = Field((0.7, 0.0, 0.2), description="r_bc_b, camera centre in the body frame, m")
    tilt_deg: float = Field(70.0, ge=0, le=90, description="optical axis below the horizontal, deg (90 = down)")
    attenuation_m: Vec3 = Field((0.45, 0.12, 0.08), description="water attenuation per metre, R, G, B, 1/m")
    veil: Vec3 = Field((0.05, 0.25, 0.30), description="backscatter veil colour at infinite range, R, G, B, 0-1")
    light_power: float = Field(6.0, gt=0, description="artificial light gain (1/r^2 falloff), m^2")
    light_beam_deg: float = Field(60.0, gt=0, le=180, description="half-power full angle of the light cone, deg")
    ambient: float = Field(0.15, ge=0, le=1, description="ambient daylight level at the floor, 0-1")
    snow_per_frame: float = Field(25.0, ge=0, description="mean number of marine-snow particles per frame")
    noise_sigma: float = Field(3.0, ge=0, description="sensor noise one-sigma, grey levels")
    image_format: Literal["png", "jpg"] = Field("jpg", description="file format of the written images")
    jpeg_quality: int = Field(92, ge=10, le=100, description="JPEG quality")
    workers: int = Field(2, ge=1, le=64, description="processes rendering frames into a folder (same images for any)")
    noiseless: bool = Field(False, description="no snow, no noise, no veil or light falloff (texture only)")


class SimConfig(_Section):
    """Simulator: scenario, truth motion and one section per sensor."""

    scenario: Literal["pool", "survey"] = Field("pool", description="world: pool or survey")
    duration_s: float = Field(300.0, gt=0, le=86400, description="mission duration, s")
    gravity_m_s2: float = Field(9.80665, gt=9.7, lt=9.9, description="gravity magnitude, m/s^2")
    trajectory: TrajectoryConfig = TrajectoryConfig()
    pool: PoolConfig = PoolConfig()
    survey: SurveyConfig = SurveyConfig()
    imu: ImuSimConfig = ImuSimConfig()
    dvl: DvlSimConfig = DvlSimConfig()
    depth: DepthSimConfig = DepthSimConfig()
    heading: HeadingSimConfig = HeadingSimConfig()
    mru: MruSimConfig = MruSimConfig()
    altimeter: AltimeterSimConfig = AltimeterSimConfig()
    usbl: UsblSimConfig = UsblSimConfig()
    sonar: SonarSimConfig = SonarSimConfig()
    camera: CameraSimConfig = CameraSimConfig()


def make_sim_config(data: dict | None = None, /, **overrides: object) -> SimConfig:
    """Build a :class:`SimConfig` from a nested dict and keyword overrides, raising ConfigError (one line).

    ``make_sim_config({"imu": {"grade": "mems"}}, duration_s=60)``.
    """
    d = dict(data or {})
    d.update(overrides)
    try:
        cfg = SimConfig.model_validate(d)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        raise ConfigError(f"sim.{loc}: {msg}") from None
    check_config(cfg)
    return cfg


def check_config(cfg: SimConfig) -> None:
    """Cross-field checks that a single field cannot express; raise ConfigError naming the field.

    Raises
    ------
    ConfigError
        Beam wider than the sector, a camera that does not see the floor or sits outside the water, a path or
        altitude that does not fit in the scenario.
    """
    s = cfg.sonar
    if s.enabled and s.sector_deg < 360 and s.beam_width_h_deg > s.sector_deg:
        raise ConfigError(
            f"sim.sonar.beam_width_h_deg: {s.beam_width_h_deg} deg is wider than the sector "
            f"sim.sonar.sector_deg = {s.sector_deg} deg"
        )
    if s.enabled and s.step_deg > s.sector_deg:
        raise ConfigError(f"sim.sonar.step_deg: {s.step_deg} deg exceeds the sector of {s.sector_deg} deg")
    c = cfg.camera
    if c.enabled:
        half_v = math.degrees(math.atan2(0.5 * c.height, c.fy))
        if c.tilt_deg - half_v <= 2.0:
            raise ConfigError(
                f"sim.camera.tilt_deg: {c.tilt_deg} deg leaves the top image row {c.tilt_deg - half_v:.1f} deg "
                f"below the horizon; the camera must see only the floor (tilt > {half_v + 2.0:.1f} deg)"
            )
    t = cfg.trajectory
    if cfg.scenario == "pool":
        p = cfg.pool
        if t.altitude_m + t.depth_amplitude_m + 0.5 > p.depth_m:
            raise ConfigError(
                f"sim.trajectory.altitude_m: {t.altitude_m} m (+ depth_amplitude_m {t.depth_amplitude_m} m) puts "
                f"the vehicle less than 0.5 m below the surface of a {p.depth_m} m pool"
            )
        for name, lever in (("camera", c.lever_arm_m), ("sonar", s.lever_arm_m)):
            reach = math.hypot(lever[0], lever[1])
            if t.margin_m <= reach + 0.2:
                raise ConfigError(
                    f"sim.trajectory.margin_m: {t.margin_m} m puts the {name} ({reach:.2f} m from the body origin) "
                    "outside the pool; increase the margin"
                )
        if 2 * t.margin_m + 2 * t.turn_radius_m > min(p.length_m, p.width_m):
            raise ConfigError(
                f"sim.trajectory.turn_radius_m: {t.turn_radius_m} m with margin {t.margin_m} m does not fit in the "
                f"{p.length_m} x {p.width_m} m pool"
            )
    else:
        v = cfg.survey
        if t.altitude_m + t.depth_amplitude_m + 3 * v.relief_m + 0.5 > v.depth_m:
            raise ConfigError(
                f"sim.trajectory.altitude_m: {t.altitude_m} m is too high for a {v.depth_m} m deep survey area"
            )
        if 2 * t.margin_m + 2 * t.turn_radius_m > v.size_m:
            raise ConfigError(f"sim.trajectory.margin_m: {t.margin_m} m does not fit in a {v.size_m} m survey area")
    if t.turn_speed_m_s > t.speed_m_s:
        raise ConfigError(
            f"sim.trajectory.turn_speed_m_s: {t.turn_speed_m_s} m/s exceeds the cruise speed {t.speed_m_s} m/s"
        )
