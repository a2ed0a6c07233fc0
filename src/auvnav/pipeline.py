"""Wire a mission bundle through sonar, camera, INS and fusion into a navigation solution (layer L6).

Public API
----------
``run_mission(bundle, config=None, *, sensors=None, smooth=None, progress=None, pool=None, warmup=None) -> RunResult``
    The whole chain in memory: a first aided-INS pass (the prior that motion-compensates the sonar scans), sonar
    and camera relative motions, the fused filter (and RTS smoother), the baselines (INS-only, the paper's
    constant-velocity model, dead reckoning), the sonar map, and the metrics of every estimator against the
    bundle's truth (else its reference).
``write_outputs(result, folder, *, background=None, progress=None, extra=None, pool=None) -> FigureIndex``
    Everything of a run folder except ``report.html`` (written by :mod:`auvnav.report`): ``trajectory.csv``,
    ``trajectory.tum``, ``estimators/*.csv``, ``truth.csv`` + ``truth.tum``, ``metrics.json``, ``nis/<sensor>.csv``,
    the georeferenced files of :func:`auvnav.export.write_geo_outputs` (``georef.json``, ``trajectory.geojson``,
    ``trajectory.kml``, ``tum/*.tum``, ``maps/*.tif`` + ``.png``),
    ``relative_<source>.csv`` (the sonar/camera relative motions fed to the filter), ``sonar_map.png``,
    ``camera_mosaic.png``, ``figures/*.png`` with ``figures/figures.json``, ``run.json`` (``wall_s`` is the measured
    wall time of :func:`run_mission` plus the outputs and figures; ``timings_s`` has each stage from its start to
    its end, and the front ends overlap; ``parallel`` says how they ran; the report is written after it).
``worker_pool(config=None)``
    Context manager: the executor of ``[run]`` (:mod:`auvnav.executor`: ``workers`` spawned processes, a Dask
    scheduler's workers when ``scheduler`` is set, or None for in-process work), shared by
    :func:`run_mission` (``pool=``, the camera chunks and the sonar task) and :func:`write_outputs` (``pool=``,
    the figures).
``start_kernel_warmup(pool, config=None) -> Future | None``
    Compile numba's fusion kernels (and the camera front end's) in workers when no valid on-disk cache exists
    (``run_mission(warmup=...)`` waits for the fusion one before its first filter).
``RunResult``
    Typed result (estimates by name, fusion result, relative motions, reports, map, evaluation, timings, notes).

``progress(stage, fraction)`` is called as the work proceeds (the command line draws a bar per stage).
Stages, in order of completion: ``prior``, ``sonar``, ``camera``, ``loops``, ``fusion``, ``baselines``,
``sonar_map``, ``mosaic`` (placed with the fused/smoothed poses), ``evaluate``. The first three overlap: the
camera odometry runs in chunks of contiguous frame pairs (``[run] camera_chunk_pairs``) in a pool of ``[run]
workers`` spawned processes from the start, the prior runs in a thread meanwhile, and the sonar odometry (which
needs the prior) takes the next free worker; the results do not depend on the number of workers (each chunk
depends on its bounds alone). ``loops`` then registers the loop closures, frames (and, when ``[sonar]
loop_closure`` is on, scans) of a place seen before, found on the prior (:mod:`auvnav.vision.loops`,
:mod:`auvnav.sonar.loops`): they enter the filter as ``camera_loop`` / ``sonar_loop`` relative motions. Progress
may be reported from a thread.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import AuvnavConfig
from .errors import AuvnavError, ConfigError, DataError, EstimationError
from .eval import (
    ESTIMATOR_ORDER,
    ESTIMATORS_DIR,
    METRICS_FILE,
    SENSORS,
    TRAJECTORY_FILE,
    TRUTH_FILE,
    RunEvaluation,
    evaluate,
    format_trajectory_csv,
    format_tum,
    nis_summary,
)
from .executor import WorkerPool, cpu_workers, open_pool
from .export import Georef, geo_columns, write_geo_outputs
from .io import format_table
from .io.atomic import atomic_write_text
from .plot import FigureIndex, MapLayer
from .types import CameraSpec, MissionBundle, RelativeMotions, Trajectory

if TYPE_CHECKING:
    from .plot.run import FigureInputs

__all__ = [
    "STAGES",
    "Progress",
    "RunResult",
    "choose_estimator",
    "run_mission",
    "start_kernel_warmup",
    "worker_pool",
    "write_outputs",
]

Progress = Callable[[str, float], None]
COMPILE_STAGE = "compiling (once)"
"""The progress stage shown while numba compiles the fusion kernels on a fresh install (cached afterwards)."""
STAGES = ("prior", "sonar", "camera", "loops", "fusion", "baselines", "sonar_map", "mosaic", "evaluate")


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything :func:`run_mission` computed.

    Attributes
    ----------
    bundle : MissionBundle
    config : AuvnavConfig
    sensors : tuple of str
        Sensors that actually fed the fused estimate (requested and present).
    smooth : bool
    estimates : dict of str to Trajectory
        ``fused`` (always), ``smoothed``, ``ins_only``, ``constant_velocity``, ``dead_reckoning`` (those run).
    reference : Trajectory or None
        The bundle's truth, else its reference (GPS), else None.
    reference_kind : str or None
        ``"truth"`` or ``"reference"``.
    fusion : FusionResult or None
        The fused filter's full result (NIS, accept/reject counts).
    relative : dict of str to RelativeMotions
        Relative motions by source (``sonar``, ``camera``).
    reports : dict of str to object
        Reports of the relative-motion front ends by source.
    sonar_map : SonarMap or None
        The sonar map stitched with the fused trajectory.
    sonar_track : Trajectory or None
        The trajectory of sonar odometry alone (paper Fig. 9).
    mosaic : Mosaic or None
        The camera mosaic.
    mosaic_kind : str or None
        How its frames were placed: ``"pose"`` (each frame on the floor with the smoothed, else fused, pose, the
        altimeter height and the camera mounting) or ``"chain"`` (the odometry's pair homographies chained).
    mosaic_ne_from_canvas : ndarray, shape (3, 3), or None
        For a ``"pose"`` mosaic, the homography from its canvas pixels to floor (north, east) metres (what
        georeferences it, :func:`auvnav.export.mosaic_grid`).
    evaluation : RunEvaluation or None
        Metrics of every estimate against ``reference``.
    timings : dict of str to float
        Wall-clock seconds per stage, from its start to its end; ``prior``, ``sonar`` and ``camera`` overlap
        when they run in worker processes, so the sum can exceed ``wall_s``.
    notes : tuple of str
        What was skipped and why.
    wall_s : float
        Wall-clock seconds of the whole :func:`run_mission` call.
    selection : dict
        The sensor selection: ``requested``, ``used``, ``absent`` (asked for, no stream), ``unused`` (present,
        not asked for); in run.json as ``sensor_selection``.
    estimator : str
        Which estimator made the fused estimate (backend and mode); in run.json.
    parallel : dict
        How the front ends ran: ``workers`` (1: in this process), ``camera_chunks``, ``camera_chunk_pairs``, and
        ``busy_s``, the seconds of work inside each front end (the sum over its chunks).
    """

    bundle: MissionBundle
    config: AuvnavConfig
    sensors: tuple[str, ...]
    smooth: bool
    estimates: dict[str, Trajectory]
    reference: Trajectory | None = None
    reference_kind: str | None = None
    fusion: Any = None
    relative: dict[str, RelativeMotions] = field(default_factory=dict)
    reports: dict[str, Any] = field(default_factory=dict)
    sonar_map: Any = None
    sonar_track: Trajectory | None = None
    mosaic: Any = None
    mosaic_kind: str | None = None
    mosaic_ne_from_canvas: np.ndarray | None = None
    evaluation: RunEvaluation | None = None
    timings: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    wall_s: float = 0.0
    parallel: dict[str, Any] = field(default_factory=dict)
    selection: dict[str, Any] = field(default_factory=dict)
    estimator: str = ""

    @property
    def main(self) -> Trajectory:
        """The main estimate (the fused filter; written as ``trajectory.csv``)."""
        return self.estimates["fused"]


