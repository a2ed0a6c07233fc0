"""Trajectory evaluation: association, alignment, ATE, RPE, drift, CEP, NEES/NIS, TUM files (layer L5).

Public API
----------
``evaluate(estimate, truth, *, align="se2", rpe_lengths_m=(5, 10, 20, 50), max_gap_s=None, at="auto") -> Metrics``
    Every number for one estimate (``Metrics.to_dict()`` for JSON).
``position_errors(estimate, truth, *, align="none") -> ErrorSeries``
    Error against time with one-sigma bounds (for the error/3-sigma figure).
``consistency(values, dof) -> Consistency | None``
    Chi-square summary of NEES or NIS samples (e.g. the fusion filter's per-sensor NIS arrays).
``associate(estimate, reference, *, at="auto", max_gap_s=None) -> Associated``
    Common-time sampling by interpolation.
``align_points(est_n, ref_n, *, mode) -> AlignmentResult``, ``umeyama(src, dst, *, with_scale)``
    Closed-form none/se2/posyaw/se3/sim3 alignment.
``read_tum(path) -> Trajectory``, ``write_tum(traj, path)``, ``format_tum(traj, *, time_offset_s=None)``
    TUM ``t x y z qx qy qz qw`` files of n-frame positions and ``R_nb``; ``epoch_ns(t, offset_s)`` and
    ``format_tum_times`` give ``t + start_unix_s`` exact to the nanosecond (no float64 noise).
``evaluate_run(run_dir, *, truth=None, config=EvalConfig(), align=None, rpe_delta=None, ...) -> RunEvaluation``
    Every estimator of a run folder (``estimators/*.csv`` or ``trajectory.csv``), or one TUM/CSV trajectory
    file, against ``truth.csv`` or a given TUM/CSV/bundle/run folder; reads only. ``write_metrics_json``.
``resolve_alignment(run_dir, *, config=EvalConfig(), align=None) -> str``
    The alignment ``evaluate_run`` uses: ``align``, else the run folder's own (its ``metrics.json``), else the
    configured one.
``rpe_pairs(ref_pos_n, delta, *, unit, all_pairs)``, ``relative_errors``, ``Stats``, ``PairError``
    The relative pose error over pairs chosen as ``evo_rpe`` chooses them, with evo's statistics.
``read_trajectory_csv``, ``write_trajectory_csv``, ``format_trajectory_csv``, ``load_trajectory``
    The run-folder trajectory CSV (columns in :mod:`auvnav.eval.runfiles`).
``primary_estimate(names)``, ``run_primary(run_json, names)``
    Which estimate is a run's primary one (``smoothed`` when smoothed, else ``fused``): ``trajectory.csv``, the
    sonar map, the camera mosaic and the MCAP's ``/tf`` follow it; a finished folder's from its ``run.json``.
``EvalConfig``, ``RunConfig``
    The ``[eval]`` and ``[run]`` configuration sections.
"""

from .align import AlignmentResult, align_points, umeyama
from .associate import Associated, associate
from .config import ALIGNMENTS, SENSORS, EvalConfig, RunConfig
from .metrics import (
    Consistency,
    ErrorSeries,
    Metrics,
    PairError,
    RpeSegment,
    Stats,
    consistency,
    evaluate,
    position_errors,
    relative_errors,
    rpe,
    rpe_pairs,
    state_nees,
)
from .runfiles import (
    ESTIMATOR_ORDER,
    ESTIMATORS_DIR,
    METRICS_FILE,
    PRIMARY_ORDER,
    TRAJECTORY_FILE,
    TRUTH_FILE,
    RunEvaluation,
    evaluate_run,
    format_trajectory_csv,
    load_trajectory,
    nis_summary,
    primary_estimate,
    read_trajectory_csv,
    resolve_alignment,
    run_primary,
    sim3_scale_note,
    write_metrics_json,
    write_trajectory_csv,
)
from .tum import epoch_ns, format_tum, format_tum_times, read_tum, write_tum

__all__ = [
    "ALIGNMENTS",
    "ESTIMATORS_DIR",
    "ESTIMATOR_ORDER",
    "METRICS_FILE",
    "PRIMARY_ORDER",
    "TRAJECTORY_FILE",
    "TRUTH_FILE",
    "RunEvaluation",
    "evaluate_run",
    "format_trajectory_csv",
    "load_trajectory",
    "nis_summary",
    "primary_estimate",
    "read_trajectory_csv",
    "resolve_alignment",
    "run_primary",
    "sim3_scale_note",
    "write_metrics_json",
    "write_trajectory_csv",
    "SENSORS",
    "AlignmentResult",
    "Associated",
    "Consistency",
    "ErrorSeries",
    "EvalConfig",
    "Metrics",
    "PairError",
    "RpeSegment",
    "Stats",
    "RunConfig",
    "align_points",
    "associate",
    "consistency",
    "evaluate",
    "epoch_ns",
    "format_tum",
    "format_tum_times",
    "position_errors",
    "read_tum",
    "relative_errors",
    "rpe",
    "rpe_pairs",
    "state_nees",
    "umeyama",
    "write_tum",
]
