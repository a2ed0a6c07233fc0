"""The import/simulate progress bars stay off a captured stdout: its first line is the command's summary."""

from __future__ import annotations

from auvnav.cli import main
from conftest import shared_data


def test_simulate_stdout_starts_with_its_summary(tmp_path, capsys):
    assert main(["simulate", "--duration", "2", "--no-camera", "--no-sonar", "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("simulated"), repr(out[:40])  # the transient bar on stdout left a blank first line


def test_ping360_import_stdout_starts_with_its_summary(tmp_path, capsys):
    log = shared_data("ping360") / "20240814-094253162.bin"
    assert main(["import", "ping360", str(log), "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{log}: 145 pings"), repr(out[:40])


def test_ping360_import_says_the_start_time_zone_is_assumed(tmp_path, capsys):
    log = shared_data("ping360") / "20240814-094253162.bin"
    assert main(["import", "ping360", str(log), "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "note: 20240814-094253162.bin: start 2024-08-14T09:42:53.162Z from the file name, taken as UTC" in err
    assert err.count("\n") == 1