class _Clock:
    def __init__(self, progress: Progress | None) -> None:
        self.progress = progress
        self.timings: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        self.tick(name, 0.0)
        try:
            yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0
        self.tick(name, 1.0)

    def tick(self, name: str, fraction: float) -> None:
        if self.progress is not None:
            self.progress(name, fraction)


def _renamed(tr: Trajectory, name: str) -> Trajectory:
    return tr if tr.name == name else dataclasses.replace(tr, name=name)


def fusion_verdict(metrics: Any, fres: Any, kind: str) -> str | None:
    """One line when the fused (or smoothed) track is worse than dead reckoning against the reference, with the
    likely cause from the filter's own counts (lock-outs, gate refusals, heading NIS); None when fusion wins.

    ``metrics`` is a sequence of :class:`~auvnav.eval.Metrics` named ``fused``, ``smoothed``, ``dead_reckoning``.
    """
    by = {m.name: m for m in metrics}
    dr = by.get("dead_reckoning")
    worse = [n for n in ("fused", "smoothed") if n in by and dr is not None and by[n].ate_m > dr.ate_m]
    if not worse:
        return None
    causes = []
    lks = list(getattr(fres, "lockouts", ()))
    if lks:
        causes.append(f"{len(lks)} gate lock-out(s), first {lks[0].sensor} at {lks[0].t:.1f} s ({lks[0].action})")
    for s in ("heading", "dvl", "depth", "attitude"):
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
    return (
        f"FUSION LOSES to dead reckoning against the {kind}: ATE {vals}, dead reckoning {dr.ate_m:.3f} m; "
        f"likely cause: {'; '.join(causes)}"
    )


def _lockout_notes(fres: Any) -> list[str]:
    """One note per gate lock-out of a trusted aid (what the filter did about it), at most 10 and a count."""
    lks = list(getattr(fres, "lockouts", ()))
    out = [f"fusion: {lk.sensor} locked out at t = {lk.t:.1f} s: {lk.action.replace('_', ' ')}" for lk in lks[:10]]
    if len(lks) > 10:
        out.append(f"fusion: {len(lks) - 10} more lock-out events (run.json fusion.lockouts)")
    return out


def _select_sensors(
    bundle: MissionBundle, sensors: tuple[str, ...]
) -> tuple[MissionBundle, tuple[str, ...], list[str], dict[str, Any]]:
    """The bundle with only the selected sensor streams, the sensors used, one loud note for each sensor asked for
    but absent or present but not asked for, and the selection for run.json."""
    from .fusion import build_problem
    from .sensors import SENSORS as ALL

    explicit = tuple(sensors) != tuple(ALL)
    prob = build_problem(bundle, sensors=sensors if explicit else None)
    notes = [f"sensor {s}: asked for but the bundle has no {s} stream (not used)" for s in prob.absent]
    notes += [f"sensor {s}: present in the bundle but not in --sensors (not used)" for s in prob.unused]
    selection = {"requested": list(prob.requested), "used": list(prob.sensors)}
    selection.update(absent=list(prob.absent), unused=list(prob.unused))
    return prob.bundle, prob.sensors, notes, selection


