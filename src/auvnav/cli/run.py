"""``auvnav run BUNDLE --out DIR``: the whole chain on a mission bundle, into a run folder with its report."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
from typer.core import TyperCommand

from . import app

SENSORS_HELP = "comma-separated subset of {names} (auvnav.sensors.REGISTRY; default: every stream present)"
"""The ``--sensors`` help; ``{names}`` is filled from the sensor registry when the help is shown."""


def sensors_help() -> str:
    """The ``--sensors`` help with the registered sensor names (imports the registry: call it lazily)."""
    from ..sensors.registry import REGISTRY

    return SENSORS_HELP.format(names=",".join(REGISTRY))


class SensorsCommand(TyperCommand):
    """A command whose ``--sensors`` help lists the registered sensors, read only when parameters are needed.

    The registry is not imported when the module is (``auvnav --help`` stays fast) but when the command's
    parameters are asked for (its own ``--help``, or a run, which imports it anyway).
    """

    def get_params(self, ctx):  # type: ignore[no-untyped-def]
        params = super().get_params(ctx)
        for p in params:
            if p.name == "sensors" and getattr(p, "help", None) == SENSORS_HELP:
                p.help = sensors_help()
        return params


@contextmanager
def stage_bars() -> Iterator[Callable[[str, float], None]]:
    """A rich progress display with one bar per stage; yields ``progress(stage, fraction)`` (on stderr)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    tasks: dict[str, int] = {}
    with Progress(
        TextColumn("{task.description:<12}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f} %"),
        TimeElapsedColumn(),
        console=console,
        disable=not console.is_terminal,
    ) as bars:

        def progress(stage: str, fraction: float) -> None:
            if stage not in tasks:
                tasks[stage] = bars.add_task(stage, total=1.0)
            bars.update(tasks[stage], completed=max(0.0, min(1.0, float(fraction))))

        yield progress


def parse_sensors(text: str | None) -> tuple[str, ...] | None:
    """``"imu,dvl"`` -> ``("imu", "dvl")``; names are checked by the pipeline."""
    if text is None:
        return None
    return tuple(s.strip() for s in text.split(",") if s.strip())


@app.command("run", cls=SensorsCommand)
def run_cmd(
    bundle: Path = typer.Argument(..., help="mission bundle folder"),
    out: Path = typer.Option(
        ..., "--out", "-o", help="run folder to write (new or empty; --overwrite replaces an earlier auvnav one)"
    ),
    config: Path | None = typer.Option(None, "--config", help="configuration TOML (see `auvnav config dump`)"),
    sensors: str | None = typer.Option(
        None,
        "--sensors",
        help=SENSORS_HELP,
    ),
    smooth: bool | None = typer.Option(
        None,
        "--smooth/--no-smooth",
        help="run the RTS smoother, whose track is then trajectory.csv (default: [run] smooth, on); "
        "--no-smooth: the causal filter alone",
        show_default=False,
    ),
    overrides: list[str] = typer.Option([], "--set", help="config override section.key=value (repeatable)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav run folder at --out"),
    allow_outside: bool = typer.Option(
        False, "--allow-outside", help="follow stream files and images whose links lead outside the bundle"
    ),
) -> None:
    """Navigate a mission: sonar/camera odometry, INS fusion, baselines, maps, metrics, figures and report.html."""
    from ..config import load_config
    from ..io import read_bundle
    from ..io.summary import check_camera_images
    from ..outputs import check_output_dir
    from ..report import run_to_folder
    from .eval_cmd import print_metrics_table

    inputs = (bundle, config)
    check_output_dir(out, kind="run", inputs=inputs, overwrite=overwrite)
    cfg = load_config(config, overrides)
    b = read_bundle(bundle, allow_outside=allow_outside)
    check_camera_images(b)  # before the warnings and progress bars, so that a refusal is the only line
    for line in b.plausibility_warnings():
        typer.echo(f"warning: {bundle}: {line}", err=True)
    with stage_bars() as progress:
        result = run_to_folder(
            b,
            out,
            config=cfg,
            sensors=parse_sensors(sensors),
            smooth=smooth,
            progress=progress,
            overwrite=overwrite,
            inputs=inputs,
            command="auvnav run",
            images_checked=True,
        )
    notes = list(result.notes)
    if notes and notes[0].startswith("FUSION LOSES"):
        typer.echo(f"warning: {notes.pop(0)}", err=True)  # said first, before the table, and only there
    if result.evaluation is not None:
        print_metrics_table(
            result.evaluation, title=f"{b.meta.mission.name}: metrics against the {result.reference_kind}"
        )
    typer.echo(f"estimator: {result.estimator}", err=True)
    typer.echo(f"trajectory.csv: {result.primary_note}", err=True)
    for note in notes:
        typer.echo(f"note: {note}", err=True)
    typer.echo(f"wrote {out}")
