"""``auvnav report DIR``: rebuild the self-contained HTML report of a run folder."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command("report")
def report_cmd(
    run_dir: Path = typer.Argument(..., help="run folder written by `auvnav run` or `auvnav demo`"),
    out: Path | None = typer.Option(None, "--out", "-o", help="write the HTML here instead of DIR/report.html"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing file at --out"),
) -> None:
    """One HTML file with every figure embedded, the metrics of every estimator and the run's settings."""
    from ..outputs import check_output_file
    from ..report import write_report
    from ..report.html import REPORT_SIGNATURE

    if out is not None:
        check_output_file(
            out, overwrite=overwrite, what="HTML file", suffixes=(".html", ".htm"), signature=REPORT_SIGNATURE
        )

    path = write_report(run_dir, path=out)
    typer.echo(str(path))
