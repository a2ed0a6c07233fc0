"""Reading a run or export folder as a bundle says what the folder is (a user's easy slip: validate RUN)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from auvnav.errors import DataError
from auvnav.io.bundle import read_meta
from auvnav.outputs import MARKER


def _marked(folder: Path, kind: str, command: str) -> Path:
    folder.mkdir()
    marker = {"auvnav_output": 1, "kind": kind, "command": command, "version": "0", "complete": True}
    (folder / MARKER).write_text(json.dumps(marker))
    return folder


def test_a_run_folder_is_named_as_one(tmp_path: Path) -> None:
    run = _marked(tmp_path / "run", "run", "auvnav run")
    with pytest.raises(DataError, match=r"mission\.toml: not found; .*is auvnav run's output, not a mission bundle"):
        read_meta(run)


def test_a_plain_folder_or_a_bundle_marker_gets_no_hint(tmp_path: Path) -> None:
    (tmp_path / "plain").mkdir()
    for folder in (tmp_path / "plain", _marked(tmp_path / "b", "bundle", "auvnav import stpere")):
        with pytest.raises(DataError) as err:
            read_meta(folder)
        assert str(err.value).endswith("a mission bundle needs a mission.toml")
