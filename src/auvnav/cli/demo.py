"""``auvnav demo``: simulate a pool mission, run every estimator on it, write the report, print a summary."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from . import app


@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(
        Path("auvnav-demo"),
        "--out",
        "-o",
        help="demo folder to write (new or empty; --overwrite replaces an earlier auvnav one)",
    ),
    duration: float = typer.Option(300.0, "--duration", help="mission length, s"),
    seed: int = typer.Option(0, "--seed", help="random seed of the simulation"),
    config: Path | None = typer.Option(None, "--config", help="configuration TOML (see `auvnav config dump`)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav demo folder at --out"),
) -> None:
    """Simulate a 5-minute pool mission with every sensor, navigate it, and write DIR/report.html."""
    from ..config import load_config
    from ..outputs import check_output_dir
    from ..report import demo_to_folder
    from .eval_cmd import print_metrics_table
    from .run import stage_bars

    check_output_dir(out, kind="demo", inputs=(config,), overwrite=overwrite)
    cfg = load_config(config)
    t0 = time.perf_counter()
    with stage_bars() as progress:
        result = demo_to_folder(
            out,
            duration_s=duration,
            seed=seed,
            config=cfg,
            progress=progress,
            overwrite=overwrite,
            inputs=(config,),
            command="auvnav demo",
        )
    if result.evaluation is not None:
        print_metrics_table(result.evaluation, title=f"demo ({duration:g} s pool mission, seed {seed})")
    total = time.perf_counter() - t0
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in result.timings.items())
    typer.echo(f"stages: {stages} (wall {total:.1f} s; the camera, sonar and prior stages overlap)")
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    typer.echo(f"report: {out / 'report.html'}")
