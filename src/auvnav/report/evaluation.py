"""``auvnav eval``: evaluate any trajectory file or run folder and write the results into a folder of their own.

The evaluated files are only read: a run folder's own ``metrics.json`` is never rewritten (the run wrote it; a
different reference or alignment goes to a folder of its own). The results folder (``--save DIR``; by default, for
a run folder, ``RUN/eval`` with the run's own alignment and ``RUN/eval-<align>`` with another one, e.g.
``RUN/eval-se3``, so that alignments are compared side by side as with evo's ``-a`` / ``-as``; nothing for a
single file) is an auvnav output of kind ``eval``
(:func:`auvnav.outputs.output_dir`: marker file, ``--overwrite``, atomic swap, never holding an input) and holds

* ``metrics.json``: :meth:`auvnav.eval.RunEvaluation.to_dict`;
* ``errors/<estimator>.csv``: ``t_s, err_north_m, err_east_m, err_down_m, err_m`` (after the alignment) and
  ``sigma_north_m ...`` when the estimate has covariances;
* ``ape.png`` (error norm of every estimator against time) and ``errors.png`` (per axis with +-3 sigma bands).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..eval import (
    METRICS_FILE,
    EvalConfig,
    RunEvaluation,
    evaluate_run,
    position_errors,
    resolve_alignment,
    write_metrics_json,
)
from ..eval.runfiles import FLOOR_UNIT, csv_length_unit
from ..export import diverged_estimators, run_length_unit
from ..io import format_table
from ..io.atomic import atomic_write_text
from ..outputs import check_output_dir, output_dir
from ..plot import plot_error_norms, plot_errors

__all__ = ["DEFAULT_EVAL_DIR", "default_eval_dir", "eval_to_folder"]

DEFAULT_EVAL_DIR = "eval"
"""Where the results of a run folder's evaluation go by default (inside the run, a folder of its own)."""


def default_eval_dir(run_dir: str | Path, *, config: EvalConfig = EvalConfig(), align: str | None = None) -> Path:
    """The default results folder of a run folder's evaluation: ``RUN/eval`` when the alignment is the one the run
    itself used (:func:`auvnav.eval.resolve_alignment` without ``align``), else ``RUN/eval-<align>``."""
    run_dir = Path(run_dir)
    own = resolve_alignment(run_dir, config=config)
    mode = resolve_alignment(run_dir, config=config, align=align)
    return run_dir / (DEFAULT_EVAL_DIR if mode == own else f"{DEFAULT_EVAL_DIR}-{mode}")


def _with_diverged(evaluation: RunEvaluation, est: Path) -> RunEvaluation:
    """``evaluation`` of ``est`` with its diverged estimators (:func:`auvnav.export.diverged_estimators`, the map
    exports' rule) against the mission area its reference spans, each estimate where the alignment of its metrics
    puts it (a metric one after sim3 without the scale, :func:`_scale_free`)."""
    if not evaluation.pairs:
        return evaluation
    tracks = {tr.name: tr for tr, _ in evaluation.pairs}
    tracks["reference"] = evaluation.pairs[0][1]  # the reference, on the first estimate's clock: same positions
    aligned = {m.name: m.transform for m in evaluation.metrics}
    diverged = diverged_estimators(tracks, aligned=aligned, scale_free=_scale_free(est))
    return dataclasses.replace(evaluation, diverged=diverged)


_TUM_UNIT = b"# length unit:"
"""The comment line a scale-free track's TUM file names its unit in (:func:`auvnav.eval.format_tum`)."""


def _scale_free(est: Path) -> bool:
    """Whether the estimates of ``est`` are in a unit of their own, not metres (a scale-free camera chain): a run
    folder's ``run.json`` ``length_unit`` (:func:`auvnav.export.run_length_unit`), a trajectory CSV's ``_fd``
    columns (:func:`auvnav.eval.runfiles.csv_length_unit`), a TUM file's ``# length unit:`` line in its first
    4 KiB (``m`` or none: metres)."""
    if est.is_dir():
        return run_length_unit(est) is not None
    if not est.is_file():
        return False
    if est.suffix.lower() in (".tum", ".txt"):
        with est.open("rb") as f:
            head = f.read(4096).splitlines()
        units = [line[len(_TUM_UNIT) :].strip() for line in head if line.startswith(_TUM_UNIT)]
        return bool(units) and units[0] not in (b"m", b"")
    return csv_length_unit(est) == FLOOR_UNIT


