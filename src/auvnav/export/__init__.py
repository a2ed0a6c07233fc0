"""Outputs for other tools (layer L6, beside ``plot`` and ``config``): georeferenced tracks and maps, TUM/KITTI
files, and a Foxglove MCAP recording of a run.

Public API
----------
``Georef(lat_deg, lon_deg, alt_m, start_unix_s, source)``, ``Georef.from_mission(meta)``, ``Georef.read(run_dir)``
    Where ``n`` lies on the Earth: ``ned_to_geodetic``, ``geodetic_to_ned``, ``crs_wkt`` (a local transverse
    Mercator on WGS 84, else :data:`LOCAL_CRS_WKT`), ``unix_times``.
``write_geo_outputs(folder, tracks, georef, *, sonar_map=None, mosaic=None, mosaic_ne_from_canvas=None)``
    A run folder's ``georef.json``, ``trajectory.geojson``/``.kml``, ``tum/*.tum``, north-up ``maps/*.tif``/``.png``.
``geo_columns(traj, georef)``
    The ``lat_deg, lon_deg, alt_m`` columns of ``trajectory.csv``.
``export_run(run_dir, out, *, formats="all", overwrite=False, bundle=None)``,
``plan_export(run_dir, formats, *, bundle=None)``
    ``auvnav export``: any of ``geojson, kml, tum, kitti, geotiff, mcap`` from a finished run folder; ``all``
    (the default) every one the run can give, leaving out ``kml`` without a geodetic origin and ``geotiff``
    without a map with a note (``ExportPlan.notes``); a format named explicitly that the run cannot give is
    refused before anything is written.
``run_length_unit(run_dir)``, ``scale_free_georef(georef)``
    A scale-free run's unit (its camera chain without an altimeter: floor distances, not metres; ``run.json``
    ``length_unit``) and the local CRS its GeoJSON/GeoTIFF are written in (said in the files; no KML).
``diverged_tracks(tracks)``, ``left_out_note(left)``, ``DIVERGED_MARGIN_M``
    The estimators the GeoJSON/KML and the MCAP's ``/<estimator>/fix`` channels leave out by default (the
    INS-only baseline, any that leaves the mission area by more than ``max(DIVERGED_MARGIN_M, the area's size)``)
    and the one note line that says so;
    ``include_diverged=True`` (``auvnav export --include-diverged``) keeps them.
``diverged_estimators(tracks)``
    The same rule without the INS-only exception: the estimators that left the mission area (or went non-finite),
    which the metrics tables mark as diverged.
``format_geojson``, ``format_kml``, ``read_geojson_tracks``, ``read_kml_tracks``, ``format_tum_absolute``,
``format_kitti``, ``write_tracks``
    The track formats (:mod:`auvnav.export.tracks`).
``NorthUpGrid``, ``write_geotiff``, ``read_geotiff``, ``write_png``, ``sonar_grid``, ``mosaic_grid``
    North-up rasters (:mod:`auvnav.export.rasters`).
``write_run_mcap(run_dir, path, ..., include_diverged=False)``, ``read_mcap_messages(path)``,
``read_mcap_metadata(path)``
    Foxglove MCAP (:mod:`auvnav.export.mcap`).
"""

from .geo import GEOREF_FILE, LOCAL_CRS_WKT, Georef
from .mcap import SCHEMAS, read_mcap_messages, read_mcap_metadata, write_run_mcap
from .rasters import NorthUpGrid, read_geotiff, write_geotiff, write_png
from .run import (
    ALL,
    FORMATS,
    MAPS_DIR,
    ExportPlan,
    export_run,
    geo_columns,
    mosaic_grid,
    plan_export,
    run_heading_reference,
    run_length_unit,
    run_tracks,
    scale_free_georef,
    sonar_grid,
    write_geo_outputs,
)
from .tracks import (
    DIVERGED_MARGIN_M,
    START_HEADING_NOTE,
    diverged_estimators,
    diverged_tracks,
    format_geojson,
    format_kitti,
    format_kml,
    format_tum_absolute,
    left_out_note,
    read_geojson_tracks,
    read_kml_tracks,
    write_tracks,
)

__all__ = [
    "ALL",
    "DIVERGED_MARGIN_M",
    "START_HEADING_NOTE",
    "run_heading_reference",
    "diverged_estimators",
    "diverged_tracks",
    "left_out_note",
    "FORMATS",
    "ExportPlan",
    "plan_export",
    "GEOREF_FILE",
    "LOCAL_CRS_WKT",
    "MAPS_DIR",
    "Georef",
    "NorthUpGrid",
    "SCHEMAS",
    "export_run",
    "format_geojson",
    "format_kitti",
    "format_kml",
    "format_tum_absolute",
    "geo_columns",
    "mosaic_grid",
    "read_geojson_tracks",
    "read_geotiff",
    "read_kml_tracks",
    "read_mcap_messages",
    "read_mcap_metadata",
    "run_length_unit",
    "run_tracks",
    "scale_free_georef",
    "sonar_grid",
    "write_geo_outputs",
    "write_geotiff",
    "write_png",
    "write_run_mcap",
    "write_tracks",
]
