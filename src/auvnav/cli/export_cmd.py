"""``auvnav export RUN --format F[,F...] --out DIR``: a finished run for GIS, evo/KITTI tools and Foxglove."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command("export")
def export_cmd(
    run_dir: Path = typer.Argument(..., help="run folder written by `auvnav run` or `auvnav demo`"),
    fmt: str = typer.Option(..., "--format", "-f", help="comma-separated: geojson, kml, tum, kitti, geotiff, mcap"),
    out: Path = typer.Option(..., "--out", "-o", help="export folder (created; never inside the run folder)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing export folder"),
    bundle: Path | None = typer.Option(
        None, "--bundle", help="mission bundle for mcap's sonar and images (default: the one in run.json)"
    ),
) -> None:
    """Georeferenced tracks (GeoJSON/KML), TUM (absolute times) and KITTI files, GeoTIFF maps, a Foxglove MCAP."""
    from ..export import export_run

    formats = tuple(dict.fromkeys(f.strip().lower() for f in fmt.split(",") if f.strip()))
    files = export_run(run_dir, out, formats=formats, overwrite=overwrite, bundle=bundle)
    for f in files:
        typer.echo(str(f))
