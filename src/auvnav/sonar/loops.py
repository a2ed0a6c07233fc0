"""Sonar loop closure: register a scan with an earlier scan of the same place (beyond the paper).

Consecutive-scan odometry (paper Section III) is a chain: its errors add up, and against a DVL-aided INS it mostly
repeats what the DVL already measured. When the vehicle comes back to a place it has scanned before (the laps of a
pool mission, the crossings of a survey), the same terrain seen again ties the two visits together directly, so
the drift accumulated in between becomes observable. The measurement is the same kind of row as the odometry's
(the body motion between two scan mid-times, with covariance); the fusion filter serves it with a stochastic
clone of the state at the earlier time (:func:`auvnav.fusion.run_filter`), whatever the time between the two.

Candidates come from a trajectory (the prior aided-INS pass of the pipeline, dead reckoning, or a fused
estimate): scan ``j`` is a candidate for scan ``k`` when it lies ``loop_min_gap_s`` or more before it, within
``loop_max_distance_m`` and ``loop_max_yaw_deg`` of it on the trajectory, and has the same geometry. The
earliest candidate is tried first (it anchors the scan to the first visit, whose state carries the least drift),
then the nearest, until one is accepted (``loop_tries``).

Registration must measure the trajectory's drift between the visits, not repeat it. The odometry's registration
(:func:`~auvnav.sonar.scanmatch.register_scans`) leans on the trajectory in two ways: both scans are cut to their
common footprint *at the trajectory's motion* (the cut ends of the walls then coincide at that motion), and its
polar rotation step takes the trajectory's translation as given (a lateral error ``e`` at range ``r`` turns into
a rotation of about ``e / r``: 0.2 m at 10 m is 1.1 deg). Between consecutive scans that costs nothing (dead
reckoning is good over one sweep, so the pull is small in metres, though those rows then partly repeat the
trajectory); over a loop it makes the match follow the prior. So a loop is registered with
``loop_rotation_method="search"``: for each rotation within ``loop_max_rotation_deg`` of the trajectory's, at
``loop_rotation_step_deg`` steps, the best translation correlation on the two scans cropped to their common
footprint, the rotation refined by a parabola through the best three scores; then registered again
``loop_iterations`` times with the crop and the search centred on the previous estimate (a fixed-point
iteration, :func:`_recentred`). ``loop_rotation_method="polar"`` keeps the odometry's rotation step.

Ping placement. Each scan's pings are placed with the pose polynomial fitted over ``loop_pose_fit_window`` scan
lengths (1: the scan itself), in the first registration and the refinements alike, apart from the odometry's
``pose_fit_window`` (1 too for the pipeline's aided-INS prior; 3 for a dead-reckoning trajectory). The longer
window averages a dead-reckoning compass's per-sample noise; a loop's trajectory is the aided-INS pass, whose
heading is the gyro's integral corrected by the filter, with no such noise, so over three scan lengths (about
10 s on the simulated pool) the cubic only bends a turn that starts or ends outside the scan into it, and the loop
row reports that as rotation: on the pool's lane-end turns (0 to 12 deg/s) a scan's placement error against the
truth is 0.41 deg rms over three scans and 0.13 deg over the scan (docs/benchmarks.md, "Sonar loop closure: the
loop's own pose fit window").

Covariance. A sector sees best the content some metres ahead and least the rotation about it, which it trades
for a lateral translation: on the simulated pool the loop errors in lateral translation and rotation correlate
at -0.93. The translation is the best one *at* the estimated rotation, so its covariance gets the coupling
``J = d t / d theta`` (``couple_rotation`` of :func:`~auvnav.sonar.scanmatch.register_scans`:
``cov_tt + J J^T var_theta``, cross terms ``J var_theta``), and the whole is multiplied by ``loop_cov_scale``
(the model error of a change of viewpoint: which walls return above the threshold, speckle), set on simulated
pool runs (docs/sonar.md, "Loop closure").

This is the scan-matching form of loop closure used by pose-graph SLAM with sonar (e.g. Mallios et al., "Scan
matching SLAM in underwater environments", Autonomous Robots 36, 2014), here fed to the filter rather than a
graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import interp_rotations, interp_vectors, se2_compose, se2_inverse, wrap_angle
from ..types import AltimeterSamples, AltimeterSpec, RelativeMotions, SonarSpec, Trajectory
from .config import SonarConfig
from .odometry import _pair_height
from .scanmatch import ScanMatch, head_to_body, register_scans
from .scans import Scan, planar_poses, sensor_pose_b

__all__ = ["LoopClosureReport", "loop_candidates", "sonar_loop_closures"]

_LOOP_FIT_WINDOW = float(SonarConfig.model_fields["loop_pose_fit_window"].default)

SOURCE = "sonar_loop"


@dataclass(frozen=True, eq=False)
class LoopClosureReport:
    """What :func:`sonar_loop_closures` did.

    Attributes
    ----------
    n_scans : int
        Scans searched.
    n_with_candidates : int
        Scans that had at least one earlier scan of the same place.
    n_tried, n_accepted : int
        Registrations run, and accepted (at most one per scan).
    rejections : list of (int, int, str)
        ``(j, k, reason)`` for every rejected registration.
    matches : list of ScanMatch
        Every registration, accepted or not.
    reason : str
        Why nothing was searched (empty otherwise).
    """

    n_scans: int
    n_with_candidates: int
    n_tried: int
    n_accepted: int
    rejections: list[tuple[int, int, str]]
    matches: list[ScanMatch] = field(repr=False)
    reason: str = ""

    def summary(self) -> str:
        """One line for logs and the CLI."""
        if self.reason:
            return f"sonar loop closure: none ({self.reason})"
        return (
            f"sonar loop closure: {self.n_with_candidates}/{self.n_scans} scans revisit a place, "
            f"{self.n_accepted}/{self.n_tried} registrations accepted"
        )


def loop_candidates(scans: list[Scan], trajectory: Trajectory, config: SonarConfig | None = None) -> list[list[int]]:
    """Earlier scans of the same place, per scan, in the order they are to be tried.

    Parameters
    ----------
    scans : list of Scan
        Time-ordered scans (:func:`~auvnav.sonar.scans.build_scans`).
    trajectory : Trajectory
        Body poses covering the scans (north, east and yaw at each scan's mid-time are used).
    config : SonarConfig, optional
        ``loop_min_gap_s``, ``loop_max_distance_m``, ``loop_max_yaw_deg``, ``loop_tries``.

    Returns
    -------
    list of list of int
        For scan ``k``, the indices (into ``scans``) of at most ``loop_tries`` candidates: the earliest first,
        then the nearest on the trajectory.
    """
    cfg = config or SonarConfig()
    if len(scans) < 2:
        return [[] for _ in scans]
    t = np.array([s.t_mid for s in scans])
    poses = planar_poses(trajectory, t)
    out: list[list[int]] = []
    max_yaw = math.radians(cfg.loop_max_yaw_deg)
    for k in range(len(scans)):
        j = np.flatnonzero(t <= t[k] - cfg.loop_min_gap_s)
        if j.size:
            dist = np.hypot(poses[j, 0] - poses[k, 0], poses[j, 1] - poses[k, 1])
            dyaw = np.abs(wrap_angle(poses[j, 2] - poses[k, 2]))
            ok = (dist <= cfg.loop_max_distance_m) & (dyaw <= max_yaw)
            ok &= np.array([scans[int(i)].same_geometry(scans[k]) for i in j])
            j, dist = j[ok], dist[ok]
        order: list[int] = []
        if j.size:
            order.append(int(j[0]))
            for i in j[np.argsort(dist, kind="stable")]:
                if len(order) >= cfg.loop_tries:
                    break
                if int(i) not in order:
                    order.append(int(i))
        out.append(order)
    return out


def sonar_loop_closures(
    scans: list[Scan],
    trajectory: Trajectory | None,
    spec: SonarSpec | None = None,
    config: SonarConfig | None = None,
    *,
    altitude: AltimeterSamples | None = None,
    altimeter: AltimeterSpec | None = None,
) -> tuple[RelativeMotions, LoopClosureReport]:
    """Body motions between each scan and an earlier scan of the same place (module docstring).

    Parameters
    ----------
    scans : list of Scan
        The odometry's filtered scans (``SonarOdometryReport.scans``).
    trajectory : Trajectory or None
        Poses for the candidate search, the motion compensation and the centre of the search; without one
        nothing is searched (the report says so).
    spec : SonarSpec, optional
        Head mounting.
    config : SonarConfig, optional
        The odometry's settings plus the ``loop_*`` fields; ``loop_closure = false`` turns the search off.
    altitude, altimeter : optional
        As for :func:`~auvnav.sonar.odometry.sonar_relative_motions` (floor projection of the slant ranges).

    Returns
    -------
    motions : RelativeMotions
        ``source="sonar_loop"``: one row per accepted closure, ``t0`` the earlier scan's mid-time, ``t1`` the
        later one's, ``delta`` the body motion ``(dx, dy, dyaw)`` in the level heading frame at ``t0``, ``cov``
        its covariance (the registration's, with the translation's coupling to the rotation, times
        ``loop_cov_scale``); rows sorted by ``t1``.
    report : LoopClosureReport
    """
    cfg = config or SonarConfig()
    empty = RelativeMotions(np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), source=SOURCE)
    why = ""
    if not cfg.loop_closure:
        why = "loop_closure is off"
    elif trajectory is None:
        why = "no trajectory to find revisits with"
    if why:
        return empty, LoopClosureReport(len(scans), 0, 0, 0, [], [], reason=why)
    rcfg = _registration_config(cfg)
    kw_reg = {
        "spec": spec,
        "crop_search": cfg.loop_rotation_method == "search",
        "couple_rotation": True,
    }
    cands = loop_candidates(scans, trajectory, cfg)
    matches: list[ScanMatch] = []
    rejections: list[tuple[int, int, str]] = []
    rows_t0, rows_t1, rows_d, rows_c = [], [], [], []
    for k, order in enumerate(cands):
        for j in order:
            a, b = scans[j], scans[k]
            h = _pair_height(altitude, a, b, spec, altimeter)
            mt = register_scans(a, b, rcfg, trajectory=trajectory, **kw_reg, height=h)
            for _ in range(cfg.loop_iterations):
                if not mt:
                    break
                # the trajectory's drift between the visits (what is being measured) is in the crop and the
                # centre of the search: register again at the estimate (a fixed-point iteration)
                # (about each scan, the trajectory over the loop's pose fit window: the same ping placement)
                t_re = _recentred(trajectory, a, b, mt, spec, window=cfg.loop_pose_fit_window)
                mt = register_scans(a, b, rcfg, trajectory=t_re, **kw_reg, height=h)
            matches.append(mt)
            if not mt:
                rejections.append((a.index, b.index, mt.reason))
                continue
            d_b, c_b = head_to_body(mt.delta_s, mt.cov_s, spec)
            rows_t0.append(mt.t0)
            rows_t1.append(mt.t1)
            rows_d.append(d_b)
            rows_c.append(0.5 * (c_b + c_b.T) * cfg.loop_cov_scale)
            break
    motions = RelativeMotions.from_rows(rows_t0, rows_t1, rows_d, rows_c, SOURCE)
    report = LoopClosureReport(
        n_scans=len(scans),
        n_with_candidates=sum(1 for c in cands if c),
        n_tried=len(matches),
        n_accepted=len(motions),
        rejections=rejections,
        matches=matches,
    )
    return motions, report


def _registration_config(cfg: SonarConfig) -> SonarConfig:
    """The odometry's registration settings with the loop closure's overrides (``loop_*`` fields)."""
    # the loop's ping placement (loop_pose_fit_window), the same in the first registration and the refinements
    update: dict = {"prior_gate_m": cfg.loop_prior_gate_m, "pose_fit_window": cfg.loop_pose_fit_window}
    if cfg.loop_rotation_method == "search":
        # a narrow search about the trajectory's heading: its profile is flat by nature, so no contrast test
        update |= {
            "rotation_method": "search",
            "max_rotation_deg": cfg.loop_max_rotation_deg,
            "rotation_step_deg": cfg.loop_rotation_step_deg,
            "min_rotation_contrast": 0.0,
        }
    return cfg.model_copy(update=update)


def _recentred(
    trajectory: Trajectory,
    a: Scan,
    b: Scan,
    mt: ScanMatch,
    spec: SonarSpec | None,
    *,
    window: float = _LOOP_FIT_WINDOW,
) -> Trajectory:
    """The trajectory about scans ``a`` and ``b`` only, with ``b``'s part moved rigidly (in the horizontal plane)
    so that the relative pose between the two mid-times equals the match's.

    About each scan the trajectory's own samples are kept over the motion compensation's fit window
    (``window`` scan lengths centred on the scan, the loop's ``loop_pose_fit_window``:
    :func:`~auvnav.sonar.scans.fitted_poses`) and 1 s beyond, with its poses at the two ends (interpolated), so
    that each scan's pings are placed exactly as on the trajectory itself: only the pose of ``b``'s part relative
    to ``a``'s changes (a rigid motion, which the per-scan pose polynomial follows).
    """
    t_tr = np.asarray(trajectory.t, dtype=np.float64)

    def span(s: Scan) -> np.ndarray:
        pad = 1.0 + 0.5 * max(float(window) - 1.0, 0.0) * (s.t_end - s.t_start)
        lo, hi = s.t_start - pad, s.t_end + pad
        inner = t_tr[(t_tr > lo) & (t_tr < hi)]
        ends = np.clip([lo, hi], t_tr[0], t_tr[-1])
        return np.unique(np.concatenate([ends, inner]))

    ta, tb = span(a), span(b)
    pa, pb = interp_vectors(t_tr, trajectory.pos_n, ta), interp_vectors(t_tr, trajectory.pos_n, tb)
    ra, rb = interp_rotations(t_tr, trajectory.att, ta), interp_rotations(t_tr, trajectory.att, tb)
    poses = planar_poses(trajectory, np.array([a.t_mid, b.t_mid]))
    T_bs = sensor_pose_b(spec)
    d_body = se2_compose(se2_compose(T_bs, mt.delta_s), se2_inverse(T_bs))
    want_b = se2_compose(poses[0], d_body)
    # world-frame correction C with want_b = C o pose_b
    corr = se2_compose(want_b, se2_inverse(poses[1]))
    c, s_ = np.cos(corr[2]), np.sin(corr[2])
    pb = pb.copy()
    pb[:, :2] = np.column_stack([c * pb[:, 0] - s_ * pb[:, 1], s_ * pb[:, 0] + c * pb[:, 1]]) + corr[:2]
    rb = Rotation.from_euler("Z", corr[2]) * rb
    keep_a = ta < tb[0]
    t = np.concatenate([ta[keep_a], tb])
    att = Rotation.concatenate([ra[np.flatnonzero(keep_a)], rb])
    return Trajectory(t=t, pos_n=np.vstack([pa[keep_a], pb]), att=att, name=f"{trajectory.name} (re-centred)")
