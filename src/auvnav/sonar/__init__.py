"""Imaging-sonar pipeline of paper Section III: ping filter, scans, correlation registration, map (layer L4).

Public API
----------
Configuration
    :class:`SonarConfig` (the ``[sonar]`` section of :class:`auvnav.config.AuvnavConfig`).
Filtering (Section III-A)
    ``filter_pings(pings, config=None, *, ringing_m=None) -> (SonarPings, FilterReport)``;
    ``estimate_ringing(bins, *, max_fraction=0.3) -> int``; ``estimate_bands(bins, *, threshold_fraction=0.5,
    k_ring=0, min_fraction=0.5, ...) -> [(k0, k1), ...]`` (a constant bottom or surface band, blanked with
    ``band_blanking = "auto"``; ``FilterReport.bands_m``).
Scans
    ``build_scans(pings, config=None, *, settings_id=None, bearing_step=None) -> list[Scan]``;
    ``scan_cartesian(scan, *, n, cell, spec=None, trajectory=None, ...) -> (n, n) image`` (motion-compensated
    when a trajectory is given); ``scan_footprint(scan, *, n, cell, ...) -> (n, n) bool`` (the area observed);
    ``fitted_poses(trajectory, t, t_lo, t_hi, *, degree=3, window=1.0) -> (M, 3)`` (per-scan pose polynomial;
    the defaults are ``SonarConfig``'s ``pose_fit_degree`` / ``pose_fit_window``).
Registration (Section III-B, eq. 6), one way: scans -> ``prepare_pair`` (returns and footprints placed with the
motion-compensated pose of each ping, the prior) -> a matcher chosen once by ``make_matcher(config)`` -> ScanMatch.
Modules: :mod:`.correlation` (plain arrays), :mod:`.scanmatch` (scan matching by correlation, the wide rotation
profile ``rotation_profile``), :mod:`.points` (per-beam returns ``beam_returns``, ``scan_point_cloud`` and the
probabilistic ICP ``pic_register``), :mod:`.matching` (``make_matcher``: ``[sonar] matcher`` = correlation, points
or auto, the choice per pair; ``ScanMatch.tried`` / ``.agreement`` say which ran), :mod:`.register` (the old import
path, re-exports). ``rotation_range = "wide"`` (default) searches every rotation the head and the vehicle allow,
the prior's heading breaking near-equal ties.
    ``register_scans(a, b, config=None, *, spec=None, trajectory=None) -> ScanMatch`` (Cartesian: rotation and
    translation; or polar with ``method="polar"``: :func:`register_polar`); a scene alike at every rotation
    gives a translation-only match, ``ScanMatch.rotation_observed`` False (rotation held at the prior's, its
    variance a stated prior, not a measurement: use ``delta_s[:2]``, ``cov_s[:2, :2]`` for the observed dof);
    ``register_grids(a, b, *, prior=(0, 0, 0), max_rotation_deg=10, max_shift=32) -> GridMatch`` on two
    head-centred Cartesian grids (rotation from one polar correlation about the head, then one translation
    correlation on the de-rotated grid); ``register_translation(a, b, *, max_shift=None, ...) -> ShiftEstimate``
    on plain arrays;
    ``correlate`` / ``find_peak`` underneath. Index convention: ``y[s] = sum_x a[x] b[x + s]``; the peak is the
    displacement of the content from ``a`` to ``b``.
Odometry
    ``sonar_relative_motions(pings, spec=None, config=None, *, trajectory=None, settings_id=None,
    altitude=None, altimeter=None) -> (RelativeMotions(source="sonar"), SonarOdometryReport)`` (pass
    ``altitude=bundle.altimeter, altimeter=bundle.meta.altimeter``: without the floor projection of the slant
    ranges, displacements come out ~2 % short on a down-tilted head);
    ``sonar_trajectory(motions, *, start_pose=None) -> Trajectory``;
    ``compose_relative_motions(motions, *, start_pose=None) -> (t, poses (K, 3), covs (K, 3, 3))``;
    ``constant_rate_trajectory(rate_b, t0, t_start, t_end) -> Trajectory`` (the self-compensation model).
    Without a trajectory the sonar compensates its own scans (``self_compensation_iterations``); with one, a
    match farther than ``prior_gate_m`` / ``prior_gate_deg`` from the trajectory's motion is rejected.
Map
    ``build_sonar_map(pings, spec, trajectory, config=None, *, filtered=False) -> SonarMap`` (bounded grid).
Readers (in :mod:`auvnav.io`, a sibling layer)
    ``auvnav.io.ping360.read_ping360(path) -> (SonarPings, Ping360Report)``;
    ``auvnav.io.micron.read_micron_bag(path, *, topic=None, time_origin=None) -> (SonarPings, MicronReport)``.
Figures (in :mod:`auvnav.plot.sonar`)
    ``fig_range_bin_map``, ``fig_consecutive_scans``, ``fig_sonar_map``, ``save_figure``.
Planted truth
    :mod:`auvnav.sonar.synthetic`: ``pool_scene``, ``sweep_angles``, ``render_pings``, ``circle_pair`` (for tests and
    benchmarks).
Compilation
    :mod:`auvnav.sonar.warmup`: ``warm_sonar_kernels(config=None, trajectory=None)`` compiles the numba kernels
    on a planted pair, of the path a run takes (with a trajectory prior, without, None both) (a worker's task on a
    fresh install, :func:`auvnav.pipeline.start_kernel_warmup`), ``sonar_kernels_cached(trajectory=None)``.

Frames: the head frame ``s`` has x along the head's zero angle and z down; head angles are radians about +z.
Bin ``k`` of a ping lies at ``range0 + k * bin_size``. Motions are those of the body, in the level heading frame
at ``t0`` (see :class:`auvnav.types.RelativeMotions`).
"""

from .config import SonarConfig
from .correlation import GridMatch, ShiftEstimate, correlate, find_peak, register_grids, register_translation
from .filtering import FilterReport, estimate_bands, estimate_ringing, filter_pings
from .mapping import SonarMap, build_sonar_map
from .matching import make_matcher
from .odometry import (
    SonarOdometryReport,
    compose_relative_motions,
    constant_rate_trajectory,
    sonar_relative_motions,
    sonar_trajectory,
)
from .scanmatch import ScanMatch, prepare_pair, register_polar, register_scans
from .scans import Scan, build_scans, fitted_poses, scan_cartesian, scan_footprint

__all__ = [
    "FilterReport",
    "GridMatch",
    "Scan",
    "ScanMatch",
    "ShiftEstimate",
    "SonarConfig",
    "SonarMap",
    "SonarOdometryReport",
    "build_scans",
    "build_sonar_map",
    "compose_relative_motions",
    "constant_rate_trajectory",
    "correlate",
    "estimate_bands",
    "estimate_ringing",
    "filter_pings",
    "find_peak",
    "fitted_poses",
    "make_matcher",
    "prepare_pair",
    "register_grids",
    "register_polar",
    "register_scans",
    "register_translation",
    "scan_cartesian",
    "scan_footprint",
    "sonar_relative_motions",
    "sonar_trajectory",
]
