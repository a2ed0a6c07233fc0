"""Denser camera loop closures for the factor graph on the simulated pool (issue 15): the graph given the loops of
``[vision] loop_spacing_s`` S, the ESKF + RTS its 10 s set.

    PYTHONPATH=src python benchmarks/bench_loop_density.py --seeds 0-9 --cache DIR --loops LDIR
    PYTHONPATH=src python benchmarks/bench_loop_density.py --seeds 10-19 --cache DIR --loops LDIR --spacings 2 --nees
    PYTHONPATH=src python benchmarks/bench_loop_density.py --seeds 0-9 --cache DIR --loops L --spacings 2 --nees-average
    PYTHONPATH=src python benchmarks/bench_loop_density.py --seeds 0-9 --cache DIR --loops L --spacings 2 \
        --registered-at 2 --floor 0.01,0 --nees-average

The 10 s spacing exists for the ESKF: each closure keeps a filter clone alive until it is used (O(n^2) in the
clones), while the graph's cost grows with the factors only. Each seed's front-end rows (sonar, camera odometry and
the pipeline's 10 s loops) are ``bench_graph_scale._front``'s (the same calls as ``bench_graph.py --pool``; cached
with ``--cache``); the loops at spacing 0 are registered again here as the pipeline's loop stage registers them
(``pipeline.stages._loops``: the prior aided-INS pass, ``vision.camera_loop_pairs``, ``camera_relative_motions``
with ``pair_frames``), on the seed's bundle simulated again with its images, and kept in ``--loops LDIR``
(``s{seed}_sp0.pkl``; about 2-3 minutes per seed; ``--registered-at 2`` registers only the 2 s set,
``s{seed}_sp2.pkl``, a quarter of the pairs). A loop pair depends only on its later frame (the earliest
visit's best frame) and each registration only on its two frames, so the set at spacing S is the greedy subset
of the spacing-0 pairs that the search's own rule takes (a pair whose registration failed still takes its slot);
at S = 10 it is checked to equal the cached rows exactly.

Per seed: the ESKF + RTS on the cached rows (10 s loops), then per spacing the graph (default settings, all rows,
the camera loops replaced): horizontal ATE and graph / RTS, the loops found and kept, how many the loop kernel
down-weighted, the kept loops' whitened residual chi^2 per dof at the solution, the loops' own errors against the
truth (``bench_graph_scale.planted_rows``: exact given the AHRS; ``cov_given_rp``-whitened chi^2 / 3, median and the
mean over the kept ones), the DVL scale and the graph's wall time (loaded); with ``--nees`` the NEES (% of epochs
inside the one-run 95 % bounds: position / velocity / roll-pitch / yaw) of the graph from
``perturbed_start(1000 + seed)``; with ``--nees-average`` (implies ``--nees``) also, per spacing, the NEES of the
M-run average over the M seeds against its M-run 95 % bounds (``bench_graph._print_nees``, as ``bench_graph.py
--pool`` and ``bench_graph_tracks.py --nees`` print it); with ``--rts-dense`` the ESKF + RTS given the same denser
loops too. With ``--floor S1,S2,...`` also the graph with ``GraphConfig.floor_heights`` at each seabed figure
``floor_sigma_m_per_sqrt_m`` (0: a flat floor), its camera rows' ``RelativeMotions.height`` recomputed where the
cached rows lack it (:func:`with_heights`); ``--no-default`` leaves out the default graph (its figures are then
those of an earlier log); ``--graph K=V,...`` also the graph with those ``GraphConfig`` settings (e.g.
``correlate_heights=true``, ``loop_kernel=huber``). Then per spacing and graph the median of the per-seed graph /
RTS ratios and the ratio of the median ATEs.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import pickle
import time

import numpy as np

from _seeds import parse_seeds


def register(seed: int, ldir: str, at: float = 0.0) -> dict:
    """The seed's camera loops at ``loop_spacing_s = at``, registered as the pipeline's loop stage does; kept in
    ``ldir/s{seed}_sp{at}.pkl`` (read back when it exists)."""
    path = os.path.join(ldir, f"s{seed}_sp{at:g}.pkl")
    if os.path.exists(path):
        with open(path, "rb") as f:
            return pickle.load(f)
    from auvnav.config import AuvnavConfig
    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.pipeline import stages as st
    from auvnav.pipeline.frontends import camera_job, fusion_sensors
    from auvnav.sim import make_sim_config, simulate

    t0 = time.perf_counter()
    cfg = AuvnavConfig(fusion=FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True))
    sens = ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera")
    b = simulate(make_sim_config({"camera": {"fps": 2}}, duration_s=600), seed=seed).bundle
    sel = st.select(b, cfg, sens, True)
    prior = run_filter(sel.bundle, cfg.fusion, sensors=fusion_sensors(sel.used, relative=False), name="prior")
    job = camera_job(sel.bundle, cfg)
    vcfg = cfg.vision.model_copy(update={"loop_spacing_s": at})
    pf, found = st.camera_loops(job, prior.trajectory, vcfg)
    if found is None:
        raise SystemExit(f"seed {seed}: no camera loop pairs at spacing {at:g}")
    rel, rep = found
    ft = np.asarray(job.frames.t)
    d = {"rel": rel, "pair_t": ft[pf], "ok": np.asarray(rep.ok)}
    os.makedirs(ldir, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(d, f)
    dt = time.perf_counter() - t0
    print(f"seed {seed}: {len(pf)} loop pairs at spacing {at:g}, {len(rel)} kept ({dt:.0f} s wall)")
    return d


def with_heights(rel: dict, b) -> dict:
    """The rows with ``RelativeMotions.height`` filled where they carry the heights' terms but not the heights
    (rows cached before the field): the front end's own heights (``vision.egomotion.camera_heights``, the same
    inputs: the default ``[vision]``, the bundle's altimeter, AHRS and mounts), exact to the bit on a fresh run."""
    from auvnav.vision.config import VisionConfig
    from auvnav.vision.egomotion import camera_heights

    m = b.meta
    kw = dict(altimeter=b.altimeter, attitude=b.attitude, altimeter_mount=m.altimeter.mount, r_bc=m.camera.mount.r_b,
              config=VisionConfig(), altitude_sigma_m=m.altimeter.sigma_m)  # fmt: skip
    out = {}
    for k, rm in rel.items():
        if rm.height_t is not None and rm.height is None and len(rm):
            h = np.column_stack([camera_heights(rm.t0, **kw), camera_heights(rm.t1, **kw)])
            rm = dataclasses.replace(rm, height=h)
        out[k] = rm
    return out


