"""One self-contained HTML report of a run folder: figures embedded as base64 data URIs, no external links.

Besides the static figures, the interactive sections of :mod:`auvnav.report.interactive` (plotly, its JavaScript
inlined) and a Content-Security-Policy that forbids every fetch (``default-src 'none'``).

The report is rebuilt from the folder alone: ``figures/figures.json`` (what each figure shows, what was omitted and
why), ``metrics.json`` (every estimator) and ``run.json`` (configuration, versions, seed, timings). A small inline
script marks, once the page has loaded, whether every ``<img>`` decoded (``data-loaded`` on each image and
``data-images-ok`` on ``<body>``), so a headless browser can check the rendering.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

from ..errors import DataError
from ..eval import sim3_scale_note
from ..io import read_json_object
from ..io._files import run_folder_hint
from ..io.atomic import atomic_write_text
from ..plot.index import FigureIndex
from .interactive import CSP, CSP_LISTENER, interactive_sections, plots_script

__all__ = ["REPORT_FILE", "REPORT_SIGNATURE", "build_report_html", "write_report"]

REPORT_FILE = "report.html"

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#1b1f23;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em} h2{font-size:1.25em;border-bottom:1px solid #ddd;padding-bottom:.2em;
margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em} th,td{border:1px solid #ccc;padding:.25em .6em}
th{background:#f3f5f7;text-align:left} td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:1.2em 0;padding:.6em;border:1px solid #e3e3e3;border-radius:4px;background:#fafafa}
figure img{max-width:100%;height:auto;display:block;margin:0 auto}
figcaption{font-size:.9em;color:#444;margin-top:.4em} .paper{color:#7a4b00;font-weight:600}
.omitted{color:#666;font-size:.9em} code{background:#f3f3f3;padding:0 .2em}
.plot{width:100%;min-height:300px;margin:.8em 0} tr.fail td{color:#b00020;font-weight:700}
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = document.querySelectorAll('img'); var ok = true;
  imgs.forEach(function (im) {
    var good = im.complete && im.naturalWidth > 0 && im.naturalHeight > 0;
    im.setAttribute('data-loaded', good ? 'yes' : 'no'); ok = ok && good;
  });
  document.body.setAttribute('data-images-ok', ok ? 'yes' : 'no');
  document.body.setAttribute('data-image-count', String(imgs.length));
});
"""

_COLUMNS = (
    ("estimator", "name", None),
    ("reference path (m)", "distance_m", 1),
    ("ATE RMSE (m)", "ate_m", 3),
    ("ATE max (m)", "ate_max_m", 3),
    ("final error (m)", "final_error_m", 3),
    ("drift (% reference path)", "final_drift_pct", 2),
    ("CEP50 (m)", "cep50_m", 3),
    ("CEP95 (m)", "cep95_m", 3),
    ("yaw RMSE (deg)", "yaw_rmse_deg", 2),
)


