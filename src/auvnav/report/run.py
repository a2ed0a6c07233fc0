"""A whole run into one folder, atomically: the pipeline, its outputs and the report (what the CLI calls).

``run_to_folder`` is ``auvnav run``; ``demo_to_folder`` is ``auvnav demo`` (simulate a pool mission into
``DIR/bundle``, then run it into ``DIR``). Both build the folder under a temporary name and move it into place
only when everything succeeded, so a failure leaves no partial output, through the output-folder guard
(:func:`auvnav.outputs.output_dir`: marker file, never the user's files or the inputs, ``overwrite`` to replace an
earlier output of the same kind). Both share one pool of ``[run] workers``
processes (:func:`auvnav.pipeline.worker_pool`) between the front ends and the figures, and compile numba's
fusion kernels there first when no cache of them exists (:func:`auvnav.pipeline.start_kernel_warmup`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..config import AuvnavConfig
from ..errors import ConfigError
from ..io.summary import check_camera_images
from ..outputs import check_output_dir, output_dir
from ..pipeline import (
    Progress,
    RunResult,
    run_mission,
    sonar_has_prior,
    start_kernel_warmup,
    worker_pool,
    write_outputs,
)
from ..plot import MapLayer
from ..types import MissionBundle
from .html import write_report

if TYPE_CHECKING:
    from ..fusion import InitialState

__all__ = ["DEMO_BUNDLE_DIR", "check_output_folder", "demo_config", "demo_to_folder", "run_to_folder"]

DEMO_BUNDLE_DIR = "bundle"


def _with_map_note(result: RunResult) -> RunResult:
    """``result`` with one note naming the estimators its ``trajectory.geojson`` (and ``.kml``, when the run writes
    one) leave out as diverged (:func:`auvnav.export.diverged_tracks`; ``pipeline.write_outputs`` leaves them
    out), when there are any.

    The run writes a KML only on a geodetic origin, in metres and with north known (``write_tracks``): a
    scale-free camera run or a start-heading run has the GeoJSON alone, and the note names only that."""
    from ..eval.runfiles import selection_length_unit
    from ..export import Georef, diverged_tracks, left_out_note
    from ..export.tracks import MAP_TRACKS

    tracks = dict(result.estimates)
    if result.reference is not None:
        tracks[result.reference_kind or "truth"] = result.reference
    scale_free = selection_length_unit(result.selection) is not None
    kml = Georef.from_mission(result.bundle.meta).geodetic and not scale_free and result.heading_reference != "start"
    where = MAP_TRACKS if kml else "the GeoJSON tracks"
    note = left_out_note(diverged_tracks(tracks), how="auvnav export RUN --include-diverged", where=where)
    return result if note is None else dataclasses.replace(result, notes=(*result.notes, note))


def check_output_folder(
    out: str | Path, *, kind: str = "run", inputs: Iterable[str | Path | None] = (), overwrite: bool = True
) -> None:
    """Fail early (:class:`~auvnav.outputs.UnsafeOutputError`, one line) when ``out`` must not be written.

    :func:`auvnav.outputs.check_output_dir` with a run's defaults; the writers check again themselves.
    """
    check_output_dir(out, kind=kind, inputs=inputs, overwrite=overwrite)


def _bundle_inputs(bundle: MissionBundle) -> list[Path]:
    paths = [bundle.root] if bundle.root is not None else []
    if bundle.camera is not None and bundle.camera.root is not None:
        paths.append(bundle.camera.root)
    return paths


def run_to_folder(
    bundle: MissionBundle,
    out: str | Path,
    *,
    config: AuvnavConfig | None = None,
    sensors: tuple[str, ...] | list[str] | None = None,
    smooth: bool | None = None,
    progress: Progress | None = None,
    background: MapLayer | None = None,
    extra: dict[str, Any] | None = None,
    overwrite: bool = True,
    inputs: Iterable[str | Path | None] = (),
    command: str | None = None,
    initial: InitialState | None = None,
    images_checked: bool = False,
) -> RunResult:
    """Run :func:`auvnav.pipeline.run_mission` and write the run folder with its report, atomically.

    Parameters
    ----------
    bundle : MissionBundle
    out : str or Path
        The run folder (replaced only when the new one is complete).
    config, sensors, smooth, progress, initial
        As :func:`auvnav.pipeline.run_mission`.
    background : MapLayer, optional
        Map drawn under trajectory figures that have no sonar map.
    extra : dict, optional
        More ``run.json`` entries.
    overwrite : bool
        Replace an earlier auvnav run folder at ``out``; a folder auvnav did not write is never replaced.
    inputs : iterable of path
        More inputs ``out`` must stay clear of (the bundle's own folder always is one), e.g. the config file.
    command : str, optional
        Recorded in the folder's ``.auvnav-output`` marker.
    images_checked : bool
        The caller has already run :func:`auvnav.io.summary.check_camera_images` on ``bundle`` (the run CLI does,
        so that its refusal comes before any other line); the images are then not read again.

    Returns
    -------
    RunResult

    Raises
    ------
    DataError
        A camera image is cut short, of another size than ``[camera]`` or not an image
        (:func:`auvnav.io.summary.check_camera_images`), before anything starts or is written; or what
        :func:`auvnav.pipeline.run_mission` raises.
    """
    out = Path(out)
    cfg = config or AuvnavConfig()
    if not images_checked:
        check_camera_images(bundle)  # before anything starts or is written: a cut or wrong-sized frame is one line
    guard = output_dir(out, kind="run", command=command, inputs=[*_bundle_inputs(bundle), *inputs], overwrite=overwrite)
    with guard as tmp, worker_pool(cfg) as pool:
        has = {"camera": bundle.camera is not None, "sonar": bundle.sonar is not None}
        # only the sonar path the run takes: with the prior pass's trajectory (an IMU used) or self-compensated
        warm = start_kernel_warmup(pool, cfg, progress, **has, sonar_trajectory=sonar_has_prior(bundle, cfg, sensors))
        result = run_mission(
            bundle, cfg, sensors=sensors, smooth=smooth, progress=progress, pool=pool, warmup=warm, initial=initial
        )
        result = _with_map_note(result)
        write_outputs(result, tmp, background=background, progress=progress, extra=extra, pool=pool)
        if result.config.run.figures:
            t0 = time.perf_counter()
            write_report(tmp)
            result.timings["report"] = time.perf_counter() - t0
    return result


def demo_config(config: AuvnavConfig | None = None, *, duration_s: float = 300.0) -> AuvnavConfig:
    """The demo's configuration: a pool mission of ``duration_s`` with every sensor, the camera at 4 frames/s.

    The paper processes one frame in five of its 20 frames/s camera (Section V); 4 frames/s is the same. The
    simulated mission declares its compass deviation and gyro scale error in mission.toml
    (``heading.deviation_sigma_deg``, ``imu.gyro_scale_ppm``), so the filter models them unless the configuration
    says otherwise.
    """
    cfg = config or AuvnavConfig()
    if not duration_s > 0:
        raise ConfigError(f"--duration: expected a positive number of seconds, got {duration_s}")
    data = cfg.model_dump()
    data["sim"]["duration_s"] = float(duration_s)
    data["sim"]["scenario"] = "pool"
    data["sim"]["camera"]["fps"] = min(float(data["sim"]["camera"]["fps"]), 4.0)
    data["run"]["smooth"] = True
    try:
        return AuvnavConfig.model_validate(data)
    except Exception as exc:  # pydantic ValidationError: report the first problem on one line
        raise ConfigError(f"demo configuration: {str(exc).splitlines()[0]}") from None


def _world_layer(world: Any) -> MapLayer | None:
    img = world.map_image(px_per_m=10.0)
    if img.ndim == 3:
        img = img[..., ::-1]  # BGR (OpenCV) to RGB
    return MapLayer(img, tuple(world.extent), label="scenario map")


def demo_to_folder(
    out: str | Path,
    *,
    duration_s: float = 300.0,
    seed: int = 0,
    config: AuvnavConfig | None = None,
    progress: Progress | None = None,
    overwrite: bool = True,
    inputs: Iterable[str | Path | None] = (),
    command: str | None = None,
) -> RunResult:
    """Simulate a pool mission into ``out/bundle`` and run every estimator on it into ``out``, atomically.

    Parameters
    ----------
    out : str or Path
        The demo folder.
    duration_s : float
        Mission length, s.
    seed : int
        Seed of the simulation (and of the run's random generators).
    config : AuvnavConfig, optional
        Base configuration (see :func:`demo_config` for what the demo changes).
    progress : callable, optional
        ``progress(stage, fraction)``; the simulation reports as ``simulate``.
    overwrite, inputs, command
        As :func:`run_to_folder` (the folder's kind is ``demo``).

    Returns
    -------
    RunResult
    """
    from ..io import BundleWriter, read_bundle
    from ..sim import simulate

    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed: expected an integer >= 0, got {seed!r}")
    cfg = demo_config(config, duration_s=duration_s)
    data = cfg.model_dump()
    data["general"]["seed"] = int(seed)
    cfg = AuvnavConfig.model_validate(data)
    out = Path(out)
    guard = output_dir(out, kind="demo", command=command, inputs=inputs, overwrite=overwrite)
    with guard as tmp, worker_pool(cfg) as pool:
        # numba's first compile of the fusion kernels (fresh install) runs in a worker during the simulation
        # (the demo's sonar task has the prior pass's trajectory when the simulated IMU is on and used)
        imu = cfg.sim.imu.enabled and "imu" in cfg.run.sensors
        warm = start_kernel_warmup(pool, cfg, progress, sonar_trajectory=imu)
        t0 = time.perf_counter()
        bdir = tmp / DEMO_BUNDLE_DIR
        with BundleWriter(bdir) as w:

            def sim_progress(stage: str, fraction: float) -> None:
                if progress is not None:
                    progress("simulate", fraction)

            sim = simulate(cfg.sim, seed=int(seed), progress=sim_progress, camera_dir=w.camera_dir)
            w.write_all(sim.bundle)
        t_sim = time.perf_counter() - t0
        sim.world.save(tmp / "world.npz")
        t1 = time.perf_counter()
        bundle = read_bundle(bdir)
        t_read = time.perf_counter() - t1
        if progress is not None:
            progress("simulate", 1.0)
        result = _with_map_note(run_mission(bundle, cfg, progress=progress, pool=pool, warmup=warm))
        result.timings["simulate"] = t_sim
        result.timings["read_bundle"] = t_read
        extra = {"demo": {"duration_s": duration_s, "seed": seed, "scenario": "pool", "sim_timings_s": sim.timings}}
        write_outputs(result, tmp, background=_world_layer(sim.world), progress=progress, extra=extra, pool=pool)
        t2 = time.perf_counter()
        write_report(tmp)
        result.timings["report"] = time.perf_counter() - t2
    return result
