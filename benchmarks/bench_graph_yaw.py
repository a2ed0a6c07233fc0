"""The graph's yaw and gyro scale on the simulated pool (issue 15): the graph with its gyro scale variable against
the graph that fixes the scale at the filter's estimate, and the ESKF + RTS, on the same rows and the same start.

    PYTHONPATH=src python benchmarks/bench_graph_yaw.py --seeds 0-9 [--duration 600] [--cache DIR]

The missions, rows and start are ``bench_graph.py --pool``'s: 600 s pool, all sensors with loop closures (the front
ends of ``pipeline.run_mission``), the matched model (compass deviation and gyro scale estimated), every estimator
started from ``campaign.montecarlo.perturbed_start(bundle, config, 1000 + seed)``, NEES at epochs every 2 s from
10 s. The peer is the ESKF + RTS (``run_filter(..., smooth=True)``) on the same rows; ``graph, scale fixed`` is
``GraphConfig(estimate_gyro_scale=False)`` (the graph before the variable), ``graph`` the default (``--start
truth``: every estimator from the truth's first sample instead, as ``bench_graph.py --pool``'s ATE). Per estimator
and seed: horizontal ATE, mean NEES and the share of epochs inside the one-run 95 % bounds per block (position 3,
velocity 3, roll/pitch 2, yaw 1 dof), yaw RMS error and median one-sigma; for the graph its z gyro scale and
marginal sigma against the simulated truth. ``--cache DIR`` keeps each seed's bundle and rows (pickle) so a rerun
skips the front ends (about 3 min of CPU a seed; the pickles hold the camera images, about 1.1 GB a seed).

Two diagnostics of the yaw one-sigma follow per seed. The compass-noise offset: the constant of a least-squares fit
of the simulated compass noise on the deviation's regressors, the one number of the noise that no estimator can
tell from a yaw offset, with its one-sigma and squared z (a smoother at the information bound has a yaw error that
follows it and a yaw NEES about its z^2). The camera rows' yaw error against the simulator's truth,
unconditioned (``cov``, the AHRS term included) and conditioned on the true roll/pitch (``cov_given_rp``, what the
graph uses with ``condition_on_attitude``), as the ratio of the actual mean square error to the declared variance.
"""

from __future__ import annotations

import argparse
import math
import os
import pickle
import time

import numpy as np

from _seeds import parse_seeds as _seeds

BOUNDS = ((0.2158, 9.3484), (0.2158, 9.3484), (0.0506, 7.3778), (0.000982, 5.0239))  # chi2 2.5 / 97.5 %, 3 3 2 1


def _mission(seed: int, duration: float, cache: str | None):
    path = None if cache is None else os.path.join(cache, f"seed{seed}_{int(duration)}.pkl")
    if path is not None and os.path.exists(path):
        with open(path, "rb") as fh:
            return pickle.load(fh)
    from auvnav.config import AuvnavConfig
    from auvnav.fusion import FusionConfig
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    sens = ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera")
    sim = simulate(make_sim_config({"camera": {"fps": 2.0}}, duration_s=duration), seed=seed)
    run = run_mission(sim.bundle, AuvnavConfig(fusion=fcfg), sensors=sens, smooth=True)
    out = (sim.bundle, dict(run.relative), sim)
    if path is not None:
        os.makedirs(cache, exist_ok=True)
        with open(path + ".tmp", "wb") as fh:
            pickle.dump(out, fh)
        os.replace(path + ".tmp", path)
    return out


def _score(traj, tr, tq):
    from auvnav.eval import state_nees
    from auvnav.fusion import interpolate_trajectory
    from auvnav.geometry import interp_rotations, interp_vectors

    e = interpolate_trajectory(traj, tq)
    n = state_nees(e, tr)
    ea = (interp_rotations(tr.t, tr.att, tq) * e.att.inv()).as_rotvec()
    pe = e.pos_n - interp_vectors(tr.t, tr.pos_n, tq)
    return {
        "ate": float(np.sqrt(np.mean(np.sum(pe[:, :2] ** 2, axis=1)))),
        "mean": n.mean(axis=0),
        "inside": np.array([np.mean((n[:, i] >= lo) & (n[:, i] <= hi)) for i, (lo, hi) in enumerate(BOUNDS)]) * 100,
        "yaw_rms_deg": math.degrees(float(np.sqrt(np.mean(ea[:, 2] ** 2)))),
        "yaw_sigma_deg": math.degrees(float(np.median(np.sqrt(e.att_cov[:, 2, 2])))),
        "yaw_err": ea[:, 2],
    }


