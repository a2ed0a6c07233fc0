"""When the local pool may spawn workers (``executor._spawn_is_safe``): a spawned process imports the caller's main
module again, unless it is a package's ``__main__.py``, which ``multiprocessing.spawn`` never runs again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")

_MAIN = """
import json, os
from auvnav.executor import open_pool

print("main ran", flush=True)
with open_pool(workers=2) as pool:
    pids = sorted({pool.submit(os.getpid).result() for _ in range(4)}) if pool is not None else []
print(json.dumps({"pool": pool is not None, "workers": len(pids), "me": os.getpid() in pids}))
"""


def _run(tmp_path: Path, argv: list[str]) -> tuple[list[str], dict]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, *argv], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    return lines, json.loads(lines[-1])


def test_python_m_package_uses_the_pool_and_runs_its_main_once(tmp_path):
    """``python -m auvnav run ...`` ran everything in one process: its ``__main__.py`` has no ``__main__`` guard
    in its text, so the pool took it for an unguarded script, which it is not (spawn never re-runs a package's
    ``__main__``). A package run with ``-m`` now gets its workers, and its main runs once."""
    (tmp_path / "pkgx").mkdir()
    (tmp_path / "pkgx" / "__init__.py").write_text("")
    (tmp_path / "pkgx" / "__main__.py").write_text(_MAIN)
    lines, got = _run(tmp_path, ["-m", "pkgx"])
    assert lines.count("main ran") == 1
    assert got["pool"] and got["workers"] >= 1 and not got["me"]


def test_an_unguarded_script_still_runs_in_process(tmp_path):
    (tmp_path / "script.py").write_text(_MAIN)
    lines, got = _run(tmp_path, ["script.py"])
    assert lines.count("main ran") == 1 and not got["pool"]
