"""``auvnav eval RUN`` without ``--align`` uses the alignment the run's own metrics used (sim3 for a scale-free
camera chain), so it gives back the run's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from auvnav.eval import evaluate_run, write_trajectory_csv
from auvnav.types import Trajectory


def _run(tmp_path: Path, alignment: str | None) -> Path:
    t = np.linspace(0.0, 50.0, 51)
    pos = np.column_stack([0.02 * t, 0.1 * np.sin(t / 8), np.zeros_like(t)])
    d = tmp_path / "run"
    (d / "estimators").mkdir(parents=True)
    write_trajectory_csv(Trajectory(t, pos, name="truth"), d / "truth.csv")
    # a scale-free chain: the path in units of a 1 m floor distance, 3x the metres
    write_trajectory_csv(Trajectory(t, 3.0 * pos, name="fused"), d / "estimators" / "fused.csv")
    if alignment is not None:
        (d / "metrics.json").write_text(json.dumps({"alignment": alignment, "estimators": {}}))
    return d


def test_the_run_alignment_is_the_default(tmp_path):
    ev = evaluate_run(_run(tmp_path, "sim3"))
    assert ev.alignment == "sim3" and ev.metrics[0].ate_m == pytest.approx(0.0, abs=1e-9)


def test_align_overrides_and_no_metrics_falls_back_to_config(tmp_path):
    run = _run(tmp_path, "sim3")
    assert evaluate_run(run, align="se2").metrics[0].ate_m > 0.1
    (run / "metrics.json").unlink()
    assert evaluate_run(run).alignment == "se2"
