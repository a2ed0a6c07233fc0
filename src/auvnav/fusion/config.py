"""The ``[fusion]`` configuration section (frozen pydantic model, every field described)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from .graph.config import GraphConfig

__all__ = ["FusionConfig"]


class FusionConfig(BaseModel):
    """Error-state Kalman filter, gating and smoother settings (paper Section IV and beyond)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: str = Field(
        "eskf",
        description="estimator backend (auvnav.fusion.backends registry): eskf = error-state Kalman filter + RTS, "
        "graph = factor-graph smoother on GTSAM ([fusion.graph])",
    )
    graph: GraphConfig = Field(default_factory=GraphConfig, description="factor-graph backend settings")
    earth_rotation: bool = Field(False, description="include the Earth rate and Coriolis terms (needs origin_lat_deg)")
    latitude_gravity: bool = Field(
        False, description="WGS-84 normal gravity at the mission origin latitude instead of the standard 9.80665 m/s^2"
    )
    max_segment_s: float = Field(0.5, gt=0, le=10, description="longest IMU propagation between filter epochs, s")
    gate_probability: float = Field(
        0.9999, gt=0.5, lt=1.0, description="chi-square NIS gate probability (per sensor, per update)"
    )
    gate: bool = Field(True, description="reject measurements whose NIS exceeds the gate")
    gate_max_consecutive: int = Field(
        50,
        ge=1,
        description="after this many gate refusals in a row of a relative-motion source or the ZUPT, accept the next "
        "one ungated",
    )
    lockout_refusals: int = Field(
        10,
        ge=2,
        description="this many gate refusals in a row of a trusted aid (DVL, depth, heading, attitude) is a lock-out: "
        "the filter re-initialises the states the aid observes, or drops the aid when the others disagree with it",
    )
    imu_gap_s: float = Field(
        0.1, gt=0, description="an IMU sample interval longer than this is a time gap (extra process noise), s"
    )
    gap_accel_sigma: float = Field(
        0.3,
        ge=0,
        description="root-PSD of the unknown acceleration during an IMU gap, m/s^2/sqrt(Hz) (an AUV's turn: 0.26 "
        "m/s^2 centripetal at 0.8 m/s on a 2.5 m radius)",
    )
    gap_rate_sigma: float = Field(
        0.16,
        ge=0,
        description="root-PSD of the unknown angular rate during an IMU gap, rad/s/sqrt(Hz) (an AUV's turn rate: "
        "0.16 rad/s at 0.4 m/s on a 2.5 m radius), so the aids carry the state across the gap",
    )
    bias_model: Literal["random_walk", "gauss_markov"] = Field(
        "random_walk",
        description=(
            "IMU bias states: random_walk = turn-on constant plus a random walk driven like the mission's "
            "Gauss-Markov bias (never decays); gauss_markov = one first-order Gauss-Markov process"
        ),
    )
    noise_scale: float = Field(1.0, gt=0, description="multiplies the IMU noise densities of mission.toml")
    dvl_sigma_scale: float = Field(1.0, gt=0, description="multiplies the DVL noise of mission.toml")
    depth_sigma_scale: float = Field(1.0, gt=0, description="multiplies the depth noise of mission.toml")
    heading_sigma_scale: float = Field(1.0, gt=0, description="multiplies the heading noise of mission.toml")
    position_sigma_scale: float = Field(
        1.0, gt=0, description="multiplies the per-fix standard deviations of position.csv (USBL, GPS)"
    )
    init_pos_sigma_m: float = Field(0.1, gt=0, description="initial one-sigma position uncertainty per axis, m")
    init_vel_sigma_m_s: float = Field(0.05, gt=0, description="initial one-sigma velocity uncertainty per axis, m/s")
    init_tilt_sigma_deg: float = Field(0.5, gt=0, description="initial one-sigma roll/pitch uncertainty, deg")
    init_yaw_sigma_deg: float = Field(2.0, gt=0, description="initial one-sigma yaw uncertainty, deg")
    init_from_truth: bool = Field(True, description="start from the truth's first sample when the bundle has one")
    estimate_dvl_scale: bool | None = Field(
        None,
        description="add a DVL scale-factor state (the DVL reads (1 + s) times the velocity); unset: when "
        "mission.toml declares dvl.scale_sigma > 0 and a DVL feeds the estimator",
    )
    dvl_scale_sigma: float | None = Field(
        None,
        gt=0,
        description="prior one-sigma DVL scale-factor error (fraction; unset: the mission's dvl.scale_sigma, else "
        "0.01)",
    )
    estimate_dvl_misalignment: bool = Field(False, description="add three DVL mounting misalignment states")
    dvl_misalignment_sigma_deg: float = Field(1.0, gt=0, description="prior one-sigma DVL misalignment, deg")
    estimate_heading_offset: bool = Field(False, description="add a compass heading-offset state")
    heading_offset_sigma_deg: float = Field(2.0, gt=0, description="prior one-sigma compass offset, deg")
    estimate_depth_bias: bool = Field(
        True,
        description="add a depth-sensor offset state (unobservable: keeps the down covariance honest about it)",
    )
    depth_bias_sigma_m: float = Field(0.03, gt=0, description="prior one-sigma depth-sensor offset, m")
    estimate_compass_deviation: bool | None = Field(
        None,
        description=(
            "add four compass deviation states B, C, D, E (heading reads yaw + B sin + C cos + D sin 2 + E cos 2 "
            "of the yaw; observable as the vehicle turns); unset: when mission.toml declares "
            "heading.deviation_sigma_deg > 0"
        ),
    )
    compass_deviation_sigma_deg: float | None = Field(
        None,
        gt=0,
        description="prior one-sigma of each compass deviation coefficient, deg (unset: the mission's "
        "heading.deviation_sigma_deg, else 1.0)",
    )
    estimate_gyro_scale: bool | None = Field(
        None,
        description="add three gyro scale-factor states (the gyro reads (1 + s) times the body rate); unset: when "
        "mission.toml declares imu.gyro_scale_ppm > 0",
    )
    gyro_scale_sigma_ppm: float | None = Field(
        None,
        gt=0,
        description="prior one-sigma gyro scale-factor error, ppm (unset: the mission's imu.gyro_scale_ppm, else "
        "200, a tactical grade's 100-300)",
    )
    estimate_relative_scale: bool = Field(
        True, description="add a scale-factor state per relative-motion source (sonar, camera displacements)"
    )
    relative_scale_sigma: float = Field(0.05, gt=0, description="prior one-sigma relative-motion scale error")
    camera_scale_sigma: float | None = Field(
        None,
        gt=0,
        description="prior one-sigma of the camera sources' scale states (camera, camera_loop), a fraction, for the "
        "ESKF and the graph alike (unset: relative_scale_sigma; fusion.graph.camera_scale_sigma, when set, "
        "overrides it for the graph alone; docs/benchmarks.md, 15t)",
    )
    use_attitude: bool = Field(True, description="use AHRS roll/pitch (and its yaw when there is no heading stream)")
    zupt: bool = Field(False, description="apply zero-velocity updates when the IMU shows the vehicle stationary")
    zupt_sigma_m_s: float = Field(0.005, gt=0, description="zero-velocity update one-sigma, m/s")
    zupt_gyro_threshold: float = Field(0.002, gt=0, description="stationary if |gyro| stays below this, rad/s")
    zupt_accel_threshold: float = Field(0.05, gt=0, description="stationary if ||f| - g| stays below this, m/s^2")
    zupt_window_s: float = Field(1.0, gt=0, description="stationarity test window and ZUPT interval, s")
    check_every: int = Field(200, ge=1, description="check the covariance is positive definite every N epochs")
