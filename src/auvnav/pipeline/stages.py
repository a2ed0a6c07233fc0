"""The stages of a run (part of :mod:`auvnav.pipeline`): each a function of typed inputs returning a frozen result.

Every result carries the ``notes`` its stage made (what was skipped and why); :func:`auvnav.pipeline.run_mission`
joins them in stage order. The front ends (prior, sonar, camera) run in :mod:`.frontends`.

- :func:`select` -> :class:`Selection`: the sensors asked for and used, the estimator they allow.
- :func:`collect` -> :class:`Motions`: the front ends' relative motions and reports by source.
- :func:`loop_closures` -> :class:`Motions`: plus the camera (and sonar) loop closures found on the prior.
- :func:`fuse` -> :class:`Fused`: the fused (and smoothed) estimate; a relative source the filter fails with is
  dropped.
- :func:`baselines` -> :class:`Estimates`: INS-only, the paper's constant-velocity model, dead reckoning.
- :func:`sonar_mapping` -> :class:`SonarMapping`: the sonar map on the run's primary track (the smoothed, else the
  fused: :func:`auvnav.eval.primary_estimate`), the sonar-odometry track.
- :func:`camera_mosaic` -> :class:`CameraMosaic`: the odometry frames placed on the floor with the primary track's
  poses.
- :func:`score` -> :class:`Scores`: metrics of every estimate against the truth (else the reference).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import AuvnavConfig
from ..errors import AuvnavError, ConfigError, DataError, EstimationError
from ..eval import ESTIMATOR_ORDER, SENSORS, Metrics, RunEvaluation, evaluate, nis_summary
from ..export.tracks import diverged_estimators
from ..text import and_list
from ..types import MissionBundle, RelativeMotions, Trajectory
from .frontends import CameraJob, FrontEnds, camera_every, fusion_sensors

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from ..fusion import FusionResult, InitialState
    from ..sonar import SonarMap
    from ..sonar.odometry import SonarOdometryReport
    from ..vision import CameraMotionReport, VisionConfig
    from ..vision.mosaic import PlacedMosaic
    from .result import FrontEndReport

__all__ = [
    "CameraMosaic",
    "Estimates",
    "Fused",
    "Motions",
    "Scores",
    "Selection",
    "SonarMapping",
    "baselines",
    "camera_loops",
    "camera_mosaic",
    "choose_estimator",
    "collect",
    "fuse",
    "FUSION_LOSES",
    "fusion_verdict",
    "loop_closures",
    "reference",
    "score",
    "select",
    "sonar_mapping",
]


@dataclass(frozen=True, eq=False)
class Selection:
    """What :func:`select` decided.

    Attributes
    ----------
    whole : MissionBundle
        The bundle as given (``RunResult.bundle``).
    bundle : MissionBundle
        Only the selected streams (with a unit altimeter for a scale-free camera chain).
    used : tuple of str
        The sensors selected and present.
    smooth : bool
    backend, estimator : str
        The estimator backend and its description (:func:`choose_estimator`).
    scale_free : bool
        Camera motions in units of the floor distance (no altimeter): the metrics use a sim3 alignment.
    camera : bool
        The camera front end runs (a camera selected, and an altimeter to scale it).
    selection : dict
        ``RunResult.selection`` (run.json ``sensor_selection``).
    notes : tuple of str
    """

    whole: MissionBundle
    bundle: MissionBundle
    used: tuple[str, ...]
    smooth: bool
    backend: str
    estimator: str
    scale_free: bool
    camera: bool
    selection: dict[str, list[str] | str]
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class Motions:
    """Relative motions by source (``sonar``, ``camera``, ``camera_loop``, ``sonar_loop``) and their reports."""

    relative: dict[str, RelativeMotions] = field(default_factory=dict)
    reports: dict[str, FrontEndReport] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    none_from: tuple[str, ...] = ()
    """The notes (also in ``notes``) of the sources that ran and gave no motion, each saying why: what an estimator
    that has nothing to chain names in its error."""


@dataclass(frozen=True, eq=False)
class Fused:
    """What :func:`fuse` made: the estimator's result, ``fused`` (and ``smoothed``), and what fed it.

    ``used`` and ``relative`` are without the relative sources dropped because the filter failed with them.
    """

    result: FusionResult
    estimates: dict[str, Trajectory]
    used: tuple[str, ...]
    relative: dict[str, RelativeMotions]
    notes: tuple[str, ...] = ()
    heading_reference: str = "north"
    """``"start"`` when nothing fixed an absolute heading (:data:`NO_HEADING_NOTE`): the run's frame is then defined
    as the start-heading frame."""


@dataclass(frozen=True, eq=False)
class Estimates:
    """Estimates by name (the baselines that ran), and why each of the others did not (``not_run``: name to
    reason; the notes say it in one line)."""

    estimates: dict[str, Trajectory] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    not_run: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class SonarMapping:
    """The sonar map stitched with the run's primary trajectory, and the trajectory of sonar odometry alone (Fig. 9)."""

    sonar_map: SonarMap | None = None
    sonar_track: Trajectory | None = None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class CameraMosaic:
    """The camera mosaic and how it was placed (None when it could not be built)."""

    placed: PlacedMosaic | None = None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class Scores:
    """The metrics of every estimate against the reference, and the verdict when fusion loses to dead reckoning."""

    evaluation: RunEvaluation | None = None
    verdict: str | None = None
    notes: tuple[str, ...] = ()


