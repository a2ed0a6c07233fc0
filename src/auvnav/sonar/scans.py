"""Group pings into scans (sweeps) and form their polar and Cartesian images.

A scan is one pass of the head: a full circle for a continuously rotating head, one pass of a one-way sector
(the head flies back to the start), or one pass of a back-and-forth sector (each direction is a scan). A scan
ends when the head reverses, jumps by more than three bearing steps, completes 360 deg, when the time gap
exceeds ``max_gap_s``, or when the geometry (range, bin size, bin count) or another setting changes.

Images
------
* Polar: ``(n_beams, n_bins)`` on a bearing grid common to all scans, row ``j`` at bearing ``j * step`` in the
  head frame ``s`` (radians about +z, so x forward at 0 and y to starboard at +pi/2) and column ``k`` at range
  ``range0 + k * bin_size``; rows the scan did not cover are 0 and ``False`` in ``beam_mask``.
* Cartesian: ``(n, n)`` grid in the head frame at the scan's reference time (its mid-time),
  ``image[i, j]`` at ``x = (i - c) * cell``, ``y = (j - c) * cell`` with ``c = (n - 1) / 2``, i.e. axis 0 is x
  (forward of the head's zero angle) and axis 1 is y (to starboard). With a trajectory each ping is placed with
  the vehicle pose at its own time (motion compensation); without one the head is taken as still.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from ..errors import DataError
from ..geometry import interp_vectors, se2_between, se2_compose, se2_inverse
from ..types import SonarPings, SonarSpec, Trajectory
from ._kernels import fill_convex_polys, grid_bin_kept, mask_lookup, place_points, point_dtype, spread_returns
from .config import SonarConfig

_EVERY = np.zeros(0, np.bool_)  # grid_bin_kept's "every point"

__all__ = [
    "Scan",
    "blur_grid",
    "build_scans",
    "estimate_bearing_step",
    "fill_footprint",
    "fitted_poses",
    "footprint_wedges",
    "in_mask",
    "planar_poses",
    "rasterize",
    "scan_cartesian",
    "scan_footprint",
    "scan_points",
    "sensor_pose_b",
]

# the per-scan pose fit's defaults are the config's ([sonar] pose_fit_degree / pose_fit_window), so that a library
# caller places pings as the pipeline does
_FIT_DEGREE: int | None = SonarConfig.model_fields["pose_fit_degree"].default
_FIT_WINDOW: float = float(SonarConfig.model_fields["pose_fit_window"].default)

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True, eq=False)
class Scan:
    """One sweep of the head.

    Attributes
    ----------
    index : int
        Position in the list of scans.
    start, stop : int
        Ping index range ``[start, stop)`` in the pings the scans were built from.
    kind : str
        ``"full"`` (360 deg) or ``"sector"``.
    direction : int
        +1 when the head angle increases during the scan, -1 otherwise.
    pings : SonarPings
        The scan's pings (filtered intensities when built from filtered pings).
    bearing_step : float
        Step of the common bearing grid, rad.
    polar : ndarray, shape (n_beams, n_bins), float32
        Intensity on the bearing grid (module docstring).
    beam_mask : ndarray of bool, shape (n_beams,)
        Bearing rows the scan covers.
    range0, bin_size : float
        Range of column 0 and the column step, m.
    """

    index: int
    start: int
    stop: int
    kind: str
    direction: int
    pings: SonarPings = field(repr=False)
    bearing_step: float
    polar: NDArray[np.float32] = field(repr=False)
    beam_mask: NDArray[np.bool_] = field(repr=False)
    range0: float
    bin_size: float

    @property
    def t_start(self) -> float:
        """Time of the first ping, s."""
        return float(self.pings.t[0])

    @property
    def t_end(self) -> float:
        """Time of the last ping, s."""
        return float(self.pings.t[-1])

    @property
    def t_mid(self) -> float:
        """Reference time of the scan (mid-time of its pings), s."""
        return 0.5 * (self.t_start + self.t_end)

    @property
    def n_bins(self) -> int:
        """Range bins per beam."""
        return int(self.polar.shape[1])

    @property
    def max_range(self) -> float:
        """Range of the last bin, m."""
        return self.range0 + (self.n_bins - 1) * self.bin_size

    @property
    def span(self) -> float:
        """Bearing span covered, rad."""
        return float(self.beam_mask.sum() * self.bearing_step)

    def same_geometry(self, other: Scan) -> bool:
        """True when both scans share bearing grid, range0, bin size and bin count."""
        return (
            self.polar.shape == other.polar.shape
            and abs(self.bin_size - other.bin_size) < 1e-9
            and abs(self.range0 - other.range0) < 1e-9
            and abs(self.bearing_step - other.bearing_step) < 1e-12
        )


def estimate_bearing_step(angle: NDArray[np.float64]) -> float:
    """Median nonzero head step of a ping sequence, rad, snapped so that a whole number of steps makes 2 pi."""
    d = np.abs(np.diff(np.unwrap(np.asarray(angle, dtype=np.float64))))
    d = d[(d > 1e-6) & (d < 0.5)]
    if d.size == 0:
        raise DataError("sonar.angle: the head never moves; cannot form scans (expected a scanning head)")
    step = float(np.median(d))
    n = max(1, int(round(TWO_PI / step)))
    return TWO_PI / n


def _split_points(
    pings: SonarPings, step: float, cfg: SonarConfig, settings_id: NDArray[np.int64] | None
) -> list[tuple[int, int, int]]:
    a = np.unwrap(pings.angle)
    n = len(pings)
    geo = np.stack([pings.range0, pings.bin_size, pings.n_bins.astype(np.float64)], 1)
    segments: list[tuple[int, int, int]] = []
    start = 0
    direction = 0
    for i in range(1, n):
        d = a[i] - a[i - 1]
        new = False
        if np.any(geo[i] != geo[i - 1]) or (settings_id is not None and settings_id[i] != settings_id[i - 1]):
            new = True
        elif pings.t[i] - pings.t[i - 1] > cfg.max_gap_s:
            new = True
        elif abs(d) > 3.0 * step + 1e-9:
            new = True  # fly-back of a one-way sector, or lost pings
        elif abs(d) > 1e-9:
            s = 1 if d > 0 else -1
            if direction == 0:
                direction = s
            elif s != direction:
                new = True  # turning point of a back-and-forth sector
        if not new and abs(a[i] - a[start]) >= TWO_PI - 0.5 * step:
            new = True  # a full circle is complete: ping i starts the next one
        if new:
            segments.append((start, i, direction))
            start = i
            direction = 0
    segments.append((start, n, direction))
    return segments


def build_scans(
    pings: SonarPings,
    config: SonarConfig | None = None,
    *,
    settings_id: NDArray[np.int64] | None = None,
    bearing_step: float | None = None,
) -> list[Scan]:
    """Group pings into scans and form each scan's polar image (module docstring).

    Parameters
    ----------
    pings : SonarPings
        Pings, usually filtered by :func:`~auvnav.sonar.filtering.filter_pings`.
    config : SonarConfig, optional
        ``bearing_step_deg``, ``max_gap_s``, ``min_beams``, ``smooth_sigma_beams``.
    settings_id : ndarray of int, shape (N,), optional
        A label per ping that changes where instrument settings change (e.g.
        :meth:`auvnav.io.ping360.Ping360Settings.settings_id`); a change starts a new scan.
    bearing_step : float, optional
        Bearing grid step, rad (overrides the configuration and the estimate from the data).

    Returns
    -------
    list of Scan
        In time order; scans with fewer than ``min_beams`` pings are left out.
    """
    cfg = config or SonarConfig()
    if len(pings) < 2:
        raise DataError(f"sonar: {len(pings)} ping(s); at least 2 are needed to form scans")
    if settings_id is not None:
        settings_id = np.asarray(settings_id)
        if settings_id.shape != (len(pings),):
            raise DataError(f"settings_id: shape {settings_id.shape}, expected ({len(pings)},)")
    if bearing_step is not None:
        step = float(bearing_step)
    elif cfg.bearing_step_deg is not None:
        step = TWO_PI / max(1, int(round(360.0 / cfg.bearing_step_deg)))
    else:
        step = estimate_bearing_step(pings.angle)
    n_beams = int(round(TWO_PI / step))
    scans: list[Scan] = []
    for s0, s1, direction in _split_points(pings, step, cfg, settings_id):
        if s1 - s0 < cfg.min_beams:
            continue
        sub = pings.select(slice(s0, s1))
        nb = int(sub.n_bins[0])
        rows = np.mod(np.round(np.mod(sub.angle, TWO_PI) / step).astype(np.int64), n_beams)
        polar = np.zeros((n_beams, nb), dtype=np.float64)
        count = np.zeros(n_beams)
        np.add.at(polar, rows, sub.bins[:, :nb])
        np.add.at(count, rows, 1.0)
        mask = count > 0
        polar[mask] /= count[mask, None]
        if cfg.smooth_sigma_beams > 0:
            num = gaussian_filter1d(polar, cfg.smooth_sigma_beams, axis=0, mode="wrap")
            den = gaussian_filter1d(mask.astype(np.float64), cfg.smooth_sigma_beams, mode="wrap")
            polar = np.where(mask[:, None], num / np.maximum(den, 1e-12)[:, None], 0.0)
        span = abs(float(np.unwrap(sub.angle)[-1] - np.unwrap(sub.angle)[0])) + step
        kind = "full" if span >= TWO_PI - 0.5 * step else "sector"
        polar32 = polar.astype(np.float32)
        polar32.setflags(write=False)
        mask.setflags(write=False)
        scans.append(
            Scan(
                index=len(scans),
                start=s0,
                stop=s1,
                kind=kind,
                direction=direction if direction else 1,
                pings=sub,
                bearing_step=step,
                polar=polar32,
                beam_mask=mask,
                range0=float(sub.range0[0]),
                bin_size=float(sub.bin_size[0]),
            )
        )
    return scans


def sensor_pose_b(spec: SonarSpec | None) -> NDArray[np.float64]:
    """Planar pose ``T_bs = (x, y, yaw)`` of the head frame in the body frame from the mount (3,), m and rad.

    Roll and pitch of the mount are ignored (the scan is treated as horizontal, the paper's assumption).
    """
    if spec is None:
        return np.zeros(3)
    r = spec.mount.r_b
    return np.array([r[0], r[1], np.radians(spec.mount.rotation_rpy_deg[2])])


def planar_poses(trajectory: Trajectory, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Planar body poses ``(north, east, yaw)`` of a trajectory interpolated at times ``t`` (M,) -> (M, 3).

    Times outside the trajectory hold its end poses. Yaw is unwrapped before interpolation (over the samples
    that bracket ``t``, so its branch may differ from a whole-trajectory unwrap by a multiple of 2 pi). Only the
    samples bracketing ``t`` are converted to Euler angles, so the cost does not grow with the mission length.
    """
    if trajectory.att is None:
        raise DataError(f"{trajectory.name}: the trajectory has no attitude; sonar placement needs the yaw")
    if len(trajectory) < 2:
        raise DataError(f"{trajectory.name}: {len(trajectory)} pose(s); at least 2 are needed to interpolate")
    tq = np.atleast_1d(np.asarray(t, dtype=np.float64))
    tt = np.asarray(trajectory.t, dtype=np.float64)
    if tq.size == 0:
        return np.zeros((0, 3))
    i0 = max(int(np.searchsorted(tt, tq.min(), side="right")) - 2, 0)
    i1 = min(int(np.searchsorted(tt, tq.max(), side="left")) + 2, tt.size)
    i0 = min(i0, max(i1 - 2, 0))
    yaw = np.unwrap(trajectory.att[i0:i1].as_euler("ZYX")[:, 0])
    vals = np.column_stack([trajectory.pos_n[i0:i1, :2], yaw])
    return interp_vectors(tt[i0:i1], vals, tq, extrapolate=True)


def fitted_poses(
    trajectory: Trajectory,
    t: NDArray[np.float64],
    t_lo: float,
    t_hi: float,
    *,
    degree: int | None = _FIT_DEGREE,
    window: float = _FIT_WINDOW,
) -> NDArray[np.float64]:
    """Planar poses at times ``t`` from a least-squares polynomial in time fitted to the trajectory over a window.

    Motion compensation needs the motion *within* a scan (a few seconds). A dead-reckoning or compass heading
    carries white noise on every sample; placing each ping with its own noisy sample smears the scan, and the
    reference pose (one noisy sample at the mid-time) rotates the whole scan against the mean of its pings, which
    the registration then reports as rotation. Over a few seconds a vehicle's motion is smooth, so a low-degree
    polynomial (local polynomial regression, the Savitzky-Golay smoother: Press et al., *Numerical Recipes*,
    3rd ed., sec. 14.9) of ``(north, east, unwrapped yaw)`` on the trajectory's samples in ``[t_lo, t_hi]`` keeps
    the motion and removes the noise; the polynomial's value at the mid-time equals the mean over the scan for
    degree 1, so the noise no longer rotates the scan.

    For degree 2 it does not: the scan's pings are placed, relative to the mid-time, with the fitted curvature
    ``c2``, and their mean heading differs from the mid-time's by ``c2 / 3`` (``u`` uniform on ``[-1, 1]``). On a
    window of the scan alone ``c2`` is as noisy as the samples allow (``var c2 = 11.25 sigma^2 / N``): with a
    0.5 deg compass at 10 Hz and 3.5 s scans, about 0.09 deg of rotation per scan, 0.13 deg per pair, which
    the registration reports as rotation (docs/benchmarks.md, 17z). A longer window (``window`` > 1, the
    Savitzky-Golay trade: more samples and a longer lever arm against the noise, a higher degree against the
    bias of the longer span; Press et al. sec. 14.9) makes the placement's noise smaller where the trajectory
    extends beyond the scan; the pings are still evaluated inside it.

    Parameters
    ----------
    trajectory : Trajectory
    t : ndarray, shape (M,)
        Times to evaluate, s.
    t_lo, t_hi : float
        The scan's first and last ping, s.
    degree : int or None
        Polynomial degree (default ``SonarConfig``'s ``pose_fit_degree``, 3); lowered to what the samples in the
        window support (``samples >= 3 (degree + 1)``); None, or fewer than 6 samples, interpolates the trajectory
        (:func:`planar_poses`).
    window : float
        Length of the fit window in units of ``t_hi - t_lo``, centred on the mid-time (default ``SonarConfig``'s
        ``pose_fit_window``, 1: the scan itself; 3: the scan and a scan's length either side, clipped to the
        trajectory's samples, which averages a dead-reckoning compass's per-sample noise).

    Returns
    -------
    ndarray, shape (M, 3)
        ``(north, east, yaw)``, m and rad.
    """
    t = np.asarray(t, dtype=np.float64)
    if degree is None:
        return planar_poses(trajectory, t)
    tt = np.asarray(trajectory.t, dtype=np.float64)
    tc = 0.5 * (t_lo + t_hi)
    if window != 1.0:
        pad = 0.5 * (float(window) - 1.0) * (t_hi - t_lo)
        t_lo, t_hi = t_lo - pad, t_hi + pad
    sel = np.flatnonzero((tt >= t_lo) & (tt <= t_hi))
    deg = min(int(degree), sel.size // 3 - 1)
    if sel.size < 6 or deg < 1:
        return planar_poses(trajectory, t)
    vals = planar_poses(trajectory, tt[sel])
    vals[:, 2] = np.unwrap(vals[:, 2])
    span = max(0.5 * (t_hi - t_lo), 1e-9)
    u = (tt[sel] - tc) / span
    coef = np.polynomial.polynomial.polyfit(u, vals, deg)
    out = np.polynomial.polynomial.polyval((t - tc) / span, coef).T
    return np.asarray(out, dtype=np.float64).reshape(t.size, 3)


_TRANSFORMS: OrderedDict[tuple, tuple] = OrderedDict()


def ping_transforms(
    scan: Scan,
    *,
    spec: SonarSpec | None,
    trajectory: Trajectory,
    pose_fit_degree: int | None = _FIT_DEGREE,
    pose_fit_window: float = _FIT_WINDOW,
) -> NDArray[np.float64]:
    """Pose of the head at each ping in the head frame at the scan's mid-time, ``(N, 3)`` (x, y m; yaw rad).

    ``T_i = T_bs^-1 T_b(ref)b(i) T_bs`` from :func:`fitted_poses` (``degree=pose_fit_degree``,
    ``window=pose_fit_window``; by default ``SonarConfig``'s, as the pipeline places them). The last few results
    are kept (keyed by the identity of the scan, trajectory and spec objects, which the cache holds), so that a
    registration that places a scan's returns and its footprint computes them once.
    """
    key = (id(scan), id(trajectory), id(spec), pose_fit_degree, float(pose_fit_window))
    hit = _TRANSFORMS.get(key)
    if hit is not None and hit[0] is scan and hit[1] is trajectory and hit[2] is spec:
        _TRANSFORMS.move_to_end(key)
        return hit[3]
    T_bs = sensor_pose_b(spec)
    tq = np.concatenate([[scan.t_mid], scan.pings.t])
    poses = fitted_poses(trajectory, tq, scan.t_start, scan.t_end, degree=pose_fit_degree, window=pose_fit_window)
    T_ref_i = se2_between(poses[0], poses[1:])  # body at ping time i in body at t_mid
    T = se2_compose(se2_compose(se2_inverse(T_bs), T_ref_i), T_bs)  # head(i) in head(ref)
    T.setflags(write=False)
    _TRANSFORMS[key] = (scan, trajectory, spec, T)
    while len(_TRANSFORMS) > 8:
        _TRANSFORMS.popitem(last=False)
    return T


def _ramp(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Raised-cosine ramp: 0 at u <= 0, 1 at u >= 1."""
    u = np.clip(u, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def _taper_weights(
    scan: Scan, ii: NDArray[np.int64], r: NDArray[np.float64], taper: float, max_range: float | None
) -> NDArray[np.float64]:
    nonzero = np.asarray(scan.pings.bins) > 0
    first = np.where(nonzero.any(axis=0))[0]
    r_lo = scan.range0 + (first[0] if first.size else 0) * scan.bin_size
    r_hi = min(scan.max_range, max_range) if max_range is not None else scan.max_range
    span = max(r_hi - r_lo, 1e-9)
    w = _ramp((r - r_lo) / (taper * span)) * _ramp((r_hi - r) / (taper * span))
    if scan.kind == "sector":
        ang = np.unwrap(scan.pings.angle)
        lo, hi = float(ang.min()), float(ang.max())
        width = max(hi - lo, 1e-9)
        a = ang[ii]
        w = w * _ramp((a - lo + 0.5 * scan.bearing_step) / (taper * width))
        w = w * _ramp((hi - a + 0.5 * scan.bearing_step) / (taper * width))
    return w


def scan_points(
    scan: Scan,
    *,
    spec: SonarSpec | None = None,
    trajectory: Trajectory | None = None,
    cell: float = 0.1,
    max_range: float | None = None,
    extra_rotation: float = 0.0,
    height: float | None = None,
    taper: float = 0.0,
    pose_fit_degree: int | None = _FIT_DEGREE,
    pose_fit_window: float = _FIT_WINDOW,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Nonzero returns of a scan as weighted points in the head frame at the scan's mid-time.

    Each nonzero (ping, bin) is spread over sub-bearings across its bearing step so that consecutive beams leave
    no gaps at long range (one point per ``cell`` of arc). With a trajectory, ping ``i`` is placed with the
    pose at its own time: ``p_ref = T_bs^-1 T_b(ref) b(i) T_bs p_i``.

    Parameters
    ----------
    scan : Scan
    spec : SonarSpec, optional
        Head mounting (lever arm and yaw in the body frame); identity when omitted.
    trajectory : Trajectory, optional
        Vehicle poses for motion compensation.
    cell : float
        Arc spacing of the sub-bearing points, m.
    max_range : float, optional
        Drop returns beyond this range, m.
    extra_rotation : float
        Rotate all points by this angle about +z (rad) after placement.
    height : float, optional
        Height of the head above a flat floor, m: slant ranges are projected onto the floor,
        ``r_h = sqrt(r^2 - h^2)`` (the slant-range correction of side-scan sonar: Blondel, *The Handbook of
        Sidescan Sonar*, 2009, sec. 4.2), and returns nearer than ``h`` are dropped. Without it ranges are
        taken as horizontal (the paper's assumption).
    pose_fit_degree : int or None
        With a trajectory: place the pings with a polynomial of this degree fitted to the trajectory about the
        scan (:func:`fitted_poses`; default ``SonarConfig``'s ``pose_fit_degree``, 3); None: its interpolated
        samples.
    pose_fit_window : float
        That fit's window in scan lengths (:func:`fitted_poses`' ``window``; default ``SonarConfig``'s
        ``pose_fit_window``, 1: the scan itself).

    Returns
    -------
    x, y : ndarray, shape (P,)
        Point coordinates in the head frame at ``t_mid``, m.
    w : ndarray, shape (P,)
        Intensities.
    """
    p = scan.pings
    bins = np.asarray(p.bins, dtype=np.float64)
    ii, kk = np.nonzero(bins)
    if max_range is not None:
        keep = p.range0[ii] + kk * p.bin_size[ii] <= max_range
        ii, kk = ii[keep], kk[keep]
    w = bins[ii, kk]
    r = p.range0[ii] + kk * p.bin_size[ii]
    if taper > 0 and ii.size:
        w = w * _taper_weights(scan, ii, r, taper, max_range)
    if height is not None and height > 0:
        keep = r > height
        ii, kk, w = ii[keep], kk[keep], w[keep]
        r = np.sqrt(r[keep] ** 2 - height**2)
    step = scan.bearing_step
    nsub = np.clip(np.ceil(r * step / cell).astype(np.int64), 1, 64)
    # per point: its ping, bearing (sub-bearing j of n at ((j + 0.5) / n - 0.5) of the step), range and share of
    # the intensity (compiled: one pass, no index temporaries)
    cont = np.ascontiguousarray
    ping, phi, rr, ww = spread_returns(
        cont(ii, np.int64), cont(r, np.float64), cont(w, np.float64), nsub, cont(p.angle, np.float64), float(step)
    )
    xs = rr * np.cos(phi)
    ys = rr * np.sin(phi)
    if trajectory is not None:
        T = ping_transforms(
            scan, spec=spec, trajectory=trajectory, pose_fit_degree=pose_fit_degree, pose_fit_window=pose_fit_window
        )
        # each ping's rotation once (the same values as per point), then applied to its points (compiled)
        c, s = np.cos(T[:, 2]), np.sin(T[:, 2])
        xs, ys = place_points(xs, ys, ping, T[:, 0].copy(), T[:, 1].copy(), c, s)
    if extra_rotation:
        c, s = np.cos(extra_rotation), np.sin(extra_rotation)
        xs, ys = c * xs - s * ys, s * xs + c * ys
    return xs, ys, ww


def scan_cartesian(
    scan: Scan,
    *,
    n: int,
    cell: float,
    spec: SonarSpec | None = None,
    trajectory: Trajectory | None = None,
    max_range: float | None = None,
    rotation: float = 0.0,
    blur_cells: float = 0.0,
    height: float | None = None,
    taper: float = 0.0,
) -> NDArray[np.float32]:
    """Cartesian image ``(n, n)`` of a scan in its head frame at ``t_mid`` (layout in the module docstring).

    Parameters
    ----------
    scan : Scan
    n : int
        Grid side, cells (the head is at the grid centre).
    cell : float
        Cell size, m.
    spec, trajectory, max_range, height, taper
        As for :func:`scan_points` (the pings placed with its default pose fit, ``SonarConfig``'s).
    rotation : float
        Rotate the scan content by this angle about +z before rasterising, rad.
    blur_cells : float
        Gaussian blur, cells (0: none).

    Returns
    -------
    ndarray, shape (n, n), float32
        Summed intensity per cell (each return's intensity is shared among its sub-bearing points); 0 where
        there is no return.
    """
    xs, ys, w = scan_points(
        scan,
        spec=spec,
        trajectory=trajectory,
        cell=cell,
        max_range=max_range,
        extra_rotation=rotation,
        height=height,
        taper=taper,
    )
    return rasterize(xs, ys, w, n=n, cell=cell, blur_cells=blur_cells)


def rasterize(
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    n: int,
    cell: float,
    rotation: float = 0.0,
    blur_cells: float = 0.0,
    keep: NDArray[np.bool_] | None = None,
) -> NDArray[np.float32]:
    """Accumulate weighted points (from :func:`scan_points`) into the ``(n, n)`` head-centred grid.

    Parameters
    ----------
    xs, ys : ndarray, shape (P,)
        Point coordinates in the head frame, m.
    w : ndarray, shape (P,)
        Weights (intensities).
    n : int
        Grid side, cells; the head sits at the centre, layout as in the module docstring.
    cell : float
        Cell size, m.
    rotation : float
        Rotate the points by this angle about +z first, rad.
    blur_cells : float
        Gaussian blur, cells (0: none).
    keep : ndarray of bool, shape (P,), optional
        Only the points it marks (the same image as of ``xs[keep], ys[keep], w[keep]``, without forming them).

    Returns
    -------
    ndarray, shape (n, n), float32
    """
    return _rasterize(xs, ys, w, n, cell, rotation, blur_cells, keep, None)


def _rasterize(
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    w: NDArray[np.float64],
    n: int,
    cell: float,
    rotation: float,
    blur_cells: float,
    keep: NDArray[np.bool_] | None,
    buf: NDArray[np.float32] | None,
    kernel: str = "gaussian",
) -> NDArray[np.float32]:
    """:func:`rasterize`, binning into ``buf`` (a flat float32 scratch array of at least ``n * n``; None: a new one)
    and blurring there in place: with ``buf`` the result is a view of it, valid until its next use (without a blur
    the grid is copied out of it). ``kernel``: :func:`blur_grid`'s."""
    cont = np.ascontiguousarray
    dt = point_dtype(xs, ys, w)  # float32 points (a prepared pair's) binned as they are, others in float64
    img = grid_bin_kept(
        cont(xs, dt),
        cont(ys, dt),
        cont(w, dt),
        _EVERY if keep is None else cont(keep, np.bool_),
        math.cos(rotation),
        math.sin(rotation),
        bool(rotation),
        int(n),
        float(cell),
        np.empty(int(n) * int(n), np.float32) if buf is None else buf,
    )  # compiled: one pass, no temporaries
    if buf is not None:
        return blur_grid(img, blur_cells, dst=img, kernel=kernel) if blur_cells > 0 else img.copy()
    return blur_grid(img, blur_cells, kernel=kernel)


def blur_grid(
    img: NDArray[np.float32], blur_cells: float, dst: NDArray[np.float32] | None = None, kernel: str = "gaussian"
) -> NDArray[np.float32]:
    """:func:`rasterize`'s Gaussian blur of a grid, ``blur_cells`` one sigma in cells (0: the grid as it is).

    The sampled Gaussian truncated at 4 sigma with zero borders, as ``scipy.ndimage.gaussian_filter(mode=
    "constant")``, in OpenCV's separable filter (several times faster on a 512 x 512 grid). ``dst``: the array to
    write the result into (``img`` itself blurs in place: OpenCV's filter buffers its rows, the same values as into
    a new array; one grid less to bring through the cache).

    ``kernel="binomial"``: where ``4 sigma^2`` is an even whole number ``k``, the binomial kernel of order ``k``
    (``C(k, i) / 2^k``, ``k + 1`` taps; variance ``k / 4``, the Gaussian's ``sigma^2``) instead: the discrete
    scale-space kernel (Lindeberg, *Scale-Space Theory in Computer Vision*, 1994, ch. 3; Burt & Adelson's pyramid
    kernel for ``k = 4``). For the default ``sigma = 1``: 5 taps instead of 9, half the filter's time (77 against
    154 us on 402 x 402 float32, one core, loaded). Other sigmas: the Gaussian.
    """
    if blur_cells <= 0:
        return img
    import cv2

    if kernel == "binomial":
        k = 4.0 * blur_cells * blur_cells
        if abs(k - round(k)) < 1e-9 and round(k) >= 2 and round(k) % 2 == 0:  # odd taps: centred
            kb = _binomial(int(round(k)))
            return cv2.sepFilter2D(img, -1, kb, kb, dst=dst, borderType=cv2.BORDER_CONSTANT)
    k = 2 * int(4.0 * blur_cells + 0.5) + 1
    return cv2.GaussianBlur(img, (k, k), blur_cells, dst=dst, borderType=cv2.BORDER_CONSTANT)


@functools.lru_cache(maxsize=8)
def _binomial(k: int) -> NDArray[np.float32]:
    """The binomial kernel of order ``k``, ``C(k, i) / 2^k`` for ``i = 0 .. k`` (float32; exact for ``k <= 24``)."""
    return np.array([math.comb(k, i) / 2.0**k for i in range(k + 1)], dtype=np.float32)


def _first_range(scan: Scan) -> float:
    """Range of the scan's first non-empty bin (the blanked near range is not observed), m."""
    nz = np.flatnonzero(np.asarray(scan.pings.bins).any(axis=0))
    return scan.range0 + (float(nz[0]) if nz.size else 0.0) * scan.bin_size


def scan_footprint(
    scan: Scan,
    *,
    n: int,
    cell: float,
    spec: SonarSpec | None = None,
    trajectory: Trajectory | None = None,
    max_range: float | None = None,
    height: float | None = None,
    rotation: float = 0.0,
    pose_fit_degree: int | None = _FIT_DEGREE,
    pose_fit_window: float = _FIT_WINDOW,
) -> NDArray[np.bool_]:
    """Area the scan observed, on the ``(n, n)`` grid of :func:`scan_cartesian`.

    Each ping observes the wedge of its bearing step between the scan's first non-empty range bin (the blanked
    near range is not observed) and ``max_range`` (slant ranges projected with ``height`` as in
    :func:`scan_points`); the wedge is placed with the ping's pose (``spec``, ``trajectory``,
    ``pose_fit_degree``, ``pose_fit_window`` as in :func:`scan_points`), rotated by ``rotation`` and filled as a
    convex polygon (``cv2.fillConvexPoly``; the footprint is the union of the wedges), so the cost does not grow
    with the number of bins. The same as
    ``fill_footprint(*footprint_wedges(scan, ...), n=n, cell=cell, rotation=rotation)``.

    Returns
    -------
    ndarray of bool, shape (n, n)
        True inside the footprint.
    """
    xs, ys = footprint_wedges(
        scan,
        spec=spec,
        trajectory=trajectory,
        max_range=max_range,
        height=height,
        pose_fit_degree=pose_fit_degree,
        pose_fit_window=pose_fit_window,
    )
    return fill_footprint(xs, ys, n=n, cell=cell, rotation=rotation)


def footprint_wedges(
    scan: Scan,
    *,
    spec: SonarSpec | None = None,
    trajectory: Trajectory | None = None,
    max_range: float | None = None,
    height: float | None = None,
    pose_fit_degree: int | None = _FIT_DEGREE,
    pose_fit_window: float = _FIT_WINDOW,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Corners of the wedge each ping observed, in the head frame at the scan's mid-time (:func:`scan_footprint`).

    Returns
    -------
    xs, ys : ndarray, shape (N, 4)
        Per ping, the corners ``(r_lo, -half step)``, ``(r_hi, -)``, ``(r_hi, +)``, ``(r_lo, +)``, m.
    """
    p = scan.pings
    r_lo = _first_range(scan)
    r_hi = min(scan.max_range, max_range) if max_range is not None else scan.max_range
    if height is not None and height > 0:
        r_lo = math.sqrt(max(r_lo**2 - height**2, 0.0))
        r_hi = math.sqrt(max(r_hi**2 - height**2, 0.0))
    half = 0.5 * scan.bearing_step
    ang = np.asarray(p.angle, dtype=np.float64)
    # four corners per ping: (r_lo, -), (r_hi, -), (r_hi, +), (r_lo, +); shape (N, 4)
    phi = ang[:, None] + np.array([-half, -half, half, half])[None, :]
    rr = np.array([r_lo, r_hi, r_hi, r_lo])[None, :]
    xs, ys = rr * np.cos(phi), rr * np.sin(phi)
    if trajectory is not None:
        T = ping_transforms(
            scan, spec=spec, trajectory=trajectory, pose_fit_degree=pose_fit_degree, pose_fit_window=pose_fit_window
        )
        c, s = np.cos(T[:, 2])[:, None], np.sin(T[:, 2])[:, None]
        xs, ys = T[:, 0:1] + c * xs - s * ys, T[:, 1:2] + s * xs + c * ys
    return xs, ys


def fill_footprint(
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    *,
    n: int,
    cell: float,
    rotation: float = 0.0,
    outline: bool = True,
) -> NDArray[np.bool_]:
    """Fill the wedges of :func:`footprint_wedges` (rotated by ``rotation`` about +z, rad) on the ``(n, n)`` grid.

    The result is the union of the wedges: each is filled alone as ``cv2.fillConvexPoly(mask, wedge, 1,
    cv2.LINE_8, 4)`` fills it (a wedge is convex), so where placed wedges overlap (a yawing head, the seam of a full
    circle) the overlap is filled. One ``cv2.fillPoly`` call over all of them would fill by the even-odd rule and
    leave the overlaps empty. Compiled (:func:`~auvnav.sonar._kernels.fill_convex_polys`): OpenCV's fixed-point
    fill, the same cells bit for bit, in one call instead of one OpenCV call per wedge (0.37 -> 0.22 ms for 200).
    ``outline=False`` leaves out the drawn outline (the pixels every side touches, a one-pixel dilation of each
    wedge): only the rows between the two chains, rounded, which is cheaper to fill (0.12 against 0.25 ms for the
    200 wedges of a full circle), inside the full fill (the crop's footprint, eroded by one pixel:
    :meth:`~auvnav.sonar.scanmatch._Correlator.crop_common`).
    """
    if rotation:
        c, s = math.cos(rotation), math.sin(rotation)
        xs, ys = c * xs - s * ys, s * xs + c * ys
    cc = (n - 1) / 2.0
    shift = 4  # sub-cell precision of the polygon vertices (fixed point, 1/16 cell)
    pts = np.round(np.stack([ys / cell + cc, xs / cell + cc], axis=-1) * (1 << shift)).astype(np.int32)
    pts = pts.reshape(-1, np.shape(xs)[-1], 2).astype(np.int64)
    px, py = np.ascontiguousarray(pts[..., 0]), np.ascontiguousarray(pts[..., 1])
    mask = fill_convex_polys(px, py, int(n), shift, bool(outline))
    return mask.view(bool)  # the filled cells hold 1, the others 0: a valid bool array, without a copy


def in_mask(mask: NDArray[np.bool_], x: NDArray[np.float64], y: NDArray[np.float64], cell: float) -> NDArray[np.bool_]:
    """Whether points ``(x, y)`` (head frame, m) fall in a ``(n, n)`` grid mask of :func:`scan_footprint`, (P,)."""
    cont = np.ascontiguousarray
    m = cont(mask)
    out = mask_lookup(
        m[:0], m, cont(x, np.float64).ravel(), cont(y, np.float64).ravel(), 1.0, 0.0, 0.0, 0.0, cell, False
    )
    return out.reshape(np.shape(x))
