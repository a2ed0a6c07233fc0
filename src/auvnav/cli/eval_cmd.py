"""``auvnav eval EST [--ref REF] [--align ...] [--save DIR]``: evo-style metrics of any trajectory or run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from . import app


def print_metrics_table(evaluation: Any, *, title: str | None = None) -> None:
    """Print a :class:`~auvnav.eval.RunEvaluation` as a rich table (one row per estimator)."""
    from rich.console import Console
    from rich.table import Table

    from ..eval import sim3_scale_note

    table = Table(title=title or f"auvnav metrics (alignment {evaluation.alignment}, reference {evaluation.reference})")
    # the distance is the reference's path length over the evaluated span: the one the drift divides by
    cols = ("estimator", "ref path m", "ATE m", "final err m", "drift %DT", "CEP50 m", "CEP95 m", "yaw deg", "NEES")
    have_pairs = any(m.rpe_pairs is not None for m in evaluation.metrics)
    if have_pairs:
        cols += ("RPE m", "RPE deg")
    for col in cols:
        table.add_column(col, justify="left" if col == "estimator" else "right", no_wrap=True)
    diverged = getattr(evaluation, "diverged", None) or {}
    for m in evaluation.metrics:
        nees = f"{m.nees.mean:.2f}" if m.nees is not None else "-"
        yaw = f"{m.yaw_rmse_deg:.2f}" if m.yaw_rmse_deg is not None else "-"
        row = [
            f"{m.name} (diverged)" if m.name in diverged else m.name,
            f"{m.distance_m:.1f}",
            f"{m.ate_m:.3f}",
            f"{m.final_error_m:.3f}",
            f"{m.final_drift_pct:.2f}",
            f"{m.cep50_m:.3f}",
            f"{m.cep95_m:.3f}",
            yaw,
            nees,
        ]
        if have_pairs:
            p = m.rpe_pairs
            row += [
                f"{p.trans.rmse:.4f}" if p is not None else "-",
                f"{p.rot_deg.rmse:.4f}" if p is not None and p.rot_deg is not None else "-",
            ]
        table.add_row(*row)
    table.caption = "ref path m: the reference's 3-D path length over the span evaluated; drift %DT = final err / it"
    for name, why in diverged.items():
        if any(m.name == name for m in evaluation.metrics):
            table.caption += f"\n{name} diverged: it {why}"  # so its errors are no position error
    note = sim3_scale_note({m.name: m.transform.scale for m in evaluation.metrics if _sim3(m)})
    if note:  # sim3's scale moves the errors (a metric estimate's diverged mark is judged without it)
        table.caption += f"\n{note}"
    Console(width=max(132, Console().width)).print(table)


def _sim3(m: Any) -> bool:
    return m.transform is not None and m.transform.mode == "sim3"


@app.command("eval")
def eval_cmd(
    est: Path = typer.Argument(..., help="estimate: TUM file, trajectory CSV or run folder (every estimator)"),
    ref: Path | None = typer.Option(
        None,
        "--ref",
        "--truth",
        help="reference: TUM file, trajectory CSV, bundle or run folder (default EST/truth.csv for a run folder)",
    ),
    align: str | None = typer.Option(
        None,
        "--align",
        help="none|se2|posyaw|se3|sim3 (default: the one a run folder's metrics.json used, else the config's, se2)",
    ),
    delta: float | None = typer.Option(
        None, "--delta", help="also the evo_rpe-style relative pose error over pairs this far apart"
    ),
    delta_unit: str = typer.Option("f", "--delta-unit", help="unit of --delta: f (frames) or m (path length)"),
    all_pairs: bool = typer.Option(False, "--all-pairs", help="RPE from every start index (evo's --all_pairs)"),
    save: Path | None = typer.Option(
        None,
        "--save",
        "--out",
        "-o",
        help="write metrics.json, error tables and plots into DIR (default for a run folder: RUN/eval with the run's "
        "own alignment, RUN/eval-ALIGN with another --align, e.g. RUN/eval-se3)",
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="replace an earlier auvnav eval folder at --save (the default one is refreshed)"
    ),
    config: Path | None = typer.Option(None, "--config", help="configuration TOML (\\[eval] section)"),
) -> None:
    """ATE, RPE, final drift, CEP and NEES like evo_ape/evo_rpe; the inputs are only read.

    The results go to a folder of their own: --save DIR, or a new folder inside a run folder, one per alignment
    (RUN/eval for the run's own, RUN/eval-se3 for --align se3, ...), so alignments can be compared side by side;
    evaluating a run again refreshes its own default folder, --overwrite replaces an earlier auvnav eval folder at
    --save DIR; a folder of yours is never replaced.
    """
    from ..config import load_config
    from ..errors import ConfigError
    from ..eval import ALIGNMENTS
    from ..outputs import MARKER
    from ..report.evaluation import default_eval_dir, eval_to_folder

    if align is not None and align not in ALIGNMENTS:
        raise ConfigError(f"--align: {align!r} is not one of {', '.join(ALIGNMENTS)}")
    units = {"f": "frames", "frames": "frames", "m": "m"}
    if delta_unit not in units:
        raise ConfigError(f"--delta-unit: {delta_unit!r} is not one of f, m")
    if delta is not None and units[delta_unit] == "frames" and not (delta >= 1 and float(delta).is_integer()):
        raise ConfigError(f"--delta: expected a whole number of frames >= 1 (--delta-unit f), got {delta:g}")
    if delta is not None and not delta > 0:
        raise ConfigError(f"--delta: expected a path length > 0 m (--delta-unit m), got {delta:g}")
    cfg = load_config(config)
    default = default_eval_dir(est, config=cfg.eval, align=align) if save is None and est.is_dir() else None
    refreshed = default is not None and (default / MARKER).is_file()
    evaluation = eval_to_folder(
        est,
        truth=ref,
        save=save,
        overwrite=overwrite,
        config=cfg.eval,
        align=align,
        rpe_delta=delta,
        rpe_unit=units[delta_unit],
        rpe_all_pairs=all_pairs,
        inputs=(config,),
    )
    print_metrics_table(evaluation)
    save = default if default is not None else save
    if save is not None:  # as every command that writes says where (the default is inside the run)
        typer.echo(f"wrote {save}" + (" (replacing the earlier auvnav eval there)" if refreshed else ""))
