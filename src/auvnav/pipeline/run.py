"""The orchestrator (part of :mod:`auvnav.pipeline`): :func:`run_mission`, the stages in order over typed results."""

from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import Future
from typing import TYPE_CHECKING

from ..config import AuvnavConfig
from ..eval import primary_estimate
from ..executor import WorkerPool
from ..types import MissionBundle
from . import stages as st
from .frontends import await_warmup, camera_job, run_front_ends
from .result import Clock, Progress, RunResult

if TYPE_CHECKING:
    from ..fusion import InitialState

__all__ = ["run_mission"]


def run_mission(
    bundle: MissionBundle,
    config: AuvnavConfig | None = None,
    *,
    sensors: Sequence[str] | None = None,
    smooth: bool | None = None,
    progress: Progress | None = None,
    pool: WorkerPool | None = None,
    warmup: Future | None = None,
    initial: InitialState | None = None,
) -> RunResult:
    """Run the whole navigation chain over a mission bundle (:mod:`auvnav.pipeline`).

    ``sensors`` (default ``[run] sensors``) and ``smooth`` (the RTS smoother, default ``[run] smooth``) choose the
    estimate; :func:`~auvnav.pipeline.choose_estimator` picks the estimator the present sensors allow, and
    requested sensors without data are skipped with a note. ``progress(stage, fraction)`` sees the stages of
    ``STAGES``. ``pool`` (:func:`~auvnav.pipeline.worker_pool`, shared with ``write_outputs``) runs the front
    ends; without one, a pool of ``[run] workers`` is opened when there is enough work. The first filter waits
    for ``warmup`` (:func:`~auvnav.pipeline.start_kernel_warmup`). ``initial`` starts the fused estimate there
    instead of the backend's default (e.g. a draw around the truth for a Monte-Carlo NEES study).

    Raises
    ------
    ConfigError
        Unknown sensor names.
    DataError
        The selected sensors allow no estimator (e.g. a depth sensor alone).
    EstimationError
        The filter cannot run.
    """
    cfg = config or AuvnavConfig()
    sel = st.select(bundle, cfg, sensors, smooth)
    clock, t_run = Clock(progress), time.perf_counter()
    job = camera_job(sel.bundle, cfg) if sel.camera else None
    front = run_front_ends(sel.bundle, cfg, sel.used, job, clock, pool, warmup)
    motions = st.collect(front)
    if job is not None or "sonar" in motions.reports:
        motions = clock.timed("loops", st.loop_closures, sel, cfg, front, job, motions)
    with clock.stage("fusion"):
        await_warmup(warmup)
        fused = st.fuse(sel, cfg, motions, initial)
    base = clock.timed("baselines", st.baselines, sel.bundle, cfg) if cfg.run.baselines else st.Estimates()
    estimates = {**fused.estimates, **base.estimates}
    # the maps are placed with the run's primary estimate, the track trajectory.csv holds (one rule: RunResult.main)
    primary = estimates[primary_estimate(fused.estimates) or "fused"]
    sonar = st.SonarMapping()
    if sel.bundle.sonar is not None and len(sel.bundle.sonar) > 0:
        sonar = clock.timed("sonar_map", st.sonar_mapping, sel.bundle, cfg, primary, fused.relative)
    mosaic = st.CameraMosaic()
    if "camera" in motions.reports:
        mosaic = clock.timed("mosaic", st.camera_mosaic, sel.bundle, cfg, motions.reports["camera"], primary)
    ref, kind = st.reference(sel.bundle)
    if ref is not None and kind is not None:
        scores = clock.timed(
            "evaluate",
            st.score,
            sel,
            cfg,
            estimates,
            fused.result,
            ref,
            kind,
            heading_reference=fused.heading_reference,
        )
    else:
        scores = st.Scores(notes=("metrics: the bundle has neither a truth nor a reference trajectory",))
    notes = [*sel.notes, *motions.notes, *fused.notes, *base.notes, *sonar.notes, *mosaic.notes, *scores.notes]
    placed = mosaic.placed
    placed_with = {"sonar_map": primary.name} if sonar.sonar_map is not None else {}
    if placed is not None and placed.kind == "pose":  # a chained mosaic is placed by its homographies alone
        placed_with["camera_mosaic"] = primary.name
    return RunResult(
        bundle=sel.whole,
        config=cfg,
        sensors=fused.used,
        selection=sel.selection,
        estimator=sel.estimator,
        smooth=sel.smooth,
        estimates=estimates,
        reference=ref,
        reference_kind=kind,
        fusion=fused.result,
        relative=fused.relative,
        reports=motions.reports,
        sonar_map=sonar.sonar_map,
        sonar_track=sonar.sonar_track,
        mosaic=placed.mosaic if placed is not None else None,
        mosaic_kind=placed.kind if placed is not None else None,
        mosaic_ne_from_canvas=placed.ne_from_canvas if placed is not None else None,
        evaluation=scores.evaluation,
        timings=clock.timings,
        notes=tuple([scores.verdict, *notes] if scores.verdict is not None else notes),
        wall_s=time.perf_counter() - t_run,
        parallel=front.parallel,
        baselines_not_run=dict(base.not_run),
        heading_reference=fused.heading_reference,
        placed_with=placed_with,
    )