def _fusion_sensors(used: tuple[str, ...], *, relative: bool) -> set[str]:
    """The filter's aiding-sensor names for the registry names ``used`` (relative sources only when asked)."""
    from .sensors import REGISTRY

    out = {s for s in used if REGISTRY[s].role == "aiding"}
    if relative:
        out |= {s for s in used if REGISTRY[s].role == "relative"}
        out |= {f"{s}_loop" for s in used if REGISTRY[s].role == "relative"}
    return out


def choose_estimator(used: tuple[str, ...], backend: str, *, root: Any = None) -> tuple[str, str]:
    """The estimator the selected sensors allow: ``(backend name, description)``.

    An IMU with any aiding: the configured backend (``[fusion] backend``), an aided INS. No IMU: DVL dead
    reckoning with propagated covariance when a DVL and a heading (compass, or AHRS yaw) are selected; else the
    relative-motion chain of the sonar or camera odometry. An IMU alone: the attitude-only AHRS (``"ahrs"``).

    Raises
    ------
    DataError
        No combination of the selected sensors makes a trajectory.
    """
    from .sensors import REGISTRY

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
    from .types import AltimeterSamples, AltimeterSpec

    t = np.asarray(bundle.camera.t)
    meta = bundle.meta.model_copy(update={"altimeter": AltimeterSpec()})
    return dataclasses.replace(bundle, meta=meta, altimeter=AltimeterSamples(t, np.ones(t.size)))


def _fuse(
    bundle: MissionBundle,
    fcfg: Any,
    used: tuple[str, ...],
    relative: dict[str, RelativeMotions],
    smooth: bool,
    backend: str | None = None,
) -> Any:
    """The fused estimate through the estimator seam (``backend``, default ``[fusion] backend``)."""
    from .fusion import build_problem, estimate

    problem = build_problem(bundle, fcfg, sensors=used, relative=relative.values(), smooth=smooth, name="fused")
    return estimate(problem, backend)


