"""The georeferenced outputs of a run folder, and ``auvnav export RUN --format ...`` from a finished run.

:func:`write_geo_outputs` is what ``auvnav run`` calls while it writes the run folder:

* ``georef.json``: the origin, start time and CRS (:class:`~auvnav.types.georef.Georef`), or that there is none;
* ``trajectory.geojson`` (every estimator, and the truth) and ``trajectory.kml`` (only with a geodetic origin);
* ``tum/<estimator>.tum``: one TUM file per estimator (absolute Unix times when the start time is known);
* ``maps/sonar_map.tif`` / ``maps/sonar_map.png``: the sonar intensity map, north-up, float32 (0: never seen);
* ``maps/camera_mosaic.tif`` / ``maps/camera_mosaic.png``: the camera mosaic resampled north-up on a metric
  grid, when it was placed with the navigation poses (a chained-homography mosaic has no metric frame).

Both maps are placed with the run's primary estimate (the track of ``trajectory.csv``,
:func:`auvnav.eval.primary_estimate`); the GeoTIFF's ``AUVNAV_TRACK`` tag names it.

:func:`export_run` rebuilds any of ``geojson, kml, tum, kitti, geotiff, mcap`` (or ``all`` of those the run can
give, :func:`plan_export`) from a finished run folder into a folder of its own.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_write_bytes, atomic_write_text
from ..errors import DataError
from ..eval import ESTIMATORS_DIR, TRUTH_FILE, load_trajectory
from ..eval.runfiles import _estimator_files
from ..io._files import run_folder_hint
from ..outputs import check_output_dir, output_dir
from ..types import Trajectory
from ..types.georef import GEOREF_FILE, Georef
from .rasters import NorthUpGrid, read_geotiff, write_geotiff, write_png
from .tracks import MAP_TRACKS, MCAP_MAP, diverged_tracks, left_out_note, tum_pairing_note, write_tracks

__all__ = [
    "ALL",
    "FORMATS",
    "MAPS_DIR",
    "ExportPlan",
    "export_run",
    "plan_export",
    "geo_columns",
    "mosaic_grid",
    "sonar_grid",
    "write_geo_outputs",
    "run_heading_reference",
    "run_length_unit",
    "scale_free_georef",
]

_log = logging.getLogger(__name__)

FORMATS = ("geojson", "kml", "tum", "kitti", "geotiff", "mcap")
MAPS_DIR = "maps"


def geo_columns(traj: Trajectory, georef: Georef) -> tuple[NDArray, NDArray, NDArray] | None:
    """Latitude, longitude (deg) and height (m) of a trajectory's samples; None without a geodetic origin."""
    return georef.ned_to_geodetic(traj.pos_n) if georef.geodetic else None


def sonar_grid(sonar_map: Any) -> NorthUpGrid:
    """The north-up raster of a :class:`auvnav.sonar.SonarMap` (mean intensity, float32, 0 = never observed; the
    observed cells are the raster's ``valid`` mask)."""
    n0, e0 = (float(v) for v in sonar_map.origin_n)
    img = np.asarray(sonar_map.intensity, dtype=np.float32)
    seen = np.asarray(sonar_map.observed) > 0
    return NorthUpGrid.from_grid(img, north_min_m=n0, east_min_m=e0, cell_m=float(sonar_map.cell_m), valid=seen)


