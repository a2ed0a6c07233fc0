"""``auvnav batch`` and ``auvnav montecarlo``: many missions on the local machine or a Dask cluster."""

from __future__ import annotations

import threading
from pathlib import Path

import typer

from . import app
from .run import SENSORS_HELP, SensorsCommand, parse_sensors


def _parse_seeds(text: str | None) -> list[int] | None:
    """``"0-9"`` or ``"1,4,7"`` (or a mix) -> a list of seeds."""
    from ..errors import ConfigError

    if text is None:
        return None
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",") if p.strip()):
            if "-" in part:
                a, b = part.split("-", 1)
                seeds.extend(range(int(a), int(b) + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise ConfigError(f"--seeds: expected e.g. 0-9 or 1,4,7, got {text!r}") from None
    return seeds


@app.command("batch")
def batch_cmd(
    bundles: list[Path] = typer.Argument(..., help="mission bundle folders (paths every worker can read)"),
    out: Path = typer.Option(..., "--out", "-o", help="campaign folder (an earlier one is resumed)"),
    config: Path | None = typer.Option(None, "--config", help="configuration TOML for every run"),
    overrides: list[str] = typer.Option([], "--set", help="config override section.key=value (repeatable)"),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler, e.g. tcp://HOST:8786"),
    workers: int = typer.Option(0, "--workers", help="local processes (0: one per core); ignored with --scheduler"),
) -> None:
    """Run every mission (one task each), write campaign.csv/json/html; a failing mission does not stop the rest."""
    from ..campaign import run_batch
    from ..config import load_config

    cfg = load_config(config, overrides)

    def progress(row, done: int, total: int) -> None:
        what = f"failed: {row.error}" if row.status == "failed" else row.status
        if row.status != "failed" and row.ate_fused_m == row.ate_fused_m:
            what += f", fused ATE {row.ate_fused_m:.3f} m"
        typer.echo(f"[{done}/{total}] {row.name}: {what}", err=True)

    camp = run_batch(bundles, out, config=cfg, scheduler=scheduler, workers=workers, progress=progress)
    if camp.executor.get("dashboard"):
        typer.echo(f"dask dashboard: {camp.executor['dashboard']}", err=True)
    typer.echo(f"wrote {out / 'campaign.csv'} ({len(camp.rows)} missions, {len(camp.failed)} failed)")
    if camp.failed:
        raise typer.Exit(1)


def montecarlo_progress(r: dict) -> str:
    """What one finished seed's progress line says: done, its wall time (labelled: it read as the mission's
    length), and the fused and smoothed ATE, as ``auvnav batch`` says the fused ATE."""
    ate = ", ".join(
        f"{est} ATE {m['ate_m']:.3f} m"
        for est, m in r.get("metrics", {}).items()
        if est in ("fused", "smoothed") and m.get("ate_m") == m.get("ate_m")  # NaN: none
    )
    return f"done in {r['wall_s']:.1f} s wall" + (f", {ate}" if ate else "")


SEED_DONE = "\0done"
"""What :func:`montecarlo_stage_line`'s ``at`` holds for a seed whose ``done`` line was printed."""


def montecarlo_stage_line(at: dict[int, str], seed: int, stage: str, fraction: float) -> str:
    """A running seed's line when it starts a stage (``seed 3: fusion``), empty while it stays in one or once
    its ``done`` line was printed (``at[seed]`` :data:`SEED_DONE`: a message that came late); ``at`` holds each
    seed's current stage. Stage ends and steps (:func:`auvnav.campaign.run_montecarlo`'s ``stage_progress``)
    print nothing: the next stage's line, or the seed's ``done`` line, says it."""
    if at.get(seed) in (stage, SEED_DONE):
        return ""
    at[seed] = stage
    return f"seed {seed}: {stage}"


@app.command("montecarlo", cls=SensorsCommand)
def montecarlo_cmd(
    out: Path = typer.Option(..., "--out", "-o", help="study folder to create"),
    scenario: str = typer.Option("pool", "--scenario", help="pool or survey"),
    runs: int | None = typer.Option(None, "--runs", help="number of simulated missions (default 10, or the seeds')"),
    seeds: str | None = typer.Option(None, "--seeds", help="seeds, e.g. 0-9 (default 0..runs-1)"),
    duration: float | None = typer.Option(None, "--duration", help="mission length, s (default: config)"),
    sensors: str | None = typer.Option(None, "--sensors", help=SENSORS_HELP),
    config: Path | None = typer.Option(None, "--config", help="configuration TOML"),
    overrides: list[str] = typer.Option([], "--set", help="config override section.key=value (repeatable)"),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler, e.g. tcp://HOST:8786"),
    workers: int = typer.Option(0, "--workers", help="local processes (0: one per core); ignored with --scheduler"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier study in --out"),
    start: str = typer.Option(
        "truth", "--start", help="truth, or perturbed: each filter starts from a draw of its initial covariance"
    ),
) -> None:
    """Simulate and run one mission per seed; NEES consistency per state, ATE/drift distributions, figures."""
    from ..campaign import run_montecarlo
    from ..config import load_config

    cfg = load_config(config, overrides)
    seed_list = _parse_seeds(seeds)
    n = runs if runs is not None else (len(seed_list) if seed_list is not None else 10)

    lock, at = threading.Lock(), {}  # the stage lines come from the channel's thread (montecarlo_stage_line)

    def progress(seed: int, r: dict, done: int, total: int) -> None:
        what = f"failed: {r['error']}" if "error" in r else montecarlo_progress(r)
        with lock:
            at[seed] = SEED_DONE
            typer.echo(f"[{done}/{total}] seed {seed}: {what}", err=True)

    def stage_progress(seed: int, stage: str, fraction: float) -> None:
        with lock:
            line = montecarlo_stage_line(at, seed, stage, fraction)
            if line:
                typer.echo(line, err=True)

    mc = run_montecarlo(
        n,
        out,
        scenario=scenario,
        seeds=seed_list,
        duration_s=duration,
        config=cfg,
        sensors=parse_sensors(sensors),
        scheduler=scheduler,
        workers=workers,
        progress=progress,
        overwrite=overwrite,
        start=start,
        stage_progress=stage_progress,
    )
    for est, states in mc.consistency.items():
        parts = ", ".join(f"{k} {100 * v['inside']:.0f} %" for k, v in states.items())
        typer.echo(f"{est}: NEES inside the 95 % bounds over {len(mc.seeds)} runs: {parts}")
    typer.echo(f"wrote {out / 'montecarlo.json'}")
    if mc.failed:
        raise typer.Exit(1)
