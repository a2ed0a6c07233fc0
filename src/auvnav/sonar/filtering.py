"""Ping filtering in the paper's order (Section III-A, Fig. 7), with one addition.

0. (Addition, ``background_pings > 0``.) Background removal: subtract from each range bin its median over
   blocks of consecutive pings of the same geometry, and clip at 0. What is the same on every bearing (the
   crosstalk, the band where a down-tilted beam meets a flat floor) moves with the vehicle and would pull the
   correlation towards zero motion; the median over bearings estimates it, as a cell-averaging CFAR detector
   estimates its clutter level (Richards, *Fundamentals of Radar Signal Processing*, 2005, sec. 6.2). The
   ringing estimate (step 1) still looks at the raw pings.
1. Estimate the near-range crosstalk ("ringing") length from the data: the median over pings of each range bin
   is high from bin 0 onwards where the transducer rings, whatever the bearing; the zone ends where that median
   profile falls back to within 10 % of the way from the far-range floor to its near-range peak.
2. Per-ping adaptive threshold: ``threshold_fraction`` times the ping's maximum, taken on the *raw* ping (before
   any smoothing, as the paper insists) and outside the ringing zone, so the crosstalk does not set the level.
3. Discard the returns below the threshold (set to 0) and blank the ringing zone. (Addition, ``band_blanking =
   "auto"``.) Blank too the range bins where most pings return (:func:`estimate_bands`): a bottom or surface
   return at a constant range on every bearing, found from the data, not from a fixed range.
4. Gaussian smoothing along range (``smooth_sigma_m``); smoothing across beams is done on the scan image.
5. Optionally keep only the principal (strongest) return of each beam.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from ..errors import DataError
from ..types import SonarPings
from .config import SonarConfig

__all__ = ["FilterReport", "estimate_bands", "estimate_ringing", "filter_pings", "geometry_groups"]


@dataclass(frozen=True, eq=False)
class FilterReport:
    """What :func:`filter_pings` did.

    Attributes
    ----------
    ringing_m : ndarray, shape (G,)
        Blanked near range of each geometry group (pings with the same range0, bin size and bin count), m.
    group_of_ping : ndarray of int, shape (N,)
        Geometry group of each ping.
    thresholds : ndarray, shape (N,)
        Adaptive threshold applied to each ping (instrument units).
    kept_fraction : float
        Fraction of valid bins that survived the threshold and blanking.
    persistent_cells : ndarray of int, shape (G,)
        (bearing, range) cells of each geometry group whose returns were suppressed as fixed to the head
        (``persistent_fraction``; 0 where none or where the whole scene is persistent, a still head).
    bands_m : list of list of (float, float)
        Per geometry group, the range intervals ``[r_lo, r_hi)`` blanked as a constant bottom or surface band
        (``band_blanking``), m; empty lists where none.
    """

    ringing_m: NDArray[np.float64]
    group_of_ping: NDArray[np.int64]
    thresholds: NDArray[np.float64]
    kept_fraction: float
    persistent_cells: NDArray[np.int64] | None = None
    bands_m: list | None = None


def geometry_groups(pings: SonarPings) -> NDArray[np.int64]:
    """Label each ping with its geometry group (same ``range0``, ``bin_size`` and ``n_bins``), shape (N,)."""
    key = np.stack([np.round(pings.range0, 6), np.round(pings.bin_size, 9), pings.n_bins.astype(np.float64)], 1)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def _subtract_background(blk: NDArray[np.float64], block: int) -> NDArray[np.float64]:
    """Subtract, per range bin, the median over blocks of ``block`` consecutive pings; clip at 0."""
    out = np.empty_like(blk)
    n = blk.shape[0]
    nblk = max(1, int(round(n / block)))
    edges = np.linspace(0, n, nblk + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        out[a:b] = np.maximum(blk[a:b] - np.median(blk[a:b], axis=0)[None, :], 0.0)
    return out


def estimate_ringing(bins: NDArray[np.floating], *, max_fraction: float = 0.3) -> int:
    """Number of near-range bins dominated by transducer ringing, estimated from the pings themselves.

    Parameters
    ----------
    bins : ndarray, shape (N, B)
        Raw intensities of pings that share one geometry.
    max_fraction : float
        Upper bound on the result as a fraction of ``B``.

    Returns
    -------
    int
        Bins ``0 .. k-1`` are ringing; 0 when the near range is not raised above the far-range floor.

    Notes
    -----
    Ringing is the same on every bearing, so the per-bin median over pings (robust to real targets, which occupy
    few bearings) is raised from bin 0. The floor is the median of that profile over the far half of the range;
    the zone ends at the first bin where the profile falls below ``floor + 0.1 (peak - floor)``, with ``peak`` the
    profile's maximum over the first ``max_fraction`` of the range and ``floor`` lowered to the profile's minimum
    beyond that peak when that is lower: a band every bearing shares farther out (the floor or the surface met by
    the vertical beam) raises the far half, on the second Micron bag to 30-40 against a peak of 89, which ended
    the zone at 0.8 m inside the ring (1.05 m now). A profile that does not rise above that level
    within its first ``max(3, B / 20)`` bins (some instruments zero the very first bins), or whose rise is within
    the noise (3 MAD of the far half), has no ringing.
    """
    b = np.asarray(bins, dtype=np.float64)
    if b.ndim != 2 or b.shape[0] == 0 or b.shape[1] < 8:
        return 0
    prof = np.median(b, axis=0)
    nb = prof.size
    far = prof[nb // 2 :]
    floor = float(np.median(far))
    mad = float(np.median(np.abs(far - floor))) + 1e-12
    lim = max(1, int(max_fraction * nb))
    peak = float(prof[:lim].max())
    if peak - floor <= 3.0 * mad or peak - floor <= 1e-9:
        return 0
    # a return every bearing shares farther out (the floor or the surface met by the vertical beam) raises the
    # far half: the level is then measured from the valley between the ring and that band
    k_peak = int(np.argmax(prof[:lim]))
    floor = min(floor, float(prof[k_peak:].min()))
    level = floor + 0.1 * (peak - floor)
    start = max(3, nb // 20)
    if prof[:start].max() <= level:
        return 0
    below = np.flatnonzero(prof[:lim] <= level)
    below = below[below > int(np.argmax(prof[:lim] > level))]
    k = int(below[0]) if below.size else lim
    return min(k + 1, lim)


def estimate_bands(
    bins: NDArray[np.floating],
    *,
    threshold_fraction: float = 0.5,
    k_ring: int = 0,
    min_fraction: float = 0.5,
    max_fraction: float = 0.5,
    min_width: int = 2,
) -> list[tuple[int, int]]:
    """Range bins where most pings return: a constant bottom or surface band, found from the data.

    A real target occupies few bearings at one range; the floor met by a down-tilted beam, or the surface met by
    an up-looking one, returns at the same range on every bearing and moves with the head, so it pulls a
    registration towards zero motion. Per range bin, the fraction of pings whose raw intensity passes their own
    adaptive threshold (``threshold_fraction`` of the ping's maximum beyond the ringing zone) is the scan's
    mean return profile; the bins where it reaches ``min_fraction`` (after a 3-bin running mean) form the
    bands, each widened by one bin either side.

    Parameters
    ----------
    bins : ndarray, shape (N, B)
        Raw intensities of pings that share one geometry.
    threshold_fraction : float
        The per-ping adaptive threshold, as in the filter.
    k_ring : int
        Bins ``0 .. k_ring - 1`` are ringing (not searched).
    min_fraction : float
        Fraction of the pings returning at a range bin that makes it a band.
    max_fraction : float
        Bands covering more than this fraction of the range beyond the ringing are the scene (a still head, a round
        tank seen from its centre): none is returned.
    min_width : int
        Narrower runs are ignored, bins.

    Returns
    -------
    list of (int, int)
        ``[k0, k1)`` bin intervals, near first.
    """
    b = np.asarray(bins, dtype=np.float64)
    if b.ndim != 2 or b.shape[0] < 8 or b.shape[1] - k_ring < 4:
        return []
    body = b[:, k_ring:]
    thr = threshold_fraction * body.max(axis=1)
    hit = (body >= thr[:, None]) & (body > 0)
    frac = hit.mean(axis=0)
    frac = np.convolve(frac, np.ones(3) / 3.0, mode="same")
    on = frac >= min_fraction
    if on.sum() > max_fraction * on.size:
        return []
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
    nb = b.shape[1]
    out = []
    for k0, k1 in zip(edges[::2], edges[1::2], strict=True):
        if k1 - k0 >= min_width:
            out.append((max(k_ring + int(k0) - 1, k_ring), min(k_ring + int(k1) + 1, nb)))
    return out


def _suppress_persistent(
    f: NDArray[np.float64], angle: NDArray[np.float64], cfg: SonarConfig, k_ring: int
) -> tuple[NDArray[np.float64], int]:
    """Blank the returns fixed to the head: (bearing, range) cells with a return on at least
    ``persistent_fraction`` of the passes over that bearing (and at least ``persistent_min_passes`` passes), the
    vehicle's own structure or a ring tail that moves with the head. When such cells hold more than
    ``persistent_max_share`` of all returns the scene itself is still (a head that does not move sees everything
    again): nothing is blanked. Returns the filtered pings and the number of cells blanked."""
    step = _median_step(angle)
    if step is None:
        return f, 0
    n_rows = max(1, int(round(2.0 * np.pi / step)))
    rows = np.mod(np.round(np.mod(angle, 2.0 * np.pi) / step).astype(np.int64), n_rows)
    hit = f > 0
    seen = np.bincount(rows, minlength=n_rows).astype(np.float64)
    count = np.zeros((n_rows, f.shape[1]))
    np.add.at(count, rows, hit.astype(np.float64))
    frac = count / np.maximum(seen, 1.0)[:, None]
    pers = (frac >= cfg.persistent_fraction) & (seen[:, None] >= cfg.persistent_min_passes)
    pers[:, :k_ring] = False
    if not pers.any():
        return f, 0
    on = pers[rows] & hit
    if on.sum() > cfg.persistent_max_share * max(int(hit.sum()), 1):
        return f, 0
    return np.where(pers[rows], 0.0, f), int(pers.sum())


def _median_step(angle: NDArray[np.float64]) -> float | None:
    d = np.abs(np.diff(np.unwrap(np.asarray(angle, dtype=np.float64))))
    d = d[(d > 1e-6) & (d < 0.5)]
    return float(np.median(d)) if d.size else None


def filter_pings(
    pings: SonarPings, config: SonarConfig | None = None, *, ringing_m: float | None = None
) -> tuple[SonarPings, FilterReport]:
    """Filter every ping: adaptive threshold, crosstalk blanking, Gaussian smoothing (paper Section III-A).

    Parameters
    ----------
    pings : SonarPings
        Raw pings.
    config : SonarConfig, optional
        ``threshold_fraction``, ``min_intensity``, ``blanking``, ``blank_range_m``, ``max_ringing_fraction``,
        ``smooth_sigma_m``, ``principal_return``, ``principal_halfwidth_m``.
    ringing_m : float, optional
        Force the blanked near range, m (overrides the configuration).

    Returns
    -------
    filtered : SonarPings
        Same times, angles and geometry; intensities filtered (0 where discarded).
    report : FilterReport
    """
    cfg = config or SonarConfig()
    groups = geometry_groups(pings)
    raw = np.asarray(pings.bins, dtype=np.float32)
    out = np.zeros_like(raw)
    thresholds = np.zeros(len(pings))
    ring_m = np.zeros(int(groups.max()) + 1 if groups.size else 0)
    persistent = np.zeros(ring_m.size, dtype=np.int64)
    bands_m: list[list[tuple[float, float]]] = [[] for _ in range(ring_m.size)]
    valid_total = 0
    kept_total = 0
    for g in range(ring_m.size):
        idx = np.flatnonzero(groups == g)
        nb = int(pings.n_bins[idx[0]])
        bs = float(pings.bin_size[idx[0]])
        r0 = float(pings.range0[idx[0]])
        blk = raw[idx, :nb].astype(np.float64)
        ring_src = blk
        if cfg.background_pings > 0:
            blk = _subtract_background(blk, cfg.background_pings)
        if ringing_m is not None:
            k_ring = int(np.clip(np.ceil((ringing_m - r0) / bs), 0, nb))
        elif cfg.blanking == "auto":
            k_ring = estimate_ringing(ring_src, max_fraction=cfg.max_ringing_fraction)
        elif cfg.blanking == "fixed":
            k_ring = int(np.clip(np.ceil((cfg.blank_range_m - r0) / bs), 0, nb))
        else:
            k_ring = 0
        ring_m[g] = r0 + k_ring * bs if k_ring else 0.0
        body = blk[:, k_ring:] if k_ring < nb else np.zeros((blk.shape[0], 1))
        thr = np.maximum(cfg.threshold_fraction * body.max(axis=1), cfg.min_intensity)
        thresholds[idx] = thr
        keep = blk >= thr[:, None]
        keep &= blk > 0
        keep[:, :k_ring] = False
        bands: list[tuple[int, int]] = []
        if cfg.band_blanking == "auto":
            bands = estimate_bands(
                ring_src,
                threshold_fraction=cfg.threshold_fraction,
                k_ring=k_ring,
                min_fraction=cfg.band_min_fraction,
                max_fraction=cfg.band_max_fraction,
            )
            for k0, k1 in bands:
                keep[:, k0:k1] = False
        bands_m[g] = [(r0 + k0 * bs, r0 + k1 * bs) for k0, k1 in bands]
        f = np.where(keep, blk, 0.0)
        valid_total += f.size
        kept_total += int(keep.sum())
        sig = cfg.smooth_sigma_m / bs
        if sig > 0.05:
            f = gaussian_filter1d(f, sig, axis=1, mode="constant")
            f[:, :k_ring] = 0.0  # keep the blanked zone empty after smoothing
            for k0, k1 in bands:
                f[:, k0:k1] = 0.0
        if cfg.persistent_fraction is not None:
            f, n_pers = _suppress_persistent(f, pings.angle[idx], cfg, k_ring)
            persistent[g] = n_pers
        if cfg.principal_return:
            hw = max(1, int(round(cfg.principal_halfwidth_m / bs)))
            peak = np.argmax(f, axis=1)
            cols = np.arange(nb)[None, :]
            f = np.where(np.abs(cols - peak[:, None]) <= hw, f, 0.0)
        out[idx, :nb] = f.astype(np.float32)
    if not np.all(np.isfinite(out)):
        raise DataError("sonar.bins: filtering produced non-finite intensities (check the input)")
    filtered = SonarPings(pings.t, pings.angle, out, pings.n_bins, pings.range0, pings.bin_size)
    rep = FilterReport(
        ringing_m=ring_m,
        group_of_ping=groups,
        thresholds=thresholds,
        kept_fraction=kept_total / valid_total if valid_total else 0.0,
        persistent_cells=persistent,
        bands_m=bands_m,
    )
    return filtered, rep