def _renamed(tr: Trajectory, name: str) -> Trajectory:
    return tr if tr.name == name else dataclasses.replace(tr, name=name)


# ------------------------------------------------------------------------------------------------ the estimator
def select(bundle: MissionBundle, cfg: AuvnavConfig, sensors: Sequence[str] | None, smooth: bool | None) -> Selection:
    """The bundle with only the selected sensor streams, the sensors used and the estimator they allow.

    One loud note for each sensor asked for but absent or present but not asked for, for an altimeter that nothing
    reads (no camera used: ``selection["idle"]``), and for a camera that cannot be used (no altimeter) or is
    scale-free (no altimeter, chained without an IMU).

    Raises
    ------
    ConfigError
        Unknown sensor names.
    DataError
        The selected sensors allow no estimator.
    """
    from ..fusion import build_problem
    from ..sensors import SENSORS as ALL

    req = tuple(dict.fromkeys(sensors if sensors is not None else cfg.run.sensors))
    bad = [s for s in req if s not in SENSORS]
    if bad:
        raise ConfigError(f"--sensors: unknown sensor {bad[0]!r}; expected some of {', '.join(SENSORS)}")
    do_smooth = cfg.run.smooth if smooth is None else bool(smooth)
    explicit = tuple(req) != tuple(ALL)
    prob = build_problem(bundle, sensors=req if explicit else None)
    notes = [f"sensor {s}: asked for but the bundle has no {s} stream (not used)" for s in prob.absent]
    notes += [f"sensor {s}: present in the bundle but not in --sensors (not used)" for s in prob.unused]
    selection: dict[str, list[str] | str] = {"requested": list(prob.requested), "used": list(prob.sensors)}
    selection.update(absent=list(prob.absent), unused=list(prob.unused))
    chosen, used = prob.bundle, prob.sensors
    try:
        backend, estimator = choose_estimator(used, cfg.fusion.backend, root=bundle.root)
    except DataError as exc:
        if not prob.absent:
            raise
        # the user asked for sensors the bundle lacks (--sensors dvl on a sonar-only log): say that first
        absent = ", ".join(prob.absent)
        raise DataError(f"{exc} (asked for {absent}, which the bundle has no stream of)") from None
    scale_free = False
    if "camera" in used and chosen.altimeter is None and backend == "relative_chain":
        chosen, scale_free = _unit_altimeter(chosen), True
        has_ref = chosen.truth is not None or chosen.reference is not None
        notes.append(
            "camera: no altimeter: the camera motions are scale-free (a unit floor distance)"
            + ("; the metrics use a similarity (sim3) alignment" if has_ref else "")  # else there are none
        )
        selection["camera_scale"] = "free (unit floor distance)"
    if "camera" in used and chosen.altimeter is None:
        notes.append("camera: not used (no altimeter stream: the floor distance scales the camera motion)")
    camera = "camera" in used and chosen.altimeter is not None
    if "altimeter" in used and not camera:
        # the altimeter only scales the camera motions (role "support"): without a camera nothing reads it
        notes.append("sensor altimeter: present but not used (it scales the camera motions, and no camera is used)")
        selection["idle"] = ["altimeter"]
    if camera and chosen.attitude is None:
        notes.append(
            f"camera: no attitude stream selected: the floor geometry takes the vehicle as level (roll/pitch "
            f"one-sigma vision.level_sigma_deg = {cfg.vision.level_sigma_deg:g} deg in the camera covariance)"
        )
    return Selection(bundle, chosen, used, do_smooth, backend, estimator, scale_free, camera, selection, tuple(notes))


FUSION_LOSES = "FUSION LOSES"
"""The prefix of :func:`fusion_verdict`'s warning (``auvnav run`` prints it first, the HTML report on top)."""


def _losers(by: Mapping[str, Metrics]) -> list[str]:
    """The names among ``fused``/``smoothed`` in ``by`` whose ATE is above dead reckoning's."""
    dr = by.get("dead_reckoning")
    return [n for n in ("fused", "smoothed") if n in by and dr is not None and by[n].ate_m > dr.ate_m]


