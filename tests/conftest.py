"""Shared test fixtures: the real-data folder (``../shared/data``), skipped with a reason when absent."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


def shared_data(name: str) -> Path:
    """Path of ``../shared/data/<name>``; skips the calling test when it is absent."""
    path = SHARED_DATA / name
    if not path.exists():
        pytest.skip(f"real data {path} is absent (it lives in ../shared/data beside the repository)")
    return path


@pytest.fixture
def data_dir():
    """Fixture form of :func:`shared_data`: ``data_dir("ping360")``."""
    return shared_data


EXAMPLE_BUNDLE = REPO / "examples" / "tiny_bundle"
"""The hand-written example bundle shipped with the repository (imu, dvl, depth, heading, truth; 2 s)."""


@pytest.fixture
def example_bundle() -> Path:
    """Path of ``examples/tiny_bundle`` (always present: it is part of the repository)."""
    return EXAMPLE_BUNDLE


@pytest.fixture
def example_bundle_copy(tmp_path: Path) -> Path:
    """A copy of ``examples/tiny_bundle`` in the test's own folder (``tmp_path / "b"``), free to edit."""
    dest = tmp_path / "b"
    shutil.copytree(EXAMPLE_BUNDLE, dest)
    return dest


_COUNT_COMPILES = r"""
import json as _json
from numba.core import event as _event
_compiled = []
class _Names(_event.Listener):
    def on_start(self, ev):
        _compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
def count_compiles():
    _event.register("numba:compile", _Names())
"""


@pytest.fixture
def run_counting_compiles():
    """Run Python source in a fresh interpreter on a given numba cache, counting what numba compiles.

    ``run(code, cache_dir)`` returns ``(compiled, result)``: the ``__qualname__`` of every function numba compiled
    after the code called ``count_compiles()`` (numba's public ``numba:compile`` event), and the code's variable
    ``result`` (JSON-serialisable, ``None`` when unset). The tree's own ``src`` is first on the path.
    """

    def run(code: str, cache_dir: Path | str) -> tuple[list[str], object]:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir), PYTHONPATH=str(REPO / "src"))
        src = _COUNT_COMPILES + code + '\nprint(_json.dumps([_compiled, globals().get("result")]))\n'
        r = subprocess.run([sys.executable, "-c", src], env=env, capture_output=True, text=True, check=True)
        compiled, result = json.loads(r.stdout.strip().splitlines()[-1])
        return compiled, result

    return run
