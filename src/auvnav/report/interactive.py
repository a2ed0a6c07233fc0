"""The interactive part of the run report: plotly figures, with plotly.js inlined (no network at view time).

Everything is rebuilt from the run folder: the tracks (``estimators/*.csv``, ``truth.csv``), ``georef.json``, the
north-up maps (``maps/*.png`` placed by ``maps/*.tif``'s transform), ``nis/*.csv`` and ``run.json``. Sections:

* **Map**: every estimator over the sonar map and the camera mosaic (pan, zoom, the time, and the latitude and
  longitude when georeferenced, on hover).
* **Errors with +-3 sigma**: each estimator with covariances against the truth, per state (position N/E/D,
  velocity N/E/D, attitude error about N/E/D: roll, pitch and yaw at level), unaligned (the error the covariance
  describes), with its ``+-3 sigma`` band.
* **Consistency**: per-sample NEES (position, velocity, attitude; 3 DoF each) and the filter's NIS per sensor,
  with the two-sided 95 % chi-square interval of a sample, and a verdict on the mean (Bar-Shalom et al. 2001,
  Sec. 5.4.2): shown in red when the mean lies outside the 95 % interval of the mean of ``n`` samples.
* **Sensors**: used by the fused estimate, updates accepted, gated (rejected by the NIS gate), and dropped
  (requested but absent or left out, from the run's notes).

The page carries a strict Content-Security-Policy (``default-src 'none'``: inline scripts and styles and
``data:`` images only), so it cannot fetch anything; a listener counts CSP violations into
``data-csp-violations`` on ``<body>`` and the plot count into ``data-plots``, which the Chromium test reads.
"""

from __future__ import annotations

import base64
import functools
import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..eval import consistency
from ..export import MAPS_DIR, Georef, read_geotiff, run_tracks
from ..geometry import interp_rotations, interp_vectors
from ..io import Column, read_table
from ..types import Trajectory

__all__ = ["CSP", "CSP_LISTENER", "interactive_sections", "plots_script", "plotly_bundle"]

CSP = "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:; font-src data:"
"""The report's Content-Security-Policy: nothing may be fetched."""

_MAX_POINTS = 1500
_COLORS = {
    "truth": "#000000",
    "fused": "#d62728",
    "smoothed": "#1f77b4",
    "ins_only": "#ff7f0e",
    "constant_velocity": "#9467bd",
    "dead_reckoning": "#2ca02c",
    "reference": "#000000",
}
_NIS_SCHEMA = (Column("t_s"), Column("nis"), Column("dof"))

CSP_LISTENER = """
window.auvnavCsp = [];
document.addEventListener('securitypolicyviolation', function (e) {
  window.auvnavCsp.push((e.violatedDirective || '?') + ' ' + (e.blockedURI || ''));
});
"""
"""Counts what the CSP blocked (first script in ``<head>``, so it sees every later attempt)."""

# each plot, then the counts: data-plots = plots whose SVG was drawn, data-csp-violations = blocked requests
_BOOT = """
window.addEventListener('load', function () {
  var specs = JSON.parse(document.getElementById('auvnav-plots').textContent); var drawn = 0;
  specs.forEach(function (s) {
    var el = document.getElementById(s.id);
    try {
      Plotly.newPlot(el, s.data, s.layout, {responsive: true, displaylogo: false, scrollZoom: true});
      if (el.querySelector('.main-svg')) { drawn += 1; }
    } catch (err) { el.setAttribute('data-error', String(err)); }
  });
  document.body.setAttribute('data-plots', String(drawn));
  document.body.setAttribute('data-plots-expected', String(specs.length));
  setTimeout(function () {
    document.body.setAttribute('data-csp-violations', String(window.auvnavCsp.length));
    document.body.setAttribute('data-csp-blocked', window.auvnavCsp.join(' | '));
  }, 500);
});
"""


