"""The ``[sonar]`` configuration section (paper Section III: ping filter, scans, registration, map)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from ..text import and_list

__all__ = ["SonarConfig", "unused_beam_width_note", "unused_footprint_note"]


class SonarConfig(BaseModel):
    """Imaging-sonar processing: ping filter, scan grouping, scan registration and the sonar map."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # --- ping filter (paper Section III-A, in the paper's order) ---
    threshold_fraction: float = Field(
        0.5, ge=0.0, lt=1.0, description="per-ping adaptive threshold as a fraction of the raw ping maximum"
    )
    min_intensity: float = Field(0.0, ge=0.0, description="absolute floor below which returns are discarded")
    blanking: Literal["auto", "fixed", "off"] = Field(
        "auto", description="near-range crosstalk blanking: estimated from the data, fixed, or none"
    )
    blank_range_m: float = Field(0.0, ge=0.0, description="blanked near range when blanking = 'fixed', m")
    background_pings: int = Field(
        100, ge=0, description="subtract the per-range median over blocks of this many pings (0: off)"
    )
    max_ringing_fraction: float = Field(
        0.15, gt=0.0, le=1.0, description="an estimated ringing zone never exceeds this fraction of the range"
    )
    persistent_fraction: float | None = Field(
        None,
        gt=0.0,
        le=1.0,
        description="blank (bearing, range) cells returning on at least this fraction of the passes over their "
        "bearing: returns fixed to the head (the vehicle's own structure), unless the whole scene is (unset: off)",
    )
    persistent_min_passes: int = Field(5, ge=2, description="a persistent cell needs at least this many passes")
    persistent_max_share: float = Field(
        0.3,
        gt=0.0,
        le=1.0,
        description="persistent cells holding more than this share of all returns mean a still scene: none blanked",
    )
    band_blanking: Literal["auto", "off"] = Field(
        "off",
        description="blank range bins where most pings return (a constant bottom or surface band, found from the "
        "data: filtering.estimate_bands)",
    )
    band_min_fraction: float = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description="band_blanking: a range bin is in a band when at least this fraction of the pings return there",
    )
    band_max_fraction: float = Field(
        0.5, gt=0.0, le=1.0, description="band_blanking: bands covering more of the range than this are the scene"
    )
    smooth_sigma_m: float = Field(0.1, ge=0.0, description="Gaussian smoothing along range (one sigma), m")
    smooth_sigma_beams: float = Field(0.0, ge=0.0, description="Gaussian smoothing across beams, in beams")
    principal_return: bool = Field(False, description="keep only the strongest return of each beam")
    principal_halfwidth_m: float = Field(0.3, gt=0.0, description="half width kept around the principal return, m")

    # --- scans ---
    bearing_step_deg: float | None = Field(
        None, gt=0.0, le=45.0, description="bearing grid step, deg (unset: the median head step of the data)"
    )
    max_gap_s: float = Field(5.0, gt=0.0, description="a time gap longer than this between pings starts a new scan")
    min_beams: int = Field(8, ge=2, description="scans with fewer pings are dropped")

    # --- registration (paper eq. 6, by FFT) ---
    method: Literal["cartesian", "polar"] = Field(
        "cartesian", description="register Cartesian images (translation + rotation) or polar (range, bearing)"
    )
    correlation: Literal["plain", "phase"] = Field(
        "plain", description="plain cross-correlation normalised by the image energies (paper eq. 6) or phase"
    )
    cell_size_m: float | None = Field(None, gt=0.0, description="Cartesian grid cell, m (unset: automatic)")
    max_grid: int = Field(512, ge=32, le=4096, description="largest Cartesian grid side, cells")
    register_range_m: float | None = Field(
        None, gt=0.0, description="use returns up to this range for registration, m (unset: all)"
    )
    max_shift_m: float = Field(3.0, gt=0.0, description="largest translation searched between consecutive scans, m")
    shift_grows_with_gap: bool = Field(
        True,
        description="a pair whose translation peak lies at the border of the max_shift_m window is searched again "
        "with the window scaled by the time between the scans over one sweep's duration (max_shift_m bounds the "
        "motion over one sweep; scans further apart may have moved further)",
    )
    min_sweep_ratio: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="refuse a pair of a full-circle scan and a fragment of one (a full-circle head's log ending "
        "mid-turn) that sweeps less than this fraction of the full circle (sector heads are not refused)",
    )
    max_rotation_deg: float = Field(10.0, ge=0.0, le=90.0, description="largest rotation searched, deg")
    rotation_range: Literal["window", "wide"] = Field(
        "wide",
        description="rotations searched: +-max_rotation_deg about the prior ('window'), or every rotation the head "
        "and the vehicle allow ('wide': the whole circle for 360 deg scans, the sectors' overlap otherwise), the "
        "prior's heading breaking ties among near-equal peaks",
    )
    min_sector_overlap: float = Field(
        0.5, gt=0.0, le=1.0, description="wide rotation range of sector scans: the sectors still overlap this much"
    )
    max_yaw_rate_deg_s: float | None = Field(
        None, gt=0.0, description="wide rotation range: the vehicle turns no faster than this, deg/s (unset: no bound)"
    )
    rotation_candidates: int = Field(4, ge=1, le=20, description="wide rotation range: peaks of the profile refined")
    rotation_tie_fraction: float = Field(
        0.05,
        ge=0.0,
        lt=1.0,
        description="wide rotation range: refined peaks scoring within this fraction of the best are near-equal; "
        "the prior's heading (prior_sigma_deg, unaided_yaw_sigma_deg) breaks the tie or the pair is ambiguous",
    )
    unaided_yaw_sigma_deg: float = Field(
        20.0, gt=0.0, description="without a trajectory: one-sigma of the heading change between scans, deg"
    )
    rotation_method: Literal["polar", "search"] = Field(
        "polar",
        description="Cartesian rotation from one polar correlation about the head, or by a search over rotations",
    )
    rotation_step_deg: float | None = Field(
        None, gt=0.0, description="rotation search step, deg (unset: half the bearing step)"
    )
    taper: float = Field(
        0.0, ge=0.0, le=0.5, description="raised-cosine taper at the range and sector edges (fraction of the window)"
    )
    footprint: Literal["common", "masked", "off"] = Field(
        "common",
        description="with a prior motion, correlate only the area both scans observed ('common'); or normalise "
        "every shift by the energies inside the footprints' overlap ('masked'); or use the whole images ('off')",
    )
    blur_cells: float = Field(1.0, ge=0.0, description="Gaussian blur of Cartesian images before correlation, cells")
    blur_kernel: Literal["binomial", "gaussian"] = Field(
        "binomial",
        description="with a prior (the crop to the common footprint): blur the Cartesian images by the binomial "
        "kernel of the same variance where 4 blur_cells^2 is an even whole number (5 taps for 1 cell: half the "
        "9-tap Gaussian's time), or by the sampled Gaussian ('gaussian', as without a prior)",
    )
    correlation_decimation: int = Field(
        2,
        ge=1,
        le=4,
        description="coarse to fine: the translation and the polar rotation step correlate the whole shift window "
        "on images decimated by this factor, then climb to the full-resolution peak by direct sums (1: one "
        "full-resolution correlation)",
    )
    min_psr: float = Field(
        3.0,
        ge=0.0,
        description="reject a match whose peak-to-sidelobe ratio is below this (with psr_false_alarm set, only "
        "the choice of the window the ratio is judged on still uses it)",
    )
    psr_false_alarm: float | None = Field(
        None,
        gt=0.0,
        lt=1.0,
        description="the translation peak's peak-to-sidelobe threshold from its own correlation window, in place of "
        "min_psr: the level the window's largest sidelobe reaches with this probability when nothing matches "
        "(the expected Euler characteristic of a smooth t-like random field over the window, its smoothness "
        "from the window's gradient variance: Worsley 1994, 1996; scanmatch.psr_threshold); unset: min_psr",
    )
    max_second_peak: float = Field(
        0.9, gt=0.0, le=1.0, description="reject a match whose second peak reaches this fraction of the first"
    )
    min_overlap: float = Field(0.05, ge=0.0, le=1.0, description="reject a pair whose peak correlation is below this")
    min_rotation_contrast: float = Field(
        0.1,
        ge=0.0,
        lt=1.0,
        description="a pair whose best rotation scores less than this fraction above the median score of the "
        "rotations searched has an ambiguous rotation (a scene that looks alike at every rotation)",
    )
    ambiguous_rotation: Literal["translation", "reject"] = Field(
        "translation",
        description="with an ambiguous rotation: measure the translation with the rotation held at the prior's "
        "(declared unobserved) when the translation peak passes its own tests, or reject the pair",
    )
    unobserved_rotation_sigma_deg: float | None = Field(
        None,
        gt=0.0,
        description="one-sigma of a rotation held at the prior's, deg (unset: max_rotation_deg / sqrt(3), a "
        "rotation uniform over the search window)",
    )
    unobserved_min_psr: float = Field(
        6.0,
        ge=0.0,
        description="with the rotation held at the prior's, reject a translation whose peak-to-sidelobe ratio is "
        "below this (no rotation peak corroborates it: stricter than min_psr)",
    )
    slant_height_m: float | None = Field(
        None, gt=0.0, description="head height above a flat floor for slant-range projection, m (unset: none)"
    )
    motion_compensation: bool = Field(
        True, description="place each ping with the pose at its own time when a trajectory is given"
    )
    pose_fit_degree: int | None = Field(
        3,
        ge=1,
        le=3,
        description="with a trajectory: place pings with a polynomial of this degree fitted to its poses over "
        "pose_fit_window scans about each scan (removes heading noise from the compensation; unset: interpolate "
        "the poses); the former default was 2, on the scan alone",
    )
    pose_fit_window: float = Field(
        1.0,
        ge=1.0,
        le=9.0,
        description="with a trajectory: that fit's window in scan lengths, centred on the scan (1: the scan "
        "itself). The pipeline's trajectory is the prior aided-INS pass, whose heading carries no per-sample noise "
        "for a longer window to average: over 3 scans the cubic only bends a turn outside the scan into it "
        "(simulated pool, held-out seeds: the rows' rotation median 0.096-0.123 deg against 0.154-0.197, NEES mean "
        "2.2-3.2 against 7.0-8.9; docs/benchmarks.md). For a trajectory with a noisy compass in every sample (DVL + "
        "compass dead reckoning) set 3: a degree-2 fit on the scan alone rotates the scan by a third of its noisy "
        "curvature (about 0.13 deg a pair with a 0.5 deg compass at 10 Hz), which 3 with pose_fit_degree 3 takes "
        "from 0.28 to 0.15 deg rms (docs/benchmarks.md, 17z)",
    )
    self_compensation_iterations: int = Field(
        2, ge=0, le=10, description="without a trajectory: compensate with the sonar's own constant-twist estimate"
    )
    self_compensation_pose_fit_window: float = Field(
        3.0,
        ge=1.0,
        le=9.0,
        description="without a trajectory: the pose fit's window (scan lengths) with which each pair's pings are "
        "placed on its constant-twist trajectory (pose_fit_window's is for an outside trajectory; this path kept "
        "the three scans it was checked with on the real logs)",
    )
    use_prior: bool = Field(True, description="centre the search on the trajectory's motion when one is given")
    prior_gate_m: float | None = Field(
        0.5, gt=0.0, description="with a trajectory: reject a match whose translation differs from it by more, m"
    )
    prior_gate_deg: float | None = Field(
        3.0, gt=0.0, description="with a trajectory: reject a match whose rotation differs from it by more, deg"
    )
    sigma_floor_m: float = Field(
        0.02,
        gt=0.0,
        description="one-sigma model-error floor added to the translation, m (the spread of dead-reckoning "
        "compensated pool simulations beyond the peak-curvature part)",
    )
    sigma_floor_deg: float = Field(
        0.2,
        gt=0.0,
        description="one-sigma model-error floor added to the rotation, deg (as sigma_floor_m, same simulations)",
    )
    cov_scale: float = Field(1.0, gt=0.0, description="multiplies every reported covariance")

    # --- the matcher, and the point-based registration (auvnav.sonar.points, auvnav.sonar.matching) ---
    matcher: Literal["correlation", "points", "auto"] = Field(
        "correlation",
        description="scan matcher: correlation of intensity images, probabilistic ICP on per-beam returns, or "
        "'auto' (the cheap one first, the other when it declines or disagrees with the prior)",
    )
    auto_first: Literal["correlation", "points"] = Field(
        "correlation", description="with matcher = 'auto': the method tried first"
    )
    agreement_chi2: float = Field(
        11.34,
        gt=0.0,
        description="with matcher = 'auto' and a prior: the first method's match disagrees with the prior when "
        "its Mahalanobis distance (3 dof, the match's and the prior's covariance) exceeds this (11.34 = 99 %)",
    )
    prior_sigma_m: float = Field(
        0.1, gt=0.0, description="one-sigma of a trajectory's relative translation between two scans, m"
    )
    prior_sigma_deg: float = Field(
        2.0, gt=0.0, description="one-sigma of a trajectory's relative heading between two scans, deg"
    )
    points_per_beam: int = Field(3, ge=1, le=20, description="strongest local maxima kept per beam")
    point_min_separation_m: float = Field(
        0.3, gt=0.0, description="smallest range between two returns kept on one beam, m"
    )
    point_returns: Literal["maxima", "first"] = Field(
        "first",
        description="per beam: the first strong return only (the nearest surface), or the strongest local maxima "
        "(on the simulated pool the second and third maxima of a beam are mostly the tail and the surface-bounce "
        "ghost of the same wall echo, 0.1-0.5 m behind it and moving with the head: out of sample, seeds 2-9, "
        "'maxima' 0.054-0.076 m median error, 'first' with point_range = 'edge' 0.033-0.054 m)",
    )
    point_first_fraction: float = Field(
        0.5, gt=0.0, le=1.0, description="a first strong return reaches this fraction of the beam's strongest"
    )
    point_range: Literal["peak", "edge"] = Field(
        "edge",
        description="range of a return: its intensity maximum (refined by a parabola), or its leading edge, where the "
        "echo first rises to point_edge_fraction of that maximum (the nearest part of an extended surface)",
    )
    point_edge_fraction: float = Field(
        0.5, gt=0.0, lt=1.0, description="with point_range = 'edge': the level of the leading edge, of the maximum"
    )
    point_edge_interpolate: bool = Field(
        True,
        description="with point_range = 'edge': the leading edge interpolated linearly between the last bin below "
        "the level and the first at or above it; off: the centre of that first bin (on a logarithmic display a bin "
        "the surface only begins in is already near its maximum, so the interpolation sits about 0.6 bin short; "
        "on by default: off did not lower the simulated pool's median error, docs/benchmarks.md, 17k)",
    )
    point_slant_projection: bool = Field(
        False,
        description="project the returns' slant ranges on a flat floor with the head's height when one is given "
        "(the altimeter, slant_height_m); off: the first return of a wall or of a standing object comes from the "
        "head's own depth, at its horizontal distance (simulated pool, DR + altimeter, seeds 0-1: 0.089 / 0.083 m "
        "median error projected, 0.037 / 0.038 m not)",
    )
    point_elevation: Literal["off", "spread", "mean", "both"] = Field(
        "off",
        description="with the head's height over the floor (altimeter, slant_height_m) and a sonar spec (tilt, "
        "vertical beam width): model each return's unknown elevation inside the vertical beam, between the head's "
        "level and the floor (points.elevation_ambiguity): 'spread' adds the variance of its horizontal range to "
        "the range covariance, 'mean' places it at the mean horizontal range, 'both' does both; 'off', or without "
        "a height or spec: the slant range on the horizontal, as before. Off by default: on the simulated pool "
        "(DR + altimeter, seeds 0-9) 'mean' takes the scale from 0.970-0.981 to 0.976-0.992 but brings a rotation "
        "bias, and no mode lowers the median error (docs/benchmarks.md, 17n)",
    )
    point_bearing_refine: bool = Field(
        False,
        description="place each return between beams at the vertex of the log-intensity parabola over its bin on the "
        "neighbouring pings (off: at its beam's centre)",
    )
    point_nearest_ray: bool = Field(
        False,
        description="with point_returns = 'first': place each return on the ray of its beam nearest its surface (the "
        "beam's edge turned towards the surface's normal, the incidence from the neighbouring returns), where its "
        "leading edge comes from, not on the beam's axis (points.nearest_ray_offset). Off by default: it puts the "
        "simulator's wall returns on the wall (0.11-0.16 m in front on the axis, 0.04-0.05 m on the nearest ray, "
        "0.01 m with point_edge_interpolate off; tests/test_sonar_points.py), but on the simulated pool, DR, seeds "
        "0-9, the median error grew on 8 of 10 seeds and the rotation error with it (docs/benchmarks.md, 17k)",
    )
    point_footprint: bool = Field(
        False,
        description="with point_returns = 'first' (and without point_nearest_ray): move each return's leading-edge "
        "range to where its beam's axis meets its surface, the surface's direction from the line the scan's own "
        "neighbouring returns trace, the beam's footprint on it from the spec's horizontal beam width (without a spec "
        "point_beam_width_deg, else the bearing step), the range "
        "variance widened by the line's direction error (points.footprint_range): the wall returns' error no "
        "longer grows with the incidence (simulated pool, seed 6: 0.085-0.360 m in front of the wall by incidence "
        "on the axis, 0.026-0.060 m, and -0.008 to +0.014 m with point_edge_interpolate off). Off by default: on "
        "the simulated pool, DR, seeds 0-9, the p90 error and the scale improve but the median does not (mean of "
        "the medians 0.043 -> 0.047 m; a lateral bias of the other sign appears; docs/benchmarks.md, 17t)",
    )
    point_footprint_grazing: Literal["keep", "inflate"] = Field(
        "keep",
        description="with point_footprint: the returns on a line steeper than 75 deg (the grazing returns along a "
        "near wall, whose leading edge the footprint does not move): 'keep' them as they are, 'inflate' their range "
        "variance by the square of the move they are not given (points.footprint_range). 'keep' by default: "
        "'inflate' (and dropping them, or moving them up to 85 deg) did not lower the simulated pool's medians "
        "(docs/benchmarks.md, 17u)",
    )
    point_footprint_spread: float = Field(
        0.0,
        ge=0.0,
        le=2.0,
        description="with point_footprint: this fraction of the range extent of each moved return's beam footprint "
        "on its line (about 2 r h tan a) added as one sigma to its range uncertainty (points.footprint_range): "
        "the steeper the incidence, the less the registration trusts the return's place along its beam. 0 (off) by "
        "default: with point_footprint and 0.3 the simulated pool's medians fall on seeds 0-9, 10-14 and 15-19 "
        "(2 of 20 seeds miss the target, today 6; on 40 fresh seeds, 20-59, 5 against 12), but on the real scans the "
        "points' cycles close within their bound less often (first Micron bag, self-compensated, 0.80 -> 0.40), "
        "and with the heads' datasheet beam widths (point_beam_width_deg) pairs and cycles are lost "
        "(docs/benchmarks.md, 17u, 17w, 17x)",
    )
    point_beam_width_deg: float | None = Field(
        None,
        gt=0.0,
        le=90.0,
        description="the horizontal -3 dB beam width the points take where the registration is given no sonar spec "
        "(a log that carries none, e.g. the Micron bags: the Tritech Micron's datasheet gives 3 deg at 700 kHz), "
        "deg: the footprint's and point_nearest_ray's half-width and the bearing's sigma (FWHM / 2.355). Unset: the "
        "bearing step. A spec's "
        "beam_width_h_deg, where one is given, wins: a mission bundle's sonar always has one (mission.toml's "
        "[sonar], 3 deg where unset), so auvnav run does not use this (its sonar note says so); for library calls "
        "without a spec (benchmarks/bench_sonar.py --beam-width datasheet on the raw logs)",
    )
    point_attitude_bearing: bool = Field(
        False,
        description="with a trajectory: turn each return's bearing by the azimuth change of its tilted beam's axis on "
        "the rolled and pitched vehicle (points.attitude_bearing_offset). Off by default: on planted still pairs "
        "rolled 6 deg it takes the nearest-ray returns' scatter about the wall back to that of no roll, but on the "
        "simulated pool, DR, it did not lower the points' median error (docs/benchmarks.md, 17k)",
    )
    point_sigma_range_m: float | None = Field(
        None, gt=0.0, description="one-sigma range uncertainty of a return, m (unset: the bin size)"
    )
    point_sigma_floor_m: float = Field(
        0.05, ge=0.0, description="isotropic one-sigma added to every return: echo extent, compensation error, m"
    )
    point_gate_chi2: float = Field(
        4.0,
        gt=0.0,
        description="association gate on the squared Mahalanobis distance (2 dof; 4.0 = 86 %: a trimmed association, "
        "set on the simulated pool, seed 1: 9.21 gave 0.088 m, 5.99 0.069 m, 4.0 0.059 m median error)",
    )
    point_line_neighbours: int = Field(
        6,
        ge=2,
        le=30,
        description="the point matcher's line test: a reference return whose this many nearest neighbours lie "
        "along a line informs only across it (point to line). With point_footprint, 4 (and point_line_ratio 0.2) "
        "gave the simulated pool's lowest medians on seeds 0-9 and 10-14 but not on 15-19, and lost pairs on the "
        "second Micron bag (docs/benchmarks.md, 17t): defaults unchanged",
    )
    point_line_ratio: float = Field(
        0.1,
        gt=0.0,
        lt=1.0,
        description="the line test's largest ratio of the neighbours' smaller spread to the larger",
    )
    point_max_iterations: int = Field(40, ge=1, le=500, description="probabilistic ICP iteration limit")
    point_min_matches: int = Field(12, ge=3, description="reject a point match with fewer associations")
    point_min_fraction: float = Field(
        0.15, ge=0.0, le=1.0, description="reject a point match associating less than this of the smaller cloud"
    )
    point_min_information: float = Field(
        0.01, ge=0.0, lt=1.0, description="reject a point match whose weakest direction carries less information"
    )
    point_cov_scale: float = Field(
        4.0,
        gt=0.0,
        description="multiplies a point match's covariance before the floors: neighbouring returns of one surface "
        "are not independent (set on the simulated pool, seed 1: NEES mean 8.9 with 1)",
    )

    # --- loop closure (non-consecutive scans of the same place; auvnav.sonar.loops) ---
    loop_closure: bool = Field(
        False, description="also register each scan with an earlier scan of the same place (needs a trajectory)"
    )
    loop_min_gap_s: float = Field(
        30.0, gt=0.0, description="an earlier scan is a loop candidate only this long before, s"
    )
    loop_max_distance_m: float = Field(
        2.0, gt=0.0, description="largest horizontal distance between the two scans' poses on the trajectory, m"
    )
    loop_max_yaw_deg: float = Field(
        10.0, gt=0.0, le=90.0, description="largest heading difference between the two scans on the trajectory, deg"
    )
    loop_prior_gate_m: float = Field(
        1.5, gt=0.0, description="reject a loop match whose translation differs from the trajectory's by more, m"
    )
    loop_iterations: int = Field(
        2, ge=0, le=5, description="re-registrations of a loop match centred on its own estimate"
    )
    loop_tries: int = Field(2, ge=1, le=10, description="candidates registered per scan until one is accepted")
    loop_cov_scale: float = Field(
        4.5,
        gt=0.0,
        description="multiplies each loop row's covariance: the model error of a change of viewpoint between the "
        "visits (wall visibility, speckle) that the correlation's curvature does not see",
    )
    loop_rotation_method: Literal["search", "polar"] = Field(
        "search",
        description="loop rotation by a search over rotations, each with its translation correlation, on scans "
        "cropped to their common footprint ('search'); or the odometry's polar step, which takes the "
        "trajectory's translation as given ('polar')",
    )
    loop_max_rotation_deg: float = Field(
        3.0, gt=0.0, le=20.0, description="rotation searched either side of the trajectory's, deg (search)"
    )
    loop_rotation_step_deg: float = Field(0.25, gt=0.0, le=2.0, description="rotation search step, deg (search)")
    loop_pose_fit_window: float = Field(
        1.0,
        ge=1.0,
        le=9.0,
        description="the pose fit's window (scan lengths) with which a loop pair's pings are placed, in its first "
        "registration and its refinements alike: the loop's trajectory is the aided-INS pass, whose heading carries "
        "no per-sample noise for a longer window to average, so the longer window only adds the cubic's lag where "
        "the vehicle turns (simulated pool: per-scan placement error 0.41 deg rms over 3 scans, 0.13 over the scan)",
    )

    # --- map ---
    map_cell_m: float = Field(0.2, gt=0.0, description="sonar map cell, m (coarsened if the map would be too big)")
    map_max_cells: int = Field(4_000_000, ge=1024, description="largest number of map cells (memory bound)")
    map_chunk_pings: int = Field(2000, ge=1, description="pings rasterised at a time into the map")