def mosaic_grid(mosaic: Any, ne_from_canvas: NDArray, *, cell_m: float | None = None) -> NorthUpGrid:
    """Resample a camera mosaic north-up on a metric grid.

    Parameters
    ----------
    mosaic : auvnav.vision.Mosaic
        The mosaic (``image`` uint8, grey or BGR; ``coverage``).
    ne_from_canvas : ndarray, shape (3, 3)
        Homography from canvas pixels ``(x, y, 1)`` to floor ``(north, east, 1)`` metres.
    cell_m : float, optional
        Output pixel size, m (default: the canvas' own mean pixel size at the covered centre).

    Returns
    -------
    NorthUpGrid
        uint8 grey or RGB; uncovered pixels 0 and outside its ``valid`` mask.
    """
    import cv2

    M = np.asarray(ne_from_canvas, dtype=np.float64)
    ys, xs = np.nonzero(mosaic.coverage)
    if xs.size == 0:
        raise DataError("camera mosaic: no covered pixel to georeference")
    corners = np.array(
        [[xs.min(), ys.min()], [xs.max() + 1, ys.min()], [xs.min(), ys.max() + 1], [xs.max() + 1, ys.max() + 1]],
        dtype=np.float64,
    )
    h = np.column_stack([corners, np.ones(4)]) @ M.T
    ne = h[:, :2] / h[:, 2:3]
    if cell_m is None:
        c = np.array([xs.mean(), ys.mean(), 1.0])
        J = np.array([M @ (c + d) for d in ([0, 0, 0], [1, 0, 0], [0, 1, 0])])
        J = J[:, :2] / J[:, 2:3]
        cell_m = float(np.sqrt(abs(np.linalg.det(np.column_stack([J[1] - J[0], J[2] - J[0]])))))
    if not cell_m > 0:
        raise DataError("camera mosaic: degenerate canvas-to-floor mapping")
    n_lo, n_hi = float(ne[:, 0].min()), float(ne[:, 0].max())
    e_lo, e_hi = float(ne[:, 1].min()), float(ne[:, 1].max())
    W = int(np.ceil((e_hi - e_lo) / cell_m))
    H = int(np.ceil((n_hi - n_lo) / cell_m))
    if W * H > 64e6:
        raise DataError(f"camera mosaic: a north-up grid of {W} x {H} pixels is too large")
    # (north, east) -> output pixel (col, row) in OpenCV's convention (integer coordinates at pixel centres, so
    # the centre of pixel (col, row) is east e_lo + (col + 0.5) cell, north n_hi - (row + 0.5) cell)
    out_from_ne = np.array(
        [[0.0, 1.0 / cell_m, -e_lo / cell_m - 0.5], [-1.0 / cell_m, 0.0, n_hi / cell_m - 0.5], [0.0, 0.0, 1.0]]
    )
    out_from_canvas = out_from_ne @ M
    img = np.asarray(mosaic.image)
    warped = cv2.warpPerspective(img, out_from_canvas, (W, H), flags=cv2.INTER_LINEAR, borderValue=0)
    cov = cv2.warpPerspective(mosaic.coverage.astype(np.uint8), out_from_canvas, (W, H), flags=cv2.INTER_NEAREST)
    warped[cov == 0] = 0
    if warped.ndim == 3:
        warped = warped[..., ::-1]  # BGR -> RGB
    return NorthUpGrid(np.ascontiguousarray(warped), n_hi, e_lo, float(cell_m), nodata=None, valid=cov > 0)


