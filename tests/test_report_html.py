"""Report: figures drawn from planted trajectories, one self-contained HTML, rendered in headless Chromium."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.eval import evaluate_run, position_errors, write_metrics_json, write_trajectory_csv
from auvnav.plot import (
    FigureEntry,
    FigureIndex,
    MapLayer,
    NisSeries,
    OmittedFigure,
    plot_errors,
    plot_metrics,
    plot_nis,
    plot_trajectories,
)
from auvnav.report import build_report_html, write_report
from auvnav.types import Trajectory

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)


def _traj(name: str, offset: float, sigma: float | None = None) -> Trajectory:
    t = np.linspace(0.0, 60.0, 601)
    pos = np.column_stack([10 * np.sin(t / 10) + offset * t / 60, 0.4 * t, np.full_like(t, 1.5)])
    yaw = np.arctan2(np.gradient(pos[:, 1]), np.gradient(pos[:, 0]))
    cov = None if sigma is None else np.tile(np.eye(3) * sigma**2, (len(t), 1, 1))
    return Trajectory(t, pos, Rotation.from_euler("z", yaw[:, None]), pos_cov_n=cov, name=name)


def make_run(tmp_path: Path) -> tuple[Path, int]:
    run = tmp_path / "run"
    (run / "estimators").mkdir(parents=True)
    truth = _traj("truth", 0.0)
    est = {"fused": _traj("fused", 0.3, 0.2), "ins_only": _traj("ins_only", 4.0)}
    write_trajectory_csv(truth, run / "truth.csv")
    for k, v in est.items():
        write_trajectory_csv(v, run / "estimators" / f"{k}.csv")
    ev = evaluate_run(run)
    write_metrics_json(ev, run / "metrics.json")
    grid = np.random.default_rng(0).random((80, 60))
    layer = MapLayer(grid, (-15.0, 15.0, -2.0, 26.0), label="echo intensity")
    figs = [
        FigureEntry(
            str(
                plot_trajectories(run / "figures" / "map.png", list(est.values()), truth=truth, background=layer)
            ).replace(str(run) + "/", ""),
            "Sonar map with the estimated trajectories",
            "planted",
            "11",
        ),
        FigureEntry(
            str(
                plot_errors(run / "figures" / "err.png", {k: position_errors(v, truth) for k, v in est.items()})
            ).replace(str(run) + "/", ""),
            "Error against time",
            "with 3 sigma",
        ),
        FigureEntry(
            str(
                plot_nis(
                    run / "figures" / "nis.png",
                    {
                        "dvl": NisSeries(np.arange(100.0), np.random.default_rng(1).chisquare(3, 100), 3),
                        "sonar": NisSeries(np.arange(10.0), np.linspace(0.5, 40, 10), 3, np.arange(10) > 7),
                    },
                )
            ).replace(str(run) + "/", ""),
            "NIS",
            "per sensor",
        ),
        FigureEntry(
            str(plot_metrics(run / "figures" / "metrics.png", ev.metrics)).replace(str(run) + "/", ""),
            "Metrics",
            "bars",
        ),
    ]
    FigureIndex(tuple(figs), (OmittedFigure("Camera corners", "the bundle has no camera stream", "2-3"),)).write(run)
    (run / "run.json").write_text(json.dumps({"mission": "planted", "seed": 3, "timings_s": {"fusion": 1.5}}))
    return run, len(figs)


def test_report_is_self_contained_and_lists_every_figure(tmp_path):
    run, n = make_run(tmp_path)
    out = write_report(run)
    text = out.read_text()
    srcs = re.findall(r"<img src='([^']*)'", text)
    assert len(srcs) == n
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    # nothing outside the inlined plotly.js refers to the network, and the page forbids any fetch
    outside_js = re.sub(r"<script>.*?</script>", "", text, flags=re.S)
    assert "http://" not in outside_js and "https://" not in outside_js
    assert not re.search(r"""(src|href)\s*=\s*['"]?(https?:)?//""", outside_js)
    assert "default-src 'none'" in text
    assert "Paper Fig. 11." in text
    assert "the bundle has no camera stream" in text
    assert "ins_only" in text and "fused" in text


def test_report_errors_are_one_line(tmp_path):
    with pytest.raises(DataError, match=r"run folder not found$"):
        build_report_html(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match="is it an auvnav run folder"):
        build_report_html(empty)
    run, _ = make_run(tmp_path)
    (run / "figures" / "nis.png").write_bytes(b"not a png")
    with pytest.raises(DataError, match=r"nis.png: figure listed in figures.json is not a PNG file$"):
        build_report_html(run)


def _dump_dom(html_path: Path, tmp_path: Path) -> str:
    if CHROMIUM is None:
        pytest.skip("headless Chromium is not installed (apt-get install chromium; .ci/run installs it)")
    profile = tmp_path / "chromium-profile"
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=10000",
        "--dump-dom",
        html_path.resolve().as_uri(),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def test_report_renders_in_headless_chromium_with_every_image_loaded(tmp_path):
    run, n = make_run(tmp_path)
    dom = _dump_dom(write_report(run), tmp_path)
    assert 'data-images-ok="yes"' in dom
    assert f'data-image-count="{n}"' in dom
    assert dom.count('data-loaded="yes"') == n


def test_chromium_check_detects_a_broken_image(tmp_path):
    # the checker itself must fail on an image that does not decode (a PNG signature followed by garbage)
    run, n = make_run(tmp_path)
    (run / "figures" / "nis.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    dom = _dump_dom(write_report(run), tmp_path)
    assert 'data-images-ok="no"' in dom
    assert dom.count('data-loaded="yes"') == n - 1