def _take(rel, mask):
    """``rel`` (a RelativeMotions) with only the rows of ``mask``."""
    kw = {}
    for f in dataclasses.fields(rel):
        v = getattr(rel, f.name)
        kw[f.name] = v[mask] if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == mask.size else v
    return dataclasses.replace(rel, **kw)


def subset(d: dict, spacing: float):
    """The registered loops that the search keeps at ``loop_spacing_s = spacing`` and the number of pairs it makes
    (``vision.loops.camera_loop_pairs``' greedy rule on the later frames' times)."""
    keep, last = [], -np.inf
    for k, t in enumerate(d["pair_t"][:, 1]):
        if t - last >= spacing:
            keep.append(k)
            last = t
    want = set(np.round(d["pair_t"][keep, 1], 6).tolist())
    rel = d["rel"]
    return _take(rel, np.array([round(float(t), 6) in want for t in rel.t1], dtype=bool)), len(keep)


def _truth_z2(loops, b) -> np.ndarray:
    """Each loop row's error against its exact value given the AHRS, whitened by ``cov_given_rp`` (chi^2, 3 dof)."""
    from bench_graph_scale import planted_rows

    e = loops.delta - planted_rows({"camera": loops}, b.truth, b.attitude)["camera"].delta
    e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
    return np.einsum("ni,ni->n", e, np.linalg.solve(loops.cov_given_rp, e[..., None])[..., 0])


