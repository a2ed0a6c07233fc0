"""Navigation figures: top views with maps (paper Figs. 9-11), errors with 3-sigma bounds, NIS, metrics.

Every function writes one PNG atomically and returns its path. Positions are drawn east to the right and north
up (a chart, not a matrix), in metres of the ``n`` frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from ..errors import DataError
from ..types import Trajectory
from ._common import COLORS, MapLayer, draw_map, new_figure, save_png

__all__ = ["NisSeries", "plot_error_norms", "plot_errors", "plot_metrics", "plot_nis", "plot_trajectories"]


def _color(name: str, k: int) -> str:
    return COLORS.get(name, f"C{k % 10}")


def plot_trajectories(
    path: str | Path,
    trajectories: Sequence[Trajectory],
    *,
    truth: Trajectory | None = None,
    background: MapLayer | None = None,
    title: str = "",
    cmap: str = "gray",
) -> Path:
    """Top view of trajectories over an optional map (paper Figs. 9, 10 and 11).

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    trajectories : sequence of Trajectory
        Estimates; each drawn with its name's colour, start (circle) and end (square) marked.
    truth : Trajectory, optional
        Drawn dashed (black, or gold over a map).
    background : MapLayer, optional
        Raster drawn underneath (sonar map or scenario map).
    title : str
    cmap : str
        Colour map for a grey background.

    Returns
    -------
    Path
    """
    if not trajectories and truth is None:
        raise DataError("plot_trajectories: nothing to draw (no trajectory and no truth)")
    fig, ax = new_figure(figsize=(7.5, 7.0))
    if background is not None:
        art = draw_map(ax, background, cmap=cmap)
        if np.asarray(background.image).ndim == 2:
            fig.colorbar(art, ax=ax, shrink=0.7, label=background.label)
    if truth is not None:
        # black on white, gold over a map (the sonar map is dark), drawn first so estimates stay on top
        tc = "gold" if background is not None else "k"
        ax.plot(truth.pos_n[:, 1], truth.pos_n[:, 0], "--", color=tc, lw=1.6, label=truth.name)
    for k, tr in enumerate(trajectories):
        c = _color(tr.name, k)
        ax.plot(tr.pos_n[:, 1], tr.pos_n[:, 0], "-", color=c, lw=1.3, label=tr.name)
        ax.plot(tr.pos_n[0, 1], tr.pos_n[0, 0], "o", color=c, ms=5)
        ax.plot(tr.pos_n[-1, 1], tr.pos_n[-1, 0], "s", color=c, ms=5)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return save_png(fig, path)


def plot_errors(path: str | Path, errors: Mapping[str, object], *, title: str = "") -> Path:
    """Position (and yaw) error against time, with the +-3 sigma band of each estimate that has covariances.

    Parameters
    ----------
    path : str or Path
    errors : mapping of str to ErrorSeries
        Estimator name to :class:`auvnav.eval.ErrorSeries` (``err_n`` (N, 3) m, ``sigma_n`` (N, 3) m or None,
        ``yaw_err`` (N,) rad or None).
    title : str

    Returns
    -------
    Path
    """
    if not errors:
        raise DataError("plot_errors: no error series")
    has_yaw = any(getattr(e, "yaw_err", None) is not None for e in errors.values())
    rows = 4 if has_yaw else 3
    fig, axes = new_figure(figsize=(9.0, 2.2 * rows), nrows=rows, sharex=True)
    labels = ("north error (m)", "east error (m)", "down error (m)", "yaw error (deg)")
    for k, (name, e) in enumerate(errors.items()):
        c = _color(name, k)
        for i in range(3):
            ax = axes[i]
            ax.plot(e.t, e.err_n[:, i], color=c, lw=1.0, label=name if i == 0 else None)
            if e.sigma_n is not None:
                s3 = 3.0 * e.sigma_n[:, i]
                ax.fill_between(e.t, -s3, s3, color=c, alpha=0.15, lw=0)
                ax.plot(e.t, s3, color=c, lw=0.6, ls=":")
                ax.plot(e.t, -s3, color=c, lw=0.6, ls=":")
        if has_yaw and e.yaw_err is not None:
            axes[3].plot(e.t, np.degrees(e.yaw_err), color=c, lw=1.0)
    for ax, lab in zip(axes, labels, strict=False):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
    axes[0].legend(loc="upper left", fontsize=8, ncol=min(len(errors), 5))
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title or "error against time (dotted: +-3 sigma)")
    return save_png(fig, path)


def plot_error_norms(path: str | Path, errors: Mapping[str, object], *, title: str = "") -> Path:
    """Horizontal position error magnitude of every estimator against time, on a log scale.

    Parameters
    ----------
    path : str or Path
    errors : mapping of str to ErrorSeries
        Estimator name to :class:`auvnav.eval.ErrorSeries`.
    title : str

    Returns
    -------
    Path
    """
    if not errors:
        raise DataError("plot_error_norms: no error series")
    fig, ax = new_figure(figsize=(9.0, 3.8))
    for k, (name, e) in enumerate(errors.items()):
        eh = np.linalg.norm(e.err_n[:, :2], axis=1)
        ax.semilogy(e.t, np.maximum(eh, 1e-4), color=_color(name, k), lw=1.1, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("horizontal error (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=min(len(errors), 5))
    ax.set_title(title or "horizontal position error of every estimator")
    return save_png(fig, path)


@dataclass(frozen=True, eq=False)
class NisSeries:
    """Normalised innovation squared of one sensor's updates.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Update times, s.
    nis : ndarray, shape (K,)
        NIS of each update (dimensionless).
    dof : int
        Measurement dimension.
    rejected : ndarray of bool, shape (K,), optional
        True where the gate rejected the update.
    """

    t: NDArray[np.float64]
    nis: NDArray[np.float64]
    dof: int
    rejected: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        t, v = np.asarray(self.t, dtype=float), np.asarray(self.nis, dtype=float)
        if t.shape != v.shape or t.ndim != 1:
            raise DataError(f"NisSeries: t {t.shape} and nis {v.shape} must be equal (K,) arrays")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "nis", v)
        if self.rejected is not None:
            r = np.asarray(self.rejected, dtype=bool)
            if r.shape != t.shape:
                raise DataError(f"NisSeries: rejected {r.shape} must match t {t.shape}")
            object.__setattr__(self, "rejected", r)


def plot_nis(
    path: str | Path,
    nis: Mapping[str, NisSeries],
    *,
    rejections: Mapping[str, tuple[int, int]] | None = None,
    title: str = "",
) -> Path:
    """Per-sensor NIS against time with the 95 % chi-square interval, and the accepted/rejected counts.

    Parameters
    ----------
    path : str or Path
    nis : mapping of str to NisSeries
        Sensor name to its updates.
    rejections : mapping of str to (accepted, rejected), optional
        Counts per sensor; default from each series' ``rejected`` mask.
    title : str

    Returns
    -------
    Path
    """
    if not nis:
        raise DataError("plot_nis: no NIS series")
    n = len(nis)
    fig, axes = new_figure(figsize=(9.0, 1.9 * n + 2.4), nrows=n + 1, squeeze=False)
    axes = axes[:, 0]
    counts = dict(rejections or {})
    for k, (name, s) in enumerate(nis.items()):
        ax = axes[k]
        ok = np.isfinite(s.nis) & (s.nis > 0)
        rej = s.rejected if s.rejected is not None else np.zeros(s.t.shape, bool)
        ax.semilogy(s.t[ok & ~rej], s.nis[ok & ~rej], ".", ms=2, color=f"C{k % 10}", label=f"{name} (dof {s.dof})")
        if (ok & rej).any():
            ax.semilogy(s.t[ok & rej], s.nis[ok & rej], "x", ms=3, color="r", label="rejected")
        lo, hi = chi2.ppf([0.025, 0.975], s.dof)
        ax.axhline(lo, color="k", ls=":", lw=0.8)
        ax.axhline(hi, color="k", ls=":", lw=0.8)
        ax.axhline(s.dof, color="k", lw=0.6)
        ax.set_ylabel("NIS")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(True, alpha=0.3)
        counts.setdefault(name, (int((~rej).sum()), int(rej.sum())))
    axes[n - 1].set_xlabel("time (s)")
    ax = axes[n]
    names = list(counts)
    acc = np.array([counts[k][0] for k in names])
    rej = np.array([counts[k][1] for k in names])
    x = np.arange(len(names))
    ax.bar(x - 0.2, acc, 0.4, label="accepted", color="tab:blue")
    ax.bar(x + 0.2, rej, 0.4, label="rejected", color="tab:red")
    for xi, a, r in zip(x, acc, rej, strict=True):
        ax.text(xi + 0.2, r, str(r), ha="center", va="bottom", fontsize=7)
        ax.text(xi - 0.2, a, str(a), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, names)
    ax.set_ylabel("updates")
    ax.legend(fontsize=7)
    axes[0].set_title(title or "normalised innovation squared per sensor (dotted: 95 % chi-square interval)")
    return save_png(fig, path)


def plot_metrics(path: str | Path, metrics: Sequence[object], *, title: str = "") -> Path:
    """Bar chart of ATE, final error and CEP95 of every estimator (from :class:`auvnav.eval.Metrics`)."""
    if not metrics:
        raise DataError("plot_metrics: no metrics")
    names = [m.name for m in metrics]
    vals = np.array([[m.ate_m, m.final_error_m, m.cep95_m] for m in metrics])
    fig, ax = new_figure(figsize=(8.0, 3.8))
    x = np.arange(len(names))
    for k, lab in enumerate(("ATE RMSE", "final error", "CEP95")):
        ax.bar(x + (k - 1) * 0.27, vals[:, k], 0.27, label=lab)
    ax.set_xticks(x, names)
    ax.set_ylabel("m")
    ax.set_yscale("log" if vals.max() > 30 * max(vals[vals > 0].min(initial=1e-9), 1e-9) else "linear")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f"position error per estimator (alignment {metrics[0].alignment})")
    return save_png(fig, path)
