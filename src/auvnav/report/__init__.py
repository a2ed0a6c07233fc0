"""Reports (layer above the pipeline): one self-contained HTML file per run folder.

Public API
----------
``write_report(run_dir, *, path=None) -> Path``
    ``run_dir/report.html`` from ``figures/figures.json``, ``metrics.json`` and ``run.json`` (figures embedded as
    base64 data URIs), plus the interactive plotly sections (:mod:`auvnav.report.interactive`: map, errors with
    +-3 sigma, NEES/NIS verdicts, sensor table), all inlined under a CSP that forbids any request.
``build_report_html(run_dir) -> str``
    The same as a string.
``run_to_folder(bundle, out, *, config=None, sensors=None, smooth=None, progress=None) -> RunResult``
    ``auvnav run``: pipeline + outputs + report into ``out``, atomically.
``demo_to_folder(out, *, duration_s=300, seed=0, config=None, progress=None) -> RunResult``
    ``auvnav demo``: simulate a pool mission into ``out/bundle`` and run it into ``out``, atomically.
``eval_to_folder(est, *, truth=None, save=None, overwrite=False, ...) -> RunEvaluation``
    ``auvnav eval``: evo-style metrics of a trajectory file or run folder; results (JSON, error tables, plots)
    into ``save``, never into the inputs.
"""

from .evaluation import eval_to_folder
from .html import REPORT_FILE, build_report_html, write_report
from .run import DEMO_BUNDLE_DIR, demo_config, demo_to_folder, run_to_folder

__all__ = [
    "DEMO_BUNDLE_DIR",
    "REPORT_FILE",
    "build_report_html",
    "demo_config",
    "demo_to_folder",
    "eval_to_folder",
    "run_to_folder",
    "write_report",
]
