"""iSAM2's update schedules on the simulated survey (issue 15): solve CPU and distance to the batch solution.

    PYTHONPATH=src python benchmarks/bench_graph_isam2.py [--duration 600] [--seed 0] [--schedules "1,1 10,5"]

The survey scenario (lawnmower, IMU + DVL + depth + compass + AHRS, sonar and camera off), simulated with
``auvnav.sim``. The peer is the batch Levenberg-Marquardt graph (``GraphConfig(solver="lm")``) on the same bundle,
in the same process; each schedule ``batch,skip`` runs ``run_graph(..., GraphConfig(solver="isam2"))`` with
``smoother._isam2``'s ``batch`` keyframes per update and relinearisation checked every ``skip`` updates (``1,1``:
one update per keyframe, checked at each: the schedule before 15m; ``10,5``: the default). Printed per schedule:
the backend's process CPU, its solve stage's, the largest position and relative position-covariance distance to
the batch solution, and the ratio of the solve CPU to the batch LM's.
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="survey length, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--schedules", default="1,1 10,5", help="space-separated batch,skip pairs")
    args = ap.parse_args()

    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph
    from auvnav.fusion.graph import smoother as S
    from auvnav.sim import make_sim_config, simulate

    scfg = make_sim_config(
        {"scenario": "survey", "sonar": {"enabled": False}, "camera": {"enabled": False}}, duration_s=args.duration
    )
    bundle = simulate(scfg, seed=args.seed).bundle
    c0 = time.process_time()
    lm = run_graph(bundle, FusionConfig(), graph=GraphConfig(solver="lm"))
    lm_cpu, lm_solve = time.process_time() - c0, lm.report.timings_s["solve_cpu"]
    print(f"survey {args.duration:.0f} s, seed {args.seed}, {lm.report.keyframes} keyframes")
    print(
        "| solver | backend CPU (s) | solve CPU (s) | solve / LM's | max position to LM (m) | covariance to LM (rel) |"
    )
    print("|---|---|---|---|---|---|")
    print(f"| batch LM (peer) | {lm_cpu:.2f} | {lm_solve:.2f} | 1.0x | - | - |")
    orig = S._isam2
    try:
        for sched in args.schedules.split():
            batch, skip = (int(x) for x in sched.split(","))
            S._isam2 = functools.partial(orig, batch=batch, skip=skip)
            c0 = time.process_time()
            r = run_graph(bundle, FusionConfig(), graph=GraphConfig(solver="isam2"))
            cpu, solve = time.process_time() - c0, r.report.timings_s["solve_cpu"]
            dp = np.abs(r.trajectory.pos_n - lm.trajectory.pos_n).max()
            c_lm = lm.trajectory.pos_cov_n
            dc = np.abs(r.trajectory.pos_cov_n - c_lm).max() / np.abs(c_lm).max()
            print(
                f"| iSAM2, {batch} keyframes per update, relinearisation every {skip} | {cpu:.2f} | {solve:.2f} "
                f"| {solve / lm_solve:.1f}x | {dp:.2e} | {dc:.1e} |"
            )
    finally:
        S._isam2 = orig


if __name__ == "__main__":
    main()