def unused_footprint_note(cfg: SonarConfig, *, points_served: bool = True) -> str:
    """One clause naming the footprint options ``cfg`` sets that do nothing, and why; empty when none is set or
    they act.

    ``point_footprint`` moves the first returns of the point matcher (:func:`auvnav.sonar.points.scan_point_cloud`):
    it does nothing with ``point_returns = "maxima"``, with ``point_nearest_ray`` (which places those returns
    instead), with ``matcher = "correlation"``, or with ``"auto"`` where the correlation served every registered
    pair (``points_served`` False); ``point_footprint_spread`` and ``point_footprint_grazing = "inflate"`` act
    through it alone. A user who set one could not tell otherwise (as ``point_elevation``'s note says of it).

    Parameters
    ----------
    cfg : SonarConfig
    points_served : bool
        Whether the point matcher served a registered pair (or nothing was registered: no claim then).

    Returns
    -------
    str
        ``[sonar] point_footprint and point_footprint_spread 0.3 not used: they move first returns only and
        point_returns is 'maxima'`` (``it moves`` where one option is named), or ``""``.
    """
    extra = [f"point_footprint_spread {cfg.point_footprint_spread:g}"] if cfg.point_footprint_spread > 0 else []
    extra += ["point_footprint_grazing 'inflate'"] if cfg.point_footprint_grazing != "keep" else []
    if not cfg.point_footprint:
        return f"[sonar] {and_list(extra)} not used: point_footprint is off" if extra else ""
    # the pronoun and the verb follow the count of the options named ("point_footprint and ... not used: they")
    it, s_ = ("they", "") if extra else ("it", "s")
    if cfg.point_returns != "first":
        why = f"{it} move{s_} first returns only and point_returns is '{cfg.point_returns}'"
    elif cfg.point_nearest_ray:
        why = "point_nearest_ray places the first returns instead (the two do not combine)"
    else:
        why = _points_not_served(cfg, points_served, it=it, s_=s_)
        if why is None:
            return ""
    return f"[sonar] {and_list(['point_footprint', *extra])} not used: {why}"