@functools.lru_cache(maxsize=1)
def plotly_bundle() -> str:
    """plotly.js (the copy the plotly package ships, read once per process), to be inlined."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def _thin(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, _MAX_POINTS)).round().astype(int))


def _f(a: np.ndarray, digits: int = 4) -> list[float | None]:
    return [None if not math.isfinite(v) else round(float(v), digits) for v in np.asarray(a, dtype=float)]


def _color(name: str, k: int) -> str:
    palette = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
    return _COLORS.get(name, palette[k % len(palette)])


def _map_images(run_dir: Path) -> list[dict[str, Any]]:
    imgs = []
    for stem, opacity in (("sonar_map", 1.0), ("camera_mosaic", 0.85)):
        tif, png = run_dir / MAPS_DIR / f"{stem}.tif", run_dir / MAPS_DIR / f"{stem}.png"
        if not (tif.exists() and png.exists()):
            continue
        bands, _, tr, _ = read_geotiff(tif)
        h, w = bands.shape[1:]
        uri = "data:image/png;base64," + base64.b64encode(png.read_bytes()).decode("ascii")
        imgs.append(
            {
                "source": uri,
                "xref": "x",
                "yref": "y",
                "x": tr.c,
                "y": tr.f,
                "sizex": tr.a * w,
                "sizey": -tr.e * h,
                "xanchor": "left",
                "yanchor": "top",
                "sizing": "stretch",
                "layer": "below",
                "opacity": opacity,
                "name": stem,
            }
        )
    return imgs


def _map_plot(tracks: dict[str, Trajectory], georef: Georef, images: list[dict[str, Any]]) -> dict[str, Any]:
    data = []
    for k, (name, tr) in enumerate(tracks.items()):
        i = _thin(len(tr))
        custom: list[list[float | None]] = [[v] for v in _f(tr.t[i], 2)]
        tmpl = f"{name}<br>t %{{customdata[0]}} s<br>north %{{y:.2f}} m, east %{{x:.2f}} m"
        if georef.geodetic:
            lat, lon, _ = georef.ned_to_geodetic(tr.pos_n[i])
            custom = [[c[0], a, b] for c, a, b in zip(custom, _f(lat, 8), _f(lon, 8), strict=True)]
            tmpl += "<br>lat %{customdata[1]:.7f}, lon %{customdata[2]:.7f}"
        data.append(
            {
                "type": "scatter",
                "mode": "lines",
                "name": name,
                "x": _f(tr.pos_n[i, 1], 3),
                "y": _f(tr.pos_n[i, 0], 3),
                "customdata": custom,
                "hovertemplate": tmpl + "<extra></extra>",
                "line": {"color": _color(name, k), "width": 2.5 if name == "truth" else 1.8},
            }
        )
    crs = "local transverse Mercator (WGS 84)" if georef.geodetic else "local engineering frame (no geodetic origin)"
    layout = {
        "title": {"text": f"Tracks over the maps: east/north, m, {crs}"},
        "xaxis": {"title": {"text": "east (m)"}},
        "yaxis": {"title": {"text": "north (m)"}, "scaleanchor": "x", "scaleratio": 1},
        "images": images,
        "height": 640,
        "hovermode": "closest",
        "legend": {"orientation": "h"},
    }
    return {"data": data, "layout": layout}


def _state_errors(est: Trajectory, truth: Trajectory) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times inside the truth and per-state (error (N, 3), sigma (N, 3)) of the estimate."""
    inside = (est.t >= truth.t[0]) & (est.t <= truth.t[-1])
    t = est.t[inside]
    out: dict[str, Any] = {}
    if est.pos_cov_n is not None:
        e = est.pos_n[inside] - interp_vectors(truth.t, truth.pos_n, t)
        out["position (m)"] = (e, np.sqrt(np.diagonal(est.pos_cov_n[inside], axis1=1, axis2=2)), est.pos_cov_n[inside])
    if est.vel_cov_n is not None and est.vel_n is not None and truth.vel_n is not None:
        e = est.vel_n[inside] - interp_vectors(truth.t, truth.vel_n, t)
        out["velocity (m/s)"] = (
            e,
            np.sqrt(np.diagonal(est.vel_cov_n[inside], axis1=1, axis2=2)),
            est.vel_cov_n[inside],
        )
    if est.att_cov is not None and est.att is not None and truth.att is not None:
        e = (interp_rotations(truth.t, truth.att, t) * est.att[inside].inv()).as_rotvec()
        out["attitude (deg)"] = (
            np.degrees(e),
            np.degrees(np.sqrt(np.diagonal(est.att_cov[inside], axis1=1, axis2=2))),
            est.att_cov[inside],
            e,
        )
    return t, out


