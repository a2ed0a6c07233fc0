"""Where the front ends run (part of :mod:`auvnav.pipeline`): the worker pool, the camera chunks, the sonar task, the
numba warm-up tasks.

``run_front_ends`` overlaps the three stages before the fusion: the camera odometry in chunks of ``[run]
camera_chunk_pairs`` contiguous frame pairs (a :class:`CameraJob`, sent to each worker) from the start, the prior
aided-INS pass in a thread of this process meanwhile, and the sonar odometry (which needs the prior) on the next
free worker. Each chunk depends on its bounds alone, so the results do not depend on the executor or the number
of workers; without a pool (one worker, no ``__main__`` guard) or when the pool breaks, the same tasks run in this
process. :func:`worker_pool` opens the ``[run]`` executor (:mod:`auvnav.executor`), :func:`start_kernel_warmup`
hands the warm-ups of :mod:`auvnav.fusion.warmup`, :mod:`auvnav.vision.warmup` and :mod:`auvnav.sonar.warmup` to
it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

from ..config import AuvnavConfig
from ..errors import AuvnavError, DataError, EstimationError
from ..executor import WorkerPool, cpu_workers, open_pool
from ..types import (
    AltimeterSamples,
    AltimeterSpec,
    AttitudeSamples,
    CameraFrames,
    CameraSpec,
    MissionBundle,
    Mount,
    RelativeMotions,
    SonarPings,
    SonarSpec,
    Trajectory,
)
from .result import COMPILE_STAGE, Clock, Progress

if TYPE_CHECKING:
    from ..sonar import SonarConfig, SonarOdometryReport
    from ..vision import CameraMotionReport, VisionConfig

    CameraOutcome: TypeAlias = tuple[RelativeMotions, CameraMotionReport] | AuvnavError
    SonarOutcome: TypeAlias = tuple[RelativeMotions, SonarOdometryReport] | AuvnavError

__all__ = [
    "CameraJob",
    "FrontEnds",
    "await_warmup",
    "camera_chunks",
    "camera_every",
    "camera_job",
    "fusion_sensors",
    "run_front_ends",
    "sonar_has_prior",
    "start_kernel_warmup",
    "worker_count",
    "worker_pool",
]


@dataclass(frozen=True, eq=False)
class CameraJob:
    """The camera front end's inputs (everything pickles; sent once to each worker).

    Attributes
    ----------
    frames : CameraFrames
    spec : CameraSpec
    altimeter : AltimeterSamples
    attitude : AttitudeSamples or None
    altimeter_mount : Mount or None
    config : VisionConfig
    every : int
        Frame step (:func:`camera_every`).
    n_pairs : int
        Frame pairs to register.
    chunk : int
        Pairs per chunk (``[run] camera_chunk_pairs``).
    attitude_sigma_rad, altitude_sigma_m : float or None
        The AHRS roll/pitch and altimeter one-sigma the bundle declares (None: the ``[vision]`` defaults), for the
        camera rows' covariance.
    """

    frames: CameraFrames
    spec: CameraSpec
    altimeter: AltimeterSamples
    attitude: AttitudeSamples | None
    altimeter_mount: Mount | None
    config: VisionConfig
    every: int
    n_pairs: int
    chunk: int
    attitude_sigma_rad: float | None = None
    altitude_sigma_m: float | None = None


@dataclass(frozen=True, eq=False)
class FrontEnds:
    """What :func:`run_front_ends` computed.

    Attributes
    ----------
    prior : Trajectory or None
        The prior aided-INS pass (None without an IMU, or when no front end needed it).
    sonar, camera : ``(motions, report)``, AuvnavError or None
        Each front end's result, or the error that stopped it; None when it did not run.
    parallel : dict
        How they ran (``RunResult.parallel``).
    """

    prior: Trajectory | None
    sonar: SonarOutcome | None
    camera: CameraOutcome | None
    parallel: dict[str, int | dict[str, float]]


def camera_every(bundle: MissionBundle, rate_hz: float) -> int:
    """Frame step that brings the camera to about ``rate_hz`` frames/s."""
    cam = bundle.camera
    fps = (len(cam) - 1) / cam.duration if cam is not None and cam.duration > 0 else rate_hz
    return max(1, int(round(fps / rate_hz)))


def camera_job(bundle: MissionBundle, cfg: AuvnavConfig) -> CameraJob:
    """The camera front end's inputs for ``bundle`` (which has a camera and an altimeter)."""
    from ..vision import camera_pair_frames

    assert bundle.camera is not None and bundle.altimeter is not None
    every = camera_every(bundle, cfg.run.camera_rate_hz)
    return CameraJob(
        frames=bundle.camera,
        spec=bundle.meta.camera or CameraSpec(),
        altimeter=bundle.altimeter,
        attitude=bundle.attitude,
        altimeter_mount=bundle.meta.altimeter.mount if bundle.meta.altimeter is not None else None,
        config=cfg.vision,
        every=every,
        n_pairs=len(camera_pair_frames(len(bundle.camera), every)),
        chunk=int(cfg.run.camera_chunk_pairs),
        attitude_sigma_rad=(
            math.radians(bundle.meta.attitude.sigma_deg)
            if bundle.attitude is not None and bundle.meta.attitude is not None
            else None
        ),
        altitude_sigma_m=bundle.meta.altimeter.sigma_m if bundle.meta.altimeter is not None else None,
    )