def _settings(text: str) -> dict:
    """``K=V,...`` as a dict (``true``/``false`` as booleans, numbers as floats, anything else as the string, e.g.
    ``loop_kernel=huber``)."""
    out: dict = {}
    for item in filter(None, text.split(",")):
        k, v = item.split("=", 1)
        v = v.strip()
        if v.lower() in ("true", "false"):
            out[k.strip()] = v.lower() == "true"
            continue
        try:
            out[k.strip()] = float(v)
        except ValueError:
            out[k.strip()] = v
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--cache", required=True, help="bench_graph_scale._front's per-seed front ends (read or made)")
    ap.add_argument("--loops", required=True, help="the spacing-0 loop registrations per seed (read or made)")
    ap.add_argument("--spacings", default="10,5,2,1,0", help="loop_spacing_s values given to the graph, s")
    ap.add_argument(
        "--registered-at",
        type=float,
        default=0.0,
        help="register the loops at this spacing (s; default 0: every "
        "pair; a larger value registers fewer and serves only the spacings at least as large)",
    )
    ap.add_argument("--nees", action="store_true", help="also the graph's NEES from perturbed_start(1000 + seed)")
    ap.add_argument(
        "--nees-average",
        action="store_true",
        help="also the NEES of the M-run average over the seeds, per spacing (implies --nees)",
    )
    ap.add_argument("--rts-dense", action="store_true", help="also the ESKF + RTS given the denser loops")
    ap.add_argument("--floor", default="", help="also the graph with floor_heights at these floor_sigma_m_per_sqrt_m")
    ap.add_argument("--no-default", action="store_true", help="leave out the default graph (with --floor)")
    ap.add_argument(
        "--graph",
        default="",
        help="also the graph with these GraphConfig settings, K=V,... (true/false, numbers, names)",
    )
    a = ap.parse_args()
    from scipy.stats import chi2

    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.eval import state_nees
    from auvnav.fusion import interpolate_trajectory, run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph
    from bench_graph import _print_nees
    from bench_graph_scale import _front, _hate

    a.nees = a.nees or a.nees_average
    seeds = parse_seeds(a.seeds)
    spacings = [float(x) for x in a.spacings.split(",")]
    bounds = [chi2.ppf([0.025, 0.975], k) for k in (3, 3, 2, 1)]
    graphs = [] if a.no_default else [("default", None)]
    graphs += [(f"floor {float(x):g}", {"floor_heights": True, "floor_sigma_m_per_sqrt_m": float(x)})
               for x in a.floor.split(",") if x]  # fmt: skip
    if a.graph:
        graphs.append((a.graph, _settings(a.graph)))
    ate_r = []
    ate_g = {(s, gn): [] for s in spacings for gn, _ in graphs}
    nees_runs: dict[tuple, list] = {(s, gn): [] for s in spacings for gn, _ in graphs}
    for seed in seeds:
        b, rel, fcfg = _front(seed, 600.0, 2.0, a.cache)
        d = register(seed, a.loops, a.registered_at)
        if a.floor:
            rel = with_heights(rel, b)
            d = {**d, "rel": with_heights({"l": d["rel"]}, b)["l"]}
        tr = b.truth
        fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
        c0 = time.perf_counter()
        rts = run_filter(b, fcfg, sensors=fs, relative=list(rel.values()), smooth=True)
        ate_r.append(_hate(rts.smoothed, tr))
        cl = rel["camera_loop"]
        print(f"seed {seed}: RTS ({len(cl)} loops) ATE {ate_r[-1]:.4f} m, {time.perf_counter() - c0:.1f} s", flush=True)
        init = perturbed_start(b, fcfg, 1000 + seed)
        tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
        for s in spacings:
            if s < a.registered_at:
                raise SystemExit(f"spacing {s:g} s is below --registered-at {a.registered_at:g}")
            loops, npairs = subset(d, s)
            if s == 10.0:
                same = len(loops) == len(cl) and bool(np.all(loops.t1 == cl.t1) and np.all(loops.delta == cl.delta))
                print(f"seed {seed}: the spacing-10 subset equals the pipeline's loop rows: {same}")
            rl = list({**rel, "camera_loop": loops}.values())
            for gn, gc in graphs:
                gcfg = None if gc is None else GraphConfig(**{**fcfg.graph.model_dump(), **gc})
                c0 = time.perf_counter()
                g = run_graph(b, fcfg, sensors=fs, relative=rl, graph=gcfg)
                t_g = time.perf_counter() - c0
                ate_g[s, gn].append(_hate(g.trajectory, tr))
                fr = g.report.factors["camera_loop"]
                kept = ~fr.downweighted(0.5)  # GraphConfig.downweight_below's default
                chi = float(np.sum(fr.norm[kept] ** 2) / np.sum(fr.dof[kept])) if kept.any() else math.nan
                z2 = _truth_z2(loops, b) / 3.0
                line = (
                    f"seed {seed} spacing {s:g} graph {gn}: {npairs} pairs, {len(loops)} loops; graph ATE "
                    f"{ate_g[s, gn][-1]:.4f} m (graph / RTS {ate_g[s, gn][-1] / ate_r[-1]:.3f}); loops down-weighted "
                    f"{g.report.downweighted.get('camera_loop', 0)}, kept loops' chi^2/dof {chi:.2f}; loops' error at "
                    f"the truth chi^2/3 median {np.median(z2):.2f}, kept mean {z2[kept].mean():.2f}, max "
                    f"{z2.max():.3g}; DVL scale {g.options['dvl_scale'][-1]:+.5f}; graph {t_g:.1f} s wall"
                )
                if "altimeter" in g.report.factors:
                    line += f"; altimeter samples down-weighted {g.report.downweighted['altimeter']}"
                if a.nees:
                    gp = run_graph(b, fcfg, sensors=fs, relative=rl, initial=init, graph=gcfg)
                    n = state_nees(interpolate_trajectory(gp.trajectory, tq), tr)
                    nees_runs[s, gn].append(n)
                    ins = "/".join(
                        f"{100 * np.mean((n[:, i] > lo) & (n[:, i] < hi)):.0f}" for i, (lo, hi) in enumerate(bounds)
                    )
                    line += f"; NEES % inside {ins} (means {'/'.join(f'{m:.2f}' for m in n.mean(axis=0))})"
                print(line, flush=True)
            if a.rts_dense and s != 10.0:
                c0 = time.perf_counter()
                rd = run_filter(b, fcfg, sensors=fs, relative=rl, smooth=True)
                print(f"seed {seed} spacing {s:g}: RTS with these loops {_hate(rd.smoothed, tr):.4f} m "
                      f"({time.perf_counter() - c0:.1f} s)", flush=True)  # fmt: skip
    r = np.array(ate_r)
    print("| graph's loop spacing (s) | graph | seeds | median of per-seed graph / RTS | median graph / median RTS | "
          "better |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for s in spacings:
        for gn, _ in graphs:
            g = np.array(ate_g[s, gn])
            print(
                f"| {s:g} | {gn} | {a.seeds} | {np.median(g / r):.2f} | {np.median(g):.4f} / {np.median(r):.4f} = "
                f"{np.median(g) / np.median(r):.2f} | {int(np.sum(g < r))} of {g.size} |"
            )
    if a.nees_average:
        for s in spacings:
            for gn, _ in graphs:
                _print_nees(f"graph {gn} at loop spacing {s:g} s, seeds {a.seeds}", nees_runs[s, gn])


if __name__ == "__main__":
    main()
