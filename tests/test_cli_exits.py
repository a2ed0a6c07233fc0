"""Exit codes as documented (``auvnav.cli``): 0, 1 internal error or "not found", 2 bad input, 130 interrupted."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auvnav import __version__
from auvnav.cli import main

CLI = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"auvnav {__version__}"


def _planted_bug(*args, **kwargs):
    raise ZeroDivisionError("planted bug")


def test_an_internal_error_is_one_line_exit_1_and_debug_shows_the_traceback(monkeypatch, capsys, example_bundle):
    import auvnav.io

    monkeypatch.setattr(auvnav.io, "read_bundle", _planted_bug)
    assert main(["validate", str(example_bundle)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("auvnav: internal error: ZeroDivisionError: planted bug") and "--debug" in err
    for argv in (["--debug", "validate", str(example_bundle)], ["validate", str(example_bundle), "--debug"]):
        with pytest.raises(ZeroDivisionError, match="planted bug"):
            main(argv)
    monkeypatch.setenv("AUVNAV_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(["validate", str(example_bundle)])


def test_ctrl_c_is_exit_130_with_one_line(monkeypatch, capsys, example_bundle):
    import auvnav.io

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(auvnav.io, "read_bundle", interrupted)
    assert main(["validate", str(example_bundle)]) == 130
    assert capsys.readouterr().err == "auvnav: interrupted; nothing written\n"


def test_homography_exits_1_when_none_is_found(tmp_path, capsys):
    import cv2

    flat = np.full((120, 160), 128, np.uint8)  # no texture: no corner, so no homography
    for name in ("a.png", "b.png"):
        cv2.imwrite(str(tmp_path / name), flat)
    assert main(["homography", str(tmp_path / "a.png"), str(tmp_path / "b.png")]) == 1
    assert "no homography" in capsys.readouterr().out


def _say_alive_after_sigint() -> str:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.2)
    return "alive"


def _ended(p) -> bool:
    """Whether worker process ``p`` has ended. ``is_alive()`` alone can read True for a process that is gone: the
    executor's manager thread and this thread both ``waitpid`` it, and the one that loses gets ECHILD and leaves
    ``returncode`` unset (seen here about 1 run in 4: ``is_alive()`` True, no ``/proc`` entry). The OS decides then."""
    if not p.is_alive():
        return True
    try:
        os.kill(p.pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_workers_ignore_ctrl_c_and_a_failure_ends_them_at_once():
    """The terminal's SIGINT reaches every worker: they leave it to the main process (no traceback from each),
    whose interrupt then ends them without waiting for their tasks."""
    from auvnav.config import AuvnavConfig
    from auvnav.pipeline import worker_pool

    cfg = AuvnavConfig.model_validate({"run": {"workers": 2}})
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), worker_pool(cfg) as pool:
        assert pool is not None
        assert pool.submit(_say_alive_after_sigint).result(timeout=120) == "alive"
        pool.submit(time.sleep, 300)
        procs = list(pool.executor._processes.values())  # the local executor: a ProcessPoolExecutor
        raise KeyboardInterrupt
    for p in procs:  # a loaded machine may take a moment to reap them
        p.join(30)
    assert time.monotonic() - t0 < 120 and procs and all(_ended(p) for p in procs)


@pytest.mark.slow
def test_ctrl_c_during_a_demo_with_workers(tmp_path: Path):
    """The whole process group gets SIGINT mid-run (as from a terminal): exit 130, one line, nothing written."""
    env = dict(os.environ, MPLBACKEND="Agg")
    out = tmp_path / "demo"
    p = subprocess.Popen(
        [sys.executable, "-c", CLI, "demo", "--out", str(out), "--duration", "60"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not any(tmp_path.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(4.0)  # the pool is up and working
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=180)
    assert p.returncode == 130, err
    assert err == "auvnav: interrupted; nothing written\n"
    assert list(tmp_path.iterdir()) == []