def _ate_list(by: Mapping[str, Metrics]) -> str:
    """``fused 0.141 m, smoothed 0.120 m, dead reckoning 0.279 m`` (the names present)."""
    names = ("fused", "smoothed", "dead_reckoning")
    return ", ".join(f"{n.replace('_', ' ')} {by[n].ate_m:.3f} m" for n in names if n in by)


def fusion_verdict(
    metrics: Sequence[Metrics], fres: FusionResult, kind: str, *, unaligned: Sequence[Metrics] = ()
) -> str | None:
    """One line when the fused (or smoothed) track is worse than dead reckoning against the reference, with the
    likely cause from the filter's own counts (lock-outs, gate refusals, heading NIS); None when fusion wins.

    ``metrics`` is a sequence of :class:`~auvnav.eval.Metrics` named ``fused``, ``smoothed``, ``dead_reckoning``,
    after the run's alignment. ``unaligned`` is the same without alignment (``align="none"``), given only where
    the reference shares the estimate's frame (the simulator's truth). An alignment that rotates removes a
    constant heading error, which is dead reckoning's main one (a compass deviation rotates its whole path), so
    fusion can lose after it and still win in the frame itself. Then the line says that instead (a note, not
    starting with :data:`FUSION_LOSES`); when fusion loses both ways the warning carries the unaligned figures.
    """
    by = {m.name: m for m in metrics}
    dr = by.get("dead_reckoning")
    worse = _losers(by)
    if not worse:
        return None
    un = {m.name: m for m in unaligned}
    align = getattr(dr, "alignment", "the")
    if un and "dead_reckoning" in un and any(n in un for n in worse) and not _losers(un):
        return (
            f"fusion loses to dead reckoning against the {kind} only after the {align} alignment, which removes "
            f"a constant heading error (dead reckoning's main one): aligned, {_ate_list(by)}; unaligned, "
            f"{_ate_list(un)}"
        )
    causes = []
    lks = list(getattr(fres, "lockouts", ()))
    if lks:
        causes.append(f"{len(lks)} gate lock-out(s), first {lks[0].sensor} at {lks[0].t:.1f} s ({lks[0].action})")
    from ..sensors import REGISTRY

    for s in (name for name, kind in REGISTRY.items() if kind.role == "aiding"):
        acc, rej = int(fres.accepted.get(s, 0)), int(fres.rejected.get(s, 0))
        if rej and rej > 0.05 * (acc + rej):
            causes.append(f"{s}: {rej} of {acc + rej} refused by the gate")
    nh = np.asarray(fres.nis.get("heading", ())) if getattr(fres, "nis", None) else np.zeros(0)
    if nh.size and float(np.mean(nh)) > 3.0:
        causes.append(f"heading NIS mean {float(np.mean(nh)):.1f} (declared compass noise too small, or deviation)")
    if not causes:
        causes.append(
            "the aids agree with the filter (few refusals), so the error is one they share: the heading source "
            "(compass deviation) or the DVL mounting/scale"
        )
    vals = ", ".join(f"{n} {by[n].ate_m:.3f} m" for n in ("fused", "smoothed") if n in by)
    also = f"; unaligned too: {_ate_list(un)}" if un and "dead_reckoning" in un else ""
    return (
        f"{FUSION_LOSES} to dead reckoning against the {kind}: ATE {vals}, dead reckoning {dr.ate_m:.3f} m{also}; "
        f"likely cause: {'; '.join(causes)}"
    )


def _lockout_notes(fres: FusionResult) -> list[str]:
    """One note per gate lock-out of a trusted aid (what the filter did about it), at most 10 and a count."""
    lks = list(getattr(fres, "lockouts", ()))
    out = [f"fusion: {lk.sensor} locked out at t = {lk.t:.1f} s: {lk.action.replace('_', ' ')}" for lk in lks[:10]]
    if len(lks) > 10:
        out.append(f"fusion: {len(lks) - 10} more lock-out events (run.json fusion.lockouts)")
    return out