def run_mission(
    bundle: MissionBundle,
    config: AuvnavConfig | None = None,
    *,
    sensors: tuple[str, ...] | list[str] | None = None,
    smooth: bool | None = None,
    progress: Progress | None = None,
    pool: Any = None,
    warmup: Any = None,
) -> RunResult:
    """Run the whole navigation chain over a mission bundle (module docstring).

    Parameters
    ----------
    bundle : MissionBundle
        The mission: any sensors; :func:`choose_estimator` picks the estimator they allow.
    config : AuvnavConfig, optional
        Every section (defaults when None).
    sensors : sequence of str, optional
        Sensors for the fused estimate among ``imu, dvl, depth, heading, sonar, camera`` (default
        ``config.run.sensors``); requested sensors without data are skipped with a note.
    smooth : bool, optional
        Also run the RTS smoother (default ``config.run.smooth``).
    progress : callable, optional
        ``progress(stage, fraction)``.
    pool : concurrent.futures.Executor, optional
        Worker processes from :func:`worker_pool` (shared with :func:`write_outputs`); without one, a pool of
        ``[run] workers`` is opened for the camera and sonar front ends when there is enough work.
    warmup : Future, optional
        From :func:`start_kernel_warmup`: the first filter waits for it (and then loads numba's cache).

    Returns
    -------
    RunResult

    Raises
    ------
    ConfigError
        Unknown sensor names.
    DataError
        The selected sensors allow no estimator (e.g. a depth sensor alone).
    EstimationError
        The filter cannot run.
    """
    from .fusion import constant_velocity, dead_reckoning, ins_only

    cfg = config or AuvnavConfig()
    req = tuple(dict.fromkeys(sensors if sensors is not None else cfg.run.sensors))
    bad = [s for s in req if s not in SENSORS]
    if bad:
        raise ConfigError(f"--sensors: unknown sensor {bad[0]!r}; expected some of {', '.join(SENSORS)}")
    do_smooth = cfg.run.smooth if smooth is None else bool(smooth)
    whole = bundle
    bundle, used, notes, selection = _select_sensors(whole, req)
    backend, estimator = choose_estimator(used, cfg.fusion.backend, root=whole.root)
    clock = _Clock(progress)
    fcfg = cfg.fusion
    relative: dict[str, RelativeMotions] = {}
    reports: dict[str, Any] = {}

    t_run = time.perf_counter()
    camera_job = None
    scale_free = False
    if "camera" in used and bundle.altimeter is None and backend == "relative_chain":
        bundle, scale_free = _unit_altimeter(bundle), True
        notes.append(
            "camera: no altimeter: the camera motions are scale-free (a unit floor distance); the metrics use a "
            "similarity (sim3) alignment"
        )
        selection["camera_scale"] = "free (unit floor distance)"
    if "camera" in used:
        if bundle.altimeter is None:
            notes.append("camera: not used (no altimeter stream: the floor distance scales the camera motion)")
        else:
            camera_job = _camera_job(bundle, cfg)
    front = _front_ends(bundle, cfg, used, camera_job, clock, pool, warmup)
    parallel = front.parallel
    for src in ("sonar", "camera"):
        if src not in front.outcomes:
            continue
        out = front.outcomes[src]
        if isinstance(out, AuvnavError):
            notes.append(f"{src}: not used ({out})")
            continue
        rel, rep = out
        reports[src] = rep
        if src == "camera" and hasattr(rep, "path_counts"):
            notes.append(f"camera: pairs registered by matcher path {rep.path_counts()}")
        if len(rel):
            relative[src] = rel
        elif src == "sonar":
            notes.append(f"sonar: no scan pair registered ({rep.summary()})")
        else:
            notes.append(f"camera: no image pair registered ({rep.n_pairs} tried)")
    if camera_job is not None or "sonar" in reports:
        with clock.stage("loops"):
            for src, (rel, rep) in _loop_closures(bundle, cfg, used, front, camera_job, reports, notes).items():
                reports[src] = rep
                if src == "camera_loop":
                    notes.append(f"camera loops: {len(rel)} of {rep.n_pairs} kept, by matcher path {rep.path_counts()}")
                if len(rel):
                    relative[src] = rel
    with clock.stage("fusion"):
        _await_warmup(warmup)
        fres = None
        drop: list[str] = []
        # a filter that fails with a relative-motion source is rerun without it (camera first), and the note says so
        for attempt in [[], *[list(relative)[::-1][: k + 1] for k in range(len(relative))]]:
            drop = attempt
            try:
                fres = _fuse(
                    bundle,
                    fcfg,
                    tuple(u for u in used if u not in drop),
                    {k: r for k, r in relative.items() if k not in drop},
                    do_smooth,
                    backend,
                )
                break
            except EstimationError as exc:
                if not relative or len(drop) == len(relative):
                    raise
                failure = str(exc)
        for k in drop:
            notes.append(f"{k}: relative motions dropped, the filter failed with them ({failure})")
            relative.pop(k)
        notes.extend(_lockout_notes(fres))
        used = tuple(u for u in used if u not in drop)
    if backend == "eskf":
        # the filter kernel is compiled now (the smoother's, when not run, compiles on its first smoothed run)
        from .fusion.warmup import mark_fusion_kernels_compiled

        mark_fusion_kernels_compiled()
    estimates: dict[str, Trajectory] = {"fused": _renamed(fres.trajectory, "fused")}
    if do_smooth and fres.smoothed is not None:
        estimates["smoothed"] = _renamed(fres.smoothed, "smoothed")

    if cfg.run.baselines:
        with clock.stage("baselines"):
            for name, fn in (
                ("ins_only", ins_only),
                ("constant_velocity", constant_velocity),
                ("dead_reckoning", dead_reckoning),
            ):
                try:
                    estimates[name] = _renamed(fn(bundle, fcfg), name)
                except (DataError, EstimationError) as exc:
                    notes.append(f"{name}: not run ({exc})")

    sonar_map = sonar_track = None
    if bundle.sonar is not None and len(bundle.sonar) > 0:
        with clock.stage("sonar_map"):
            from .sonar import build_sonar_map, sonar_trajectory

            try:
                sonar_map = build_sonar_map(
                    bundle.sonar, bundle.meta.sonar, estimates["fused"], getattr(cfg, "sonar", None)
                )
            except DataError as exc:
                notes.append(f"sonar map: not built ({exc})")
            if "sonar" in relative:
                sonar_track = _sonar_track(relative["sonar"], estimates["fused"], sonar_trajectory)

    mosaic = mosaic_kind = mosaic_ne = None
    if "camera" in reports:
        with clock.stage("mosaic"):
            from .fusion import interpolate_trajectory
            from .vision.mosaic import odometry_mosaic

            placed_on = estimates.get("smoothed", estimates["fused"])
            try:
                placed = odometry_mosaic(
                    bundle.camera,
                    reports["camera"].H_21,
                    every=_camera_every(bundle, cfg.run.camera_rate_hz),
                    max_frames=cfg.run.mosaic_max_frames,
                    spec=bundle.meta.camera,
                    altimeter=bundle.altimeter,
                    altimeter_mount=bundle.meta.altimeter.mount if bundle.meta.altimeter is not None else None,
                    attitude=bundle.attitude,
                    pose_at=(lambda t: interpolate_trajectory(placed_on, t)) if placed_on.att is not None else None,
                    config=cfg.vision,
                )
                mosaic, mosaic_kind, mosaic_ne = placed.mosaic, placed.kind, placed.ne_from_canvas
            except DataError as exc:
                notes.append(f"camera mosaic: not built ({exc})")

    ref, kind = (bundle.truth, "truth") if bundle.truth is not None else (bundle.reference, "reference")
    evaluation = None
    if ref is not None:
        with clock.stage("evaluate"):
            ms = []
            for name in ESTIMATOR_ORDER:
                if name not in estimates:
                    continue
                try:
                    ms.append(
                        evaluate(
                            estimates[name],
                            ref,
                            align="sim3" if scale_free else cfg.eval.align,
                            rpe_lengths_m=cfg.eval.rpe_lengths_m,
                            max_gap_s=cfg.eval.max_gap_s,
                        )
                    )
                except DataError as exc:
                    notes.append(f"{name}: not evaluated ({exc})")
            nis = nis_summary(fres.nis, fres.nis_dof) if getattr(fres, "nis", None) else {}
            verdict = fusion_verdict(ms, fres, kind)
            if verdict is not None:
                notes.insert(0, verdict)
            evaluation = RunEvaluation(kind, "sim3" if scale_free else cfg.eval.align, tuple(ms), nis) if ms else None
    else:
        notes.append("metrics: the bundle has neither a truth nor a reference trajectory")
        kind = None

    return RunResult(
        bundle=whole,
        config=cfg,
        sensors=used,
        selection=selection,
        estimator=estimator,
        smooth=do_smooth,
        estimates=estimates,
        reference=ref,
        reference_kind=kind,
        fusion=fres,
        relative=relative,
        reports=reports,
        sonar_map=sonar_map,
        sonar_track=sonar_track,
        mosaic=mosaic,
        mosaic_kind=mosaic_kind,
        mosaic_ne_from_canvas=mosaic_ne,
        evaluation=evaluation,
        timings=clock.timings,
        notes=tuple(notes),
        wall_s=time.perf_counter() - t_run,
        parallel=parallel,
    )


def _camera_every(bundle: MissionBundle, rate_hz: float) -> int:
    """Frame step that brings the camera to about ``rate_hz`` frames/s."""
    cam = bundle.camera
    fps = (len(cam) - 1) / cam.duration if cam is not None and cam.duration > 0 else rate_hz
    return max(1, int(round(fps / rate_hz)))


