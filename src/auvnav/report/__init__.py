"""Reports (layer above the pipeline): one self-contained HTML file per run folder.

Public API
----------
``write_report(run_dir, *, path=None) -> Path``
    ``run_dir/report.html`` from ``figures/figures.json``, ``metrics.json`` and ``run.json`` (figures embedded as
    base64 data URIs).
``build_report_html(run_dir) -> str``
    The same as a string.
"""

from .html import REPORT_FILE, build_report_html, write_report

__all__ = ["REPORT_FILE", "build_report_html", "write_report"]
