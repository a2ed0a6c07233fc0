"""Walk every CLI command with a malformed input of each kind: one line on stderr, exit code 2, no traceback.

All cases run in one subprocess (one interpreter start-up) through ``auvnav.cli.main`` as the ``auvnav`` script
calls it, each under a 60 s alarm so that a reader blocking on a FIFO or ``/dev/zero`` fails the walk instead of
hanging it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

DRIVER = r"""
import contextlib, io, json, signal, sys
from auvnav.cli import main

def alarm(*_):
    raise TimeoutError("hung")

signal.signal(signal.SIGALRM, alarm)
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        signal.alarm(60)
        try:
            code = main(argv)
        except BaseException as exc:  # a hang or an escaped exception: both fail the walk
            code = f"{type(exc).__name__}: {exc}"
        finally:
            signal.alarm(0)
    results.append({"argv": argv, "code": code, "stderr": err.getvalue()})
print(json.dumps(results))
"""


def _inputs(tmp: Path) -> dict[str, str]:
    (tmp / "empty.bin").write_bytes(b"")
    (tmp / "garbage.bin").write_bytes(bytes(range(256)) * 8)
    (tmp / "empty-folder").mkdir()
    os.mkfifo(tmp / "fifo")
    (tmp / "text.txt").write_text("not, what, anyone, expects\n1,2\n")
    return {
        "missing": str(tmp / "missing"),
        "empty-file": str(tmp / "empty.bin"),
        "garbage": str(tmp / "garbage.bin"),
        "text": str(tmp / "text.txt"),
        "empty-folder": str(tmp / "empty-folder"),
        "fifo": str(tmp / "fifo"),
        "dev-zero": "/dev/zero",
    }


def _commands(x: str, out: str, bundle: str) -> list[list[str]]:
    return [
        ["validate", x],
        ["run", x, "--out", out],
        ["eval", x],
        ["eval", x, "--ref", x],
        ["export", x, "--format", "geojson", "--out", out],
        ["report", x],
        ["homography", x, x],
        ["import", "stpere", x, "--out", out],
        ["import", "images", x, "--out", out],
        ["import", "roscsv", x, "--map", "eva_auv", "--out", out],
        ["import", "rosbag", x, "--out", out],
        ["import", "ping360", x, "--out", out],
        ["merge", x, x, "--out", out],
        ["run", bundle, "--out", out, "--config", x],
        ["simulate", "--out", out, "--config", x],
        ["demo", "--out", out, "--config", x],
        ["import", "roscsv", bundle, "--map", x, "--out", out],
    ]


def test_every_command_with_every_kind_of_malformed_input(tmp_path: Path, example_bundle: Path) -> None:
    inputs = _inputs(tmp_path)
    out = str(tmp_path / "out")
    cases = []
    for kind, x in inputs.items():
        for argv in _commands(x, out, str(example_bundle)):
            if "--config" in argv and kind in ("empty-file", "empty-folder"):
                continue  # an empty file is a valid (empty) configuration; a folder is tested as every other input
            cases.append(argv)
    env = dict(os.environ, MPLBACKEND="Agg", COLUMNS="160")
    r = subprocess.run(
        [sys.executable, "-c", DRIVER, json.dumps(cases)], capture_output=True, text=True, timeout=1200, env=env
    )
    assert r.returncode == 0, r.stderr[-3000:]
    results = json.loads(r.stdout.strip().splitlines()[-1])
    bad = [
        (res["argv"], res["code"], res["stderr"])
        for res in results
        if res["code"] != 2
        or res["stderr"].count("\n") != 1
        or "Traceback" in res["stderr"]
        or not res["stderr"].startswith(("auvnav: error: ", "Usage:", "Error:"))
    ]
    if os.environ.get("AUVNAV_WALK_SHOW"):
        print("\n".join(f"{res['argv'][:2]} {res['code']} {res['stderr'].strip()[:150]}" for res in results))
    assert not bad, "\n".join(f"{a} -> {c}: {e!r}" for a, c, e in bad[:20])
    assert len(results) == len(cases) > 100
    assert not Path(out).exists()  # nothing written by any of them
