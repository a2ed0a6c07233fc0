"""Shared plumbing of the figures: the Agg backend, atomic PNG output, a map layer type."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..io.atomic import atomic_write_bytes

__all__ = ["COLORS", "MapLayer", "new_figure", "save_png"]

COLORS = {
    "truth": "k",
    "reference": "k",
    "fused": "tab:blue",
    "smoothed": "tab:cyan",
    "ins_only": "tab:red",
    "constant_velocity": "tab:orange",
    "dead_reckoning": "tab:green",
}
"""Fixed colour per estimator name, so every figure of a report reads the same way."""


@dataclass(frozen=True, eq=False)
class MapLayer:
    """A georeferenced raster drawn under the trajectories (a sonar map, the scenario map).

    Attributes
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Row ``i`` is north ``n0 + (i + 0.5) (n1 - n0) / H``, column ``j`` east likewise (north up when drawn).
        Grey maps are float or uint8 intensities; colour maps are RGB uint8.
    extent : tuple of 4 float
        ``(n0, n1, e0, e1)``, m.
    label : str
        What the raster is (for the colour bar/caption).
    """

    image: NDArray
    extent: tuple[float, float, float, float]
    label: str = "map"

    def __post_init__(self) -> None:
        im = np.asarray(self.image)
        if im.ndim not in (2, 3) or im.shape[0] < 1 or im.shape[1] < 1:
            raise DataError(f"map layer {self.label!r}: image shape {im.shape}, expected (H, W) or (H, W, 3)")
        n0, n1, e0, e1 = (float(v) for v in self.extent)
        if not (n1 > n0 and e1 > e0):
            raise DataError(f"map layer {self.label!r}: extent {self.extent} must be (n0 < n1, e0 < e1)")
        object.__setattr__(self, "extent", (n0, n1, e0, e1))


def new_figure(*, figsize: tuple[float, float] = (7.0, 6.0), nrows: int = 1, ncols: int = 1, **kw: Any):
    """A matplotlib figure on the Agg backend (no display needed); returns ``(fig, axes)``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=figsize, **kw)


def save_png(fig: Any, path: str | Path, *, dpi: int = 110) -> Path:
    """Render ``fig`` to PNG, write it atomically, close the figure; returns the path."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def draw_map(ax: Any, layer: MapLayer, *, cmap: str = "gray") -> Any:
    """Draw a map layer on ``ax`` with east to the right and north up; returns the image artist."""
    n0, n1, e0, e1 = layer.extent
    im = np.asarray(layer.image)
    kw: dict[str, Any] = {"origin": "lower", "extent": (e0, e1, n0, n1), "interpolation": "nearest"}
    if im.ndim == 2:
        kw["cmap"] = cmap
    return ax.imshow(im, **kw)
