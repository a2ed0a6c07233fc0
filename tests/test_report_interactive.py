"""The interactive report: plotly inlined, strict CSP, verdicts; rendered in headless Chromium (plots drawn, no
request leaves the page, and the check itself catches a page that tries one)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from auvnav.export import Georef, NorthUpGrid, write_geotiff, write_png
from auvnav.io import format_table
from auvnav.report import build_report_html, write_report
from test_report_html import _dump_dom, make_run


def _interactive_run(tmp_path):
    run, n = make_run(tmp_path)
    (run / "georef.json").write_text(Georef(42.1, 3.1, 0.0, 1.7e9).to_json())
    g = NorthUpGrid(np.random.default_rng(2).random((80, 60)).astype(np.float32), 26.0, -15.0, 0.5)
    write_geotiff(run / "maps" / "sonar_map.tif", g, Georef(42.1, 3.1))
    write_png(run / "maps" / "sonar_map.png", g)
    rng = np.random.default_rng(5)
    t = np.arange(200.0)
    (run / "nis").mkdir()
    (run / "nis" / "dvl.csv").write_text(format_table({"t_s": t, "nis": rng.chisquare(3, 200), "dof": t * 0 + 3}))
    (run / "nis" / "sonar.csv").write_text(format_table({"t_s": t, "nis": 4 * rng.chisquare(3, 200), "dof": t * 0 + 3}))
    return run, n


def test_report_has_plots_verdicts_and_a_strict_csp(tmp_path):
    run, _ = _interactive_run(tmp_path)
    text = build_report_html(run)
    assert "default-src 'none'" in text and "Plotly.newPlot" in text
    # the map, the fused errors (position), NEES and NIS plots
    assert text.count("<div class='plot' id='plot") == 4
    verdicts = {name: cls for cls, name in re.findall(r"<tr class='(ok|fail)'[^>]*><td>([^<]+)</td>", text)}
    assert verdicts["NIS dvl"] == "ok"  # chi-square(3) samples
    assert verdicts["NIS sonar"] == "fail"  # four times too large
    assert verdicts["NEES fused position"] == "fail"  # a 0.3 m drift against a 0.2 m sigma
    assert "OUTSIDE: overconfident" in text


def test_interactive_report_renders_in_chromium_without_any_request(tmp_path):
    run, n = _interactive_run(tmp_path)
    dom = _dump_dom(write_report(run), tmp_path)
    assert 'data-plots="4"' in dom and 'data-plots-expected="4"' in dom
    assert 'data-csp-violations="0"' in dom, re.findall(r'data-csp-blocked="[^"]*"', dom)
    assert 'data-images-ok="yes"' in dom
    assert dom.count('class="main-svg"') >= 4  # plotly drew its SVG layers


def test_chromium_check_catches_a_page_that_reaches_out(tmp_path):
    run, _ = _interactive_run(tmp_path)
    page = write_report(run)
    text = page.read_text().replace("</body>", "<img src='https://example.invalid/x.png' alt='x'></body>")
    page.write_text(text)
    dom = _dump_dom(page, tmp_path)
    m = re.search(r'data-csp-violations="(\d+)"', dom)
    assert m and int(m.group(1)) >= 1
    assert "example.invalid" in dom


@pytest.mark.parametrize("georef", [False, True])
def test_map_hover_has_time_and_lat_lon_when_georeferenced(tmp_path, georef):
    run, _ = make_run(tmp_path)
    if georef:
        (run / "georef.json").write_text(Georef(42.1, 3.1).to_json())
    text = build_report_html(run)
    assert "t %{customdata[0]} s" in text
    assert ("lat %{customdata[1]" in text) is georef


def test_an_unreadable_track_is_an_error_not_a_report_without_a_map(tmp_path):
    from auvnav.errors import DataError

    run, _ = _interactive_run(tmp_path)
    (run / "estimators" / "fused.csv").write_text("t_s,x_m\nnot,a number\n")
    with pytest.raises(DataError, match="fused.csv"):
        build_report_html(run)