# ------------------------------------------------------------------------------------------- front ends in workers
@dataclass(frozen=True, eq=False)
class _FrontEnds:
    """What :func:`_front_ends` computed: the prior, each front end's ``(motions, report)`` or its error."""

    prior: Trajectory | None
    outcomes: dict[str, Any]
    parallel: dict[str, Any]


def _worker_count(cfg: AuvnavConfig, pool: Any = None) -> int:
    """Tasks that run at once: the pool's, else ``[run] workers`` (0: the CPU cores this process may use)."""
    if pool is not None and getattr(pool, "workers", 0):
        return int(pool.workers)
    return cpu_workers(cfg.run.workers)


def _camera_job(bundle: MissionBundle, cfg: AuvnavConfig) -> dict[str, Any]:
    """The camera front end's inputs (everything pickles; sent once to each worker)."""
    from .vision import camera_pair_frames

    every = _camera_every(bundle, cfg.run.camera_rate_hz)
    return {
        "frames": bundle.camera,
        "spec": bundle.meta.camera or CameraSpec(),
        "altimeter": bundle.altimeter,
        "attitude": bundle.attitude,
        "altimeter_mount": bundle.meta.altimeter.mount if bundle.meta.altimeter is not None else None,
        "config": cfg.vision,
        "every": every,
        "n_pairs": len(camera_pair_frames(len(bundle.camera), every)),
        "chunk": int(cfg.run.camera_chunk_pairs),
    }


def _camera_chunks(job: dict[str, Any]) -> list[tuple[int, int]]:
    """Contiguous ranges ``(a, b)`` of pair indices (``b - a <= chunk``) covering every pair in order (one empty
    range when there is no pair)."""
    n, c = job["n_pairs"], job["chunk"]
    return [(a, min(a + c, n)) for a in range(0, n, c)] or [(0, 0)]


@contextmanager
def worker_pool(config: AuvnavConfig | None = None) -> Iterator[WorkerPool | None]:
    """The executor of ``config``'s ``[run]`` section for :func:`run_mission` and :func:`write_outputs`, or None.

    ``[run] scheduler`` set: a client of that Dask scheduler; else ``[run] workers`` spawned local processes, or
    None (everything then runs in this process, with the same results) for one worker or a main script without
    an ``if __name__ == "__main__":`` guard. See :mod:`auvnav.executor`. Closed on leaving the block; when the
    block raises (Ctrl-C included: local workers ignore SIGINT) the local workers are ended at once.

    Yields
    ------
    auvnav.executor.WorkerPool or None
    """
    cfg = config or AuvnavConfig()
    with open_pool(workers=cfg.run.workers, scheduler=cfg.run.scheduler) as pool:
        yield pool


def _warm_vision_kernels(vcfg: Any) -> float:
    """:func:`auvnav.vision.warmup.warm_vision_kernels` on a 2 s simulated mission (a worker's task)."""
    from .sim import make_sim_config, simulate
    from .vision.warmup import warm_vision_kernels

    t0 = time.perf_counter()
    b = simulate(make_sim_config({"sonar": {"enabled": False}}, duration_s=2.0), seed=0).bundle
    warm_vision_kernels(b, vcfg)
    return time.perf_counter() - t0


def start_kernel_warmup(pool: Any, config: AuvnavConfig | None = None, progress: Progress | None = None) -> Any:
    """Compile the fusion kernels in a worker of ``pool`` when numba has no valid cache of them (else None).

    The camera front end's kernels, when not cached either, are compiled in another worker at the same time.

    Pass the returned future to :func:`run_mission` (``warmup=``): its first filter waits for it and then loads
    the cache. On a fresh install this moves numba's one-off compilation (tens of seconds) off the critical path,
    in parallel with the simulation or the camera odometry.
    """
    if pool is None:
        return None
    cfg = config or AuvnavConfig()
    from .fusion.warmup import fusion_kernels_cached, warm_fusion_kernels
    from .vision.warmup import vision_kernels_cached

    try:
        if not vision_kernels_cached():
            pool.submit(_warm_vision_kernels, cfg.vision)  # its own worker; nothing waits for it
        if fusion_kernels_cached():
            return None
        fut = pool.submit(warm_fusion_kernels, cfg.fusion)
        if progress is not None:
            progress(COMPILE_STAGE, 0.0)
            fut.add_done_callback(lambda _f: progress(COMPILE_STAGE, 1.0))
        return fut
    except RuntimeError:  # a broken or shut-down pool: the run compiles in this process
        return None


def _await_warmup(warmup: Any) -> None:
    if warmup is None:
        return
    try:
        warmup.result()
    except Exception:  # the warm-up is an optimisation: the run compiles itself if it failed
        return


def _camera_chunk(bounds: tuple[int, int], job: dict[str, Any]) -> tuple[Any, float]:
    """Register pairs ``a..b-1``; returns ``((motions, report) or error, seconds)``.

    Each chunk starts without a homography prediction (the previous pair's homography only centres the disparity
    search; see ``pairs`` of :func:`auvnav.vision.camera_relative_motions`), so a chunk's result depends on its
    bounds alone: the same for any number of workers.
    """
    from .vision import camera_relative_motions

    t0 = time.perf_counter()
    try:
        out: Any = camera_relative_motions(
            job["frames"],
            job["spec"],
            altimeter=job["altimeter"],
            attitude=job["attitude"],
            altimeter_mount=job["altimeter_mount"],
            config=job["config"],
            every=job["every"],
            pairs=slice(*bounds),
        )
    except (DataError, EstimationError) as exc:
        out = exc
    return out, time.perf_counter() - t0