def choose_estimator(used: tuple[str, ...], backend: str, *, root: Path | str | None = None) -> tuple[str, str]:
    """The estimator the selected sensors allow: ``(backend name, description)``.

    An IMU with any aiding: the configured backend (``[fusion] backend``), an aided INS. No IMU: DVL dead
    reckoning with propagated covariance when a DVL and a heading (compass, or AHRS yaw) are selected; else the
    relative-motion chain of the sonar or camera odometry. An IMU alone: the attitude-only AHRS (``"ahrs"``).

    Raises
    ------
    DataError
        No combination of the selected sensors makes a trajectory.
    """
    from ..sensors import REGISTRY

    aiding = [s for s in used if REGISTRY[s].role == "aiding"]
    rel = [s for s in used if REGISTRY[s].role == "relative"]
    if "imu" in used:
        if aiding or rel:
            return backend, f"{backend}: IMU-aided INS ({', '.join(aiding + rel)})"
        return "ahrs", "ahrs: attitude only (IMU alone: gyro levelled by the accelerometer; position not estimated)"
    if "dvl" in used and ("heading" in used or "attitude" in used):
        extra = [s for s in aiding if s not in ("dvl",)]
        return "dead_reckoning", f"dead_reckoning: DVL + {' + '.join(extra)} with propagated covariance (no IMU)"
    if rel:
        return "relative_chain", f"relative_chain: {' / '.join(rel)} odometry chained in SE(2) (no IMU)"
    where = f"{root}: " if root is not None else ""
    raise DataError(
        f"{where}no estimator for the sensors {', '.join(used) or '(none)'}: need an imu, a dvl with heading or "
        "attitude, or sonar/camera odometry"
    )


def _unit_altimeter(bundle: MissionBundle) -> MissionBundle:
    """The bundle with a constant 1 m altimeter at the camera times: camera motions in units of the floor distance
    (scale-free), for a camera-only chain without an altimeter."""
    from ..types import AltimeterSamples, AltimeterSpec

    t = np.asarray(bundle.camera.t)
    meta = bundle.meta.model_copy(update={"altimeter": AltimeterSpec()})
    return dataclasses.replace(bundle, meta=meta, altimeter=AltimeterSamples(t, np.ones(t.size)))


def fuse(sel: Selection, cfg: AuvnavConfig, motions: Motions, initial: InitialState | None = None) -> Fused:
    """The fused estimate through the estimator seam (``sel.backend``), with the RTS smoother when asked, started
    from ``initial`` (default: the backend's own start).

    A filter that fails with a relative-motion source is rerun without it (the last source first), and a note
    says so.

    Raises
    ------
    EstimationError
        The filter fails without any relative source too.
    """
    from ..fusion import build_problem, estimate

    relative = dict(motions.relative)
    notes: list[str] = []
    fres = None
    drop: list[str] = []
    failure = ""
    for attempt in [[], *[list(relative)[::-1][: k + 1] for k in range(len(relative))]]:
        drop = attempt
        used = tuple(u for u in sel.used if u not in drop)
        rel = {k: r for k, r in relative.items() if k not in drop}
        try:
            problem = build_problem(
                sel.bundle,
                cfg.fusion,
                sensors=used,
                relative=rel.values(),
                initial=initial,
                smooth=sel.smooth,
                name="fused",
            )
            fres = estimate(problem, sel.backend)
            break
        except EstimationError as exc:
            if not relative and motions.none_from:  # say why the sources gave nothing, not only that they did
                raise EstimationError(f"{exc}; {'; '.join(motions.none_from)}") from exc
            if not relative or len(drop) == len(relative):
                raise
            failure = str(exc)
    assert fres is not None
    for k in drop:
        notes.append(f"{k}: relative motions dropped, the filter failed with them ({failure})")
        relative.pop(k)
    notes.extend(_lockout_notes(fres))
    rep = getattr(fres, "report", None)  # the graph backend: which accelerometer scale figure it used
    ispec = sel.bundle.meta.imu
    declared = ispec is not None and ispec.accel_scale_ppm is not None
    if getattr(rep, "accel_scale_note", "") and (declared or getattr(rep, "accel_scale_sigma_ppm", None) is not None):
        notes.append(f"graph: {rep.accel_scale_note}")
    note = _no_heading_note(sel, cfg, initial)
    if note:
        notes.append(note)
    heading = "start" if note else "north"
    if sel.backend == "eskf":
        # the filter kernel is compiled now (the smoother's, when not run, compiles on its first smoothed run)
        from ..fusion.warmup import fusion_kernel_path_note, mark_fusion_kernels_compiled

        mark_fusion_kernels_compiled()
        notes.append(fusion_kernel_path_note())  # ahead-of-time build or numba's JIT: one line, never silent
        if declared and ispec.accel_scale_ppm > 0:  # declared, and this estimator does not use it: say so
            notes.append(
                f"imu: accel_scale_ppm {ispec.accel_scale_ppm:g} declared in mission.toml; the ESKF does not model an "
                'accelerometer scale factor (the graph backend, fusion.backend = "graph", does)'
            )
    estimates: dict[str, Trajectory] = {"fused": _renamed(fres.trajectory, "fused")}
    if sel.smooth and fres.smoothed is not None:
        estimates["smoothed"] = _renamed(fres.smoothed, "smoothed")
    return Fused(fres, estimates, tuple(u for u in sel.used if u not in drop), relative, tuple(notes), heading)


