"""Figures of a Monte-Carlo study (:mod:`auvnav.campaign`): run-averaged NEES with its bounds, ATE over the runs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._common import COLORS, new_figure, save_png

__all__ = ["save_ate_figure", "save_nees_figure"]

_STATE_LABELS = ("position (3 dof)", "velocity (3 dof)", "roll/pitch (2 dof)", "yaw (1 dof)")
_STATE_KEYS = ("position", "velocity", "roll_pitch", "yaw")


def save_nees_figure(
    path: str | Path, t: np.ndarray, nees: dict[str, np.ndarray], consistency: dict[str, dict[str, Any]]
) -> None:
    """Run-averaged NEES per state against time with the 95 % bounds of the average; one panel per state.

    Parameters
    ----------
    path : str or Path
        PNG to write.
    t : ndarray, shape (T,)
        Epochs, s.
    nees : dict of str to ndarray, shape (M, T, 4)
        NEES per estimate (``fused``, ``smoothed``).
    consistency : dict
        :func:`auvnav.campaign.montecarlo.consistency_over_runs` per estimate (bounds and share inside).
    """
    fig, axes = new_figure(figsize=(8.0, 8.0), nrows=4, ncols=1, sharex=True)
    for k, ax in enumerate(np.ravel(axes)):
        key = _STATE_KEYS[k]
        for est, arr in nees.items():
            c = consistency[est][key]
            ax.semilogy(
                t,
                arr[:, :, k].mean(axis=0),
                color=COLORS.get(est),
                lw=1.0,
                label=f"{est}: {100 * c['inside']:.0f} % inside",
            )
        lo, hi = next(iter(consistency.values()))[key]["bounds"]
        ax.axhspan(lo, hi, color="0.85", zorder=0)
        ax.set_ylabel(_STATE_LABELS[k], fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    m = next(iter(nees.values())).shape[0]
    np.ravel(axes)[0].set_title(f"NEES averaged over {m} runs; grey: 95 % bounds of the average")
    np.ravel(axes)[-1].set_xlabel("time from start, s")
    save_png(fig, path)


def save_ate_figure(path: str | Path, metrics: Sequence[dict[str, dict[str, float]]]) -> None:
    """ATE of every estimator over the runs (one dot per run, the median as a bar)."""
    names = [n for n in COLORS if any(n in m for m in metrics)]
    fig, ax = new_figure(figsize=(7.0, 4.0))
    for i, n in enumerate(names):
        v = np.array([m[n]["ate_m"] for m in metrics if n in m and m[n]["ate_m"] is not None], dtype=float)
        v = v[np.isfinite(v)]
        if not v.size:
            continue
        ax.scatter(np.full(v.size, i), v, color=COLORS.get(n), s=12)
        ax.hlines(np.median(v), i - 0.3, i + 0.3, color="k")
    ax.set_xticks(range(len(names)), names, rotation=20, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("ATE, m")
    ax.set_title(f"ATE over {len(metrics)} runs (bar: median)")
    save_png(fig, path)
