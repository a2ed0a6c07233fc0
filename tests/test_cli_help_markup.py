"""``--help`` shows the ``[section]`` names of the configuration and mission files (rich markup would eat them)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    ("command", "text"),
    [
        ("eval", "configuration TOML ([eval] section)"),
        ("homography", "TOML configuration file ([vision] section)"),
        ("homography", "The [vision] matcher rule chooses"),
        ("validate", "check its size against [camera] (the pixels"),
    ],
)
def test_help_keeps_section_names(command, text):
    code = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, COLUMNS="250", TERM="dumb", NO_COLOR="1")
    out = subprocess.run([sys.executable, "-c", code, command, "--help"], capture_output=True, text=True, env=env)
    assert out.returncode == 0
    assert text in " ".join(out.stdout.split())