NO_HEADING_NOTE = (
    "heading: no compass, AHRS yaw or position fix was fused, so the run's frame is the start-heading frame (yaw 0 "
    "at the start): yaw and north/east are relative to the vehicle's heading at the start, not geographic, and the "
    "yaw and position sigmas are in that frame (run.json heading_reference 'start'; no track is placed on the Earth)"
)


def _no_heading_note(sel: Selection, cfg: AuvnavConfig, initial: InitialState | None) -> str | None:
    """:data:`NO_HEADING_NOTE` when nothing gives the fused track an absolute heading: no start given (``initial``)
    or taken from the truth, and no heading stream, AHRS yaw or position fixes among the fused sensors (a MEMS gyro
    cannot find north; DVL, depth and relative motions do not observe it).

    What is honest then: the run's frame is *defined* as the start-heading frame. The filter starts at yaw 0 with
    ``init_yaw_sigma_deg`` (2 deg), which is right in that frame: the start yaw is 0 there by definition, and the
    small sigma keeps the ESKF's small-angle error linearisation valid (a wide yaw sigma, e.g. 180 deg, would break
    it; the gyro alone cannot shrink it). The yaw sigma column is then the heading's uncertainty relative to the
    start, not to geographic north, so every output says so: run.json ``heading_reference`` ``"start"``, a comment
    line in each estimator's TUM file, and the geodetic outputs refuse to place the track on the Earth (no KML and
    no lat/lon columns; GeoJSON, GeoTIFF and MCAP in the local engineering CRS, saying why), since rotated by the
    unknown start heading it would look right on a map and be wrong (:mod:`auvnav.export.tracks`).
    """
    b = sel.bundle
    if initial is not None or (cfg.fusion.init_from_truth and b.truth is not None and b.truth.att is not None):
        return None
    used = set(sel.used)
    yaw = "attitude" in used and b.attitude is not None and bool(np.isfinite(np.asarray(b.attitude.rpy)[:, 2]).any())
    return None if ({"heading", "position"} & used or yaw) else NO_HEADING_NOTE


# ------------------------------------------------------------------------------------- relative-motion sources
def collect(front: FrontEnds) -> Motions:
    """The front ends' relative motions and reports by source, and a note for each that gave none."""
    relative: dict[str, RelativeMotions] = {}
    reports: dict[str, FrontEndReport] = {}
    notes: list[str] = []
    none_from: list[str] = []
    for src, out in (("sonar", front.sonar), ("camera", front.camera)):
        if out is None:
            continue
        if isinstance(out, AuvnavError):
            notes.append(f"{src}: not used ({out})")
            none_from.append(notes[-1])
            continue
        rel, rep = out
        reports[src] = rep
        if len(rel):
            relative[src] = rel
            # every source says how many of its pairs it kept and why it refused the others
            notes.append(rep.summary() if src == "sonar" else _camera_pairs_note(rep))
        elif src == "sonar":
            notes.append(_no_sonar_pair_note(rep))
            none_from.append(notes[-1])
        else:
            notes.append(f"camera: no image pair registered ({rep.n_pairs} tried)")
            none_from.append(notes[-1])
    return Motions(relative, reports, tuple(notes), tuple(none_from))


def _no_sonar_pair_note(rep: SonarOdometryReport) -> str:
    """Why the sonar gave no motion, short enough for a one-line error: ``sonar: none of 2 scan pairs registered
    (770 pings, 3 scans): <reason> (1 pair, first at 3.4 -> 23.8 s); <reason> (1 pair, ...)``; each reason to its
    first colon (``ambiguous rotation``), counted, with the mid times of the first pair it refused."""
    if rep.n_pairs == 0:
        return (
            f"sonar: no scan pair to register ({rep.n_pings} pings made {rep.n_scans} scan"
            f"{'' if rep.n_scans == 1 else 's'}; a pair needs two scans of the same settings)"
        )
    seen: dict[str, tuple[int, str]] = {}
    for i, j, reason in rep.rejections:
        short = reason.split(":")[0].strip()
        if short not in seen:
            at = (
                f"{rep.scans[i].t_mid:.1f} -> {rep.scans[j].t_mid:.1f} s"
                if max(i, j) < len(rep.scans)
                else f"scans {i} -> {j}"
            )
            seen[short] = (0, at)
        seen[short] = (seen[short][0] + 1, seen[short][1])
    why = "; ".join(f"{k} ({n} pair{'' if n == 1 else 's'}, first at {at})" for k, (n, at) in seen.items())
    return f"sonar: none of {rep.n_pairs} scan pairs registered ({rep.n_pings} pings, {rep.n_scans} scans)" + (
        f": {why}" if why else ""
    )


def _counts(counts: dict[str, int]) -> str:
    """``paper 35, invariant 3`` (a note printed a Python dict, ``{'paper': 35, 'invariant': 3}``)."""
    return ", ".join(f"{k} {v}" for k, v in counts.items()) or "none"


