"""Estimator backends: a registry ``name -> callable(problem) -> FusionResult`` and :func:`estimate`.

The error-state Kalman filter with its RTS smoother is the backend ``"eskf"``. Another module registers its own
backend with :func:`register_backend` (the factor-graph smoother registers ``"graph"``); a backend whose module is
not imported yet is found through :data:`BACKEND_MODULES`. Every backend returns the one result type
:class:`~auvnav.fusion.FusionResult`, with the per-sensor ``accepted``/``rejected``/``reasons``/``nis`` filled, so
that :attr:`FusionResult.diagnostics` means the same whatever the backend.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from ..errors import ConfigError
from .filter import FusionResult, run_filter
from .problem import EstimationProblem

__all__ = ["BACKENDS", "BACKEND_MODULES", "Backend", "backend_names", "estimate", "register_backend"]

Backend = Callable[[EstimationProblem], FusionResult]

BACKENDS: dict[str, Backend] = {}
"""Registered backends by name."""

BACKEND_MODULES: dict[str, str] = {
    "dead_reckoning": "auvnav.fusion.deadreckon",
    "relative_chain": "auvnav.fusion.deadreckon",
    "graph": "auvnav.fusion.graph.backend",
    "ahrs": "auvnav.fusion.ahrs",
}
"""Modules (absolute names) that register a backend when imported, by backend name, for lazy loading."""


def register_backend(name: str, fn: Backend | None = None) -> Callable[[Backend], Backend] | Backend:
    """Register ``fn`` as backend ``name`` (usable as a decorator: ``@register_backend("graph")``)."""

    def deco(f: Backend) -> Backend:
        BACKENDS[name] = f
        return f

    return deco(fn) if fn is not None else deco


def backend_names() -> tuple[str, ...]:
    """Every backend name, registered or loadable."""
    return tuple(sorted(set(BACKENDS) | set(BACKEND_MODULES)))


def estimate(problem: EstimationProblem, backend: str | None = None) -> FusionResult:
    """Run the backend ``backend`` (default ``problem.config.backend``) on ``problem``.

    Raises
    ------
    ConfigError
        An unknown backend name.
    EstimationError
        The backend cannot estimate (from the backend).
    """
    name = backend if backend is not None else problem.config.backend
    if name not in BACKENDS and name in BACKEND_MODULES:
        importlib.import_module(BACKEND_MODULES[name])
    fn = BACKENDS.get(name)
    if fn is None:
        raise ConfigError(f"fusion.backend: unknown backend {name!r}; expected one of {', '.join(backend_names())}")
    return fn(problem)


def _eskf(problem: EstimationProblem) -> FusionResult:
    """The error-state Kalman filter (+ RTS smoother when ``problem.smooth``), :func:`run_filter`."""
    return run_filter(
        problem.bundle,
        problem.config,
        relative=problem.relative,
        sensors=problem.filter_sensors,
        smooth=problem.smooth,
        initial=problem.initial,
        name=problem.name,
    )


register_backend("eskf", _eskf)