def _loop_closures(
    bundle: MissionBundle,
    cfg: AuvnavConfig,
    used: tuple[str, ...],
    front: _FrontEnds,
    camera_job: dict[str, Any] | None,
    reports: dict[str, Any],
    notes: list[str],
) -> dict[str, tuple[RelativeMotions, Any]]:
    """Loop closures of the camera (and of the sonar when configured), found on the prior; by source.

    Registered in this process: there are few of them (at most one per ``loop_spacing_s``), and each keeps a filter
    clone alive. The prior is the front ends' (computed here when the sonar did not need one).
    """
    from .fusion import run_filter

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
        prior = run_filter(bundle, cfg.fusion, sensors=_fusion_sensors(used, relative=False), name="prior").trajectory
    out: dict[str, tuple[RelativeMotions, Any]] = {}
    if want_cam:
        from .vision import camera_loop_pairs, camera_relative_motions
        from .vision.loops import loop_prior_motion

        job = camera_job
        pf = camera_loop_pairs(
            job["frames"].t, prior, job["spec"], altimeter=job["altimeter"], config=vcfg, every=job["every"]
        )
        if len(pf):
            pm = loop_prior_motion(job["frames"].t, prior, pf)  # the matcher's hint and the geometric check
            try:
                out["camera_loop"] = camera_relative_motions(
                    job["frames"],
                    job["spec"],
                    altimeter=job["altimeter"],
                    attitude=job["attitude"],
                    altimeter_mount=job["altimeter_mount"],
                    config=vcfg,
                    pair_frames=pf,
                    source="camera_loop",
                    prior_rotation_rad=pm[:, 2],
                    prior_motion=pm,
                )
            except (DataError, EstimationError) as exc:
                notes.append(f"camera loop closure: not used ({exc})")
    if want_sonar:
        from .sonar.loops import sonar_loop_closures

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


def _sonar_task(
    pings: Any, spec: Any, config: Any, prior: Trajectory | None, altitude: Any = None, altimeter: Any = None
) -> tuple[Any, float]:
    """Sonar odometry of the whole mission; returns ``((motions, report) or error, seconds)``.

    ``altitude``/``altimeter`` (the bundle's altimeter stream and its spec) give the head's height over the floor,
    so slant ranges are projected to the floor (without them the displacements come out about 1 % short).
    """
    from .sonar import sonar_relative_motions

    t0 = time.perf_counter()
    try:
        out: Any = sonar_relative_motions(pings, spec, config, trajectory=prior, altitude=altitude, altimeter=altimeter)
    except (DataError, EstimationError) as exc:
        out = exc
    return out, time.perf_counter() - t0


def _merge_camera(parts: list[Any]) -> Any:
    """Chunk results (in pair order) into one ``(motions, report)``, or the first chunk's error."""
    from .vision import merge_camera_motions

    for p in parts:
        if isinstance(p, AuvnavError):
            return p
    return merge_camera_motions(parts)


def _front_ends(
    bundle: MissionBundle,
    cfg: AuvnavConfig,
    used: tuple[str, ...],
    camera_job: dict[str, Any] | None,
    clock: _Clock,
    pool: Any,
    warmup: Any,
) -> _FrontEnds:
    """The prior (for the sonar's motion compensation), the sonar and the camera odometry, overlapped.

    The camera chunks go to the worker pool (``pool``, else one of ``[run] workers`` opened here) from the start;
    the prior aided-INS pass runs meanwhile in a thread of this process (its first call may compile the fusion
    kernel), and the sonar odometry, which needs the prior, goes to the next free worker as soon as the prior is
    done. Without a pool (one worker, no ``__main__`` guard) or when the pool breaks, the same work runs in this
    process with the same results.
    """
    from contextlib import ExitStack

    from .fusion import run_filter

    do_sonar = "sonar" in used
    chunks = _camera_chunks(camera_job) if camera_job is not None else []
    n_pairs = max(camera_job["n_pairs"], 1) if camera_job is not None else 1
    n_workers = _worker_count(cfg, pool)
    outcomes: dict[str, Any] = {}
    busy: dict[str, float] = {}
    if not do_sonar and not chunks:
        return _FrontEnds(None, outcomes, {"workers": 0})

    def prior_pass() -> Trajectory | None:
        if "imu" not in used:
            return None  # the sonar compensates its own motion
        with clock.stage("prior"):
            _await_warmup(warmup)
            sens = _fusion_sensors(used, relative=False)
            return run_filter(bundle, cfg.fusion, sensors=sens, name="prior").trajectory

    cam_parts: list[Any] = [None] * len(chunks)
    cam_secs = [0.0] * len(chunks)
    prior: Trajectory | None = None
    sonar_out: Any = None
    pooled = False
    with ExitStack() as stack:
        if pool is None and n_workers > 1 and len(chunks) + int(do_sonar) > 1:
            pool = stack.enter_context(worker_pool(cfg))
        if pool is not None:
            pooled = True
            n_workers = _worker_count(cfg, pool)
            prior, sonar_out = _run_pool(
                bundle, cfg, camera_job, chunks, cam_parts, cam_secs, prior_pass if do_sonar else None, pool, clock
            )
            if sonar_out is not None:
                clock.tick("sonar", 1.0)
    # the in-process path, and whatever a broken pool left undone
    if do_sonar and sonar_out is None:
        if prior is None:
            prior = prior_pass()
        t0 = time.perf_counter()
        clock.tick("sonar", 0.0)
        sonar_out = _sonar_task(
            bundle.sonar, bundle.meta.sonar, getattr(cfg, "sonar", None), prior, bundle.altimeter, bundle.meta.altimeter
        )
        clock.timings["sonar"] = time.perf_counter() - t0
        clock.tick("sonar", 1.0)
    if do_sonar:
        outcomes["sonar"], busy["sonar"] = sonar_out
    if chunks:
        t0 = time.perf_counter()
        todo = [k for k, p in enumerate(cam_parts) if p is None]
        if todo and not pooled:
            clock.tick("camera", 0.0)
        for k in todo:
            cam_parts[k], cam_secs[k] = _camera_chunk(chunks[k], camera_job)
            clock.tick("camera", min(chunks[k][1] / n_pairs, 0.999))
        if todo:
            clock.timings["camera"] = clock.timings.get("camera", 0.0) + time.perf_counter() - t0
        outcomes["camera"] = _merge_camera(cam_parts)
        busy["camera"] = float(sum(cam_secs))
        clock.tick("camera", 1.0)
    parallel = {
        "workers": n_workers if pooled else 1,
        "camera_chunks": len(chunks),
        "camera_chunk_pairs": int(cfg.run.camera_chunk_pairs),
        "busy_s": busy,
    }
    return _FrontEnds(prior, outcomes, parallel)