def camera_chunks(n_pairs: int, chunk: int) -> list[tuple[int, int]]:
    """Contiguous ranges ``(a, b)`` of pair indices (``b - a <= chunk``) covering every pair in order (one empty
    range when there is no pair)."""
    return [(a, min(a + chunk, n_pairs)) for a in range(0, n_pairs, chunk)] or [(0, 0)]


def fusion_sensors(used: tuple[str, ...], *, relative: bool) -> set[str]:
    """The filter's aiding-sensor names for the registry names ``used`` (relative sources only when asked)."""
    from ..sensors import REGISTRY

    out = {s for s in used if REGISTRY[s].role == "aiding"}
    if relative:
        out |= {s for s in used if REGISTRY[s].role == "relative"}
        out |= {f"{s}_loop" for s in used if REGISTRY[s].role == "relative"}
    return out


def worker_count(cfg: AuvnavConfig, pool: WorkerPool | None = None) -> int:
    """Tasks that run at once: the pool's, else ``[run] workers`` (0: the CPU cores this process may use)."""
    if pool is not None and getattr(pool, "workers", 0):
        return int(pool.workers)
    return cpu_workers(cfg.run.workers)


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


def _warm_vision_kernels(vcfg: VisionConfig) -> float:
    """:func:`auvnav.vision.warmup.warm_vision_kernels` on tiny inputs (a worker's task; no mission simulated)."""
    from ..vision.warmup import warm_vision_kernels

    return warm_vision_kernels(None, vcfg)


def start_kernel_warmup(
    pool: WorkerPool | None,
    config: AuvnavConfig | None = None,
    progress: Progress | None = None,
    *,
    camera: bool = True,
    sonar: bool = True,
    sonar_trajectory: bool | None = None,
) -> Future | None:
    """Compile the fusion kernels in a worker of ``pool`` when numba has no valid cache of them (else None).

    With more than one local worker, the kernel's independent parts are compiled in a second worker at the same
    time (:func:`auvnav.fusion.warmup.warm_fusion_parts`; numba's on-disk cache hands them to the first). The
    camera front end's kernels and then the sonar's (:func:`auvnav.sonar.warmup.warm_sonar_kernels`), when not
    cached either, are compiled next in a worker.

    Pass the returned future to :func:`run_mission` (``warmup=``): its first filter waits for it and then loads
    the cache. On a fresh install this moves numba's one-off compilation (tens of seconds) off the critical path,
    in parallel with the simulation or the camera odometry. ``camera`` / ``sonar`` False (a bundle without that
    stream) skip that front end's warm-up: on two cores it would only take CPU from the fusion compile.
    ``sonar_trajectory`` says whether the run's sonar task will have an outside trajectory prior (an IMU used:
    :func:`sonar_has_prior`), so that only that path's kernels are compiled (float32 returns with a prior,
    float64 without); None (not known yet) compiles both.
    """
    if pool is None:
        return None
    cfg = config or AuvnavConfig()
    from ..fusion.warmup import fusion_kernels_cached, warm_fusion_kernels, warm_fusion_parts
    from ..sonar.warmup import sonar_kernels_cached, warm_sonar_kernels
    from ..vision.warmup import vision_kernels_cached

    try:
        fut = None
        if not fusion_kernels_cached():
            # the kernel's independent parts in a second worker at the same time (numba's on-disk cache carries
            # them over to the first: see auvnav.fusion.warmup; a Dask cluster's workers may not share a disk);
            # the camera's warm-up follows them there
            if pool.kind == "local" and pool.workers > 1:
                # (the smoother's clone-aware passes only for a bundle with relative motions to smooth)
                pool.submit(warm_fusion_parts, camera or sonar)
            fut = pool.submit(warm_fusion_kernels, cfg.fusion)
            if progress is not None:
                progress(COMPILE_STAGE, 0.0)
                fut.add_done_callback(lambda _f: progress(COMPILE_STAGE, 1.0))
        if camera and not vision_kernels_cached():
            pool.submit(_warm_vision_kernels, cfg.vision)  # nothing waits for it
        if sonar and not sonar_kernels_cached(sonar_trajectory):
            # after the camera's: the sonar task starts only when the prior is done (after the fusion warm-up) and
            # is queued behind the first camera chunks, which need the camera kernels first
            pool.submit(warm_sonar_kernels, getattr(cfg, "sonar", None), sonar_trajectory)
        return fut
    except RuntimeError:  # a broken or shut-down pool: the run compiles in this process
        return None


