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


def test_overwrite_replaces_a_report_but_never_a_users_own_html(tmp_path, capsys):
    """``report --out mine.html --overwrite`` replaced any .html file, a user's hand-written page too; now only a
    file that holds the report's signature (its title, in the first 4 kB) is replaced."""
    from auvnav.cli import main
    from auvnav.report.html import REPORT_SIGNATURE

    run, _ = make_run(tmp_path)
    mine = tmp_path / "notes.html"
    mine.write_text("<html><title>my dive notes</title></html>")
    assert main(["report", str(run), "--out", str(mine), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{mine}: already exists and is not an HTML file auvnav wrote" in err
    assert mine.read_text() == "<html><title>my dive notes</title></html>"
    ours = tmp_path / "r.html"
    assert main(["report", str(run), "--out", str(ours)]) == 0
    assert REPORT_SIGNATURE in ours.read_bytes()[:4096]
    assert main(["report", str(run), "--out", str(ours), "--overwrite"]) == 0  # its own report: replaced
    mine_toml = tmp_path / "mine.toml"
    mine_toml.write_text("[fusion]\n")
    assert main(["config", "dump", "--out", str(mine_toml), "--overwrite"]) == 2
    assert mine_toml.read_text() == "[fusion]\n"
    assert main(["config", "dump", "--out", str(tmp_path / "d.toml")]) == 0
    assert main(["config", "dump", "--out", str(tmp_path / "d.toml"), "--overwrite"]) == 0