def _camera_pairs_note(rep: CameraMotionReport) -> str:
    """``camera: 38 of 39 pairs registered (by matcher path: paper 35, invariant 3); 1 refused (first: frames at
    12.000-13.000 s, reason)``."""
    line = f"camera: {rep.n_ok} of {rep.n_pairs} pairs registered (by matcher path: {_counts(rep.path_counts())})"
    bad = np.flatnonzero(~np.asarray(rep.ok, dtype=bool))
    if bad.size:
        k = int(bad[0])
        why = rep.reasons[k] if k < len(rep.reasons) and rep.reasons[k] else "no reason given"
        line += f"; {bad.size} refused (first: frames at {float(rep.t0[k]):.3f}-{float(rep.t1[k]):.3f} s, {why})"
    return line


def loop_closures(
    sel: Selection, cfg: AuvnavConfig, front: FrontEnds, job: CameraJob | None, motions: Motions
) -> Motions:
    """``motions`` plus the loop closures of the camera (and of the sonar when configured), found on the prior."""
    from ..vision.loops import loop_spacing_s

    relative, reports, notes = dict(motions.relative), dict(motions.reports), list(motions.notes)
    for src, (rel, rep) in _loops(sel.bundle, cfg, sel.used, front, job, reports, notes).items():
        reports[src] = rep
        if src == "camera_loop":
            by = _counts(rep.path_counts())
            spacing = loop_spacing_s(cfg.vision, cfg.fusion.backend)
            notes.append(
                f"camera loops: {len(rel)} of {rep.n_pairs} kept (at most one per {spacing:g} s), by matcher path: {by}"
            )
        if len(rel):
            relative[src] = rel
    return Motions(relative, reports, tuple(notes), motions.none_from)


def _loops(
    bundle: MissionBundle,
    cfg: AuvnavConfig,
    used: tuple[str, ...],
    front: FrontEnds,
    camera_job: CameraJob | None,
    reports: Mapping[str, FrontEndReport],
    notes: list[str],
) -> dict[str, tuple[RelativeMotions, FrontEndReport]]:
    """Loop closures of the camera (and of the sonar when configured), found on the prior; by source.

    Registered in this process: there are few of them (at most one per ``loop_spacing_s``; unset, the backend's:
    10 s for the ESKF, whose every closure keeps a filter clone alive, 2 s for the graph,
    :func:`auvnav.vision.loops.loop_spacing_s`). The prior is the front ends' (computed here when the sonar did not
    need one).
    """
    from ..fusion import run_filter

    vcfg = cfg.vision
    scfg = getattr(cfg, "sonar", None)
    want_cam = camera_job is not None and vcfg.loop_closure
    want_sonar = "sonar" in reports and scfg is not None and scfg.loop_closure
    if not (want_cam or want_sonar):
        return {}
    prior = front.prior
    if prior is None and "imu" not in used:
        notes.append("loop closures: not searched (no IMU: no prior trajectory to find them on)")
        return {}
    if prior is None:
        prior = run_filter(bundle, cfg.fusion, sensors=fusion_sensors(used, relative=False), name="prior").trajectory
    out: dict[str, tuple[RelativeMotions, FrontEndReport]] = {}
    if want_cam and camera_job is not None:
        from ..vision.loops import loop_spacing_s

        vcfg = vcfg.model_copy(update={"loop_spacing_s": loop_spacing_s(vcfg, cfg.fusion.backend)})
        try:
            _, found = camera_loops(camera_job, prior, vcfg)
        except (DataError, EstimationError) as exc:
            notes.append(f"camera loop closure: not used ({exc})")
        else:
            if found is not None:
                out["camera_loop"] = found
    if want_sonar:
        from ..sonar.loops import sonar_loop_closures

        try:
            out["sonar_loop"] = sonar_loop_closures(
                reports["sonar"].scans,
                prior,
                bundle.meta.sonar,
                scfg,
                altitude=bundle.altimeter,
                altimeter=bundle.meta.altimeter,
            )
        except (DataError, EstimationError) as exc:
            notes.append(f"sonar loop closure: not used ({exc})")
    return out