def _points_not_served(cfg: SonarConfig, points_served: bool, *, it: str = "it", s_: str = "s") -> str | None:
    """Why an option of the point matcher's returns did nothing because that matcher served no pair (the
    correlation matcher chosen, or ``"auto"`` where the correlation served every registered pair); None when it
    served one. ``it`` / ``s_``: the pronoun and the verb's ending for the options named."""
    if cfg.matcher == "correlation":
        return f"{it} act{s_} on the point matcher's returns and matcher is 'correlation'"
    if not points_served:
        return "the correlation served every registered pair (matcher 'auto')"
    return None


def unused_beam_width_note(cfg: SonarConfig, *, spec_beam_width_deg: float | None, points_served: bool = True) -> str:
    """One clause saying that ``point_beam_width_deg`` does nothing, and why; empty when it is unset or acts.

    The setting is the point matcher's beam width where the registration is given no sonar spec
    (:func:`auvnav.sonar.points.scan_point_cloud`). A mission bundle's sonar always has one (``mission.toml``'s
    ``[sonar]``, whose ``beam_width_h_deg`` is 3 deg where the file leaves it out), so in ``auvnav run`` the spec
    wins and the setting is not used; nor with ``matcher = "correlation"``, or ``"auto"`` where the correlation
    served every registered pair. A user who set it could not tell otherwise (as :func:`unused_footprint_note`).

    Parameters
    ----------
    cfg : SonarConfig
    spec_beam_width_deg : float or None
        The sonar spec's horizontal beam width, deg (``SonarSpec.beam_width_h_deg``); None without a spec.
    points_served : bool
        Whether the point matcher served a registered pair (or nothing was registered: no claim then).

    Returns
    -------
    str
        ``[sonar] point_beam_width_deg 2 not used: the sonar spec gives the beam width (beam_width_h_deg 3 deg,
        mission.toml [sonar])``, or ``""``.
    """
    if cfg.point_beam_width_deg is None:
        return ""
    why = _points_not_served(cfg, points_served)
    if why is None and spec_beam_width_deg is not None:
        why = (
            f"the sonar spec gives the beam width (beam_width_h_deg {spec_beam_width_deg:g} deg, mission.toml [sonar])"
        )
    if why is None:
        return ""
    return f"[sonar] point_beam_width_deg {cfg.point_beam_width_deg:g} not used: {why}"
