"""Factor-graph smoother on GTSAM: the second fusion backend (``[fusion] backend = "graph"``; layer L5).

Public API
----------
``run_graph(bundle, config=None, *, relative=(), sensors=None, initial=None, name="fusion", graph=None)
-> GraphResult``
    Same inputs as :func:`auvnav.fusion.run_filter`. With an IMU: keyframes with pose, velocity and bias, GTSAM's
    ``CombinedImuFactor``, DVL body velocity with lever arm, depth, compass heading with deviation, AHRS roll/pitch
    (compiled custom factors with analytic Jacobians), sonar/camera odometry and loop closures as robust between
    factors, priors; solved by batch Levenberg-Marquardt or iSAM2; marginal covariances at the keyframes.
    Without an IMU: :func:`run_pose_graph`.
``run_pose_graph(bundle, config=None, *, relative=(), ...) -> GraphResult``
    Planar pose graph (Pose2) of relative motions, DVL dead-reckoning between keyframes and compass heading, for
    camera-only or sonar-only logs.
``GraphConfig``
    The graph settings (keyframe spacing, solver, robust kernels, marginals).
``GraphResult``, ``GraphReport``, ``FactorReport``
    The result (a :class:`~auvnav.fusion.FusionResult` whose ``trajectory`` and ``smoothed`` are the smoothed
    solution), and the per-factor residuals and robust-kernel weights at the solution.

See ``docs/fusion.md`` (Factor-graph smoother).
"""

from .config import GraphConfig
from .pose_graph import run_pose_graph
from .smoother import FactorReport, GraphReport, GraphResult, run_graph

__all__ = ["FactorReport", "GraphConfig", "GraphReport", "GraphResult", "run_graph", "run_pose_graph"]
