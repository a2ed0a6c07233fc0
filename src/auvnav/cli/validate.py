"""``auvnav validate BUNDLE``: load a mission bundle with every check, print a summary table."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command("validate")
def validate(
    bundle: Path = typer.Argument(..., help="mission bundle folder (holding mission.toml)"),
    allow_outside: bool = typer.Option(
        False, "--allow-outside", help="follow stream files and images whose links lead outside the bundle"
    ),
) -> None:
    """Check a mission bundle (files, headers, every line, times, units, shapes) and summarise its streams.

    Also checks that the streams share one clock (their time spans overlap), decodes the header of every camera
    image to check its size against \\[camera] (the pixels are not decoded) and reads its last bytes to check that
    a JPEG or PNG is not cut short (`auvnav run` checks the same), and warns (stderr, exit code still 0)
    on values that are valid but implausible (a 25 m lever arm, a gyro at 20 rad/s, a depth spike). Exit code 0
    when the bundle is valid; on the first problem, one line naming the file and line and exit code 2.
    """
    from rich.console import Console
    from rich.table import Table

    from ..io import read_bundle
    from ..io.summary import check_camera_images, check_clocks, summarize_bundle

    with Console(stderr=True).status(f"reading {bundle} ...", spinner="dots"):  # shown on a terminal only
        b = read_bundle(bundle, allow_outside=allow_outside)
        check_clocks(b)
        check_camera_images(b)
    for line in b.plausibility_warnings():
        typer.echo(f"warning: {line}", err=True)
    rows = summarize_bundle(b)
    table = Table(title=f"{bundle} ({b.meta.mission.name}): valid")
    for col in ("stream", "samples", "rate Hz", "start s", "duration s", "largest gap s", "invalid"):
        table.add_column(col, justify="left" if col == "stream" else "right")
    for r in rows:
        table.add_row(
            r.name,
            f"{r.samples:d}",
            f"{r.rate_hz:.3g}",
            f"{r.start_s:.3f}",
            f"{r.duration_s:.3f}",
            f"{r.largest_gap_s:.3f}",
            f"{100 * r.invalid_fraction:.1f}%",
        )
    Console().print(table)