REPORT_SIGNATURE = b"<title>auvnav report"
"""What every report holds in its first 4 kB (its title, after the CSP header): ``auvnav report --out FILE
--overwrite`` replaces only a file that holds it."""


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def _num(v: Any, digits: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{float(v):.{digits}f}"


def _metrics_section(metrics: dict[str, Any] | None) -> str:
    if not metrics or not metrics.get("estimators"):
        return (
            "<h2>Metrics</h2><p class='omitted'>No metrics: the bundle has neither a truth nor a reference "
            "trajectory to compare with.</p>"
        )
    rows = []
    for m in metrics["estimators"].values():
        cells = []
        for _, key, digits in _COLUMNS:
            if digits is None:
                mark = " <b>(diverged)</b>" if m.get("diverged") else ""
                cells.append(f"<td>{_e(m.get(key, ''))}{mark}</td>")
            else:
                cells.append(f"<td class='num'>{_num(m.get(key), digits)}</td>")
        nees = m.get("nees")
        cells.append(
            f"<td class='num'>{_num(nees['mean'], 2)} (95 % of mean: {_num(nees['mean_bounds'][0], 2)}-"
            f"{_num(nees['mean_bounds'][1], 2)})</td>"
            if nees
            else "<td class='num'>-</td>"
        )
        rpe = m.get("rpe") or []
        cells.append(
            "<td>" + "; ".join(f"{_num(s['length_m'], 0)} m: {_num(s['trans_rmse_pct'], 2)} %" for s in rpe) + "</td>"
        )
        rows.append("<tr>" + "".join(cells) + "</tr>")
    head = "".join(f"<th>{_e(c[0])}</th>" for c in _COLUMNS) + "<th>position NEES (3 DoF)</th><th>RPE</th>"
    diverged_html = "".join(
        f"<p class='warning'>{_e(m.get('name', ''))} diverged: it {_e(m['diverged'])}; its errors measure that, not "
        "a position error.</p>"
        for m in metrics["estimators"].values()
        if m.get("diverged")
    )
    scales = {
        m.get("name", k): m["transform"]["scale"]
        for k, m in metrics["estimators"].items()
        if (m.get("transform") or {}).get("mode") == "sim3"
    }
    scale_note = sim3_scale_note(scales)
    scale_html = f"<p>{_e(scale_note)}.</p>" if scale_note else ""
    nis = metrics.get("nis") or {}
    nis_html = ""
    if nis:
        nrows = "".join(
            f"<tr><td>{_e(k)}</td><td class='num'>{v['n']}</td><td class='num'>{v['dof']}</td>"
            f"<td class='num'>{_num(v['mean'], 2)}</td><td class='num'>{_num(v['mean_bounds'][0], 2)}-"
            f"{_num(v['mean_bounds'][1], 2)}</td><td class='num'>{_num(100 * v['frac_inside_95'], 1)}</td></tr>"
            for k, v in nis.items()
        )
        nis_html = (
            "<p>Fused filter innovations (NIS; a consistent filter has mean = dof and 95 % of samples inside the "
            "95 % chi-square interval):</p><table><tr><th>sensor</th><th>updates</th><th>dof</th><th>mean NIS</th>"
            f"<th>95 % interval of the mean</th><th>% inside 95 %</th></tr>{nrows}</table>"
        )
    return (
        "<h2>Metrics</h2>"
        f"<p>Against <code>{_e(metrics.get('reference', 'truth'))}</code>, alignment "
        f"<code>{_e(metrics.get('alignment', '?'))}</code>. ATE: RMSE of the 3-D position error; reference path: the "
        "reference's 3-D path length over the span evaluated (not the estimate's own, which a filter's small jumps "
        "at each aiding update lengthen); drift: final horizontal error in % of it; CEP: percentiles of the "
        "horizontal error; NEES uses the unaligned error (3 = consistent).</p>"
        f"<table><tr>{head}</tr>{''.join(rows)}</table>" + diverged_html + scale_html + nis_html
    )


def _figure_html(run_dir: Path, fig: Any) -> str:
    path = run_dir / fig.file
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: figure listed in figures.json cannot be read ({exc.strerror or exc})") from None
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise DataError(f"{path}: figure listed in figures.json is not a PNG file")
    uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
    paper = f"<span class='paper'>Paper Fig. {_e(fig.paper_fig)}.</span> " if fig.paper_fig else ""
    return (
        f"<figure><img src='{uri}' alt='{_e(fig.title)}'>"
        f"<figcaption><b>{_e(fig.title)}.</b> {paper}{_e(fig.caption)}</figcaption></figure>"
    )


def _run_section(run: dict[str, Any] | None) -> str:
    if not run:
        return "<h2>Run</h2><p class='omitted'>No run.json in the folder.</p>"
    parts = ["<h2>Run</h2><table>"]
    for k in ("bundle", "bundle_abs", "sensors", "smooth", "primary", "seed", "started_utc", "wall_s"):
        if k in run:
            v = run[k]
            if k == "primary":  # which estimate trajectory.csv / .tum hold, and why
                k, v = "trajectory.csv", run.get("primary_note") or v
            v = ", ".join(v) if isinstance(v, list) else v
            parts.append(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>")
    parts.append("</table>")
    timings = run.get("timings_s") or {}
    if timings:
        parts.append("<table><tr><th>stage</th><th>seconds</th></tr>")
        parts += [f"<tr><td>{_e(k)}</td><td class='num'>{_num(v, 2)}</td></tr>" for k, v in timings.items()]
        parts.append("</table>")
    versions = run.get("versions") or {}
    if versions:
        parts.append(
            "<p class='omitted'>Versions: " + ", ".join(f"{_e(k)} {_e(v)}" for k, v in versions.items()) + "</p>"
        )
    return "".join(parts)


def _notes_section(run: dict[str, Any] | None) -> str:
    notes = (run or {}).get("notes") or []
    if not notes:
        return ""
    used = ", ".join((run or {}).get("sensors") or [])
    head = f"<p>Sensors used by the fused estimate: <code>{_e(used)}</code>.</p>" if used else ""
    return "<h2>Notes</h2>" + head + "<ul>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>"


def build_report_html(run_dir: str | Path) -> str:
    """The report of a run folder as one HTML string (see the module docstring).

    Raises
    ------
    DataError
        The folder does not exist, a JSON file is invalid, or a listed figure is missing or not a PNG.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise DataError(f"{run_dir}: run folder not found")
    index = FigureIndex.read(run_dir)
    metrics = read_json_object(run_dir / "metrics.json")
    run = read_json_object(run_dir / "run.json")
    if not index.figures and metrics is None and run is None:
        raise DataError(f"{run_dir}: no figures/figures.json, metrics.json or run.json ({run_folder_hint(run_dir)})")
    name = (run or {}).get("mission") or run_dir.name
    desc = (run or {}).get("description", "")
    interactive, plots = interactive_sections(run_dir, run)
    body = [
        f"<h1>auvnav report: {_e(name)}</h1>",
        f"<p>{_e(desc)}</p>" if desc else "",
        "".join(
            f"<p class='warning'><b>{_e(n)}</b></p>"
            for n in ((run or {}).get("notes") or [])[:1]
            if str(n).startswith("FUSION LOSES")
        ),
        _metrics_section(metrics),
        interactive,
        _notes_section(run),
        "<h2>Figures</h2>",
    ]
    body += [_figure_html(run_dir, f) for f in index.figures]
    if not index.figures:
        body.append("<p class='omitted'>No figures were drawn.</p>")
    if index.omitted:
        body.append("<h2>Figures left out</h2><ul class='omitted'>")
        for o in index.omitted:
            paper = f" (paper Fig. {_e(o.paper_fig)})" if o.paper_fig else ""
            body.append(f"<li><b>{_e(o.title)}</b>{paper}: {_e(o.reason)}</li>")
        body.append("</ul>")
    body.append(_run_section(run))
    body.append(plots_script(plots))
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        f"<script>{CSP_LISTENER}</script>"
        f"<title>auvnav report: {_e(name)}</title><style>{_CSS}</style>"
        f"<script>{_SCRIPT}</script></head>\n<body>\n" + "\n".join(b for b in body if b) + "\n</body></html>\n"
    )


def write_report(run_dir: str | Path, *, path: str | Path | None = None) -> Path:
    """Write ``run_dir/report.html`` (or ``path``) atomically; returns the path."""
    run_dir = Path(run_dir)
    try:
        text = build_report_html(run_dir)
    except (KeyError, TypeError, AttributeError, IndexError, ValueError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(
            f"{run_dir}: metrics.json, run.json or figures/figures.json does not have the structure auvnav writes "
            f"({type(exc).__name__}: {exc})"
        ) from None
    out = Path(path) if path is not None else run_dir / REPORT_FILE
    atomic_write_text(out, text)
    return out
