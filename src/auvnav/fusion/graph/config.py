"""The ``[fusion.graph]`` settings of the factor-graph backend (frozen pydantic model, every field described)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["GraphConfig"]


class GraphConfig(BaseModel):
    """Factor-graph smoother settings (:func:`auvnav.fusion.graph.run_graph`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    keyframe_s: float = Field(
        1.0,
        gt=0,
        le=10,
        description="keyframe spacing, s (pose, velocity and IMU bias variables; snapped to IMU samples)",
    )
    solver: Literal["lm", "isam2"] = Field(
        "lm",
        description="batch Levenberg-Marquardt over the whole mission, or iSAM2 incremental (keyframe by keyframe, "
        "relinearising as it goes: on long missions far slower than the batch solve, 283 s against 2 s of CPU on "
        "a 1 h survey)",
    )
    max_iterations: int = Field(50, ge=1, description="Levenberg-Marquardt iteration limit")
    relative_tolerance: float = Field(1e-6, gt=0, description="Levenberg-Marquardt relative error decrease to stop")
    aiding_kernel: Literal["none", "huber", "cauchy"] = Field(
        "huber", description="robust kernel of the DVL, depth, heading and roll/pitch residuals (per sample)"
    )
    aiding_kernel_k: float = Field(
        3.0, gt=0, description="kernel width of the aiding residuals, in sigmas (see kernel_width_per_dof)"
    )
    odometry_kernel: Literal["none", "huber", "cauchy"] = Field(
        "huber", description="robust kernel of the sonar/camera odometry rows (between consecutive frames or scans)"
    )
    odometry_kernel_k: float = Field(
        3.0, gt=0, description="kernel width of the odometry rows, in sigmas (see kernel_width_per_dof)"
    )
    loop_kernel: Literal["none", "huber", "cauchy"] = Field(
        "cauchy", description="robust kernel of the loop closures (sources ending in '_loop')"
    )
    loop_kernel_k: float = Field(
        2.0, gt=0, description="kernel width of the loop closures, in sigmas (see kernel_width_per_dof)"
    )
    position_kernel: Literal["none", "huber", "cauchy"] = Field(
        "cauchy", description="robust kernel of the position fixes (USBL, GPS, NavSatFix; one per fix)"
    )
    position_kernel_k: float = Field(
        3.0, gt=0, description="kernel width of the position fixes, in sigmas (see kernel_width_per_dof)"
    )
    kernel_width_per_dof: bool = Field(
        False,
        description="true: read each *_kernel_k as a one-dof sigma and give the kernel of an m-dof residual (a 3-dof "
        "sonar/camera row, a 2-3 dof fix or DVL sample) the Mahalanobis-norm width of the same chi-square tail "
        "probability, sqrt(chi2.ppf(chi2.cdf(k^2, 1), m)) (k 2: 2.83 at 3 dof; k 3: 3.76 at 3 dof, 3.44 at 2), "
        "as the ESKF sizes its gate per dimension from one gate_probability; 1-dof residuals keep k. False: k is "
        "the width on the whitened norm itself, whatever the dof (a correct 3-dof row's norm exceeds 2 with "
        "probability 0.26, so the loops' Cauchy at 2 down-weights a quarter of the correct loops). Off by default: "
        "on, it moved the simulated pool's ATE by a few mm (better with sparse loops), but the St Pere log's untuned "
        "half 2.09 -> 2.15 m and the pool's 10-run velocity NEES on seeds 0-9 91 -> 89 % inside (docs/benchmarks.md)",
    )
    downweight_below: float = Field(
        0.5,
        gt=0,
        le=1,
        description="a factor whose kernel weight at the solution is below this counts as down-weighted",
    )
    condition_on_attitude: bool = Field(
        True,
        description="condition camera rows that carry their roll/pitch terms on the graph's own roll/pitch at "
        "both frames (RelativeMotions.cov_given_rp) instead of counting each frame's AHRS error once per row",
    )
    pose_graph_condition_on_attitude: bool = Field(
        False,
        description="the no-IMU pose graph's condition_on_attitude: a roll/pitch variable per camera frame with the "
        "AHRS as its prior (off: the pose graph has no compass-deviation states, and with a deviating compass the "
        "conditioned rows carried the yaw misfit into the positions, simulated pool 1.15x the ATE; docs/benchmarks.md)",
    )
    correlate_heights: bool = Field(
        False,
        description="with condition_on_attitude: give the altimeter samples that camera rows' floor heights share "
        "one unit noise variable each (RelativeMotions.height_t/height_w), so rows whose heights share samples "
        "err together instead of as independent rows (off: on the simulated pool it made ATE and NEES worse on "
        "seeds 0, 3, 8, the heights' unmodelled line bias then driving the stiffer rows; docs/fusion.md)",
    )
    floor_heights: bool = Field(
        False,
        description="seabed depth variables (one per keyframe, a random walk along the track: "
        "floor_sigma_m_per_sqrt_m) with one factor per valid altimeter sample (its range predicted from the pose, "
        "the mount's lever arm and beam, and the floor; altimeter_kernel), and the camera rows (camera, "
        "camera_loop) moved to the graph's own camera heights, floor less the camera's depth, with their "
        "covariance's heights part removed (rows that carry RelativeMotions.height and the heights' terms; "
        "correlate_heights is then not used); off: each row keeps the front end's 5 s altimeter fit of its "
        "frames (docs/fusion.md)",
    )
    floor_sigma_m_per_sqrt_m: float = Field(
        0.01,
        ge=0,
        description="floor_heights: the seabed depth's random walk along the track, m per sqrt(m) of horizontal "
        "distance (the depth change over d metres has variance sigma^2 d: a Brownian profile, the 1-D form of the "
        "k^-3 power-law seabed roughness spectra). 0.01: 1 cm over a metre of track, 10 cm over 100 m, as sand "
        "ripples and a gentle slope; 0: a flat floor, one depth variable for the mission (a pool)",
    )
    altimeter_kernel: Literal["none", "huber", "cauchy"] = Field(
        "cauchy",
        description="floor_heights: robust kernel of the altimeter samples (objects on the floor give short ranges)",
    )
    altimeter_kernel_k: float = Field(3.0, gt=0, description="kernel width of the altimeter samples, in sigmas")
    camera_scale_sigma: float | None = Field(
        None,
        gt=0,
        description="prior one-sigma of the camera sources' scale variables (camera, camera_loop), a fraction: the "
        "rows' metric scale is the altimeter's floor distance (sound speed) and the calibrated focal length, which "
        "mission.toml declares no figure for (unset: fusion.relative_scale_sigma, 0.05, for every source; on the "
        "simulated pool, whose rows' true scale is within -0.06 to +0.08 %, 0.001 pins the velocity scale that the "
        "graph's ATE follows; overrides fusion.camera_scale_sigma, which the ESKF reads too, for the graph alone; "
        "docs/benchmarks.md, 15s, 15t)",
    )
    estimate_gyro_scale: bool = Field(
        True,
        description="where the filter estimates a gyro scale factor (fusion.estimate_gyro_scale): a per-axis "
        "scale variable, a constant of the mission with the filter's prior, entering every IMU factor as the "
        "interval's mean rate times the scale change (off: the filter pass's final estimate calibrates the gyro "
        "and the graph holds it fixed, so its error is counted nowhere; on the simulated pool that fixed estimate "
        "left seed 7's yaw over-confident; docs/benchmarks.md)",
    )
    estimate_accel_scale: bool | None = Field(
        None,
        description="an accelerometer scale-factor variable on the x and y axes: a constant of the mission entering "
        "every IMU factor as the derivative of its error on each axis's scale (z's scale times gravity is a z bias "
        "to first order and is left to it). Unset: on where mission.toml declares imu.accel_scale_ppm > 0 (the "
        "simulator does: 300 ppm for its tactical IMU) or accel_scale_sigma_ppm is set, else off; false: off, the "
        "accelerometer scale taken as exact; true: on, with accel_scale_sigma_ppm, else the mission's figure (an "
        "error when neither gives one). The ESKF does not model it (docs/benchmarks.md, 15p, 15r)",
    )
    accel_scale_sigma_ppm: float | None = Field(
        None,
        gt=0,
        description="prior one-sigma of the accelerometer scale variable, ppm (unset: the mission's "
        "imu.accel_scale_ppm); setting it turns the variable on unless estimate_accel_scale is false",
    )
    marginals: bool = Field(True, description="compute the marginal covariances at the keyframes (honest 1-sigma)")
    pose_graph_heading_sigma_deg: float | None = Field(
        None, gt=0, description="heading sigma of the no-IMU pose graph, deg (unset: the mission's heading sigma)"
    )
    pose_graph_motion_sigma_m_s: float = Field(
        0.5,
        gt=0,
        description="no-IMU pose graph: one-sigma speed of the weak motion prior that links keyframes without "
        "DVL or relative motion, m/s",
    )
