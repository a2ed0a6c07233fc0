"""Peak resident memory of a command and every process it starts (its pool workers), summed: measures, never asserts.

``/usr/bin/time -v`` reports the largest single process's peak ("maximum resident set size"), so a run whose pool
workers each hold memory of their own reads smaller than it is. This runs the command, reads every descendant's
``VmHWM`` (its own peak resident set, Linux ``/proc/PID/status``) every ``--every`` seconds while it lives, and
prints the largest single peak, the sum of the peaks (an upper bound of the tree's peak: the processes need not
peak at once), the largest sum of the current ``VmRSS`` seen at one sampling (a lower bound), and the processes
seen. A process that lives shorter than the sampling step may be missed (the count says how many were seen).

    python benchmarks/bench_rss_tree.py -- auvnav run BUNDLE --out RUN --overwrite
    AUVNAV_MALLOC_TUNE=0 python benchmarks/bench_rss_tree.py -- auvnav run BUNDLE --out RUN --overwrite  # the peer
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


def _status_kb(pid: int, key: str) -> int | None:
    """``key`` (``VmHWM``, ``VmRSS``) of ``/proc/PID/status`` in kB, None when the process is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return None


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (``/proc/PID/task/*/children``)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _tree(root: int) -> list[int]:
    seen, todo = [], [root]
    while todo:
        pid = todo.pop()
        seen.append(pid)
        todo += _children(pid)
    return seen


def measure(argv: list[str], every_s: float = 0.05) -> dict:
    """Run ``argv``; the peaks of its process tree (module docstring), in MB (10^6 bytes)."""
    proc = subprocess.Popen(argv)
    hwm: dict[int, int] = {}
    rss_max = 0
    t0 = time.perf_counter()
    while proc.poll() is None:
        now = 0
        for pid in _tree(proc.pid):
            peak, rss = _status_kb(pid, "VmHWM"), _status_kb(pid, "VmRSS")
            if peak is not None:
                hwm[pid] = max(hwm.get(pid, 0), peak)
            now += rss or 0
        rss_max = max(rss_max, now)
        time.sleep(every_s)
    mb = 1024 / 1e6
    return {
        "returncode": proc.returncode,
        "wall_s": time.perf_counter() - t0,
        "processes": len(hwm),
        "largest_peak_mb": max(hwm.values(), default=0) * mb,
        "sum_of_peaks_mb": sum(hwm.values()) * mb,
        "largest_sampled_sum_mb": rss_max * mb,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=float, default=0.05, help="sampling step, s")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")
    a = ap.parse_args()
    argv = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not argv:
        ap.error("no command given (after --)")
    print(json.dumps(measure(argv, a.every)))


if __name__ == "__main__":
    sys.exit(main())
