"""``auvnav export RUN --format F[,F...] --out DIR``: a finished run for GIS, evo/KITTI tools and Foxglove."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command("export")
def export_cmd(
    run_dir: Path = typer.Argument(..., help="run folder written by `auvnav run` or `auvnav demo`"),
    fmt: str = typer.Option(
        "all",
        "--format",
        "-f",
        help="comma-separated: geojson, kml, tum, kitti, geotiff, mcap, or all (default: every format the run can "
        "give; kml without a geodetic origin and geotiff without a map are left out with a note; a format named "
        "here that the run cannot give is refused, nothing written)",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="export folder (created; never inside the run folder)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing export folder"),
    bundle: Path | None = typer.Option(
        None, "--bundle", help="mission bundle for mcap's sonar and images (default: the one in run.json)"
    ),
    include_diverged: bool = typer.Option(
        False,
        "--include-diverged",
        help="keep the diverged estimators (ins_only, any that leaves the mission area by > 1 km or its size) in "
        "the GeoJSON/KML and the MCAP's map (/<estimator>/fix); by default they are left out with a note "
        "(TUM/KITTI and the MCAP's poses always hold every estimator)",
    ),
) -> None:
    """Georeferenced tracks (GeoJSON/KML), TUM (absolute times) and KITTI files, GeoTIFF maps, a Foxglove MCAP."""
    from ..export import export_run, plan_export

    plan = plan_export(run_dir, fmt, bundle=bundle, include_diverged=include_diverged)
    files = export_run(run_dir, out, formats=plan, overwrite=overwrite, bundle=bundle)
    for f in files:
        typer.echo(str(f))
    for note in plan.notes:  # after the export: a refused one says only why, in one line
        typer.echo(f"note: {note}", err=True)