def write_geo_outputs(
    folder: str | Path,
    tracks: Mapping[str, Trajectory],
    georef: Georef,
    *,
    sonar_map: Any = None,
    mosaic: Any = None,
    mosaic_ne_from_canvas: NDArray | None = None,
    include_diverged: bool = False,
    length_unit: str | None = None,
    start_heading: bool = False,
    placed_with: Mapping[str, str] | None = None,
) -> list[Path]:
    """Write a run folder's georeferenced files (module docstring) into ``folder``; returns them.

    ``placed_with`` names the estimate that placed each map (``sonar_map``, ``camera_mosaic``: the run's primary
    one, ``RunResult.placed_with``): said in the GeoTIFF's ``AUVNAV_TRACK`` tag and description.

    ``start_heading`` (the estimates' north is their start heading, :data:`~auvnav.export.tracks.START_HEADING_NOTE`):
    nothing is placed on the Earth (``georef`` without its geodetic origin: no KML, the GeoJSON and the maps in the
    local engineering CRS), and the files say why.

    The GeoJSON/KML leave out the diverged estimators (:func:`~auvnav.export.tracks.diverged_tracks`) unless
    ``include_diverged``; the caller says so (:func:`~auvnav.export.tracks.left_out_note`).

    A map that cannot be made a north-up raster (an empty grid, a degenerate or huge mosaic footprint) is left out
    with a logged warning: the run's other outputs do not depend on it.
    """
    folder = Path(folder)
    atomic_write_text(folder / GEOREF_FILE, georef.to_json())
    out = [folder / GEOREF_FILE]
    if start_heading:
        georef = scale_free_georef(georef)  # rotated by the unknown start heading, it would be wrong on the map
    out += write_tracks(
        tracks,
        georef,
        folder,
        formats=("geojson", "kml", "tum"),
        include_diverged=include_diverged,
        length_unit=length_unit,
        start_heading=start_heading,
    )
    grids = []
    try:
        if sonar_map is not None:
            grids.append(("sonar_map", "sonar intensity", sonar_grid(sonar_map)))
    except DataError as exc:
        _log.warning("sonar map GeoTIFF left out: %s", exc)
    try:
        if mosaic is not None and mosaic_ne_from_canvas is not None:
            grids.append(("camera_mosaic", "camera mosaic", mosaic_grid(mosaic, mosaic_ne_from_canvas)))
    except DataError as exc:
        _log.warning("camera mosaic GeoTIFF left out: %s", exc)
    for stem, what, g in grids:
        tif = folder / MAPS_DIR / f"{stem}.tif"
        track = (placed_with or {}).get(stem)
        out.append(
            write_geotiff(
                tif, g, georef, description=what, length_unit=length_unit, start_heading=start_heading, track=track
            )
        )
        out.append(write_png(folder / MAPS_DIR / f"{stem}.png", g))
    return out


def scale_free_georef(georef: Georef) -> Georef:
    """``georef`` without its geodetic origin: where a scale-free run's tracks and maps are placed (the local
    engineering CRS; floor-distance units are not metres on the Earth)."""
    import dataclasses

    return dataclasses.replace(georef, lat_deg=None, lon_deg=None) if georef.geodetic else georef


def run_length_unit(run_dir: str | Path) -> str | None:
    """The unit of a run folder's estimates when it is not metres (a scale-free camera chain: ``run.json``
    ``length_unit``, or in an older folder its ``sensor_selection.camera_scale`` ``free ...``), else None."""
    from ..eval.runfiles import selection_length_unit
    from .mcap import run_info

    info = run_info(Path(run_dir))
    unit = info.get("length_unit")
    if isinstance(unit, str) and unit != "m":
        return unit
    return selection_length_unit(info.get("sensor_selection") or {})


def run_heading_reference(run_dir: str | Path) -> str:
    """``"start"`` when a run folder's estimates take their north from the start heading (``run.json``
    ``heading_reference``: no compass, AHRS yaw or position fix was fused), else ``"north"`` (older folders too)."""
    from .mcap import run_info

    return "start" if run_info(Path(run_dir)).get("heading_reference") == "start" else "north"


def run_tracks(run_dir: Path, *, missing_ok: bool = False) -> dict[str, Trajectory]:
    """Every estimator of a run folder and its truth (as ``truth``), read from the CSV files.

    A folder without any estimator file is a :class:`DataError`, or ``{}`` with ``missing_ok`` (a run that made no
    track, e.g. attitude-only); a file that is there but unreadable is a :class:`DataError` either way.
    """
    files = _estimator_files(run_dir)
    if not files:
        if missing_ok:
            return {}
        raise DataError(f"{run_dir}: no trajectory.csv or {ESTIMATORS_DIR}/*.csv ({run_folder_hint(run_dir)})")
    tracks = {f.stem: load_trajectory(f, name=f.stem) for f in files}
    if (run_dir / TRUTH_FILE).exists():
        tracks["truth"] = load_trajectory(run_dir / TRUTH_FILE, name="truth")
    return tracks


ALL = "all"
"""The ``--format`` value (and default) that asks for every format the run can give (:func:`plan_export`)."""

_NO_MAP = (
    "the run made no map (no {maps}/*.tif; a run that used sonar makes one, and a camera run whose frames the "
    "navigation placed, with an altimeter)"
)
_NO_ORIGIN = "KML needs a geodetic origin (mission.toml [mission] origin_lat_deg/origin_lon_deg); the run has none"
_MAP_NAMES = {"geojson": "GeoJSON", "kml": "KML"}
_START_HEADING = (
    "the run's north is its start heading (no compass, AHRS yaw or position fix was fused, run.json "
    "heading_reference): on the Earth its tracks would be rotated by that unknown heading"
)