def _error_plot(name: str, t: np.ndarray, states: dict[str, Any]) -> dict[str, Any]:
    axes = ("north", "east", "down")
    att_names = ("roll (about north)", "pitch (about east)", "yaw (about down)")
    data: list[dict[str, Any]] = []
    layout: dict[str, Any] = {
        "title": {"text": f"{name}: error against time with its +-3 sigma band (unaligned)"},
        "height": 260 * len(states) + 80,
        "showlegend": False,
        "grid": {"rows": len(states), "columns": 3, "pattern": "independent"},
    }
    i = _thin(len(t))
    tt = _f(t[i], 2)
    for r, (label, st) in enumerate(states.items()):
        err, sig = st[0], st[1]
        for c in range(3):
            k = r * 3 + c + 1
            ax = "" if k == 1 else str(k)
            band = 3 * sig[i, c]
            data.append(
                {
                    "type": "scatter",
                    "x": tt + tt[::-1],
                    "y": _f(band) + _f(-band[::-1]),
                    "fill": "toself",
                    "fillcolor": "rgba(31,119,180,0.18)",
                    "line": {"width": 0},
                    "hoverinfo": "skip",
                    "xaxis": f"x{ax}",
                    "yaxis": f"y{ax}",
                }
            )
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": tt,
                    "y": _f(err[i, c], 5),
                    "line": {"color": "#d62728", "width": 1.2},
                    "hovertemplate": "t %{x} s: %{y}<extra></extra>",
                    "xaxis": f"x{ax}",
                    "yaxis": f"y{ax}",
                }
            )
            comp = att_names[c] if label.startswith("attitude") else axes[c]
            layout[f"xaxis{ax}"] = {"title": {"text": "t (s)"} if r == len(states) - 1 else {}}
            layout[f"yaxis{ax}"] = {"title": {"text": f"{label.split(' ')[0]} {comp} {label.split(' ')[1]}"}}
    return {"data": data, "layout": layout}


def _verdict_row(label: str, c: Any) -> str:
    if c is None:
        return ""
    lo, hi = c.mean_bounds
    ok = lo <= c.mean <= hi
    style = "" if ok else " style='color:#b00020;font-weight:700'"
    verdict = "consistent" if ok else ("overconfident" if c.mean > hi else "pessimistic (too large covariance)")
    return (
        f"<tr class='{'ok' if ok else 'fail'}'{style}><td>{_e(label)}</td><td class='num'>{c.n}</td>"
        f"<td class='num'>{c.dof}</td><td class='num'>{c.mean:.3f}</td><td class='num'>{lo:.3f}-{hi:.3f}</td>"
        f"<td class='num'>{100 * c.frac_inside_95:.1f}</td><td>{'' if ok else 'OUTSIDE: '}{verdict}</td></tr>"
    )


def _chi_plot(title: str, series: dict[str, tuple[np.ndarray, np.ndarray, int]]) -> dict[str, Any]:
    from scipy.stats import chi2

    data: list[dict[str, Any]] = []
    for k, (name, (t, v, dof)) in enumerate(series.items()):
        i = _thin(len(t))
        lo, hi = chi2.ppf([0.025, 0.975], dof)
        col = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")[k % 6]
        data.append(
            {
                "type": "scatter",
                "mode": "markers" if len(t) < 400 else "lines",
                "name": f"{name} ({dof} DoF)",
                "x": _f(t[i], 2),
                "y": _f(v[i], 4),
                "marker": {"size": 4, "color": col},
                "line": {"width": 1, "color": col},
            }
        )
        for b in (lo, hi):
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": [float(t[0]), float(t[-1])],
                    "y": [float(b), float(b)],
                    "line": {"dash": "dash", "width": 1, "color": col},
                    "showlegend": False,
                    "hoverinfo": "skip",
                }
            )
    layout = {
        "title": {"text": title},
        "yaxis": {"type": "log", "title": {"text": "normalised squared error"}},
        "xaxis": {"title": {"text": "t (s)"}},
        "height": 380,
    }
    return {"data": data, "layout": layout}


