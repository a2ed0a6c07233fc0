"""The graph backend's speed-related code paths: the peak-memory figure of its report (a planted allocation), and
that the backend no longer traces Python allocations (tracemalloc made the 1 h survey about 20x slower)."""

from __future__ import annotations

import tracemalloc

import numpy as np

from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.fusion.graph.smoother import peak_rss_mb
from test_fusion_truth import make_bundle


def test_peak_rss_sees_a_planted_allocation():
    """200 MB written page by page raise the process's high-water mark by at least 190 MB (the planted truth)."""
    before = peak_rss_mb()
    assert np.isfinite(before) and before > 0
    a = np.empty(25_000_000)  # 200 MB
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
