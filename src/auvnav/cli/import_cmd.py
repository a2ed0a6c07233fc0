"""``auvnav import FORMAT SRC --out BUNDLE``: the group every importer command registers on."""

from __future__ import annotations

import typer

from . import app

import_app = typer.Typer(help="Import a recorded log into a mission bundle.", no_args_is_help=True)
app.add_typer(import_app, name="import")