def sonar_has_prior(
    bundle: MissionBundle, config: AuvnavConfig | None = None, sensors: Sequence[str] | None = None
) -> bool:
    """Whether a run of ``bundle`` hands its sonar task the prior pass's trajectory (before anything runs).

    The prior aided-INS pass runs only with an IMU among the sensors used (``sensors``, else ``[run] sensors``,
    as :func:`auvnav.pipeline.stages.select` chooses them); without one the sonar compensates its own motion.
    For :func:`start_kernel_warmup`'s ``sonar_trajectory``.
    """
    from ..fusion import present_sensors

    cfg = config or AuvnavConfig()
    req = sensors if sensors is not None else cfg.run.sensors
    return "imu" in req and "imu" in present_sensors(bundle)


def await_warmup(warmup: Future | None) -> None:
    """Wait for :func:`start_kernel_warmup`'s future (its failure is ignored: the run then compiles itself)."""
    if warmup is None:
        return
    try:
        warmup.result()
    except Exception:  # the warm-up is an optimisation: the run compiles itself if it failed
        return


def _camera_chunk(bounds: tuple[int, int], job: CameraJob) -> tuple[CameraOutcome, float]:
    """Register pairs ``a..b-1``; returns ``((motions, report) or error, seconds)``.

    Each chunk starts without a homography prediction (the previous pair's homography only centres the disparity
    search; see ``pairs`` of :func:`auvnav.vision.camera_relative_motions`), so a chunk's result depends on its
    bounds alone: the same for any number of workers.
    """
    from ..vision import camera_relative_motions

    t0 = time.perf_counter()
    try:
        out: CameraOutcome = camera_relative_motions(
            job.frames,
            job.spec,
            altimeter=job.altimeter,
            attitude=job.attitude,
            altimeter_mount=job.altimeter_mount,
            config=job.config,
            every=job.every,
            pairs=slice(*bounds),
            attitude_sigma_rad=job.attitude_sigma_rad,
            altitude_sigma_m=job.altitude_sigma_m,
        )
    except (DataError, EstimationError) as exc:
        out = exc
    return out, time.perf_counter() - t0


def _sonar_task(
    pings: SonarPings,
    spec: SonarSpec | None,
    config: SonarConfig | None,
    prior: Trajectory | None,
    altitude: AltimeterSamples | None = None,
    altimeter: AltimeterSpec | None = None,
) -> tuple[SonarOutcome, float]:
    """Sonar odometry of the whole mission; returns ``((motions, report) or error, seconds)``.

    ``altitude``/``altimeter`` (the bundle's altimeter stream and its spec) give the head's height over the floor,
    so slant ranges are projected to the floor (without them the displacements come out about 1 % short).
    """
    from ..sonar import sonar_relative_motions

    t0 = time.perf_counter()
    try:
        out: SonarOutcome = sonar_relative_motions(
            pings, spec, config, trajectory=prior, altitude=altitude, altimeter=altimeter
        )
    except (DataError, EstimationError) as exc:
        out = exc
    return out, time.perf_counter() - t0


