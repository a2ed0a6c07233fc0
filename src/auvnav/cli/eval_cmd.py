"""``auvnav eval DIR [--truth FILE] [--align ...]``: metrics of every estimator of a run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from . import app


def print_metrics_table(evaluation: Any, *, title: str | None = None) -> None:
    """Print a :class:`~auvnav.eval.RunEvaluation` as a rich table (one row per estimator)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title or f"auvnav metrics (alignment {evaluation.alignment}, reference {evaluation.reference})")
    cols = ("estimator", "distance m", "ATE m", "final err m", "drift %DT", "CEP50 m", "CEP95 m", "yaw deg", "NEES")
    for col in cols:
        table.add_column(col, justify="left" if col == "estimator" else "right", no_wrap=True)
    for m in evaluation.metrics:
        nees = f"{m.nees.mean:.2f}" if m.nees is not None else "-"
        yaw = f"{m.yaw_rmse_deg:.2f}" if m.yaw_rmse_deg is not None else "-"
        table.add_row(
            m.name,
            f"{m.distance_m:.1f}",
            f"{m.ate_m:.3f}",
            f"{m.final_error_m:.3f}",
            f"{m.final_drift_pct:.2f}",
            f"{m.cep50_m:.3f}",
            f"{m.cep95_m:.3f}",
            yaw,
            nees,
        )
    Console(width=max(132, Console().width)).print(table)


@app.command("eval")
def eval_cmd(
    run_dir: Path = typer.Argument(..., help="run folder written by `auvnav run`"),
    truth: Path | None = typer.Option(
        None, "--truth", help="reference: TUM file, trajectory CSV or bundle folder (default DIR/truth.csv)"
    ),
    align: str | None = typer.Option(None, "--align", help="none|se2|posyaw|se3|sim3 (default from config: se2)"),
    config: Path | None = typer.Option(None, "--config", help="configuration TOML ([eval] section)"),
    out: Path | None = typer.Option(None, "--out", "-o", help="folder for the results (default DIR/eval)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav eval folder"),
) -> None:
    """ATE, RPE, final drift, CEP and NEES of every estimator in a run folder; writes DIR/eval/metrics.json.

    The run's own files are never changed: the results go to a new ``eval`` folder inside the run (or to --out).
    """
    from ..config import load_config
    from ..errors import ConfigError
    from ..eval import ALIGNMENTS, METRICS_FILE, evaluate_run, write_metrics_json
    from ..outputs import check_output_dir, output_dir

    if align is not None and align not in ALIGNMENTS:
        raise ConfigError(f"--align: {align!r} is not one of {', '.join(ALIGNMENTS)}")
    # the default folder lies inside the run (which it may); --out must stay clear of the run
    dest, inputs = (run_dir / "eval", (truth, config)) if out is None else (out, (run_dir, truth, config))
    check_output_dir(dest, kind="eval", inputs=inputs, overwrite=overwrite)
    cfg = load_config(config)
    evaluation = evaluate_run(run_dir, truth=truth, config=cfg.eval, align=align)
    with output_dir(dest, kind="eval", command="auvnav eval", inputs=inputs, overwrite=overwrite) as tmp:
        write_metrics_json(evaluation, tmp / METRICS_FILE)
    print_metrics_table(evaluation)
