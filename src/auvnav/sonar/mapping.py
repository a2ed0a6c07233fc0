"""The sonar map: pings stitched into a fixed-size intensity / occupancy grid in ``n`` (paper Fig. 9).

Each ping is placed with the vehicle pose at its own time from any trajectory (sonar-only, INS, fused) and the
head mounting. The grid covers the trajectory's horizontal extent plus the largest range; when that would need
more than ``map_max_cells`` cells the cell is enlarged so the memory stays bounded whatever the mission length.
Pings are rasterised ``map_chunk_pings`` at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..geometry import se2_compose
from ..types import SonarPings, SonarSpec, Trajectory
from .config import SonarConfig
from .filtering import filter_pings
from .scans import estimate_bearing_step, planar_poses, sensor_pose_b

__all__ = ["SonarMap", "build_sonar_map"]


@dataclass(frozen=True, eq=False)
class SonarMap:
    """An intensity / occupancy grid in the navigation frame.

    Cell ``[i, j]`` covers north ``origin_n[0] + i * cell_m`` and east ``origin_n[1] + j * cell_m`` (its lower
    corner): axis 0 is north, axis 1 is east.

    Attributes
    ----------
    intensity : ndarray, shape (H, W), float32
        Mean filtered intensity of the samples that fell in each cell (0 where never observed).
    hits : ndarray, shape (H, W), int32
        Samples with a return (nonzero after filtering).
    observed : ndarray, shape (H, W), int32
        All samples (returns and empty bins): how often the cell was looked at.
    origin_n : ndarray, shape (2,)
        North, east of the grid corner, m.
    cell_m : float
        Cell size, m.
    """

    intensity: NDArray[np.float32]
    hits: NDArray[np.int32]
    observed: NDArray[np.int32]
    origin_n: NDArray[np.float64]
    cell_m: float

    @property
    def occupancy(self) -> NDArray[np.float64]:
        """Fraction of samples with a return, per cell (NaN where never observed), shape (H, W)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.observed > 0, self.hits / np.maximum(self.observed, 1), np.nan)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(east_min, east_max, north_min, north_max)`` in m (matplotlib ``imshow`` extent order)."""
        h, w = self.intensity.shape
        return (
            float(self.origin_n[1]),
            float(self.origin_n[1] + w * self.cell_m),
            float(self.origin_n[0]),
            float(self.origin_n[0] + h * self.cell_m),
        )


def build_sonar_map(
    pings: SonarPings,
    spec: SonarSpec | None,
    trajectory: Trajectory,
    config: SonarConfig | None = None,
    *,
    filtered: bool = False,
) -> SonarMap:
    """Stitch pings into a bounded grid in ``n`` using a trajectory (module docstring).

    Parameters
    ----------
    pings : SonarPings
        Raw pings (filtered here with ``config``) or, with ``filtered=True``, already filtered ones.
    spec : SonarSpec or None
        Head mounting (identity when None).
    trajectory : Trajectory
        Vehicle poses with attitude, covering the pings (ends are held outside it).
    config : SonarConfig, optional
        ``map_cell_m``, ``map_max_cells``, ``map_chunk_pings`` and the filter settings.
    filtered : bool
        Skip the ping filter.

    Returns
    -------
    SonarMap
    """
    cfg = config or SonarConfig()
    if len(pings) == 0:
        raise DataError("sonar: no pings to map")
    p = pings if filtered else filter_pings(pings, cfg)[0]
    step = estimate_bearing_step(p.angle) if len(p) > 1 else math.radians(1.8)
    T_bs = sensor_pose_b(spec)
    poses_b = planar_poses(trajectory, p.t)
    rmax = float(np.max(p.max_range))
    lo = poses_b[:, :2].min(axis=0) - rmax - 1.0
    hi = poses_b[:, :2].max(axis=0) + rmax + 1.0
    cell = cfg.map_cell_m
    size = np.ceil((hi - lo) / cell)
    if size[0] * size[1] > cfg.map_max_cells:
        cell *= math.sqrt(size[0] * size[1] / cfg.map_max_cells)
        size = np.ceil((hi - lo) / cell)
        while size[0] * size[1] > cfg.map_max_cells:  # the ceilings can add a row and a column
            cell *= 1.01
            size = np.ceil((hi - lo) / cell)
    h, w = int(size[0]), int(size[1])
    s_int = np.zeros(h * w)
    hits = np.zeros(h * w, dtype=np.int64)
    obs = np.zeros(h * w, dtype=np.int64)
    bins = np.asarray(p.bins)
    for c0 in range(0, len(p), cfg.map_chunk_pings):
        sl = slice(c0, min(len(p), c0 + cfg.map_chunk_pings))
        T_ns = se2_compose(poses_b[sl], T_bs)  # head pose in n, (n, 3)
        blk = bins[sl]
        nb = p.n_bins[sl]
        ii, kk = np.nonzero(np.arange(blk.shape[1])[None, :] < nb[:, None])
        r = p.range0[sl][ii] + kk * p.bin_size[sl][ii]
        v = blk[ii, kk].astype(np.float64)
        nsub = np.clip(np.ceil(r * step / cell).astype(np.int64), 1, 64)
        rep = np.repeat(np.arange(ii.size), nsub)
        j = np.arange(rep.size) - (np.cumsum(nsub) - nsub)[rep]
        phi = T_ns[ii, 2][rep] + p.angle[sl][ii][rep] + ((j + 0.5) / nsub[rep] - 0.5) * step
        north = T_ns[ii, 0][rep] + r[rep] * np.cos(phi)
        east = T_ns[ii, 1][rep] + r[rep] * np.sin(phi)
        gi = np.floor((north - lo[0]) / cell).astype(np.int64)
        gj = np.floor((east - lo[1]) / cell).astype(np.int64)
        ok = (gi >= 0) & (gi < h) & (gj >= 0) & (gj < w)
        flat = gi[ok] * w + gj[ok]
        vv = v[rep][ok]
        s_int += np.bincount(flat, weights=vv, minlength=h * w)
        hits += np.bincount(flat, weights=(vv > 0).astype(np.float64), minlength=h * w).astype(np.int64)
        obs += np.bincount(flat, minlength=h * w)
    with np.errstate(invalid="ignore", divide="ignore"):
        inten = np.where(obs > 0, s_int / np.maximum(obs, 1), 0.0)
    return SonarMap(
        intensity=inten.reshape(h, w).astype(np.float32),
        hits=hits.reshape(h, w).astype(np.int32),
        observed=obs.reshape(h, w).astype(np.int32),
        origin_n=lo.astype(np.float64),
        cell_m=float(cell),
    )