def camera_loops(
    job: CameraJob, prior: Trajectory, vcfg: VisionConfig
) -> tuple[NDArray[np.int64], tuple[RelativeMotions, FrontEndReport] | None]:
    """The camera's loop pairs found on ``prior`` and their registrations, as the loop stage makes them.

    ``vcfg.loop_spacing_s`` is used as it is (the loop stage resolves an unset one by backend first). Returns the
    pair frames ``(M, 2)`` and ``(motions, report)`` of :func:`auvnav.vision.camera_relative_motions` (source
    ``camera_loop``; ``None`` when no pair was found). Raises what the registration raises (``DataError``,
    ``EstimationError``).
    """
    from ..vision import camera_loop_pairs, camera_relative_motions
    from ..vision.loops import loop_prior_motion

    pf = camera_loop_pairs(job.frames.t, prior, job.spec, altimeter=job.altimeter, config=vcfg, every=job.every)
    if not len(pf):
        return pf, None
    pm = loop_prior_motion(job.frames.t, prior, pf)  # the matcher's hint and the geometric check
    found = camera_relative_motions(
        job.frames,
        job.spec,
        altimeter=job.altimeter,
        attitude=job.attitude,
        altimeter_mount=job.altimeter_mount,
        config=vcfg,
        pair_frames=pf,
        source="camera_loop",
        prior_rotation_rad=pm[:, 2],
        prior_motion=pm,
        attitude_sigma_rad=job.attitude_sigma_rad,
        altitude_sigma_m=job.altitude_sigma_m,
    )
    return pf, found


# ------------------------------------------------------------------------------------------ after the fusion
def baselines(bundle: MissionBundle, cfg: AuvnavConfig) -> Estimates:
    """The baselines: free INS, the paper's constant-velocity model, dead reckoning (each that can run).

    Those that cannot run (a sonar-only or camera-only bundle has none of them) are named in one note,
    :func:`baselines_not_run_note`, and kept by name with their reasons in ``not_run`` (run.json's
    ``baselines_not_run``).
    """
    from ..fusion import constant_velocity, dead_reckoning, ins_only

    estimates: dict[str, Trajectory] = {}
    not_run: dict[str, str] = {}
    for name, fn in (
        ("ins_only", ins_only),
        ("constant_velocity", constant_velocity),
        ("dead_reckoning", dead_reckoning),
    ):
        try:
            estimates[name] = _renamed(fn(bundle, cfg.fusion), name)
        except (DataError, EstimationError) as exc:
            not_run[name] = _baseline_reason(str(exc))
    note = baselines_not_run_note(not_run)
    return Estimates(estimates, (note,) if note else (), not_run)


_BASELINE_LABELS = ("ins_only: ", "ins_only ", "dead reckoning: ", "dead reckoning ", "constant velocity: ")


def _baseline_reason(message: str) -> str:
    """A baseline's error without the estimator's own label (``dead reckoning needs a DVL stream ...`` -> ``needs a
    DVL stream ...``): the constant-velocity model raises dead reckoning's DVL error, and one reason is shared."""
    for label in _BASELINE_LABELS:
        if message.startswith(label):
            return message[len(label) :]
    return message


def _not_run_clause(names: Sequence[str], why: str) -> str:
    """``ins_only, as the bundle has no IMU stream ...``, ``constant_velocity and dead_reckoning, as each needs a
    DVL stream ...``; a reason that reads as no clause follows a colon (``a: x``)."""
    who = and_list(names)
    if why.startswith("needs "):
        return f"{who}, as {'it' if len(names) == 1 else 'each'} {why}"
    if why.startswith("the "):
        return f"{who}, as {why}"
    return f"{who}: {why}"


def baselines_not_run_note(not_run: Mapping[str, str]) -> str | None:
    """One sentence for the baselines that did not run, grouped by reason in their order:
    ``baselines not run: ins_only, as the bundle has no IMU stream (at least 2 samples are needed);
    constant_velocity and dead_reckoning, as each needs a DVL stream with at least 2 samples``; None when every
    baseline ran. (The reasons are the estimators' own errors without their labels; the note read
    ``ins_only (the bundle has no IMU stream (at least 2 samples are needed))``, parentheses in parentheses.)"""
    if not not_run:
        return None
    by_reason: dict[str, list[str]] = {}
    for name, reason in not_run.items():
        by_reason.setdefault(reason, []).append(name)
    return "baselines not run: " + "; ".join(_not_run_clause(names, why) for why, names in by_reason.items())


def sonar_mapping(
    bundle: MissionBundle, cfg: AuvnavConfig, placed_on: Trajectory, relative: Mapping[str, RelativeMotions]
) -> SonarMapping:
    """The sonar map stitched with ``placed_on`` (the run's primary estimate: the smoothed track when the run
    smoothed, else the fused, :func:`auvnav.eval.primary_estimate`); the sonar-odometry track, started at its pose,
    when there are sonar motions."""
    from ..sonar import build_sonar_map, sonar_trajectory

    sonar_map = sonar_track = None
    notes: list[str] = []
    assert bundle.sonar is not None
    try:
        sonar_map = build_sonar_map(bundle.sonar, bundle.meta.sonar, placed_on, getattr(cfg, "sonar", None))
    except DataError as exc:
        notes.append(f"sonar map: not built ({exc})")
    if "sonar" in relative:
        sonar_track = _sonar_track(relative["sonar"], placed_on, sonar_trajectory)
    return SonarMapping(sonar_map, sonar_track, tuple(notes))


