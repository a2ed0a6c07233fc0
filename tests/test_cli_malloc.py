"""The command line keeps glibc's heap between calls (auvnav._malloc), its own and its pool workers', and only
there: not in a host program, not in the programs it starts.

glibc has no getter for its thresholds, so the tests watch what they change: a 16 MiB array allocated and freed
twice faults its pages in again on the second time under glibc's defaults (it was mapped and unmapped), and not
with the heap kept. Each case runs in its own interpreter, so that this process's allocator is never touched; the
pool cases read the probe from a real spawned worker of :func:`auvnav.executor.open_pool`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from auvnav import _malloc

SRC = str(Path(__file__).resolve().parents[1] / "src")

# minor page faults of allocating, filling and freeing a 16 MiB array, twice; and the process's MALLOC_ variables
_CYCLE = """
import os, resource
import numpy as np

def cycle():
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(2 << 20)
    del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0

def probe():
    faults = [cycle(), cycle()]
    return {"faults": faults, "env": {k: v for k, v in os.environ.items() if k.startswith("MALLOC_")}}
"""

_PROBE = "import json, sys\n" + _CYCLE + "\nSETUP\nprint(json.dumps(probe()))\n"

_ENTRY = "sys.argv = ['auvnav', '--version']\nfrom auvnav.cli import main\nmain()"


def _run(script: str, **env: str) -> dict:
    """Run ``script`` in a fresh interpreter with ``env`` added to a clean environment; its last line, as JSON."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != _malloc.TUNE_ENV}
    base.pop("GLIBC_TUNABLES", None)
    base["PYTHONPATH"] = SRC + os.pathsep + base.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, "-c", script], env={**base, **env}, capture_output=True, text=True, check=True, timeout=120
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def _probe(setup: str = "", **env: str) -> dict:
    """The probe in a fresh interpreter after ``setup``."""
    return _run(_PROBE.replace("SETUP", setup), **env)


def _in_worker(tmp_path: Path, setup: str = "", pool: str = "open_pool") -> dict:
    """The probe in a spawned worker of a fresh interpreter's pool, opened after ``setup``: ``open_pool``
    (:mod:`auvnav.executor`'s local pool, two workers) or ``camera`` (the camera simulator's pool initializer)."""
    (tmp_path / "malloc_probe.py").write_text(_CYCLE)
    if pool == "open_pool":
        body = (
            "from auvnav.executor import open_pool\n"
            "with open_pool(workers=2) as pool:\n"
            "    assert pool is not None and pool.kind == 'local'\n"
            "    got = pool.submit(malloc_probe.probe).result()\n"
        )
    else:
        body = (
            "import multiprocessing\nfrom concurrent.futures import ProcessPoolExecutor\n"
            "from auvnav._malloc import worker_tuning\nfrom auvnav.sim import camera\n"
            "ctx = multiprocessing.get_context('spawn')\n"
            "with ProcessPoolExecutor(1, mp_context=ctx, initializer=camera._worker_init,"
            " initargs=({}, worker_tuning())) as ex:\n"
            "    got = ex.submit(malloc_probe.probe).result()\n"
        )
    script = f"import json, sys\nsys.path.insert(0, {str(tmp_path)!r})\nimport malloc_probe\n{setup}\n{body}"
    return _run(script + "print(json.dumps(got))\n")


glibc = pytest.mark.skipif(not _malloc._is_glibc(), reason="glibc's allocator only")


@glibc
def test_cli_entry_keeps_the_heap_and_exports_nothing():
    plain = _probe()
    tuned = _probe(_ENTRY)
    # the defaults: the second array faults its pages in again (mapped anew); kept: it reuses the first's
    assert tuned["faults"][1] * 4 < plain["faults"][1]
    assert tuned["faults"][1] * 4 < tuned["faults"][0]
    assert tuned["env"] == {} and plain["env"] == {}  # no MALLOC_ variable for the programs it starts


@glibc
def test_a_program_the_cli_starts_keeps_glibc_s_defaults():
    # a child program started after the entry's setup (a user's tool, a shell command) got the exported MALLOC_
    # aliases; it now inherits nothing and re-faults as without auvnav
    child = (
        _ENTRY + "\nimport subprocess\n"
        "r = subprocess.run([sys.executable, '-c', " + repr(_PROBE.replace("SETUP", "")) + "], capture_output=True, "
        "text=True, check=True)\nprint(r.stdout.strip().splitlines()[-1])\nsys.exit(0)"
    )
    tuned = _probe(_ENTRY)
    started = _probe(child)
    assert started["env"] == {}
    assert started["faults"][1] > 4 * tuned["faults"][1]


