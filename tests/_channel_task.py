"""A task for the progress-channel test on Dask (``tests/test_executor_dask.py``), in a module of its own with light
imports: the scheduler and the workers import it by name (the cluster's PYTHONPATH holds this folder)."""

from __future__ import annotations

import time
from pathlib import Path


def echo_task(k: int, flag_dir: str, send) -> bool:
    """Send ``[k, "start"]``, wait until the parent's sink has it (it writes ``ack-k``), then send five steps:
    True when the message came back while this task was still running."""
    send([k, "start", 0.0])
    flag = Path(flag_dir) / f"ack-{k}"
    deadline = time.monotonic() + 120
    while not flag.exists():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    for i in range(5):
        send([k, "step", float(i)])
    return True