def _merge_camera(parts: list[CameraOutcome | None]) -> CameraOutcome:
    """Chunk results (in pair order) into one ``(motions, report)``, or the first chunk's error."""
    from ..vision import merge_camera_motions

    done: list[tuple[RelativeMotions, CameraMotionReport]] = []
    for p in parts:
        if isinstance(p, AuvnavError):
            return p
        assert p is not None  # every chunk ran
        done.append(p)
    return merge_camera_motions(done)


def run_front_ends(
    bundle: MissionBundle,
    cfg: AuvnavConfig,
    used: tuple[str, ...],
    camera_job: CameraJob | None,
    clock: Clock,
    pool: WorkerPool | None,
    warmup: Future | None,
) -> FrontEnds:
    """The prior (for the sonar's motion compensation), the sonar and the camera odometry, overlapped.

    The camera chunks go to the worker pool (``pool``, else one of ``[run] workers`` opened here) from the start;
    the prior aided-INS pass runs meanwhile in a thread of this process (its first call may compile the fusion
    kernel), and the sonar odometry, which needs the prior, goes to the next free worker as soon as the prior is
    done. Without a pool (one worker, no ``__main__`` guard) or when the pool breaks, the same work runs in this
    process with the same results.
    """
    from contextlib import ExitStack

    from ..fusion import run_filter

    do_sonar = "sonar" in used
    chunks = camera_chunks(camera_job.n_pairs, camera_job.chunk) if camera_job is not None else []
    n_pairs = max(camera_job.n_pairs, 1) if camera_job is not None else 1
    n_workers = worker_count(cfg, pool)
    busy: dict[str, float] = {}
    if not do_sonar and not chunks:
        return FrontEnds(None, None, None, {"workers": 0})

    def prior_pass() -> Trajectory | None:
        if "imu" not in used:
            return None  # the sonar compensates its own motion
        with clock.stage("prior"):
            await_warmup(warmup)
            sens = fusion_sensors(used, relative=False)
            return run_filter(bundle, cfg.fusion, sensors=sens, name="prior").trajectory

    cam_parts: list[CameraOutcome | None] = [None] * len(chunks)
    cam_secs = [0.0] * len(chunks)
    prior: Trajectory | None = None
    sonar_out: tuple[SonarOutcome, float] | None = None
    pooled = False
    with ExitStack() as stack:
        if pool is None and n_workers > 1 and len(chunks) + int(do_sonar) > 1:
            pool = stack.enter_context(worker_pool(cfg))
        if pool is not None:
            pooled = True
            n_workers = worker_count(cfg, pool)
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
    sonar: SonarOutcome | None = None
    if do_sonar and sonar_out is not None:
        sonar, busy["sonar"] = sonar_out
    camera: CameraOutcome | None = None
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
        camera = _merge_camera(cam_parts)
        busy["camera"] = float(sum(cam_secs))
        clock.tick("camera", 1.0)
    parallel = {
        "workers": n_workers if pooled else 1,
        "camera_chunks": len(chunks),
        "camera_chunk_pairs": int(cfg.run.camera_chunk_pairs),
        "busy_s": busy,
    }
    return FrontEnds(prior, sonar, camera, parallel)


def _run_pool(
    bundle: MissionBundle,
    cfg: AuvnavConfig,
    camera_job: CameraJob | None,
    chunks: list[tuple[int, int]],
    cam_parts: list[CameraOutcome | None],
    cam_secs: list[float],
    prior_pass: Callable[[], Trajectory | None] | None,
    pool: WorkerPool,
    clock: Clock,
) -> tuple[Trajectory | None, tuple[SonarOutcome, float] | None]:
    """Run the camera chunks and the sonar task in ``pool`` (fills ``cam_parts``); returns ``(prior, sonar)``.

    At most ``[run] workers`` tasks are handed to the pool at a time, so the sonar task, queued when the prior is
    ready, starts on the next free worker instead of after every camera chunk. A broken pool leaves the rest
    undone (None) for the caller to run in this process.
    """
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    n_workers = worker_count(cfg, pool)
    n_pairs = max(camera_job.n_pairs, 1) if camera_job is not None else 1
    prior: Trajectory | None = None
    sonar_out: tuple[SonarOutcome, float] | None = None
    pending = deque(range(len(chunks)))
    done_pairs = 0
    t_start = time.perf_counter()
    t_sonar = t_start
    with ThreadPoolExecutor(1) as thread:
        prior_f = thread.submit(prior_pass) if prior_pass is not None else None
        inflight: dict[Future, int] = {}  # future -> chunk index (-1: the sonar task)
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