@glibc
def test_the_pool_workers_keep_the_heap(tmp_path):
    """A real spawned worker of the local pool (where the sonar's pairs run) opened by the ``auvnav`` program keeps
    its heap, by its initializer, with no MALLOC_ variable in its environment; one opened by a host program that
    only imports auvnav keeps glibc's defaults. The camera simulator's pool initializer does the same."""
    tuned = _in_worker(tmp_path, _ENTRY)
    hosted = _in_worker(tmp_path)
    assert tuned["env"] == {} and hosted["env"] == {}
    assert tuned["faults"][1] * 4 < hosted["faults"][1]
    assert tuned["faults"][1] * 4 < tuned["faults"][0]
    camera = _in_worker(tmp_path, _ENTRY, pool="camera")
    assert camera["env"] == {} and camera["faults"][1] * 4 < hosted["faults"][1]


@glibc
def test_main_with_argv_leaves_the_host_process_alone():
    hosted = _probe("from auvnav.cli import main\nmain(['--version'])")
    plain = _probe()
    assert hosted["env"] == {}
    assert hosted["faults"][1] * 4 > plain["faults"][1]  # the defaults' re-faulting, as without auvnav
    assert _run(
        "from auvnav.cli import main\nmain(['--version'])\nfrom auvnav._malloc import worker_tuning\n"
        "import json\nprint(json.dumps({'w': list(worker_tuning())}))"
    ) == {"w": []}


@glibc
@pytest.mark.parametrize("off", ["0", "off", "False"])
def test_opt_out_leaves_the_defaults(off):
    opted = _probe(_ENTRY, **{_malloc.TUNE_ENV: off})
    tuned = _probe(_ENTRY)
    assert opted["env"] == {}
    assert opted["faults"][1] > 4 * tuned["faults"][1]


@glibc
def test_the_users_malloc_variables_win():
    # the user's own setting (here: the defaults' 128 KiB trim threshold, written out) is kept, nothing added
    mine = _probe(_ENTRY, MALLOC_TRIM_THRESHOLD_="131072")
    tuned = _probe(_ENTRY)
    assert mine["env"] == {"MALLOC_TRIM_THRESHOLD_": "131072"}
    assert mine["faults"][1] > 4 * tuned["faults"][1]


@pytest.mark.parametrize(
    "env",
    [
        {_malloc.TUNE_ENV: "0"},
        {"MALLOC_ARENA_MAX": "2"},
        {"MALLOC_TOP_PAD_": "0"},
        {"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=0"},
    ],
)
def test_skipped_without_calling_the_c_library(monkeypatch, env):
    def no_call(*args, **kwargs):
        raise AssertionError("ctypes.CDLL called")

    monkeypatch.setattr("ctypes.CDLL", no_call)
    environ = dict(env)
    assert _malloc.tune_malloc(environ) is False
    assert environ == env and _malloc.worker_tuning() == ()


def test_no_glibc_does_nothing_and_raises_nothing(monkeypatch):
    # musl / macOS / Windows: no C library to load, or one without mallopt, or no CS_GNU_LIBC_VERSION
    import ctypes

    monkeypatch.setattr(_malloc, "_is_glibc", lambda: True)

    def fails(*args, **kwargs):
        raise OSError("no libc")

    monkeypatch.setattr(ctypes, "CDLL", fails)
    environ: dict[str, str] = {}
    assert _malloc.tune_malloc(environ) is False
    assert environ == {}

    class NoMallopt:
        def __init__(self, *args, **kwargs):
            pass

        def __getattr__(self, name):
            raise AttributeError(name)

    monkeypatch.setattr(ctypes, "CDLL", NoMallopt)
    assert _malloc.tune_malloc(environ) is False
    assert environ == {}

    monkeypatch.undo()

    def no_confstr(name):
        raise ValueError("unrecognized configuration name")

    monkeypatch.setattr(os, "confstr", no_confstr)
    monkeypatch.setattr(ctypes, "CDLL", fails)
    assert _malloc._is_glibc() is False
    assert _malloc.tune_malloc(environ) is False
    assert environ == {}
