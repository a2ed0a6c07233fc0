"""Figures of the camera pipeline (paper Section II, Figs. 2-5): corners, putative and inlier matches, mosaics.

Functions take plain numpy arrays (no dependency on the vision package) and write PNG files atomically.
matplotlib is imported inside each function with the Agg backend.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..io.atomic import atomic_write_bytes

__all__ = ["plot_mosaic", "plot_registration"]


def _grey(im: NDArray) -> NDArray:
    a = np.asarray(im)
    if a.ndim == 3:
        a = a[..., :3].mean(axis=2)
    return a


def _pair_canvas(im1: NDArray, im2: NDArray) -> tuple[NDArray, float]:
    a, b = _grey(im1).astype(np.float64), _grey(im2).astype(np.float64)
    h = max(a.shape[0], b.shape[0])
    canvas = np.full((h, a.shape[1] + b.shape[1]), np.nan)
    canvas[: a.shape[0], : a.shape[1]] = a
    canvas[: b.shape[0], a.shape[1] :] = b
    return canvas, float(a.shape[1])


def plot_registration(
    path: str | Path,
    image1: NDArray,
    image2: NDArray,
    corners1: NDArray,
    corners2: NDArray,
    match_xy1: NDArray,
    match_xy2: NDArray,
    inliers: NDArray,
    *,
    title: str = "",
    dpi: int = 110,
) -> Path:
    """Three panels like the paper's Figs. 2-5: corners on both images, putative matches, inlier matches.

    Parameters
    ----------
    path : str or Path
        PNG file to write (atomically).
    image1, image2 : ndarray, shape (H, W) or (H, W, 3)
        The two images.
    corners1, corners2 : ndarray, shape (N1, 2), (N2, 2)
        Detected corners (x, y), pixels.
    match_xy1, match_xy2 : ndarray, shape (M, 2)
        Putative correspondences (x, y), pixels.
    inliers : ndarray of bool, shape (M,)
        RANSAC inlier mask (all false when the fit failed).
    title : str
        Figure title.
    dpi : int
        Resolution.

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    canvas, off = _pair_canvas(image1, image2)
    m1 = np.asarray(match_xy1, dtype=float).reshape(-1, 2)
    m2 = np.asarray(match_xy2, dtype=float).reshape(-1, 2)
    inl = np.asarray(inliers, dtype=bool).reshape(-1)
    c1 = np.asarray(corners1, dtype=float).reshape(-1, 2)
    c2 = np.asarray(corners2, dtype=float).reshape(-1, 2)
    aspect = canvas.shape[0] / canvas.shape[1]
    fig, axes = plt.subplots(3, 1, figsize=(10, 3 * 10 * aspect + 1.2))
    panels = (
        (f"Harris corners ({len(c1)} and {len(c2)})", None),
        (f"putative NCC matches ({len(m1)})", np.ones(len(m1), bool)),
        (f"RANSAC inliers ({int(inl.sum())})", inl),
    )
    for ax, (label, sel) in zip(axes, panels, strict=True):
        ax.imshow(canvas, cmap="gray", interpolation="nearest")
        ax.set_title(label, fontsize=9)
        ax.set_axis_off()
        if sel is None:
            ax.plot(c1[:, 0], c1[:, 1], "+", color="yellow", ms=4, mew=0.8)
            ax.plot(c2[:, 0] + off, c2[:, 1], "+", color="yellow", ms=4, mew=0.8)
            continue
        colour = "lime" if sel is inl else "red"
        if sel.any():
            xs = np.stack([m1[sel, 0], m2[sel, 0] + off])
            ys = np.stack([m1[sel, 1], m2[sel, 1]])
            ax.plot(xs, ys, "-", color=colour, lw=0.5, alpha=0.8)
            ax.plot(m1[sel, 0], m1[sel, 1], ".", color=colour, ms=2)
            ax.plot(m2[sel, 0] + off, m2[sel, 1], ".", color=colour, ms=2)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    p = Path(path)
    atomic_write_bytes(p, buf.getvalue())
    return p


def plot_mosaic(
    path: str | Path, mosaic: NDArray, *, centres: NDArray | None = None, title: str = "", bgr: bool = False
) -> Path:
    """Draw a camera mosaic, optionally with the frame-centre track, to a PNG file (atomically).

    Parameters
    ----------
    path : str or Path
        PNG file.
    mosaic : ndarray, shape (H, W) or (H, W, 3)
        Mosaic image (uint8 or float).
    centres : ndarray, shape (N, 2), optional
        Frame centres on the canvas (x, y), pixels.
    title : str
        Figure title.
    bgr : bool
        The colour mosaic is in OpenCV's BGR order (frames read from files); it is shown as RGB.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = np.asarray(mosaic)
    if bgr and m.ndim == 3:
        m = m[..., ::-1]
    h, w = m.shape[:2]
    fig, ax = plt.subplots(figsize=(8, 8 * h / max(w, 1) + 0.5))
    ax.imshow(m, cmap=None if m.ndim == 3 else "gray", interpolation="nearest")
    if centres is not None and len(centres):
        c = np.asarray(centres, dtype=float)
        ax.plot(c[:, 0], c[:, 1], "-", color="orange", lw=1)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    p = Path(path)
    atomic_write_bytes(p, buf.getvalue())
    return p
