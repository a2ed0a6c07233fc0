"""Figures (layer L6): the only code that imports matplotlib (Agg backend); each function writes one PNG atomically.

Public API
----------
``plot_trajectories(path, trajectories, *, truth=None, background=None, title="")``
    Top view east/north over an optional :class:`MapLayer` (paper Figs. 9, 10, 11).
``plot_errors(path, errors: {name: ErrorSeries}, *, title="")``
    Error against time with +-3 sigma bands.
``plot_error_norms(path, errors: {name: ErrorSeries}, *, title="")``
    Horizontal error magnitude of every estimator, log scale.
``plot_nis(path, nis: {sensor: NisSeries}, *, rejections=None, title="")``
    Per-sensor NIS with chi-square bounds plus accepted/rejected counts.
``plot_metrics(path, metrics, *, title="")``
    ATE / final error / CEP95 per estimator.
``FigureIndex(figures, omitted)`` with ``FigureEntry``/``OmittedFigure``
    ``figures/figures.json`` of a run folder (``write(run_dir)``, ``FigureIndex.read(run_dir)``).
``MapLayer(image, extent=(n0, n1, e0, e1), label)``, ``NisSeries(t, nis, dof, rejected)``, ``save_png``,
``new_figure``.

Camera figures (Figs. 2-5, mosaic) are in :mod:`auvnav.plot.vision` and sonar figures (Figs. 6, 8, map) in
:mod:`auvnav.plot.sonar`, owned by the vision and sonar code. A run folder's figures and their captions (which
figure, drawn from what, and why one is left out) are in :mod:`auvnav.plot.run` (``draw_run_figures``).
"""

from ._common import COLORS, MapLayer, new_figure, save_png
from .index import FIGURES_DIR, INDEX_FILE, FigureEntry, FigureIndex, OmittedFigure
from .navigation import NisSeries, plot_error_norms, plot_errors, plot_metrics, plot_nis, plot_trajectories

__all__ = [
    "COLORS",
    "FIGURES_DIR",
    "INDEX_FILE",
    "FigureEntry",
    "FigureIndex",
    "OmittedFigure",
    "MapLayer",
    "NisSeries",
    "new_figure",
    "plot_error_norms",
    "plot_errors",
    "plot_metrics",
    "plot_nis",
    "plot_trajectories",
    "save_png",
]