def _run_pool(
    bundle: MissionBundle,
    cfg: AuvnavConfig,
    camera_job: dict[str, Any] | None,
    chunks: list[tuple[int, int]],
    cam_parts: list[Any],
    cam_secs: list[float],
    prior_pass: Callable[[], Trajectory] | None,
    pool: Any,
    clock: _Clock,
) -> tuple[Trajectory | None, Any]:
    """Run the camera chunks and the sonar task in ``pool`` (fills ``cam_parts``); returns ``(prior, sonar)``.

    At most ``[run] workers`` tasks are handed to the pool at a time, so the sonar task, queued when the prior is
    ready, starts on the next free worker instead of after every camera chunk. A broken pool leaves the rest
    undone (None) for the caller to run in this process.
    """
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    n_workers = _worker_count(cfg, pool)
    n_pairs = max(camera_job["n_pairs"], 1) if camera_job is not None else 1
    prior: Trajectory | None = None
    sonar_out: Any = None
    pending = deque(range(len(chunks)))
    done_pairs = 0
    t_start = time.perf_counter()
    t_sonar = t_start
    with ThreadPoolExecutor(1) as thread:
        prior_f = thread.submit(prior_pass) if prior_pass is not None else None
        inflight: dict[Any, int] = {}  # future -> chunk index (-1: the sonar task)
        try:
            sonar_sent = prior_f is None
            if chunks:
                clock.tick("camera", 0.0)
            while pending or inflight or not sonar_sent:
                if not sonar_sent and prior_f.done():
                    prior = prior_f.result()
                    clock.tick("sonar", 0.0)
                    t_sonar = time.perf_counter()
                    sonar_cfg = getattr(cfg, "sonar", None)
                    inflight[
                        pool.submit(
                            _sonar_task,
                            bundle.sonar,
                            bundle.meta.sonar,
                            sonar_cfg,
                            prior,
                            bundle.altimeter,
                            bundle.meta.altimeter,
                        )
                    ] = -1
                    sonar_sent = True
                while pending and len(inflight) < n_workers:
                    k = pending.popleft()
                    inflight[pool.submit(_camera_chunk, chunks[k], camera_job)] = k
                waiting = set(inflight) | ({prior_f} if not sonar_sent else set())
                finished, _ = wait(waiting, return_when=FIRST_COMPLETED)
                for f in finished:
                    if f is prior_f:
                        continue
                    k = inflight.pop(f)
                    if k < 0:
                        sonar_out = f.result()
                        clock.timings["sonar"] = time.perf_counter() - t_sonar
                    else:
                        cam_parts[k], cam_secs[k] = f.result()
                        done_pairs += chunks[k][1] - chunks[k][0]
                        clock.tick("camera", min(done_pairs / n_pairs, 0.999))
                        if not pending and all(p is not None for p in cam_parts):
                            clock.timings["camera"] = time.perf_counter() - t_start
        except BrokenProcessPool:
            for f in inflight:
                f.cancel()  # the caller runs what is left in this process
        if prior is None and prior_f is not None:
            prior = prior_f.result()
    return prior, sonar_out


def _sonar_track(rel: RelativeMotions, fused: Trajectory, sonar_trajectory: Callable[..., Trajectory]) -> Trajectory:
    """Sonar odometry alone, started at the fused pose of its first scan time (paper Fig. 9)."""
    from .fusion import interpolate_trajectory

    start = interpolate_trajectory(fused, [rel.t0[0]])
    yaw0 = float(start.rpy[0, 2]) if start.att is not None else 0.0
    pose = np.array([start.pos_n[0, 0], start.pos_n[0, 1], yaw0])
    return sonar_trajectory(rel, start_pose=pose, depth=float(start.pos_n[0, 2]), name="sonar_odometry")


