"""``auvnav report`` as a user runs it (subprocess): rebuilds report.html; bad folders and outputs fail cleanly."""

from __future__ import annotations

from test_cli_e2e_eval import auvnav
from test_report_html import make_run


def test_report_command_rebuilds_the_html(tmp_path):
    run, n = make_run(tmp_path)
    r = auvnav("report", str(run))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(run / "report.html")
    assert (run / "report.html").read_text().count("<img src='data:image/png;base64,") == n
    other = tmp_path / "elsewhere" / "r.html"
    r = auvnav("report", str(run), "--out", str(other))
    assert r.returncode == 0 and other.is_file()


def test_report_command_failures_are_one_line_with_exit_2(tmp_path):
    r = auvnav("report", str(tmp_path / "missing"))
    assert r.returncode == 2
    assert r.stderr.strip() == f"auvnav: error: {tmp_path / 'missing'}: run folder not found"
    run, _ = make_run(tmp_path)
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    r = auvnav("report", str(run), "--out", str(blocker / "r.html"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cannot write" in r.stderr
    assert not (run / "report.html").exists() and blocker.read_text() == "x"
    (run / "metrics.json").write_text("{not json")
    r = auvnav("report", str(run))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "metrics.json: not valid JSON" in r.stderr
    assert not (run / "report.html").exists()
