"""The graph backend's speed-related code paths: the peak-memory figure of its report (a planted allocation), and
that the backend no longer traces Python allocations (tracemalloc made the 1 h survey about 20x slower)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.fusion.graph.smoother import peak_rss_mb
from test_fusion_truth import make_bundle


def _rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as fh:
        return next(float(line.split()[1]) / 1024.0 for line in fh if line.startswith("VmRSS:"))


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="Linux /proc only")
def test_peak_rss_sees_a_planted_allocation():
    """An allocation written page by page that takes the resident set 200 MB above the high-water mark raises the
    mark by at least 190 MB (the planted truth; earlier tests may have left the mark above the current RSS)."""
    before = peak_rss_mb()
    assert np.isfinite(before) and before > 0
    mb = max(before - _rss_mb(), 0.0) + 200.0
    a = np.empty(int(mb * 2**20 / 8))
    a[::512] = 1.0  # touch every 4 KiB page
    after = peak_rss_mb()
    del a
    assert after - before >= 190.0


def test_graph_reports_process_peak_without_tracing_allocations(monkeypatch):
    """run_graph starts no tracemalloc session, and its report's peak memory is the process's high-water mark."""
    calls = []
    monkeypatch.setattr(tracemalloc, "start", lambda *a: calls.append(a))
    b = make_bundle(20.0, seed=3)
    before = peak_rss_mb()
    g = run_graph(b, FusionConfig(), graph=GraphConfig(keyframe_s=2.0))
    assert not calls and not tracemalloc.is_tracing()
    # (Linux's RSS counters are cached per thread: the mark may read a fraction of a MB lower later)
    assert before - 2.0 <= g.report.peak_memory_mb <= peak_rss_mb() + 2.0


def test_isam2_callbacks_get_the_held_linearisation_point_not_a_copy():
    """What ``smoother._isam2`` relies on: with a Python reference to iSAM2's linearisation point held, every
    custom-factor callback receives that very object (no copy of the state per call); without it, copies."""
    import gtsam

    def run(hold: bool) -> tuple[int, int, bool]:
        seen: list[object] = []

        def err(this, values, H):
            seen.append(values)  # keep them alive: distinct copies keep distinct ids
            if H is not None:
                H[0] = np.eye(1)
            return values.atVector(1) - 1.0

        isam = gtsam.ISAM2()
        theta = isam.getLinearizationPoint() if hold else None
        for k in range(20):
            g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
            v.insert(100 + k, np.zeros(1))
            if k == 0:
                v.insert(1, np.zeros(1))
                g.add(gtsam.PriorFactorVector(100, np.zeros(1), gtsam.noiseModel.Unit.Create(1)))
            else:
                g.add(gtsam.BetweenFactorVector(100 + k - 1, 100 + k, np.zeros(1), gtsam.noiseModel.Unit.Create(1)))
            g.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [1], err))
            isam.update(g, v)
        assert abs(isam.calculateEstimate().atVector(1)[0] - 1.0) < 1e-9
        return len(seen), len({id(s) for s in seen}), all(s is theta for s in seen)

    n, distinct, same = run(hold=True)
    assert n >= 20 and distinct == 1 and same
    n, distinct, same = run(hold=False)
    assert distinct == n and not same