def _camera_rows(rel, tr) -> str:
    """Actual / declared yaw variance of the camera rows, unconditioned and given the true roll/pitch."""
    from auvnav.geometry import interp_rotations, interp_vectors, wrap_angle
    from auvnav.sensors.attitude import roll_pitch_model
    from auvnav.sensors.relative import relative_motion_model

    parts = []
    for name, rm in sorted(rel.items()):
        if rm.rp_assumed is None or not len(rm):
            continue
        R0 = interp_rotations(tr.t, tr.att, rm.t0).as_matrix()
        R1 = interp_rotations(tr.t, tr.att, rm.t1).as_matrix()
        p0 = interp_vectors(tr.t, tr.pos_n, rm.t0)
        p1 = interp_vectors(tr.t, tr.pos_n, rm.t1)
        e = np.empty(len(rm))
        ec = np.empty(len(rm))
        for j in range(len(rm)):
            h = relative_motion_model(p0[j], R0[j], p1[j], R1[j])[0]
            e[j] = wrap_angle(rm.delta[j, 2] - h[2])
            d = rm.rp_assumed[j] - np.concatenate([roll_pitch_model(R0[j])[0], roll_pitch_model(R1[j])[0]])
            ec[j] = e[j] - rm.rp_jacobian[j, 2] @ d  # the row's yaw error given the true roll/pitch
        parts.append(
            f"{name} {np.mean(e**2) / np.mean(rm.cov[:, 2, 2]):.2f} unconditioned, "
            f"{np.mean(ec**2) / np.mean(rm.cov_given_rp[:, 2, 2]):.2f} given the true roll/pitch"
        )
    return "; ".join(parts)