# ------------------------------------------------------------------------------------------------------ outputs
def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("auvnav", "numpy", "scipy", "opencv-python-headless", "matplotlib", "pydantic"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_outputs(
    result: RunResult,
    folder: str | Path,
    *,
    background: MapLayer | None = None,
    progress: Progress | None = None,
    extra: dict[str, Any] | None = None,
    pool: Any = None,
) -> FigureIndex:
    """Write a run folder's files (all but ``report.html``) into ``folder`` (module docstring).

    Use inside :func:`auvnav.io.atomic.atomic_dir` so a failure leaves nothing half-written.

    Parameters
    ----------
    result : RunResult
    folder : str or Path
        An existing (temporary) folder.
    background : MapLayer, optional
        A map drawn under trajectory figures that have no sonar map (e.g. the simulator's scenario map).
    progress : callable, optional
        ``progress("outputs", fraction)``.
    extra : dict, optional
        More entries for ``run.json`` (e.g. the demo's simulator settings).
    pool : concurrent.futures.Executor, optional
        Worker processes from :func:`worker_pool`: the figures are drawn there in parallel (same files) when the
        run's front ends used it too (its workers are then started; else the figures are drawn here).

    Returns
    -------
    FigureIndex
        The figures written and those left out.
    """
    from .plot.run import draw_run_figures

    folder = Path(folder)
    clock = _Clock(progress)
    t_start = time.perf_counter()

    georef = Georef.from_mission(result.bundle.meta)

    def tables() -> None:
        with clock.stage("outputs"):
            atomic_write_text(
                folder / TRAJECTORY_FILE, format_trajectory_csv(result.main, geo=geo_columns(result.main, georef))
            )
            atomic_write_text(folder / "trajectory.tum", format_tum(result.main))
            for name, tr in result.estimates.items():
                atomic_write_text(folder / ESTIMATORS_DIR / f"{name}.csv", format_trajectory_csv(tr))
            if result.reference is not None:
                atomic_write_text(folder / TRUTH_FILE, format_trajectory_csv(result.reference))
                atomic_write_text(folder / "truth.tum", format_tum(result.reference))
            if result.evaluation is not None:
                atomic_write_text(
                    folder / METRICS_FILE, json.dumps(result.evaluation.to_dict(), indent=2, allow_nan=False) + "\n"
                )
            for src, rel in result.relative.items():
                atomic_write_text(folder / f"relative_{src}.csv", _relative_csv(rel))
            tracks = dict(result.estimates)
            if result.reference is not None:
                tracks[result.reference_kind or "truth"] = result.reference
            write_geo_outputs(
                folder,
                tracks,
                georef,
                sonar_map=result.sonar_map,
                mosaic=result.mosaic,
                mosaic_ne_from_canvas=result.mosaic_ne_from_canvas,
            )
            fres = result.fusion
            for sensor, v in (getattr(fres, "nis", None) or {}).items():
                if len(v):  # each update's NIS and its degrees of freedom (the interactive report's input)
                    dof = np.broadcast_to(np.asarray(fres.nis_dof[sensor], dtype=np.float64), np.shape(v))
                    cols = {"t_s": np.asarray(fres.nis_t[sensor]), "nis": np.asarray(v), "dof": dof}
                    atomic_write_text(folder / "nis" / f"{sensor}.csv", format_table(cols))

    index = FigureIndex()
    if result.parallel.get("workers", 1) <= 1:
        pool = None  # workers that have not started yet would cost more than they save on the figures alone
    if result.config.run.figures:
        # the tables are written here while the pool draws the figures (the two stages overlap)
        with clock.stage("figures"):
            index = draw_run_figures(
                _figure_inputs(result),
                folder,
                background=background,
                pool=pool,
                tick=lambda f: clock.tick("figures", f),
                after=tables if pool is not None else None,
            )
            index.write(folder)
        if "outputs" not in clock.timings:
            tables()
    else:
        tables()
    result.timings.update(clock.timings)
    meta = result.bundle.meta
    fres = result.fusion
    run = {
        "mission": meta.mission.name,
        "description": meta.mission.description,
        "bundle": str(result.bundle.root) if result.bundle.root is not None else None,
        "sensors": list(result.sensors),
        "sensor_selection": dict(result.selection),
        "estimator": result.estimator,
        "smooth": result.smooth,
        "seed": result.config.general.seed,
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "timings_s": dict(result.timings),
        "wall_s": float(result.wall_s + time.perf_counter() - t_start),
        "parallel": dict(result.parallel),
        "versions": _versions(),
        "estimators": list(result.estimates),
        "reference": result.reference_kind,
        "fusion": None
        if fres is None
        else {
            "accepted": dict(fres.accepted),
            "rejected": dict(fres.rejected),
            "reasons": {k: dict(v) for k, v in fres.reasons.items()},
            "diagnostics": {k: dataclasses.asdict(v) for k, v in fres.diagnostics.items()},
            "epochs": int(fres.epochs),
            "lockouts": [lk.to_dict() for lk in getattr(fres, "lockouts", ())],
        },
        "relative": {k: len(v) for k, v in result.relative.items()},
        "notes": list(result.notes),
        "config": result.config.model_dump(mode="json"),
    }
    if extra:
        run.update(extra)
    atomic_write_text(folder / "run.json", json.dumps(run, indent=2, default=_json_default) + "\n")
    return index


def _figure_inputs(result: RunResult) -> FigureInputs:
    """What :func:`auvnav.plot.run.draw_run_figures` needs of a run."""
    from .plot.run import FigureInputs

    return FigureInputs(
        bundle=result.bundle,
        sensors=result.sensors,
        estimates=result.estimates,
        reference=result.reference,
        reference_kind=result.reference_kind,
        camera_report=result.reports.get("camera"),
        sonar_report=result.reports.get("sonar"),
        mosaic=result.mosaic,
        mosaic_kind=result.mosaic_kind,
        sonar_map=result.sonar_map,
        sonar_track=result.sonar_track,
        fusion=result.fusion,
        evaluation=result.evaluation,
        vision=result.config.vision,
        max_gap_s=result.config.eval.max_gap_s,
    )


def _relative_csv(rel: RelativeMotions) -> str:
    from .io import format_table

    cols = {
        "t0_s": rel.t0,
        "t1_s": rel.t1,
        "dx_m": rel.delta[:, 0],
        "dy_m": rel.delta[:, 1],
        "dyaw_rad": rel.delta[:, 2],
        "sigma_dx_m": np.sqrt(rel.cov[:, 0, 0]),
        "sigma_dy_m": np.sqrt(rel.cov[:, 1, 1]),
        "sigma_dyaw_rad": np.sqrt(rel.cov[:, 2, 2]),
    }
    return format_table(cols)
