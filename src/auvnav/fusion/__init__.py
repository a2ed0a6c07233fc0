"""Error-state Kalman filter, measurement updates, gating and RTS smoother (paper Section IV and beyond; layer L5).

Public API
----------
``FusionConfig``
    The ``[fusion]`` config section (``AuvnavConfig.fusion``).
``run_filter(bundle, config=None, *, relative=(), sensors=None, smooth=False, name="fusion") -> FusionResult``
    INS + DVL + depth + heading (+ AHRS roll/pitch, ZUPT, sonar/camera relative motions by stochastic cloning).
    ``FusionResult``: ``.trajectory`` (Trajectory with position/velocity/attitude covariances), ``.smoothed``
    (RTS, when ``smooth=True``), ``.nis`` / ``.nis_t`` / ``.nis_dof`` per sensor, ``.accepted`` / ``.rejected``
    counts per sensor, ``.reasons`` (why), bias estimates, ``.at(t)`` for output at extra times.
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

The epoch loop and the smoother are compiled with numba (``cache=True``); see ``docs/fusion.md``.
"""

from .baselines import constant_velocity, dead_reckoning, ins_only
from .config import FusionConfig
from .filter import FusionResult, InitialState, initial_state, interpolate_trajectory, run_filter

__all__ = [
    "FusionConfig",
    "FusionResult",
    "InitialState",
    "constant_velocity",
    "dead_reckoning",
    "initial_state",
    "ins_only",
    "interpolate_trajectory",
    "run_filter",
]
