"""Registers the factor-graph smoother as the fusion backend ``"graph"`` (imported lazily by
:func:`auvnav.fusion.estimate` through ``BACKEND_MODULES``)."""

from __future__ import annotations

from ..backends import register_backend
from ..filter import FusionResult
from ..problem import EstimationProblem
from .smoother import run_graph

__all__ = ["graph_backend"]


def graph_backend(problem: EstimationProblem) -> FusionResult:
    """:func:`run_graph` on the problem's bundle, relative motions, sensors, initial state and name (the graph is
    a smoother: ``trajectory`` and ``smoothed`` are both its solution, whatever ``problem.smooth``)."""
    return run_graph(
        problem.bundle,
        problem.config,
        relative=problem.relative,
        sensors=problem.filter_sensors,
        initial=problem.initial,
        name=problem.name,
    )


register_backend("graph", graph_backend)
