"""``auvnav import ping360 LOG.bin`` whose name carries no start time: one warning line, also with ``-q``."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from auvnav.cli import main
from conftest import shared_data


def test_unknown_start_is_a_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = shared_data("ping360") / "20240814-094253162.bin"  # skips without the shared data
    named = tmp_path / "harbour-test.bin"
    shutil.copyfile(src, named)
    assert main(["import", "ping360", str(named), "--out", str(tmp_path / "b"), "-q"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: harbour-test.bin: start time unknown")
    assert "start_unix_s" not in (tmp_path / "b" / "mission.toml").read_text()
    assert main(["import", "ping360", str(src), "--out", str(tmp_path / "c"), "-q"]) == 0
    assert capsys.readouterr().err == ""
