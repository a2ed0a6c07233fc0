"""Accuracy with USBL position fixes: the simulated pool mission with a USBL fix every 10 s (range-dependent
noise, 5 % outliers, 10 % dropouts: the simulator's defaults), through the IMU-aided ESKF and the no-IMU DVL dead
reckoning, each with and without the fixes; ATE against the truth (no alignment: the fixes make the position
absolute) and how many fixes the gate refused (against the simulator's own list of outliers).

    python benchmarks/bench_position.py [--duration 600] [--seeds 0-4] [--rate 0.1]

The peer is the same estimator without the fixes (the seam's claim is that the fixes bound the error, and that
the gate refuses the outliers and little else).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _seeds import parse_seeds as _seeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--rate", type=float, default=0.1, help="USBL fix rate, Hz")
    a = ap.parse_args()

    from auvnav.eval import evaluate
    from auvnav.fusion import build_problem, estimate
    from auvnav.sim import make_sim_config, simulate
    from auvnav.sim.nav import simulate_usbl

    rows = []
    for seed in _seeds(a.seeds):
        cfg = make_sim_config(
            {"sonar": {"enabled": False}, "camera": {"enabled": False}, "usbl": {"enabled": True, "rate_hz": a.rate}},
            duration_s=a.duration,
        )
        sim = simulate(cfg, seed=seed)
        b = sim.bundle
        # the simulator's outlier flags of the same fixes (same generator stream)
        children = np.random.SeedSequence(seed).spawn(10)
        _, _, outlier = simulate_usbl(sim.truth, cfg.usbl, np.random.default_rng(children[9]))
        out = {"seed": seed, "fixes": len(b.position), "outliers": int(outlier.sum())}
        for label, backend, sensors in (
            ("eskf", "eskf", ["imu", "dvl", "depth", "heading", "attitude"]),
            ("eskf+usbl", "eskf", ["imu", "dvl", "depth", "heading", "attitude", "position"]),
            ("dr", "dead_reckoning", ["dvl", "depth", "heading", "attitude"]),
            ("dr+usbl", "dead_reckoning", ["dvl", "depth", "heading", "attitude", "position"]),
        ):
            t0 = time.perf_counter()
            res = estimate(build_problem(b, sensors=sensors), backend=backend)
            dt = time.perf_counter() - t0
            m = evaluate(res.trajectory, b.truth, align="none")
            out[label] = m.ate_m
            out[label + "_s"] = dt
            if "position" in sensors:
                gated_t = res.rejected_t.get("position", np.zeros(0))
                hit = np.isin(np.round(gated_t, 6), np.round(b.position.t[outlier], 6))
                out[label + "_gated"] = int(gated_t.size)
                out[label + "_gated_outliers"] = int(hit.sum())
        rows.append(out)
        print(
            f"seed {seed}: {out['fixes']} fixes ({out['outliers']} outliers) | ATE eskf {out['eskf']:.3f} m, "
            f"+usbl {out['eskf+usbl']:.3f} m (gated {out['eskf+usbl_gated']}, of them outliers "
            f"{out['eskf+usbl_gated_outliers']}) | dr {out['dr']:.3f} m, +usbl {out['dr+usbl']:.3f} m "
            f"(gated {out['dr+usbl_gated']}, outliers {out['dr+usbl_gated_outliers']})",
            flush=True,
        )
    for k in ("eskf", "eskf+usbl", "dr", "dr+usbl"):
        v = np.array([r[k] for r in rows])
        print(f"{k:10s} ATE median {np.median(v):.3f} m, max {v.max():.3f} m over {len(v)} seeds")


if __name__ == "__main__":
    main()