def _sonar_track(rel: RelativeMotions, start_on: Trajectory, sonar_trajectory: Callable[..., Trajectory]) -> Trajectory:
    """Sonar odometry alone, started at ``start_on``'s pose of its first scan time (paper Fig. 9)."""
    from ..fusion import interpolate_trajectory

    start = interpolate_trajectory(start_on, [rel.t0[0]])
    yaw0 = float(start.rpy[0, 2]) if start.att is not None else 0.0
    pose = np.array([start.pos_n[0, 0], start.pos_n[0, 1], yaw0])
    return sonar_trajectory(rel, start_pose=pose, depth=float(start.pos_n[0, 2]), name="sonar_odometry")


def camera_mosaic(
    bundle: MissionBundle, cfg: AuvnavConfig, rep: CameraMotionReport, placed_on: Trajectory
) -> CameraMosaic:
    """The camera mosaic (:func:`auvnav.vision.mosaic.odometry_mosaic`), frames placed with ``placed_on``'s poses
    (the run's primary estimate, as the sonar map's)."""
    from ..fusion import interpolate_trajectory
    from ..vision.mosaic import odometry_mosaic

    assert bundle.camera is not None
    try:
        placed = odometry_mosaic(
            bundle.camera,
            rep.H_21,
            every=camera_every(bundle, cfg.run.camera_rate_hz),
            max_frames=cfg.run.mosaic_max_frames,
            spec=bundle.meta.camera,
            altimeter=bundle.altimeter,
            altimeter_mount=bundle.meta.altimeter.mount if bundle.meta.altimeter is not None else None,
            attitude=bundle.attitude,
            pose_at=(lambda t: interpolate_trajectory(placed_on, t)) if placed_on.att is not None else None,
            config=cfg.vision,
        )
    except DataError as exc:
        return CameraMosaic(None, (f"camera mosaic: not built ({exc})",))
    return CameraMosaic(placed)


def reference(bundle: MissionBundle) -> tuple[Trajectory | None, str | None]:
    """The bundle's truth, else its reference (GPS), and which (``"truth"``, ``"reference"``; None without)."""
    if bundle.truth is not None:
        return bundle.truth, "truth"
    return (bundle.reference, "reference") if bundle.reference is not None else (None, None)


def score(
    sel: Selection,
    cfg: AuvnavConfig,
    estimates: Mapping[str, Trajectory],
    fres: FusionResult,
    ref: Trajectory,
    kind: str,
    *,
    heading_reference: str = "north",
) -> Scores:
    """Metrics of every estimate against ``ref`` (of ``kind``), and :func:`fusion_verdict`.

    When fusion loses after the run's alignment and the reference shares the estimate's frame (``kind ==
    "truth"``: the simulator's truth, in the run's ``n`` frame by construction; not in a start-heading frame,
    ``heading_reference == "start"``), the verdict also compares fused, smoothed and dead reckoning unaligned.
    A real reference (GPS) is left to the aligned comparison: its frame is the importer's, not known equal here.
    """
    notes: list[str] = []
    ms = []
    align = "sim3" if sel.scale_free else cfg.eval.align
    for name in ESTIMATOR_ORDER:
        if name not in estimates:
            continue
        try:
            ms.append(
                evaluate(
                    estimates[name],
                    ref,
                    align=align,
                    rpe_lengths_m=cfg.eval.rpe_lengths_m,
                    max_gap_s=cfg.eval.max_gap_s,
                )
            )
        except DataError as exc:
            notes.append(f"{name}: not evaluated ({exc})")
    nis = nis_summary(fres.nis, fres.nis_dof) if getattr(fres, "nis", None) else {}
    unaligned: list[Metrics] = []
    same_frame = kind == "truth" and heading_reference != "start" and not sel.scale_free
    if same_frame and align != "none" and _losers({m.name: m for m in ms}):
        for name in ("fused", "smoothed", "dead_reckoning"):
            if name in estimates:
                try:
                    unaligned.append(evaluate(estimates[name], ref, align="none", max_gap_s=cfg.eval.max_gap_s))
                except DataError:
                    pass  # the aligned pass said why in its note
    verdict = fusion_verdict(ms, fres, kind, unaligned=unaligned)
    # the map exports' rule, in the metrics too, on each estimate as its alignment puts it (what its metrics measure)
    diverged = diverged_estimators(
        {**estimates, kind: ref}, aligned={m.name: m.transform for m in ms}, scale_free=sel.scale_free
    )
    evaluation = RunEvaluation(kind, align, tuple(ms), nis, diverged=diverged) if ms else None
    return Scores(evaluation, verdict, tuple(notes))
