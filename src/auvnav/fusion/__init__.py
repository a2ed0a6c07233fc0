"""Error-state Kalman filter, measurement updates, gating and RTS smoother (paper Section IV and beyond; layer L5).

Public API
----------
``build_problem(bundle, config=None, *, sensors=None, relative=(), initial=None, smooth=False, name="fusion")``
    -> ``EstimationProblem``: the frozen input of every backend (the bundle with only the selected streams, the
    relative motions, the config, the initial state, the sensors used / asked for but absent / present but
    unused, the named ESKF ``StateLayout``).
``estimate(problem, backend=None) -> FusionResult``
    Runs ``problem.config.backend`` (``[fusion] backend``; default ``"eskf"``, the filter + RTS below) from the
    registry of :mod:`.backends` (``register_backend(name, fn)``; ``backend_names()``).
``FusionConfig``
    The ``[fusion]`` config section (``AuvnavConfig.fusion``).
``run_filter(bundle, config=None, *, relative=(), sensors=None, smooth=False, name="fusion") -> FusionResult``
    INS + DVL + depth + heading (+ AHRS roll/pitch, ZUPT, sonar/camera relative motions by stochastic cloning).
    ``FusionResult``: ``.trajectory`` (Trajectory with position/velocity/attitude covariances), ``.smoothed``
    (RTS, when ``smooth=True``), ``.nis`` / ``.nis_t`` / ``.nis_dof`` per sensor, ``.accepted`` / ``.rejected``
    counts per sensor, ``.reasons`` (why), ``.diagnostics`` (``SensorDiagnostics`` per sensor: accepted, gated,
    rejected, mean NIS), bias estimates, ``.at(t)`` for output at extra times.
``ins_only(bundle, config=None) -> Trajectory``
    Free inertial navigation from the filter's initial state.
``dead_reckoning(bundle, config=None) -> Trajectory``
    DVL velocity rotated by compass heading (and AHRS roll/pitch) and integrated, depth from the depth sensor.
``constant_velocity(bundle, config=None) -> Trajectory``
    The paper's constant-velocity vehicle model (Fig. 10): a Kalman filter with a white-noise-acceleration
    model, corrected by the DVL velocity (rotated by the compass) and depth, without the IMU.
``initial_state(bundle, *, use_truth=True) -> InitialState``, ``interpolate_trajectory(traj, t) -> Trajectory``.
``mounting.ahrs_yaw_mounting(bundle) -> AhrsMounting``, ``mounting.remount_ahrs(bundle, mounting) -> MissionBundle``
    The yaw of an AHRS relative to the vehicle (compass) axes found from the data (St Pere marina MTi).
``observability.dvl_scale_observability(bundle, config=None, *, delta=0.02) -> ScaleObservability``
    Planted-scale test: is the DVL scale observable from this mission's manoeuvres? (``dvl_yaw_observability``:
    the same for the DVL mounting yaw.)

The epoch loop and the smoother are compiled with numba (``cache=True``); see ``docs/fusion.md``. Their one-off
compilation on a fresh install is done off the critical path by :mod:`.warmup` (``warm_fusion_kernels`` and, in a
second worker, ``warm_fusion_parts``, both by numba's ``Dispatcher.compile`` with the filter's one signature; the
stamp that says it was done: ``fusion_kernels_cached``, ``mark_fusion_kernels_compiled``).
"""

from .backends import BACKENDS, backend_names, estimate, register_backend
from .baselines import constant_velocity, dead_reckoning, ins_only
from .config import FusionConfig
from .filter import (
    FusionResult,
    InitialState,
    Lockout,
    SensorDiagnostics,
    initial_state,
    interpolate_trajectory,
    run_filter,
)
from .layout import StateLayout, eskf_layout
from .problem import EstimationProblem, build_problem, check_sensor_names, present_sensors

__all__ = [
    "BACKENDS",
    "EstimationProblem",
    "FusionConfig",
    "FusionResult",
    "InitialState",
    "Lockout",
    "SensorDiagnostics",
    "StateLayout",
    "backend_names",
    "build_problem",
    "check_sensor_names",
    "eskf_layout",
    "estimate",
    "present_sensors",
    "register_backend",
    "constant_velocity",
    "dead_reckoning",
    "initial_state",
    "ins_only",
    "interpolate_trajectory",
    "run_filter",
]
