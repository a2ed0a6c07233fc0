"""``auvnav config dump``: write the default configuration with comments."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app

config_app = typer.Typer(help="Inspect the configuration.", no_args_is_help=True)
app.add_typer(config_app, name="config")


@config_app.command("dump")
def dump(
    out: Path | None = typer.Option(None, "--out", "-o", help="write to FILE instead of stdout"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing FILE"),
) -> None:
    """Print every configuration key with its default and a comment."""
    from ..config import dump_defaults
    from ..io.atomic import atomic_write_text
    from ..outputs import check_output_file

    if out is not None:
        check_output_file(
            out, overwrite=overwrite, what="TOML file", suffixes=(".toml",), signature=b"# auvnav configuration"
        )

    text = dump_defaults()
    if out is None:
        typer.echo(text, nl=False)
    else:
        atomic_write_text(out, text)
