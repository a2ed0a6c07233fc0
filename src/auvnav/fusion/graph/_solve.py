"""Levenberg-Marquardt over a GTSAM graph, driven from Python so that custom factors stay linear in cost.

Why not ``gtsam.LevenbergMarquardtOptimizer``: a ``gtsam.CustomFactor`` calls back into Python with the
optimizer's ``Values``; pybind11 hands a C++ ``Values`` that has no Python owner to the callback *by copy*, so every
custom factor copies the whole state at every linearisation and error evaluation, and the cost grows with the
square of the mission length (measured with GTSAM 4.3.0: 1000, 2000, 4000 one-variable custom factors, one LM
iteration 0.74, 3.3, 14.7 s, while ``graph.linearize(values)`` from Python takes 0.015, 0.038, 0.075 s; on the 1 h
survey 70-150 s per iteration against 1.6 s here). Here every ``Values`` is a Python object
(``values.retract(dx)``), so the callbacks receive it by reference; the linear algebra (linearisation of the
built-in factors, COLAMD ordering, multifrontal Cholesky) is GTSAM's.

The iteration is GTSAM's default Levenberg-Marquardt: the Gauss-Newton system damped by ``lambda I`` (one
``JacobianFactor`` ``sqrt(lambda) I`` per variable), lambda divided by ``lambda_factor`` after an accepted step and
multiplied by it after a rejected one or an indeterminate system, stop when the relative decrease of the error is
below ``relative_tolerance``, the error below ``absolute_tolerance``, lambda above ``lambda_max`` or after
``max_iterations`` linearisations.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

__all__ = ["LMResult", "levenberg_marquardt"]


@dataclass(frozen=True, eq=False)
class LMResult:
    """Solution and counts of :func:`levenberg_marquardt`."""

    values: gtsam.Values
    iterations: int
    error_initial: float
    error_final: float
    converged: bool


def _damping(dims: dict[int, int], lam: float) -> list[gtsam.JacobianFactor]:
    s = float(np.sqrt(lam))
    out = []
    for key, d in dims.items():
        out.append(gtsam.JacobianFactor(key, s * np.eye(d), np.zeros(d), gtsam.noiseModel.Unit.Create(d)))
    return out


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    *,
    max_iterations: int = 50,
    relative_tolerance: float = 1e-6,
    absolute_tolerance: float = 1e-9,
    lambda_initial: float = 1e-5,
    lambda_factor: float = 10.0,
    lambda_max: float = 1e10,
) -> LMResult:
    """Minimise ``graph.error`` from ``values`` (module docstring).

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    values : gtsam.Values
        Linearisation point (not modified).
    max_iterations : int
        Linearisations at most.
    relative_tolerance, absolute_tolerance : float
        Stop when an accepted step lowers the error by less than this fraction, or the error is below this.
    lambda_initial, lambda_factor, lambda_max : float
        Damping schedule (GTSAM's defaults 1e-5 and 10; give up on a step when lambda exceeds ``lambda_max``).

    Returns
    -------
    LMResult

    Raises
    ------
    RuntimeError
        The damped system stayed indeterminate up to ``lambda_max`` at the first iteration (GTSAM's message).
    """
    ordering = graph.orderingCOLAMD()
    zero = values.zeroVectors()
    dims = {int(k): int(zero.at(k).size) for k in values.keys()}
    err0 = err = float(graph.error(values))
    lam = lambda_initial
    it = 0
    converged = False
    while it < max_iterations and not converged:
        lin = graph.linearize(values)
        it += 1
        accepted = False
        last_exc: RuntimeError | None = None
        while lam <= lambda_max:
            damped = lin.clone()
            for f in _damping(dims, lam):
                damped.push_back(f)
            try:
                dx = damped.optimize(ordering)
            except RuntimeError as exc:  # indeterminate system: damp harder
                last_exc = exc
                lam *= lambda_factor
                continue
            new = values.retract(dx)
            e = float(graph.error(new))
            if np.isfinite(e) and e <= err:
                dec = err - e
                values, err = new, e
                lam = max(lam / lambda_factor, 1e-12)
                accepted = True
                converged = dec <= relative_tolerance * max(err, 1e-300) or err <= absolute_tolerance
                break
            lam *= lambda_factor
        if not accepted:
            if it == 1 and last_exc is not None:
                raise last_exc
            converged = True  # no damping lowers the error: a minimum
            break
    return LMResult(values, it, err0, err, converged)