@dataclass(frozen=True)
class ExportPlan:
    """What an export of a run folder writes (:func:`plan_export`).

    Attributes
    ----------
    formats : tuple of str
        The formats to write, in :data:`FORMATS` order.
    maps : tuple of Path
        The run's GeoTIFF maps (checked readable) that ``geotiff`` copies.
    notes : tuple of str
        One line per format that ``all`` left out, and why (and when ``mcap`` has to go without the sonar and
        camera channels of a run that used them).
    bundle : Path or None
        The mission bundle ``mcap`` reads its sonar pings and camera images from (None: without them).
    include_diverged : bool
        Whether the GeoJSON/KML and the MCAP's ``/<estimator>/fix`` channels keep the diverged estimators (by
        default they are left out, said in ``notes``).
    tracks : dict of str to Trajectory or None
        The run's tracks, when the plan read them to find the diverged ones (:func:`export_run` writes these
        rather than reading the CSV files again); None: not read.
    """

    formats: tuple[str, ...]
    maps: tuple[Path, ...] = ()
    notes: tuple[str, ...] = ()
    bundle: Path | None = None
    include_diverged: bool = False
    tracks: dict[str, Trajectory] | None = field(default=None, repr=False, compare=False)


def plan_export(
    run_dir: str | Path,
    formats: str | tuple[str, ...] | list[str] = ALL,
    *,
    bundle: str | Path | None = None,
    include_diverged: bool = False,
) -> ExportPlan:
    """Decide what an export of ``run_dir`` writes, before anything is written.

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``auvnav run``.
    formats : str or sequence of str
        Some of :data:`FORMATS`, or :data:`ALL` (a string is split at commas). A format named explicitly must be
        producible; with ``all``, ``kml`` (no geodetic origin) and ``geotiff`` (no map) are left out with a note.
    bundle : str or Path, optional
        The run's mission bundle for ``mcap`` (default: the one ``run.json`` names, when it is found and holds the
        run's mission; else a note says the MCAP goes without the sonar and camera channels).
    include_diverged : bool
        Keep the diverged estimators in the GeoJSON/KML and give them the MCAP's ``/<estimator>/fix`` channel
        (by default they are left out of those maps, with one note: :func:`~auvnav.export.tracks.diverged_tracks`;
        their MCAP poses, TUM and KITTI files are written either way).

    Returns
    -------
    ExportPlan

    Raises
    ------
    DataError
        An unknown format; no run folder; an explicitly named format the run cannot give (``kml`` without a
        geodetic origin, ``geotiff`` without a map, each naming what is missing); an unreadable map; a ``bundle``
        that is not a mission bundle or holds another mission than the run's.
    """
    run_dir = Path(run_dir)
    asked = [f.strip().lower() for f in (formats.split(",") if isinstance(formats, str) else formats)]
    asked = list(dict.fromkeys(f for f in asked if f))
    bad = [f for f in asked if f not in (*FORMATS, ALL)]
    if bad or not asked:
        expected = f"some of {', '.join(FORMATS)}, or {ALL}"
        # the file kinds users name (tiff, json): the format that writes them
        alias = {"tif": "geotiff", "tiff": "geotiff", "json": "geojson"}
        hints = [f"{b!r} is {alias[b]!r}" for b in bad if b in alias]
        hint = f" ({'; '.join(hints)})" if hints else ""
        raise DataError(f"--format: {', '.join(bad) or 'none given'}; expected {expected}{hint}")
    if not run_dir.is_dir():
        raise DataError(f"{run_dir}: run folder not found")
    every = ALL in asked
    wanted = [f for f in FORMATS if every or f in asked]
    notes: list[str] = []
    unit = run_length_unit(run_dir)
    relative = run_heading_reference(run_dir) == "start"
    if "kml" in wanted and relative and unit is None:
        if "kml" in asked:
            raise DataError(f"{run_dir}: --format kml: {_START_HEADING}")
        wanted.remove("kml")
        notes.append(f"kml left out: {_START_HEADING}")
    if relative and {"geojson", "mcap"} & set(wanted) and Georef.read(run_dir).geodetic:
        notes.append("the GeoJSON/MCAP use the local engineering CRS, not the geodetic origin: " + _START_HEADING)
    if "kml" in wanted and unit is not None:
        why = f"the run's estimates are in {unit}, which cannot be placed on the Earth"
        if "kml" in asked:
            raise DataError(f"{run_dir}: --format kml: {why}")
        wanted.remove("kml")
        notes.append(f"kml left out: {why}")
    elif "kml" in wanted and not Georef.read(run_dir).geodetic:
        if "kml" in asked:
            raise DataError(f"{run_dir}: --format kml: {_NO_ORIGIN}")
        wanted.remove("kml")
        notes.append(f"kml left out: {_NO_ORIGIN}")
    if unit is not None and {"geojson", "tum", "kitti", "mcap"} & set(wanted):
        notes.append(f"the estimates are in {unit}: the GeoJSON/GeoTIFF use the local engineering CRS and say so")
    maps: tuple[Path, ...] = ()
    if "geotiff" in wanted:
        maps = tuple(sorted((run_dir / MAPS_DIR).glob("*.tif"))) if (run_dir / MAPS_DIR).is_dir() else ()
        if not maps and "geotiff" in asked:
            raise DataError(f"{run_dir}: --format geotiff: {_NO_MAP.format(maps=MAPS_DIR)}")
        if not maps:
            wanted.remove("geotiff")
            notes.append(f"geotiff left out: {_NO_MAP.format(maps=MAPS_DIR)}")
        for t in maps:
            read_geotiff(t)  # a readable GeoTIFF, or a one-line error, before anything is written
    found = None
    if "mcap" in wanted:
        from .mcap import _bundle_path, run_info

        found = _bundle_path(run_dir, bundle)  # a --bundle that is not the run's is refused here, before writing
        info = run_info(run_dir)
        used = {s for s in info.get("sensors") or () if s in ("sonar", "camera")}
        if found is None and used:
            notes.append(
                f"mcap without {' and '.join(sorted(used))}: the run's bundle {info.get('bundle')!r} (run.json) is "
                "not found from here or holds another mission; pass --bundle"
            )
    tracks = None
    if "tum" in wanted:
        tracks = _named_as_in_the_run(run_dir, run_tracks(run_dir, missing_ok=True))
        kind = next((k for k in ("reference", "truth") if k in tracks), None)
        pairing = tum_pairing_note(tracks, kind) if kind is not None else None
        if pairing:
            notes.append(pairing)
    on_maps = [f for f in ("geojson", "kml") if f in wanted]  # name only the track maps this export writes
    maps_of_tracks = [MAP_TRACKS if len(on_maps) == 2 else f"the {_MAP_NAMES[on_maps[0]]} tracks"] if on_maps else []
    if "mcap" in wanted and unit is None and not relative and Georef.read(run_dir).geodetic:
        maps_of_tracks.append(MCAP_MAP)  # its LocationFix channels (a scale-free run's MCAP has none)
    if not include_diverged and maps_of_tracks:
        if tracks is None:
            tracks = _named_as_in_the_run(run_dir, run_tracks(run_dir, missing_ok=True))
        note = left_out_note(diverged_tracks(tracks), where=" and ".join(maps_of_tracks))
        if note:
            notes.append(note)
    # none found ({}) is not kept: export_run reads them itself and refuses a run folder without any
    return ExportPlan(tuple(wanted), maps, tuple(notes), found, include_diverged, tracks or None)


