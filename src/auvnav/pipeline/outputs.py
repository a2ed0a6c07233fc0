"""A run folder's files (part of :mod:`auvnav.pipeline`): :func:`write_outputs`, everything but ``report.html``.

The tables (``trajectory.csv`` / ``.tum``: the primary estimate, ``RunResult.main``; ``estimators/*.csv``,
``truth.csv`` / ``.tum``, ``metrics.json``, ``relative_<source>.csv``, ``nis/<sensor>.csv``, the georeferenced
files of :func:`auvnav.export.write_geo_outputs`) are written by this process while the worker pool draws the
figures (:mod:`auvnav.plot.run`); ``run.json`` comes last, with the timings of every stage and the outputs.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..eval import ESTIMATORS_DIR, METRICS_FILE, TRAJECTORY_FILE, TRUTH_FILE, format_trajectory_csv, format_tum
from ..eval.runfiles import FLOOR_UNIT, selection_length_unit
from ..executor import WorkerPool
from ..export import Georef, geo_columns, write_geo_outputs
from ..export.tracks import tum_heading_comment
from ..io import format_table
from ..io.atomic import atomic_write_text
from ..plot import FigureIndex, MapLayer
from ..types import RelativeMotions
from .result import Clock, Progress, RunResult

if TYPE_CHECKING:
    from ..plot.run import FigureInputs

__all__ = ["write_outputs"]


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("auvnav", "numpy", "scipy", "opencv-python-headless", "matplotlib", "pydantic"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


#: the unit of each estimated mission constant in run.json ``fusion.constants`` (docs/outputs.md)
CONSTANT_UNITS = {
    "dvl_scale": "fraction",
    "dvl_misalignment": "rad (x, y, z)",
    "heading_offset": "rad",
    "depth_bias": "m",
    "compass_deviation": "rad (B, C, D, E)",
    "gyro_scale": "fraction (x, y, z)",
    "accel_scale": "fraction (x, y)",
}


def fusion_constants(fres: object) -> dict[str, dict[str, object]]:
    """The mission constants the fused estimator estimated (DVL scale, gyro/accelerometer scale, compass deviation,
    each relative source's scale, ...): for run.json's ``fusion.constants``.

    Each is ``{"value": ..., "unit": ...}`` at the end of the run (the filter's last estimate of a constant uses
    every sample; the graph's is one variable), with ``"sigma"`` where the estimator gives a marginal (the graph
    backend's ``GraphReport.constants_sigma``). Vectors are lists.
    """
    options = getattr(fres, "options", None) or {}
    report = getattr(fres, "report", None)
    sigmas = getattr(report, "constants_sigma", None) or {}
    out: dict[str, dict[str, object]] = {}
    for name in sorted(options):
        arr = np.asarray(options[name], dtype=float)
        if arr.size == 0:
            continue
        last = arr[-1]
        entry: dict[str, object] = {
            "value": last.tolist() if np.ndim(last) else float(last),
            "unit": CONSTANT_UNITS.get(name, "fraction" if name.endswith("_scale") else ""),
        }
        if name in sigmas:
            sig = np.asarray(sigmas[name], dtype=float)
            entry["sigma"] = sig.tolist() if sig.size > 1 else float(sig.reshape(-1)[0])
        out[name] = entry
    return out


def _json_default(o: object) -> object:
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
    extra: Mapping[str, object] | None = None,
    pool: WorkerPool | None = None,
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
    from ..plot.run import draw_run_figures

    folder = Path(folder)
    clock = Clock(progress)
    t_start = time.perf_counter()

    georef = Georef.from_mission(result.bundle.meta)
    unit = selection_length_unit(result.selection)
    relative = result.heading_reference == "start"

    def tables() -> None:
        with clock.stage("outputs"):
            # a scale-free camera chain's lengths are floor distances: named so in the columns, never on the Earth
            # nor is a track whose north is its start heading (no compass, AHRS yaw or fix): no lat/lon columns
            geo = None if unit is not None or relative else geo_columns(result.main, georef)
            csv_unit = FLOOR_UNIT if unit is not None else "m"
            atomic_write_text(
                folder / TRAJECTORY_FILE, format_trajectory_csv(result.main, geo=geo, length_unit=csv_unit)
            )
            tum = format_tum(result.main, length_unit=unit)
            atomic_write_text(folder / "trajectory.tum", tum_heading_comment(tum) if relative else tum)
            for name, tr in result.estimates.items():
                atomic_write_text(
                    folder / ESTIMATORS_DIR / f"{name}.csv", format_trajectory_csv(tr, length_unit=csv_unit)
                )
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
                length_unit=unit,
                start_heading=relative,
                placed_with=result.placed_with,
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
        "bundle_abs": str(Path(result.bundle.root).resolve()) if result.bundle.root is not None else None,
        "sensors": list(result.sensors),
        "sensor_selection": dict(result.selection),
        "estimator": result.estimator,
        "smooth": result.smooth,
        "primary": result.main_name,
        "primary_note": result.primary_note,
        "placed_with": dict(result.placed_with),
        "seed": result.config.general.seed,
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "timings_s": dict(result.timings),
        "wall_s": float(result.wall_s + time.perf_counter() - t_start),
        "parallel": dict(result.parallel),
        "versions": _versions(),
        "estimators": list(result.estimates),
        "baselines_not_run": dict(result.baselines_not_run),
        "reference": result.reference_kind,
        "length_unit": unit or "m",
        "heading_reference": result.heading_reference,
        "fusion": None
        if fres is None
        else {
            "accepted": dict(fres.accepted),
            "rejected": dict(fres.rejected),
            "reasons": {k: dict(v) for k, v in fres.reasons.items()},
            "diagnostics": {k: dataclasses.asdict(v) for k, v in fres.diagnostics.items()},
            "epochs": int(fres.epochs),
            "lockouts": [lk.to_dict() for lk in getattr(fres, "lockouts", ())],
            "constants": fusion_constants(fres),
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
    from ..plot.run import FigureInputs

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
        placed_with=dict(result.placed_with),
    )


def _relative_csv(rel: RelativeMotions) -> str:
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
