"""Sonar figures (matplotlib, Agg): range-bin map (paper Fig. 6), consecutive scans (Fig. 8), map (Fig. 9)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import OutputError
from ..sonar import Scan, SonarMap, scan_cartesian
from ..types import Trajectory

__all__ = ["fig_consecutive_scans", "fig_range_bin_map", "fig_sonar_map", "save_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _sector_rows(scan: Scan) -> np.ndarray:
    rows = np.flatnonzero(scan.beam_mask)
    if rows.size == 0:
        return rows
    # order the covered rows as one contiguous run even when the sector wraps through 0
    gaps = np.diff(np.r_[rows, rows[0] + scan.beam_mask.size])
    start = (int(np.argmax(gaps)) + 1) % rows.size
    return np.roll(rows, -start)


def fig_range_bin_map(scan: Scan, *, title: str | None = None, raw: Scan | None = None):
    """Range-bin map of one scan: bearing (deg) against range (m), intensity as grey level (paper Fig. 6).

    Parameters
    ----------
    scan : Scan
        The scan (filtered or raw).
    title : str, optional
    raw : Scan, optional
        The same scan before filtering, drawn alongside for comparison.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _plt()
    panels = [("filtered" if raw is not None else "scan", scan)] + ([("raw", raw)] if raw is not None else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.5), squeeze=False)
    for ax, (label, s) in zip(axes[0], panels[::-1] if raw is not None else panels, strict=True):
        rows = _sector_rows(s)
        img = np.asarray(s.polar)[rows]
        bearing = np.degrees(np.unwrap(rows * s.bearing_step))
        ext = (s.range0, s.max_range, bearing[-1] if bearing.size else 0, bearing[0] if bearing.size else 1)
        ax.imshow(img, aspect="auto", cmap="gray", extent=ext, interpolation="nearest")
        ax.set_xlabel("range (m)")
        ax.set_ylabel("head bearing (deg)")
        ax.set_title(f"{label}: scan {s.index}, {np.degrees(s.span):.0f} deg, t = {s.t_mid:.1f} s")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig_consecutive_scans(a: Scan, b: Scan, *, match=None, cell: float | None = None, title: str | None = None):
    """Two consecutive scans in Cartesian form side by side, plus their overlay (paper Fig. 8).

    With a :class:`~auvnav.sonar.ScanMatch` the second scan is also drawn moved by the estimated motion, so a good
    registration shows the two scans' echoes on top of each other.
    """
    plt = _plt()
    rmax = a.max_range
    cell = cell or max(a.bin_size, 2 * rmax / 400)
    n = int(np.ceil(2 * rmax / cell)) + 1
    ia = scan_cartesian(a, n=n, cell=cell, blur_cells=0.7)
    ib = scan_cartesian(b, n=n, cell=cell, blur_cells=0.7)
    ncol = 3 if match is not None and match.ok else 2
    fig, axes = plt.subplots(1, ncol, figsize=(4.6 * ncol, 4.4))
    ext = (-rmax, rmax, -rmax, rmax)  # x: starboard (y_s), y: forward (x_s)
    for ax, img, lab in ((axes[0], ia, f"scan {a.index}"), (axes[1], ib, f"scan {b.index}")):
        ax.imshow(img[::-1], cmap="gray", extent=ext, vmax=np.percentile(img[img > 0], 99) if np.any(img) else 1)
        ax.set_title(f"{lab} (t = {a.t_mid if lab.endswith(str(a.index)) else b.t_mid:.1f} s)")
        ax.set_xlabel("starboard (m)")
        ax.set_ylabel("forward (m)")
    if ncol == 3:
        d = match.delta_s
        # bring b into a's frame: x_a = R(dyaw) x_b + t; rasterise b rotated, then shift by t
        ib_rot = scan_cartesian(b, n=n, cell=cell, rotation=float(d[2]), blur_cells=0.7)
        sh = np.round(d[:2] / cell).astype(int)
        ib_in_a = np.roll(ib_rot, tuple(sh), axis=(0, 1))
        va = ia / (ia.max() or 1)
        vb = ib_in_a / (ib_in_a.max() or 1)
        rgb = np.clip(np.stack([va, vb, 0.5 * (va + vb)], -1) * 2.0, 0, 1)
        axes[2].imshow(rgb[::-1], extent=ext)
        axes[2].set_title(
            f"overlay: dx {d[0]:+.2f} m, dy {d[1]:+.2f} m, dyaw {np.degrees(d[2]):+.1f} deg (PSR {match.psr:.1f})"
        )
        axes[2].set_xlabel("starboard (m)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig_sonar_map(
    sonar_map: SonarMap,
    trajectories: Sequence[Trajectory] = (),
    *,
    layer: str = "intensity",
    title: str | None = None,
):
    """The sonar map in ``n`` with trajectories on top (paper Fig. 9): east to the right, north up.

    Parameters
    ----------
    sonar_map : SonarMap
    trajectories : sequence of Trajectory
        Drawn as lines (first one also marked at its start).
    layer : {"intensity", "occupancy"}
    title : str, optional
    """
    plt = _plt()
    img = sonar_map.intensity if layer == "intensity" else np.nan_to_num(sonar_map.occupancy)
    fig, ax = plt.subplots(figsize=(7, 6))
    pos = img[img > 0]
    vmax = float(np.percentile(pos, 99)) if pos.size else 1.0
    e0, e1, n0, n1 = sonar_map.extent
    ax.imshow(img, origin="lower", extent=(e0, e1, n0, n1), cmap="gray", vmax=vmax, interpolation="nearest")
    for k, tr in enumerate(trajectories):
        ax.plot(tr.pos_n[:, 1], tr.pos_n[:, 0], lw=1.5, label=tr.name)
        if k == 0 and len(tr):
            ax.plot(tr.pos_n[0, 1], tr.pos_n[0, 0], "o", ms=5, color="C0")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    if trajectories:
        ax.legend(loc="best", fontsize=8)
    ax.set_title(title or f"sonar map ({layer}, cell {sonar_map.cell_m:.2f} m)")
    fig.tight_layout()
    return fig


def save_figure(fig, path: str | Path, *, dpi: int = 120) -> Path:
    """Save a figure atomically (PNG/SVG/PDF by suffix) and close it."""
    import io

    from ..io.atomic import atomic_write_bytes

    path = Path(path)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=dpi)
    except ValueError as exc:
        raise OutputError(f"{path}: cannot save figure ({exc})") from None
    finally:
        _plt().close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path
