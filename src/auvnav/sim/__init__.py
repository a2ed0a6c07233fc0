"""Simulator (layer L4): truth trajectories, sensor corruption, pool and survey scenarios.

Truth motion is kept apart from the sensors that corrupt it (as GTSAM's ``Scenario`` / ``ScenarioRunner``), and the
ideal measurements come from :mod:`auvnav.sensors`, the same models the filter linearises.

Public API
----------
``simulate(config: SimConfig, *, seed: int, progress=None, camera_dir=None) -> SimResult``
    ``SimResult.bundle`` (:class:`~auvnav.types.MissionBundle`, truth in ``bundle.truth``, true mountings and
    noise figures in ``bundle.meta``), ``.world`` (:class:`World`, with ``save(path)`` writing ``world.npz`` +
    ``world.png``), ``.truth`` (:class:`TruthTrajectory`: exact state at any time), ``.imu_errors``,
    ``.timings`` (seconds per component).
``SimConfig`` / ``make_sim_config(dict, **overrides)``
    Frozen pydantic sections ``trajectory, pool, survey, imu, dvl, depth, heading, mru, altimeter, sonar,
    camera``; bad values raise :class:`~auvnav.errors.ConfigError` (``make_sim_config`` and ``simulate``).
``TruthTrajectory.state(t) -> TruthState``
    ``pos_n, vel_n, acc_n, att (R_nb), rpy, rpy_rate, omega_b, accel_b`` at any times.
``CircleCurve``, ``SplineCurve``, ``plan_path``
    Closed-form and planned translations.
``IMU_GRADES``
    The ``mems`` / ``tactical`` / ``navigation`` figures (deg/sqrt(h), deg/h, m/s/sqrt(h), mg, ppm).
``floor_homography(R_nc1, C1_n, R_nc2, C2_n, K, floor_down) -> H_21``
    Exact floor-plane homography between two camera poses (undistorted pixels); from a bundle alone:
    ``floor_homography_from_truth(bundle.truth, t1, t2, bundle.meta.camera, floor_down)`` with
    ``floor_down = world.flat_floor_down`` (= ``SimConfig.pool.depth_m``).
``camera_mount(cfg) -> (r_bc_b, R_bc)``, ``camera_poses(pos_n, att, r_bc_b, R_bc) -> (C_n, R_nc)``,
``render_frames(world, C_n, R_nc, cfg, rng)``
    Camera geometry and rendering from explicit poses (BGR uint8 frames).
``render_pings(world, pos_s_n, R_ns, angles, cfg, rng)``, ``ping_times``, ``head_angles``
    The MSIS model from explicit head poses (intensities 0-255, bin ``k`` covers ``[k, k+1) * bin_size``;
    ``SonarPings.range0`` is the centre of bin 0).

Frames follow the package conventions (``n`` NED, ``b`` FRD, ``d`` DVL, ``c`` camera (OpenCV), ``s`` sonar head).
"""

from .camera import (
    camera_intrinsics,
    camera_mount,
    camera_poses,
    floor_homography,
    floor_homography_from_truth,
    render_frames,
)
from .config import (
    IMU_GRADES,
    AltimeterSimConfig,
    CameraSimConfig,
    DepthSimConfig,
    DvlSimConfig,
    HeadingSimConfig,
    ImuSimConfig,
    MruSimConfig,
    PoolConfig,
    SimConfig,
    SonarSimConfig,
    SurveyConfig,
    TrajectoryConfig,
    check_config,
    make_sim_config,
)
from .core import SimResult, build_world, plan_truth, simulate
from .nav import ImuErrors, compass_deviation, gauss_markov
from .sonar import head_angles, ping_times, render_pings
from .trajectory import CircleCurve, SplineCurve, TruthState, TruthTrajectory, plan_path, sample_times
from .world import World, make_pool, make_survey

__all__ = [
    "IMU_GRADES",
    "AltimeterSimConfig",
    "CameraSimConfig",
    "CircleCurve",
    "DepthSimConfig",
    "DvlSimConfig",
    "HeadingSimConfig",
    "ImuErrors",
    "ImuSimConfig",
    "MruSimConfig",
    "PoolConfig",
    "SimConfig",
    "SimResult",
    "SonarSimConfig",
    "SplineCurve",
    "SurveyConfig",
    "TrajectoryConfig",
    "TruthState",
    "TruthTrajectory",
    "World",
    "build_world",
    "camera_intrinsics",
    "camera_mount",
    "camera_poses",
    "floor_homography",
    "floor_homography_from_truth",
    "head_angles",
    "ping_times",
    "render_frames",
    "render_pings",
    "check_config",
    "compass_deviation",
    "gauss_markov",
    "make_pool",
    "make_sim_config",
    "make_survey",
    "plan_path",
    "plan_truth",
    "sample_times",
    "simulate",
]