def _read_nis(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = {}
    d = run_dir / "nis"
    if d.is_dir():
        for f in sorted(d.glob("*.csv")):
            c = read_table(f, _NIS_SCHEMA, label=str(f))
            out[f.stem] = (c["t_s"], c["nis"], c["dof"].astype(int))
    return out


def _note_sensor(note: str) -> str:
    """The sensor a run note is about: the text before its colon, without the ``sensor`` of the selection's notes
    (``"sensor dvl: asked for but ..."``, ``"camera: not used ..."``)."""
    return note.split(":")[0].strip().removeprefix("sensor ").strip()


def _sensor_table(run: dict[str, Any]) -> str:
    fusion = run.get("fusion") or {}
    acc, rej, reasons = fusion.get("accepted") or {}, fusion.get("rejected") or {}, fusion.get("reasons") or {}
    used = set(run.get("sensors") or [])
    notes = run.get("notes") or []
    config_sensors = ((run.get("config") or {}).get("run") or {}).get("sensors") or []
    names = list(dict.fromkeys([*config_sensors, *used, *acc, *rej]))
    if not names:
        return "<p class='omitted'>No sensor information in run.json.</p>"
    rows = []
    for s in names:
        dropped = "; ".join(n for n in notes if _note_sensor(n).startswith(s))
        why = ", ".join(f"{k} {v}" for k, v in (reasons.get(s) or {}).items())
        rows.append(
            f"<tr><td>{_e(s)}</td><td>{'yes' if s in used or s in acc else 'no'}</td>"
            f"<td class='num'>{_e(acc.get(s, '-'))}</td><td class='num'>{_e(rej.get(s, '-'))}</td>"
            f"<td>{_e(why)}</td><td>{_e(dropped)}</td></tr>"
        )
    return (
        "<table class='sensors'><tr><th>sensor</th><th>used</th><th>updates accepted</th><th>gated (rejected)</th>"
        "<th>gate reasons</th><th>dropped</th></tr>" + "".join(rows) + "</table>"
    )


def interactive_sections(run_dir: str | Path, run: dict[str, Any] | None) -> tuple[str, list[dict[str, Any]]]:
    """The HTML of the interactive sections and the plot specifications (``{"id", "data", "layout"}``).

    Raises
    ------
    DataError
        A track, map or NIS file of the folder is unreadable.
    """
    run_dir = Path(run_dir)
    plots: list[dict[str, Any]] = []
    parts: list[str] = []

    def add(spec: dict[str, Any]) -> str:
        pid = f"plot{len(plots)}"
        plots.append({"id": pid, **spec})
        return f"<div class='plot' id='{pid}'></div>"

    tracks = run_tracks(run_dir, missing_ok=True)
    georef = Georef.read(run_dir)
    truth = tracks.get("truth")
    if tracks:
        parts.append("<h2>Map</h2>")
        where = (
            f"Georeferenced: origin {georef.lat_deg:.7f}, {georef.lon_deg:.7f} (WGS 84); hover for latitude/longitude."
            if georef.geodetic
            else "No geodetic origin: metres in the mission's local frame."
        )
        parts.append(f"<p>{_e(where)} Drag to pan, scroll to zoom, double-click to reset.</p>")
        parts.append(add(_map_plot(tracks, georef, _map_images(run_dir))))
    verdicts: list[str] = []
    nees_series: dict[str, tuple[np.ndarray, np.ndarray, int]] = {}
    if truth is not None:
        for name, tr in tracks.items():
            if name == "truth":
                continue
            t, states = _state_errors(tr, truth)
            if not states or t.size < 2:
                continue
            if not verdicts:
                parts.append("<h2>Errors with +-3 sigma bands</h2>")
            parts.append(add(_error_plot(name, t, states)))
            for label, st in states.items():
                err = st[3] if len(st) > 3 else st[0]
                cov = st[2]
                nees = np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])
                kind = label.split(" ")[0]
                verdicts.append(_verdict_row(f"NEES {name} {kind}", consistency(nees, 3)))
                if name in ("fused", "smoothed"):
                    nees_series[f"{name} {kind}"] = (t, nees, 3)
    nis = _read_nis(run_dir)
    for sensor, (_t, v, dof) in nis.items():
        for d in np.unique(dof):
            m = dof == d
            label = sensor if np.unique(dof).size == 1 else f"{sensor}/dof{d}"
            verdicts.append(_verdict_row(f"NIS {label}", consistency(v[m], int(d))))
    if nees_series or nis:
        parts.append("<h2>Consistency (NEES, NIS)</h2>")
        parts.append(
            "<p>Each sample against its two-sided 95 % chi-square interval (dashed); the verdict tests the mean of "
            "the n samples against the 95 % interval of a mean of n independent samples (red: outside). Position "
            "NEES uses the full covariance; velocity and attitude NEES use the one-sigma columns of the run's "
            "CSV files (their diagonal).</p>"
        )
        parts.append(
            "<table class='verdicts'><tr><th>check</th><th>n</th><th>DoF</th><th>mean</th>"
            "<th>95 % interval of the mean</th><th>% samples inside 95 %</th><th>verdict</th></tr>"
            + "".join(verdicts)
            + "</table>"
        )
        if nees_series:
            parts.append(add(_chi_plot("NEES of the fused/smoothed estimate per state", nees_series)))
        if nis:
            series = {k: (t, v, int(np.max(d))) for k, (t, v, d) in nis.items()}
            parts.append(add(_chi_plot("NIS of the fused filter per sensor", series)))
    if run:
        parts.append("<h2>Sensors</h2>" + _sensor_table(run))
    return "\n".join(parts), plots


def plots_script(plots: list[dict[str, Any]]) -> str:
    """The ``<script>`` elements: plot data (JSON), plotly.js and the boot script; empty without plots."""
    if not plots:
        return ""
    payload = json.dumps(plots, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return (
        f"<script type='application/json' id='auvnav-plots'>{payload}</script>\n"
        f"<script>{plotly_bundle()}</script>\n<script>{_BOOT}</script>"
    )