def eval_to_folder(
    est: str | Path,
    *,
    truth: str | Path | None = None,
    save: str | Path | None = None,
    overwrite: bool = False,
    config: EvalConfig = EvalConfig(),
    align: str | None = None,
    rpe_delta: float | None = None,
    rpe_unit: str = "frames",
    rpe_all_pairs: bool = False,
    inputs: tuple[str | Path | None, ...] = (),
) -> RunEvaluation:
    """Evaluate ``est`` (trajectory file or run folder) against ``truth``; with ``save``, write the results there.

    Parameters
    ----------
    est : str or Path
        TUM file, trajectory CSV or run folder (every estimator in it).
    truth : str or Path, optional
        Reference (see :func:`auvnav.eval.evaluate_run`).
    save : str or Path, optional
        Results folder (module docstring); default :func:`default_eval_dir` for a run folder (``est/eval``, or
        ``est/eval-<align>`` for another alignment than the run's own), none for a file. Never an input, inside one
        or holding one (the default inside the run excepted).
    overwrite : bool
        Replace an earlier ``eval`` output at ``save``. The default folder inside a run folder is always refreshed
        when it holds an earlier ``eval`` output (auvnav's own, derived from the run: evaluating the run again
        replaces it); like every output, a folder auvnav did not write is never replaced.
    inputs : sequence of path
        Further inputs the folder must keep clear of (e.g. the configuration file).
    config, align, rpe_delta, rpe_unit, rpe_all_pairs
        As :func:`auvnav.eval.evaluate_run`.

    Returns
    -------
    RunEvaluation

    Raises
    ------
    DataError
        Bad inputs (see :func:`auvnav.eval.evaluate_run`).
    OutputError
        The results folder may not be written there (:func:`auvnav.outputs.check_output_dir`), or cannot be.
    """
    est = Path(est)
    if save is None and est.is_dir():
        save = default_eval_dir(est, config=config, align=align)
        guarded = (truth, *inputs)  # inside the run: allowed for the default only
        # auvnav's own folder inside auvnav's run: a second `auvnav eval RUN` (the table again) refreshes an earlier
        # eval there; a folder auvnav did not write, or another kind's output, is still refused
        overwrite = True
    else:
        guarded = (est, truth, *inputs)
    if save is not None:
        check_output_dir(save, kind="eval", inputs=guarded, overwrite=overwrite)
    kw = {"rpe_delta": rpe_delta, "rpe_unit": rpe_unit, "rpe_all_pairs": rpe_all_pairs}
    evaluation = _with_diverged(evaluate_run(est, truth=truth, config=config, align=align, **kw), est)
    if save is None:
        return evaluation
    out = Path(save)
    mode = evaluation.alignment
    series = {tr.name: position_errors(tr, ref, align=mode, max_gap_s=config.max_gap_s) for tr, ref in evaluation.pairs}
    with output_dir(out, kind="eval", command="auvnav eval", inputs=guarded, overwrite=overwrite) as tmp:
        write_metrics_json(evaluation, tmp / METRICS_FILE)
        for name, s in series.items():
            cols = {"t_s": s.t}
            cols.update(zip(("err_north_m", "err_east_m", "err_down_m"), s.err_n.T, strict=True))
            cols["err_m"] = np.linalg.norm(s.err_n, axis=1)
            if s.sigma_n is not None:
                cols.update(zip(("sigma_north_m", "sigma_east_m", "sigma_down_m"), s.sigma_n.T, strict=True))
            if s.yaw_err is not None:
                cols["err_yaw_rad"] = s.yaw_err
            atomic_write_text(tmp / "errors" / f"{name}.csv", format_table(cols))
        title = f"alignment {mode}"
        plot_error_norms(tmp / "ape.png", series, title=f"position error ({title})")
        plot_errors(tmp / "errors.png", series, title=f"error and 3-sigma ({title})")
    return evaluation