def _named_as_in_the_run(run_dir: Path, tracks: dict[str, Trajectory]) -> dict[str, Trajectory]:
    """``tracks`` with the run's ``truth.csv`` under the name the run gave it (``run.json`` ``reference``: a GPS
    track is ``reference``, as in the run's own ``tum/reference.tum`` and ``trajectory.geojson``)."""
    from .mcap import run_info

    kind = run_info(run_dir).get("reference")
    if "truth" not in tracks or kind != "reference" or kind in tracks:
        return tracks
    return {(kind if k == "truth" else k): v for k, v in tracks.items()}


def export_run(
    run_dir: str | Path,
    out: str | Path,
    *,
    formats: str | tuple[str, ...] | list[str] | ExportPlan = ALL,
    overwrite: bool = False,
    bundle: str | Path | None = None,
    include_diverged: bool = False,
) -> list[Path]:
    """Export a finished run folder in the given formats into the folder ``out`` (atomically).

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``auvnav run``.
    out : str or Path
        The export folder: an auvnav output of kind ``export`` (:func:`auvnav.outputs.output_dir`: never an
        input, inside one or holding one; an earlier export is replaced only with ``overwrite``, atomically).
    formats : str, sequence of str or ExportPlan
        Some of :data:`FORMATS`, or :data:`ALL` (default; see :func:`plan_export`, whose notes are logged as
        warnings), or the plan :func:`plan_export` made for this ``run_dir`` (a caller that shows its notes).
        ``geotiff`` copies the run's north-up maps; ``mcap`` adds the sonar and camera channels from the mission
        bundle (``bundle``, default the one named in ``run.json``).
    overwrite : bool
    bundle : str or Path, optional
        As :func:`plan_export`'s.
    include_diverged : bool
        As :func:`plan_export`'s (a caller's plan's own setting is used when ``formats`` is a plan).

    Returns
    -------
    list of Path
        Files written (their final paths).

    Raises
    ------
    DataError
        See :func:`plan_export`; a run folder without tracks; ``bundle`` not a mission bundle or not the run's.
        Nothing is written then.
    """
    run_dir, out = Path(run_dir), Path(out)
    plan = (
        formats
        if isinstance(formats, ExportPlan)
        else plan_export(run_dir, formats, bundle=bundle, include_diverged=include_diverged)
    )
    if not isinstance(formats, ExportPlan):
        for note in plan.notes:
            _log.warning("%s: %s", run_dir, note)
    if "mcap" not in plan.formats:
        bundle = None
    elif bundle is None or not isinstance(formats, ExportPlan):
        bundle = plan.bundle
    else:  # a caller's plan and its own bundle: checked as plan_export checks it, before writing
        from .mcap import _bundle_path

        bundle = _bundle_path(run_dir, bundle)
    inputs = (run_dir, bundle)  # the bundle the MCAP reads (run.json's, by default) is an input too
    check_output_dir(out, kind="export", inputs=inputs, overwrite=overwrite)
    georef = Georef.read(run_dir)
    tracks = plan.tracks if plan.tracks is not None else _named_as_in_the_run(run_dir, run_tracks(run_dir))
    formats = plan.formats
    written: list[Path] = []
    with output_dir(out, kind="export", command="auvnav export", inputs=inputs, overwrite=overwrite) as tmp:
        unit = run_length_unit(run_dir)
        relative = run_heading_reference(run_dir) == "start"
        files = write_tracks(
            tracks,
            georef,
            tmp,
            formats=formats,
            include_diverged=plan.include_diverged,
            length_unit=unit,
            start_heading=relative,
        )
        atomic_write_text(tmp / GEOREF_FILE, georef.to_json())
        files.append(tmp / GEOREF_FILE)
        for t in plan.maps if "geotiff" in formats else ():
            atomic_write_bytes(tmp / MAPS_DIR / t.name, t.read_bytes())
            files.append(tmp / MAPS_DIR / t.name)
        if "mcap" in formats:
            from .mcap import write_run_mcap

            # no LocationFix of scale-free units, nor of a track rotated by an unknown start heading
            mgeo = georef if unit is None and not relative else scale_free_georef(georef)
            mcap = write_run_mcap(
                run_dir,
                tmp / "run.mcap",
                tracks=tracks,
                georef=mgeo,
                bundle=bundle,
                include_diverged=plan.include_diverged,
            )
            files.append(mcap)
        written = [out / f.relative_to(tmp) for f in files]
    return written
