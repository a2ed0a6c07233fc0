"""Factor-graph smoother on GTSAM: the second fusion backend (``[fusion] backend = "graph"``; layer L5).

Public API
----------
``run_graph(bundle, config=None, *, relative=(), sensors=None, initial=None, name="fusion", graph=None)
-> GraphResult``
    Same inputs as :func:`auvnav.fusion.run_filter`. With an IMU: keyframes with pose, velocity and bias, GTSAM's
    ``CombinedImuFactor`` (with a per-axis gyro scale variable where the filter estimates one), DVL body velocity
    with lever arm, depth, compass heading with deviation, AHRS roll/pitch, position fixes with lever arm (compiled
    custom factors with analytic Jacobians), sonar/camera odometry and loop closures as robust between factors,
    priors; solved by batch Levenberg-Marquardt or iSAM2; marginal covariances at the keyframes.
    Without an IMU: :func:`run_pose_graph`.
``run_pose_graph(bundle, config=None, *, relative=(), ...) -> GraphResult``
    Planar pose graph (Pose2) of relative motions, DVL dead-reckoning between keyframes and compass heading, for
    camera-only or sonar-only logs; with an AHRS, camera rows that carry their roll/pitch terms are conditioned on
    a roll/pitch variable at each frame (``GraphConfig.condition_on_attitude``).
``GraphConfig``
    The graph settings (keyframe spacing, solver, robust kernels, marginals).
``GraphResult``, ``GraphReport``, ``FactorReport``
    The result (a :class:`~auvnav.fusion.FusionResult` whose ``trajectory`` and ``smoothed`` are the smoothed
    solution), and the per-factor residuals and robust-kernel weights at the solution.

As the backend ``"graph"`` (``[fusion] backend = "graph"``, settings in ``[fusion.graph]``): module
:mod:`.backend`. See ``docs/fusion.md`` (Factor-graph smoother).
"""

from __future__ import annotations

from typing import Any

from .config import GraphConfig

__all__ = ["FactorReport", "GraphConfig", "GraphReport", "GraphResult", "run_graph", "run_pose_graph"]

_LAZY = {
    "FactorReport": "smoother",
    "GraphReport": "smoother",
    "GraphResult": "smoother",
    "run_graph": "smoother",
    "run_pose_graph": "pose_graph",
}


def __getattr__(name: str) -> Any:
    # GTSAM is imported on first use only (``auvnav.fusion.config`` imports this package for GraphConfig)
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