def _compass_offset(b, sim) -> tuple[float, float]:
    """This seed's compass-noise offset and its one-sigma, rad: the constant of the least-squares fit of the
    compass's noise (heading less the true yaw and the simulated deviation) on the deviation's regressors
    (``1, sin h, cos h, sin 2h, cos 2h``). With the relative yaw known from the gyro and the rows, this is the
    part of the noise that no estimator can tell from a yaw offset: the yaw error's floor, one number per run."""
    from auvnav.geometry import interp_rotations, wrap_angle
    from auvnav.sim.nav import compass_deviation

    h = b.heading
    yaw = interp_rotations(b.truth.t, b.truth.att, h.t).as_euler("ZYX")[:, 0]
    r = wrap_angle(h.yaw - yaw - compass_deviation(yaw, sim.config.heading.deviation_deg))
    A = np.column_stack([np.ones_like(yaw), np.sin(yaw), np.cos(yaw), np.sin(2 * yaw), np.cos(2 * yaw)])
    x = np.linalg.lstsq(A, r, rcond=None)[0]
    sd = math.radians(b.meta.heading.sigma_deg)
    return float(x[0]), float(sd * math.sqrt(np.linalg.inv(A.T @ A)[0, 0]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--cache", default=None, help="folder for each seed's bundle and rows (pickle)")
    ap.add_argument(
        "--start",
        choices=("perturbed", "truth"),
        default="perturbed",
        help="every estimator from the perturbed start (the NEES runs) or from the truth (bench_graph --pool's ATE)",
    )
    a = ap.parse_args()
    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    runs = {"RTS": [], "graph, scale fixed": [], "graph": []}
    offsets: list[float] = []
    for seed in _seeds(a.seeds):
        b, rel, sim = _mission(seed, a.duration, a.cache)
        tr = b.truth
        fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
        init = perturbed_start(b, fcfg, 1000 + seed) if a.start == "perturbed" else None
        tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
        rows = list(rel.values())
        c0 = time.process_time()
        r = run_filter(b, fcfg, sensors=fs, relative=rows, smooth=True, initial=init)
        c1 = time.process_time()
        g0 = run_graph(b, fcfg, sensors=fs, relative=rows, initial=init, graph=GraphConfig(estimate_gyro_scale=False))
        c2 = time.process_time()
        g = run_graph(b, fcfg, sensors=fs, relative=rows, initial=init)
        c3 = time.process_time()
        for key, traj in (("RTS", r.smoothed), ("graph, scale fixed", g0.trajectory), ("graph", g.trajectory)):
            runs[key].append(_score(traj, tr, tq))
        s_true = sim.imu_errors.gyro_scale[2] * 1e6
        print(
            f"seed {seed}: z gyro scale truth {s_true:.0f} ppm, filter {r.options['gyro_scale'][-1, 2] * 1e6:.0f}, "
            f"graph {g.options['gyro_scale'][-1, 2] * 1e6:.0f} +- {g.report.constants_sigma['gyro_scale'][2] * 1e6:.0f}"
            f"; CPU RTS {c1 - c0:.1f} s, graph fixed {c2 - c1:.1f} s, graph {c3 - c2:.1f} s",
            flush=True,
        )
        for key, rs in runs.items():
            s = rs[-1]
            print(
                f"  {key}: ATE {s['ate']:.3f} m; mean NEES {np.round(s['mean'], 2).tolist()}; inside % "
                f"{np.round(s['inside']).astype(int).tolist()}; yaw RMS {s['yaw_rms_deg']:.4f} deg, "
                f"one-sigma {s['yaw_sigma_deg']:.4f} deg",
                flush=True,
            )
        off, off_sd = _compass_offset(b, sim)
        offsets.append((off / off_sd) ** 2)
        print(
            f"  compass-noise offset {math.degrees(off):+.4f} +- {math.degrees(off_sd):.4f} deg (z^2 {offsets[-1]:.2f})"
            f"; graph's mean yaw error {-np.mean(runs['graph'][-1]['yaw_err']) * 180 / math.pi:+.4f} deg (est - true)",
            flush=True,
        )
        print(f"  camera rows' yaw, actual / declared variance: {_camera_rows(rel, tr)}", flush=True)
    seeds = _seeds(a.seeds)
    print()
    head = "| seed | estimator | ATE m | / RTS | NEES % inside: position | velocity | roll/pitch | yaw | yaw mean NEES"
    print(head + " | yaw RMS / one-sigma, deg |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for i, seed in enumerate(seeds):
        for key, rs in runs.items():
            s = rs[i]
            ratio = s["ate"] / runs["RTS"][i]["ate"]
            ins = " | ".join(f"{x:.0f}" for x in s["inside"])
            print(
                f"| {seed} | {key} | {s['ate']:.3f} | {ratio:.2f} | {ins} | {s['mean'][3]:.2f} | "
                f"{s['yaw_rms_deg']:.4f} / {s['yaw_sigma_deg']:.4f} |"
            )
    for key, rs in runs.items():
        ate = np.array([s["ate"] for s in rs])
        ins = np.array([s["inside"] for s in rs])
        ym = np.array([s["mean"][3] for s in rs])
        print(
            f"{key}: median ATE {np.median(ate):.3f} m (graph/RTS median "
            f"{np.median(ate / np.array([s['ate'] for s in runs['RTS']])):.2f}); seeds with every block >= 90 % "
            f"inside: {int((ins >= 90).all(axis=1).sum())} of {len(rs)}; lowest share per block "
            f"{np.round(ins.min(axis=0)).astype(int).tolist()}; yaw mean NEES over seeds {ym.mean():.2f} "
            f"(10-run bounds 0.32-2.05)"
        )
    print(f"compass-noise offset z^2 over seeds: mean {np.mean(offsets):.2f}, per seed {np.round(offsets, 2).tolist()}")


if __name__ == "__main__":
    main()
