"""Sonar odometry: filter, scan, register consecutive scans, and output relative motions and a trajectory."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import EstimationError
from ..geometry import se2_compose_cov, se2_exp, se2_log, wrap_angle
from ..types import AltimeterSamples, AltimeterSpec, RelativeMotions, SonarPings, SonarSpec, Trajectory
from .config import SonarConfig, unused_beam_width_note, unused_footprint_note
from .filtering import FilterReport, filter_pings
from .matching import make_matcher
from .scanmatch import ScanMatch, head_to_body
from .scans import Scan, build_scans

__all__ = [
    "SonarOdometryReport",
    "alternating_pairs",
    "compose_relative_motions",
    "constant_rate_trajectory",
    "sonar_relative_motions",
    "sonar_trajectory",
    "twist_of_motion",
]


@dataclass(frozen=True, eq=False)
class SonarOdometryReport:
    """What :func:`sonar_relative_motions` did.

    Attributes
    ----------
    n_pings, n_scans, n_pairs, n_accepted : int
        Pings in, scans formed, consecutive pairs tried, pairs accepted.
    rejections : list of (int, int, str)
        ``(i, j, reason)`` for every rejected pair.
    matches : list of ScanMatch
        Every pair's registration, accepted or not.
    scans : list of Scan
        The scans (filtered intensities).
    filter : FilterReport
        The ping filter's report (estimated ringing length per geometry).
    motion_compensated : bool
        Whether pings were placed with the trajectory's poses.
    elevation_note : str
        With ``point_elevation`` on and a point matcher: how many pairs had the head's height and a sonar spec for
        the elevation model; the others' points are placed as with it off (no altimeter, no ``slant_height_m``,
        or no spec). With it on and no pair served by the point matcher (``matcher = "correlation"``, or
        ``"auto"`` where the correlation served all): that it was not used. Empty otherwise.
    footprint_note : str
        With ``point_footprint`` (or its spread / grazing option) set where it does nothing: which and why
        (:func:`~auvnav.sonar.config.unused_footprint_note`). Empty otherwise.
    beam_width_note : str
        With ``point_beam_width_deg`` set where it does nothing (a sonar spec given, whose beam width wins, or no
        pair served by the point matcher): that and why (:func:`~auvnav.sonar.config.unused_beam_width_note`).
        Empty otherwise.
    alternation : list of (int, int, float)
        Without an outside trajectory, on a back-and-forth sector: ``(i, j, chi2)`` for each opposite-pass pair
        whose motion zigzags against its two neighbours beyond their covariance (:func:`alternating_pairs`), the
        signature of a sweep distortion the constant-twist compensation did not remove, or of a motion that
        changed between sweeps. Empty otherwise.
    alternation_offset : (ndarray, float, int, float) or None
        Without an outside trajectory: :func:`alternation_offset` (the one per-direction offset that best
        explains the zigzag, its residual chi-square and dof, the chi-square without it); the note says how much
        of the zigzag it explains. None with fewer than two tested pairs.
    """

    n_pings: int
    n_scans: int
    n_pairs: int
    n_accepted: int
    rejections: list[tuple[int, int, str]]
    matches: list[ScanMatch] = field(repr=False)
    scans: list[Scan] = field(repr=False)
    filter: FilterReport = field(repr=False)
    motion_compensated: bool = False
    elevation_note: str = ""
    footprint_note: str = ""
    beam_width_note: str = ""
    alternation: list[tuple[int, int, float]] = field(default_factory=list)
    alternation_offset: tuple[NDArray[np.float64], float, int, float] | None = field(default=None, repr=False)

    def alternation_note(self) -> str:
        """One clause naming the pairs of :attr:`alternation`, empty when there are none."""
        if not self.alternation:
            return ""
        names = ", ".join(f"{i}->{j} (chi2 {c:.0f})" for i, j, c in self.alternation)
        return (
            f"{len(self.alternation)} opposite-pass pairs zigzag beyond their covariance (a sweep distortion the "
            f"constant twist did not remove, or a motion that changed between sweeps; their motions are suspect): "
            f"{names}" + self._offset_clause()
        )

    def _offset_clause(self) -> str:
        if self.alternation_offset is None:
            return ""
        e, chi, dof, total = self.alternation_offset
        share = 100.0 * max(0.0, 1.0 - chi / total) if total > 0 else 0.0
        return (
            f"; one per-direction offset of ({e[0]:+.2f}, {e[1]:+.2f}) m, the signature of a sweep distortion, "
            f"explains {share:.0f} % of the pairs' chi-square (residual {chi:.0f} on {dof} dof)"
        )

    def served_by(self) -> dict[str, int]:
        """Accepted pairs per matcher that served them (``ScanMatch.method``: cartesian, polar, points)."""
        out: dict[str, int] = {}
        for m in self.matches:
            if m:
                out[m.method] = out.get(m.method, 0) + 1
        return out

    def summary(self) -> str:
        """One line for logs and the CLI."""
        served = self.served_by()
        by = f" ({', '.join(f'{k} {v}' for k, v in sorted(served.items()))})" if len(served) > 1 else ""
        return (
            f"sonar: {self.n_pings} pings, {self.n_scans} scans, {self.n_accepted}/{self.n_pairs} pairs registered"
            + by
            + (f"; {len(self.rejections)} rejected (first: {self.rejections[0][2]})" if self.rejections else "")
            + (f"; {self.elevation_note}" if self.elevation_note else "")
            + (f"; {self.footprint_note}" if self.footprint_note else "")
            + (f"; {self.beam_width_note}" if self.beam_width_note else "")
            + (f"; {self.alternation_note()}" if self.alternation else "")
        )


# 95 % chi-square bound on 2 degrees of freedom (the translation's second difference)
_ZIGZAG_CHI2 = 5.991


def alternating_pairs(matches: list[ScanMatch], scans: list[Scan]) -> list[tuple[int, int, float]]:
    """Opposite-pass pairs of a back-and-forth sector whose motions zigzag beyond their covariance.

    Consecutive passes of a back-and-forth sector are swept in opposite directions, so a vehicle's motion
    distorts them oppositely, and a registration of two opposite passes that leaves the distortion in measures
    the motion plus a bias whose sign alternates from one pair to the next. For each accepted pair ``k`` with
    accepted neighbours ``k - 1`` and ``k + 1`` (consecutive, the middle one's scans swept opposite ways), the
    translation rates' second difference ``D_k = r_k - (r_{k-1} + r_{k+1}) / 2`` (head frame, m/s) is tested
    against its covariance ``C_k + (C_{k-1} + C_{k+1}) / 4`` (chi-square, 2 dof, 95 %): a constant twist gives
    about zero, an alternating bias ``+-b`` gives ``+-2b``. A pair is named when it exceeds the bound and its
    ``D`` points against a neighbour's that exceeds it too (the sign flips: a smooth change of motion does not;
    a step in the motion between two sweeps does, for the two pairs about it, and is named too: the constant
    twist does not describe it either. On the simulated pool the named pairs are the first pairs, which measured
    about zero against 1.4 m, and a 0.25-0.47 m bump; on Ping360 `-11` four translation-only pairs that zigzag
    by 1-2 m with or without compensation).

    Parameters
    ----------
    matches : list of ScanMatch
        The consecutive pairs' registrations, ``matches[k]`` between ``scans[k]`` and ``scans[k + 1]``.
    scans : list of Scan

    Returns
    -------
    list of (int, int, float)
        ``(i, j, chi2)``: the scans' indices and the chi-square, in pair order.
    """
    d = _second_differences(matches, scans)
    out = []
    for k, (dk, _, chi) in d.items():
        if chi <= _ZIGZAG_CHI2:
            continue
        flips = any(j in d and d[j][2] > _ZIGZAG_CHI2 and float(dk @ d[j][0]) < 0.0 for j in (k - 1, k + 1))
        if flips:
            out.append((scans[k].index, scans[k + 1].index, chi))
    return out


def _second_differences(
    matches: list[ScanMatch], scans: list[Scan]
) -> dict[int, tuple[NDArray[np.float64], NDArray[np.float64], float]]:
    """Per testable pair ``k``: the translation rates' second difference ``D_k``, its covariance and chi-square
    (:func:`alternating_pairs`)."""
    n = len(matches)
    d: dict[int, tuple[NDArray[np.float64], NDArray[np.float64], float]] = {}
    for k in range(1, n - 1):
        ms = matches[k - 1 : k + 2]
        if not all(ms) or scans[k].direction == scans[k + 1].direction or scans[k].direction == 0:
            continue
        if any(abs(m.t0 - p.t1) > 1e-3 for p, m in zip(ms[:-1], ms[1:], strict=True)):
            continue
        r = [m.delta_s[:2] / (m.t1 - m.t0) for m in ms]
        c = [m.cov_s[:2, :2] / (m.t1 - m.t0) ** 2 for m in ms]
        dk = r[1] - 0.5 * (r[0] + r[2])
        sk = c[1] + 0.25 * (c[0] + c[2])
        try:
            chi = float(dk @ np.linalg.solve(sk, dk))
        except np.linalg.LinAlgError:
            continue
        d[k] = (dk, sk, chi)
    return d


def alternation_offset(
    matches: list[ScanMatch], scans: list[Scan]
) -> tuple[NDArray[np.float64], float, int, float] | None:
    """Whether one constant per-direction offset explains the zigzag of :func:`alternating_pairs`.

    A distortion tied to the sweep direction (a head lag, a time-stamp convention, a constant motion left
    uncompensated) shifts every scan swept one way by about the same ``e`` (head frame) and every scan swept the
    other way by ``-e``. Pair ``k`` (first scan's direction ``s_k``) then measures its motion plus ``-2 s_k e``,
    and the second difference of :func:`alternating_pairs` is ``D_k = s_k g`` with ``g = -4 e / dt``. ``g`` is
    the weighted least-squares fit of the tested pairs' ``D_k`` (weights their covariances' inverses; the
    overlap of neighbouring ``D`` is ignored). The residual's chi-square against the ``D_k``'s own (their sum)
    tells how much of the zigzag one offset explains; a motion that changed between sweeps does not give one
    ``g`` (with ``n`` tested pairs, an unrelated zigzag is explained by about ``1 / n`` on average). Planted (the
    135 deg sector at a constant 0.3 m/s and 2 deg/s, uncompensated): 99 % explained (6 scans; residual 5.4 on
    2 dof) and 89 % (8 scans). Ping360 `-11`: 48 % uncompensated (residual 145 on 6 dof) and 43 %
    self-compensated (152 on 8 dof), and its same-direction ``k -> k+2`` registrations, which no per-direction
    offset shifts, show the same 1-2 m swings of the path (``benchmarks/bench_sonar_zigzag.py``).

    Parameters
    ----------
    matches : list of ScanMatch
    scans : list of Scan
        As for :func:`alternating_pairs`.

    Returns
    -------
    (ndarray, float, int, float) or None
        The offset ``e`` (m, head frame; ``-g dt / 4`` with the tested pairs' mean time), the residual
        chi-square, its degrees of freedom ``2 (n - 1)`` for ``n`` tested pairs, and the chi-square without the
        offset (the sum of the ``D_k``'s); None with fewer than two tested pairs or a singular fit.
    """
    d = _second_differences(matches, scans)
    if len(d) < 2:
        return None
    s = {k: float(scans[k].direction) for k in d}
    try:
        w = {k: np.linalg.inv(sk) for k, (_, sk, _) in d.items()}
        g = np.linalg.solve(sum(w.values()), sum(w[k] @ (s[k] * d[k][0]) for k in d))
    except np.linalg.LinAlgError:
        return None
    chi = sum(float((d[k][0] - s[k] * g) @ w[k] @ (d[k][0] - s[k] * g)) for k in d)
    dt = float(np.mean([matches[k].t1 - matches[k].t0 for k in d]))
    return -g * dt / 4.0, chi, 2 * (len(d) - 1), sum(c for *_, c in d.values())


def constant_rate_trajectory(
    rate_b: NDArray[np.float64], t0: float, t_start: float, t_end: float, *, n: int = 64
) -> Trajectory:
    """Poses of a body moving with a constant body-frame twist, in the body frame at ``t0`` (identity there).

    Parameters
    ----------
    rate_b : ndarray, shape (3,)
        ``(vx, vy, wz)``: forward and starboard velocity (m/s) and yaw rate (rad/s) in the body frame.
    t0 : float
        Time of the identity pose, s.
    t_start, t_end : float
        Time span to cover, s (``t_start <= t0 <= t_end`` not required).
    n : int
        Samples.

    Returns
    -------
    Trajectory
        Level attitude with the integrated yaw; the SE(2) exponential of the twist (exact for a constant twist:
        :func:`auvnav.geometry.se2.se2_exp`).
    """
    t = np.linspace(min(t_start, t0) - 1e-3, max(t_end, t0) + 1e-3, n)
    x, y, th = se2_exp(rate_b, t - t0).T
    att = Rotation.from_euler("ZYX", np.column_stack([th, np.zeros(n), np.zeros(n)]))
    return Trajectory(t=t, pos_n=np.column_stack([x, y, np.zeros(n)]), att=att, name="constant-rate")


def _self_compensation_config(cfg: SonarConfig) -> SonarConfig:
    """The registration settings of self-compensation: no outside trajectory to gate on; and the extrapolated
    twist is no INS (its translation may be off by a metre, which the polar rotation step, trusting the prior
    translation, would turn into a rotation error), so the rotation is searched jointly with the translation; the
    pings are placed on the twist's trajectory with ``self_compensation_pose_fit_window``."""
    update = {"prior_gate_m": None, "prior_gate_deg": None, "rotation_method": "search"}
    return cfg.model_copy(update=update | {"pose_fit_window": cfg.self_compensation_pose_fit_window})


def _self_compensation_matchers(cfg: SonarConfig):
    """The self-compensation's matchers ``(full, sector)``: for full-circle pairs one matcher; for sector pairs
    the pair ``(unaided, aided)`` of :func:`_register_self_compensated` (no gates, rotation searched)."""
    sc_cfg = _self_compensation_config(cfg)
    self_full = make_matcher(sc_cfg)
    if sc_cfg.rotation_range != "wide":
        return self_full, self_full
    # sector scans: about the extrapolated twist, the window (its wide range, the sectors' overlap, let a
    # rotationally ambiguous scene claim 40-55 deg between consecutive sweeps of a slow ROV, which the next pair's
    # twist then follows); the first, unaided pass keeps the wide range
    window = make_matcher(sc_cfg.model_copy(update={"rotation_range": "window"}))
    if cfg.matcher == "correlation":
        return self_full, (self_full, window)
    # the correlation's unaided wide pass holds an ambiguous rotation at zero (translation only); the point
    # matcher's takes the start that associates most, on the Ping360 pool's sweeps 70-76 deg, and the twist then
    # follows it: with points (or auto) the unaided pass of sector scans is the window too. The aided pass uses
    # the twist to place the pings only, not as the start: the twist is the previous pair's motion, not a
    # measurement of this one, and the ICP's fixed point keeps part of its start's error (about 30 % of a 0.1 m
    # offset on the simulated pool), so each pair repeated the last one's (Ping360 `-11`: 1.2 m per 8 s sweep, in
    # one direction, where the unaided pairs measure about 0.1 m)
    aided = make_matcher(sc_cfg.model_copy(update={"rotation_range": "window", "use_prior": False}))
    return self_full, (window, aided)


def _register_self_compensated(
    a: Scan, b: Scan, matcher, spec: SonarSpec | None, h: float | None, rate: NDArray[np.float64] | None, n_iter: int
) -> ScanMatch:
    """Register with motion compensation from the sonar's own estimate (constant twist), iterated. ``matcher``
    may be a pair ``(unaided, aided)``: the first for the uncompensated seed, the second about the twist.

    ``rate`` is the sequence's prior: the previous accepted pair's twist (a constant-velocity model). When the
    registration about it declines, that hypothesis is dropped, not the pair: the pair's own uncompensated
    registration seeds the twist instead and the compensation is iterated from there; if that declines too, the
    uncompensated registration serves (it passed its own tests; its error is the sweep's motion distortion,
    which the constant twist failed to remove). A vehicle that changes its motion between sweeps (the second
    Micron bag's platform yaws -14 to +20 deg from one 8.6 s sweep to the next) breaks the constant-velocity
    prior, not the scans: about the previous twist 5 of its 10 pairs were declined, four of them registered
    unaided."""
    seed_matcher = matcher
    if isinstance(matcher, tuple):
        seed_matcher, matcher = matcher
    # two scans swept the same way (full circles; a sector's passes in one direction) carry alike distortions,
    # so their uncompensated registration is nearly unbiased and may serve; a back-and-forth sector's
    # consecutive passes are distorted oppositely and their uncompensated registration does not serve
    same_way = a.direction == b.direction

    def iterate(r: NDArray[np.float64], seed: ScanMatch | None = None) -> ScanMatch:
        mt = None
        for _ in range(n_iter):
            traj = constant_rate_trajectory(r, a.t_mid, a.t_start, b.t_end)
            mt = matcher.match_scans(a, b, spec=spec, trajectory=traj, height=h)
            if not mt:
                return mt
            if seed is not None and not _within_compensation(mt, seed, a, b):
                # the iteration ran away from its own seed (a motion that changed between the sweeps)
                return seed if same_way else replace(mt, ok=False, reason=_RUNAWAY)
            r = _twist(mt, spec)
        return mt

    first = None
    if rate is None:
        first = seed_matcher.match_scans(a, b, spec=spec, height=h)
        if not first:
            return first
        rate = _twist(first, spec)
    mt = iterate(rate, first)
    if mt is None or mt:
        return mt
    if first is None:
        # the previous pair's twist did not serve this pair: seed from the pair's own uncompensated registration
        first = seed_matcher.match_scans(a, b, spec=spec, height=h)
        if not first:
            if first.reason == mt.reason:  # refused before any registration (geometry, an incomplete sweep)
                return mt
            return replace(mt, reason=f"{mt.reason} (about the previous pair's twist; unaided: {first.reason})")
        mt2 = iterate(_twist(first, spec), first)
        if mt2 or not same_way:
            return mt2
    return first


_RUNAWAY = "the compensated registration moved beyond what compensating its uncompensated seed can move it"


def _within_compensation(mt: ScanMatch, seed: ScanMatch, a: Scan, b: Scan) -> bool:
    """Whether a compensated match lies where compensating its uncompensated seed can move it: each scan's pings
    move by at most the seed's twist times half that scan's sweep, so the match moves by at most the twist times
    the mean sweep (translation and rotation alike), plus three sigma of the two matches' spread. A compensated
    match beyond that came from another peak, not from the compensation (on a planted change of motion between
    two sweeps the iteration ran from 0.9 m to 2.3 m, the truth 0.6 m)."""
    sweep = 0.5 * ((a.t_end - a.t_start) + (b.t_end - b.t_start))
    dt = seed.t1 - seed.t0
    if not dt > 0:
        return True
    rate = seed.delta_s / dt
    d = mt.delta_s - seed.delta_s
    d[2] = float(wrap_angle(d[2]))
    var = np.diag(mt.cov_s) + np.diag(seed.cov_s)
    move_t = float(np.hypot(rate[0], rate[1])) * sweep + 3.0 * math.sqrt(float(var[0] + var[1]))
    move_r = abs(float(rate[2])) * sweep + 3.0 * math.sqrt(float(var[2]))
    return bool(np.hypot(d[0], d[1]) <= move_t and (not mt.rotation_observed or abs(d[2]) <= move_r))


def _twist(m: ScanMatch, spec: SonarSpec | None) -> NDArray[np.float64]:
    """The body twist ``(vx, vy, wz)`` of an accepted match (its motion over the time between the scans)."""
    d_b, _ = head_to_body(m.delta_s, m.cov_s, spec)
    return twist_of_motion(d_b, m.t1 - m.t0)


def twist_of_motion(d_b: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """The constant body twist ``(vx, vy, wz)`` that moves the body by ``d_b = (dx, dy, dyaw)`` in ``dt``: the
    SE(2) logarithm over ``dt`` (:func:`auvnav.geometry.se2.se2_log`), the inverse of :func:`constant_rate_trajectory`.

    A turning vehicle's displacement is a chord, turned from its initial heading by half the turn: ``d_b / dt``
    takes that chord for the velocity and so puts a lateral velocity of ``v sin(dyaw / 2)`` into a vehicle that
    only moves ahead (0.04 m/s at 0.3 m/s and 15 deg per pair), and the compensation with it distorts each
    pass of a back-and-forth sector oppositely (a zigzag of about 0.1 m per pair on the simulated sector).
    """
    return se2_log(d_b, dt)


def _seed_rate(
    scans: list[Scan], k: int, matcher, spec: SonarSpec | None, h: float | None
) -> NDArray[np.float64] | None:
    """A first body twist for self-compensation: scans ``k`` and ``k + 2`` of a back-and-forth sector sweep in
    the same direction, so their motion distortion is alike and an uncompensated registration is nearly unbiased;
    None when that pair is not available or not accepted (the caller then starts from an uncompensated pair)."""
    if k + 2 >= len(scans) or scans[k].direction == scans[k + 1].direction:
        return None
    a, c = scans[k], scans[k + 2]
    if c.direction != a.direction:
        return None
    m = matcher.match_scans(a, c, spec=spec, height=h)
    if not m:
        return None
    return _twist(m, spec)


def _pair_height(
    altitude: AltimeterSamples | None, a: Scan, b: Scan, spec: SonarSpec | None, alt_spec: AltimeterSpec | None
) -> float | None:
    """Height of the head over the floor for a pair: the median valid altitude over the scans' spans (from the
    start of ``a`` to the end of ``b`` when they are consecutive, else the two spans), plus the mounts' offsets."""
    if altitude is None or len(altitude) == 0:
        return None
    if b.t_start <= a.t_end + 1.0:
        sel = (altitude.t >= a.t_start) & (altitude.t <= b.t_end)
    else:
        sel = ((altitude.t >= a.t_start) & (altitude.t <= a.t_end)) | (
            (altitude.t >= b.t_start) & (altitude.t <= b.t_end)
        )
    sel &= altitude.valid
    if not sel.any():
        return None
    # z is down: the floor lies altitude + z_altimeter below the body origin, the head z_sonar below it
    dz = -float(spec.mount.lever_arm_m[2]) if spec is not None else 0.0
    if alt_spec is not None:
        dz += float(alt_spec.mount.lever_arm_m[2])
    h = float(np.median(altitude.altitude[sel])) + dz
    return h if h > 0 else None


def sonar_relative_motions(
    pings: SonarPings,
    spec: SonarSpec | None = None,
    config: SonarConfig | None = None,
    *,
    trajectory: Trajectory | None = None,
    settings_id: NDArray[np.int64] | None = None,
    altitude: AltimeterSamples | None = None,
    altimeter: AltimeterSpec | None = None,
) -> tuple[RelativeMotions, SonarOdometryReport]:
    """Relative motions of the vehicle between consecutive sonar scans (paper Section III, Fig. 7).

    Pipeline: :func:`~auvnav.sonar.filtering.filter_pings` -> :func:`~auvnav.sonar.scans.build_scans` ->
    :func:`~auvnav.sonar.scanmatch.register_scans` on each consecutive pair -> body-frame motion.

    Parameters
    ----------
    pings : SonarPings
        Raw pings.
    spec : SonarSpec, optional
        Head geometry and mounting (identity mount when omitted).
    config : SonarConfig, optional
    trajectory : Trajectory, optional
        Any trajectory covering the pings (INS, dead reckoning, fused): used for motion compensation inside
        each scan and as the centre of the search; the measurement itself comes from the sonar (its pairs'
        returns held in float32, :func:`~auvnav.sonar.scanmatch.prepare_pair`'s ``float32_returns``). Without one
        (and with ``motion_compensation`` on) the sonar compensates itself: each pair is registered assuming
        the vehicle keeps the body-frame twist of the previous accepted pair (or of an uncompensated first
        registration), and the estimate is iterated ``self_compensation_iterations`` times (with the point
        matcher on sector scans the twist places the pings only; the registration starts from zero motion).
    settings_id : ndarray of int, shape (N,), optional
        Per-ping settings label (a change starts a new scan).
    altitude : AltimeterSamples, optional
        Height above the floor: each pair's slant ranges are projected onto the floor with the median valid
        altitude over the two scans plus the head's height above the altimeter (``-lever_arm_z`` of the sonar
        mount; plus the altimeter's ``lever_arm_z`` when ``altimeter`` is given, else the altimeter is taken at
        the body origin). Without it ``slant_height_m`` applies (if set).
    altimeter : AltimeterSpec, optional
        The altimeter's mount (``bundle.meta.altimeter``): its depth below the body origin adds to the height.

    Returns
    -------
    motions : RelativeMotions
        ``source="sonar"``: one row per accepted pair, ``t0``/``t1`` the scans' mid-times, ``delta`` the body
        motion ``(dx, dy, dyaw)`` in the level heading frame at ``t0``, ``cov`` its covariance.
    report : SonarOdometryReport
    """
    cfg = config or SonarConfig()
    filtered, frep = filter_pings(pings, cfg)
    scans = build_scans(filtered, cfg, settings_id=settings_id)
    matches: list[ScanMatch] = []
    rows_t0, rows_t1, rows_d, rows_c = [], [], [], []
    rejections: list[tuple[int, int, str]] = []
    self_comp = trajectory is None and cfg.motion_compensation and cfg.self_compensation_iterations > 0
    # the matchers, chosen once: the configured one, and the self-compensation's (no gates, rotation searched)
    matcher = make_matcher(cfg)
    self_full, self_sector = _self_compensation_matchers(cfg) if self_comp else (None, None)
    rate_prev: NDArray[np.float64] | None = None  # body twist (vx, vy, wz) of the last accepted pair
    t_prev = -np.inf
    elev: list[bool] = []  # per pair: its points had a height and a spec for the elevation model (point_elevation)
    for k, (a, b) in enumerate(zip(scans[:-1], scans[1:], strict=True)):
        h = _pair_height(altitude, a, b, spec, altimeter)
        elev.append(spec is not None and (h if h is not None else cfg.slant_height_m) is not None)
        if self_comp:
            if rate_prev is None or a.t_mid - t_prev >= 3 * (b.t_mid - a.t_mid):
                rate_prev = _seed_rate(scans, k, matcher, spec, h)
            rate = rate_prev if a.t_mid - t_prev < 3 * (b.t_mid - a.t_mid) else None
            sm = self_full if (a.kind == "full" and b.kind == "full") else self_sector
            mt = _register_self_compensated(a, b, sm, spec, h, rate, cfg.self_compensation_iterations)
        else:
            # an outside trajectory's prior: the returns in float32 (prepare_pair's float32_returns); the
            # self-compensated pairs above keep float64 (their estimates feed the next pair's prior)
            mt = matcher.match_scans(a, b, spec=spec, trajectory=trajectory, height=h, float32_returns=True)
        matches.append(mt)
        if not mt:
            rejections.append((a.index, b.index, mt.reason))
            continue
        d_b, c_b = head_to_body(mt.delta_s, mt.cov_s, spec)
        rate_prev = twist_of_motion(d_b, mt.t1 - mt.t0)
        t_prev = mt.t1
        rows_t0.append(mt.t0)
        rows_t1.append(mt.t1)
        rows_d.append(d_b)
        rows_c.append(0.5 * (c_b + c_b.T))
    motions = RelativeMotions.from_rows(rows_t0, rows_t1, rows_d, rows_c, "sonar")
    points_served = not any(matches) or any(m and m.method == "points" for m in matches)
    report = SonarOdometryReport(
        n_pings=len(pings),
        n_scans=len(scans),
        n_pairs=len(matches),
        n_accepted=len(motions),
        rejections=rejections,
        matches=matches,
        scans=scans,
        filter=frep,
        motion_compensated=trajectory is not None and cfg.motion_compensation,
        elevation_note=_elevation_note(cfg, elev, matches),
        footprint_note=unused_footprint_note(cfg, points_served=points_served),
        beam_width_note=unused_beam_width_note(
            cfg, spec_beam_width_deg=spec.beam_width_h_deg if spec is not None else None, points_served=points_served
        ),
        alternation=alternating_pairs(matches, scans) if trajectory is None else [],
        alternation_offset=alternation_offset(matches, scans) if trajectory is None else None,
    )
    return motions, report


def _elevation_note(cfg: SonarConfig, elev: list[bool], matches: list[ScanMatch]) -> str:
    """The report's ``elevation_note``: empty unless ``point_elevation`` is on.

    The elevation model acts on the point matcher's returns alone: with ``matcher = "correlation"``, or
    ``"auto"`` where the correlation served every registered pair, the note says that the option did nothing (a
    user who set it could not tell otherwise); with ``"auto"`` it counts the pairs the point matcher served.
    ``elev[k]``: pair ``k`` had the head's height and a sonar spec.
    """
    if cfg.point_elevation == "off" or not matches:
        return ""
    opt = f"point elevation model '{cfg.point_elevation}'"
    if cfg.matcher == "correlation":
        return f"{opt} not used: it acts on the point matcher's returns and [sonar] matcher is 'correlation'"
    if cfg.matcher == "auto":
        served = [e for e, m in zip(elev, matches, strict=True) if m and m.method == "points"]
        if not served and any(matches):
            return f"{opt} not used: the correlation served every registered pair ([sonar] matcher 'auto')"
        what, n_elev, n_pairs = "pairs the point matcher served", sum(served), len(served)
        if not served:
            return ""  # no pair registered: the sonar line says why
    else:
        what, n_elev, n_pairs = "pairs", sum(elev), len(matches)
    note = f"{opt} on {n_elev} of {n_pairs} {what}"
    if n_elev < n_pairs:
        note += " (the others had no head height over the floor or no sonar spec: slant ranges as measured)"
    return note


def compose_relative_motions(
    motions: RelativeMotions,
    *,
    start_pose: NDArray[np.float64] | None = None,
    start_cov: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Chain relative motions into planar poses with first-order covariance propagation.

    Rows must form a chain (``t0`` of each row equal, within 1 ms, to ``t1`` of the previous); a gap (a
    rejected pair) is bridged by repeating the previous motion scaled to the gap's duration (constant velocity),
    with four times its covariance.

    Returns
    -------
    t : ndarray, shape (K,)
        Pose times, s.
    poses : ndarray, shape (K, 3)
        ``(north, east, yaw)``, m and rad.
    covs : ndarray, shape (K, 3, 3)
        Pose covariances.
    """
    if len(motions) == 0:
        raise EstimationError("sonar: no accepted scan registration to build a trajectory from")
    pose = np.zeros(3) if start_pose is None else np.asarray(start_pose, dtype=np.float64)
    P = np.zeros((3, 3)) if start_cov is None else np.asarray(start_cov, dtype=np.float64)
    ts, poses, covs = [float(motions.t0[0])], [pose.copy()], [P.copy()]
    last_d, last_c, last_dt = None, None, None

    for k in range(len(motions)):
        t0, t1 = float(motions.t0[k]), float(motions.t1[k])
        if t0 > ts[-1] + 1e-3 and last_d is not None:
            sc = (t0 - ts[-1]) / last_dt
            pose, P = se2_compose_cov(pose, P, last_d * sc, last_c * 4.0 * sc)
            ts.append(t0)
            poses.append(pose.copy())
            covs.append(P.copy())
        pose, P = se2_compose_cov(pose, P, motions.delta[k], motions.cov[k])
        last_d, last_c, last_dt = motions.delta[k], motions.cov[k], t1 - t0
        ts.append(t1)
        poses.append(pose.copy())
        covs.append(P.copy())
    return np.array(ts), np.array(poses), np.array(covs)


def sonar_trajectory(
    motions: RelativeMotions,
    *,
    start_pose: NDArray[np.float64] | None = None,
    depth: float = 0.0,
    name: str = "sonar",
) -> Trajectory:
    """The sonar-only trajectory: relative motions chained from ``start_pose`` (north, east, yaw).

    Positions are planar (``down = depth``); the attitude is level with the chained yaw; ``pos_cov_n`` holds the
    propagated planar covariance (the vertical variance is set to 0) and ``att_cov`` the yaw variance.
    """
    t, poses, covs = compose_relative_motions(motions, start_pose=start_pose)
    pos = np.column_stack([poses[:, :2], np.full(t.size, depth)])
    pc = np.zeros((t.size, 3, 3))
    pc[:, :2, :2] = covs[:, :2, :2]
    pc[:, 2, 2] = 0.0
    ac = np.zeros((t.size, 3, 3))
    ac[:, 2, 2] = covs[:, 2, 2]
    att = Rotation.from_euler("ZYX", np.column_stack([poses[:, 2], np.zeros(t.size), np.zeros(t.size)]))
    return Trajectory(t=t, pos_n=pos, att=att, pos_cov_n=pc, att_cov=ac, name=name)
