"""Factor-graph smoother (GTSAM) against the ESKF+RTS on the same runs: accuracy with loop closures, NEES of the
smoothed output, solve time and memory on a 1 h survey, and the St Pere marina log.

    PYTHONPATH=src python benchmarks/bench_graph.py --pool --seeds 0-9      # 600 s pool, all sensors + loops
    PYTHONPATH=src python benchmarks/bench_graph.py --pool --seeds 5 --lean # only the RTS and the graph
    PYTHONPATH=src python benchmarks/bench_graph.py --pool --seeds 11 --lean --cache DIR --start-draws 20
    PYTHONPATH=src python benchmarks/bench_graph.py --pool --seeds 0-9 --lean --cache DIR --no-accel-scale
    PYTHONPATH=src python benchmarks/bench_graph.py --survey                # 1 h survey, solve time and memory
    PYTHONPATH=src python benchmarks/bench_graph.py --marina                # St Pere whole log and halves
    PYTHONPATH=src python benchmarks/bench_graph.py --marina-marginals      # St Pere marginals vs a sparse LU
    PYTHONPATH=src python benchmarks/bench_graph.py --subvo ../shared/data/subvo_pool   # camera only
    PYTHONPATH=src python benchmarks/bench_graph.py --pose-camera --seeds 0-9 --duration 60   # no IMU, camera+AHRS

The peer is auvnav's own ESKF + RTS smoother (``run_filter(..., smooth=True)``) on the same bundle and the same
relative motions; the ratio graph / RTS is printed for every number. ``--pool`` also runs the graph with the camera
rows independent (``GraphConfig(condition_on_attitude=False)``: each row with its AHRS term) on the same rows, and
starts the NEES runs from ``campaign.montecarlo.perturbed_start(bundle, config, 1000 + seed)``; it also prints each
seed's horizontal position NEES with the start's offset taken out (the pool's horizontal position is a gauge that
the start's prior alone fixes: ``_start_offset_nees``) and, with ``--start-draws M``, the position NEES of the M-run
average over M start draws on the seed's mission. ``--pose-camera`` compares the no-IMU pose graph with its camera
rows conditioned on a roll/pitch variable per frame against the same rows taken as independent (its peer is itself
with ``condition_on_attitude=False``). The simulated missions declare their accelerometer scale figure
(``imu.accel_scale_ppm``, 300 ppm), so the pool's graph has the accelerometer scale variable unless
``--no-accel-scale`` (the graph as before the figure was declared) or ``--accel-scale-ppm P``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from _seeds import parse_seeds as _seeds


def _hate(traj, tr) -> float:
    """Horizontal RMS position error over the run, m."""
    from auvnav.geometry import interp_vectors

    pt = interp_vectors(tr.t, tr.pos_n, traj.t, extrapolate=True)
    return float(np.sqrt(np.mean(np.sum((traj.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))


def _start_offset_nees(traj, tr, off, sigma0: float):
    """Horizontal position NEES with the start's offset taken out (2 dof), and the down error in sigmas.

    On a mission without absolute horizontal aiding (no position fixes: the pool) the horizontal position is a gauge
    that only the start's prior ``N(init.pos_n, sigma0^2 I)`` fixes, so in any exact Gaussian smoother ``x_k = x_0 +
    r_k`` with ``r_k`` independent of ``x_0``: the error is the start's own offset (one draw per run, constant over
    the mission) plus the error of ``r_k``, and the marginal is ``sigma0^2 I + Cov(r_k)``. The per-epoch NEES of one
    run then reads one draw of that offset at every epoch. This takes it out exactly: ``e_k - off`` (``off`` = the
    start's position minus the truth's) against ``P_k - sigma0^2 I`` (epochs where that is not positive definite,
    near the start, are skipped). The down error (in sigmas) is returned as it is: on the pool it is the posterior
    of the start's down draw against the depth sensor's constant offset, also one value per run.
    """
    from auvnav.geometry import interp_vectors

    e = traj.pos_n - interp_vectors(tr.t, tr.pos_n, traj.t)
    d = e[:, :2] - off[:2]
    D = traj.pos_cov_n[:, :2, :2] - sigma0**2 * np.eye(2)
    ok = np.linalg.eigvalsh(D)[:, 0] > 1e-10
    n = np.einsum("ni,nij,nj->n", d[ok], np.linalg.inv(D[ok]), d[ok])
    zd = e[:, 2] / np.sqrt(traj.pos_cov_n[:, 2, 2])
    return n, zd


def _pool(
    seeds: list[int],
    duration: float,
    fps: float,
    lean: bool = False,
    corr_heights: bool = False,
    indep_nees: bool = False,
    cache: str | None = None,
    start_draws: int = 0,
    accel_scale_ppm: float | None = None,
    accel_scale_off: bool = False,
) -> None:
    from scipy.stats import chi2

    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.config import AuvnavConfig
    from auvnav.eval import state_nees
    from auvnav.fusion import FusionConfig, initial_state, interpolate_trajectory, run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    acfg = AuvnavConfig(fusion=fcfg)
    sens = ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera")  # the altimeter scales
    # the camera, the AHRS levels it (without "attitude" the camera took the vehicle as level)
    rows = []
    nees = {"rts": [], "graph": [], "graph_indep": []}
    indep = GraphConfig(condition_on_attitude=False)  # the camera rows as before: each with its AHRS term
    # the graph measured (default: the library's default)
    # (the accelerometer scale: the figure the simulated mission declares unless --accel-scale-ppm / --no-accel-scale)
    gdef = GraphConfig(
        correlate_heights=corr_heights,
        accel_scale_sigma_ppm=accel_scale_ppm,
        estimate_accel_scale=False if accel_scale_off else None,
    )
    for seed in seeds:
        t0 = time.perf_counter()
        if cache is not None:  # bench_graph_scale's front ends, kept per seed (the same calls as below)
            from bench_graph_scale import _front

            b, rel, _ = _front(seed, duration, fps, cache)
        else:
            b = simulate(make_sim_config({"camera": {"fps": fps}}, duration_s=duration), seed=seed).bundle
            rel = run_mission(b, acfg, sensors=sens, smooth=True).relative
        t_front = time.perf_counter() - t0
        tr = b.truth
        fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
        t0 = time.perf_counter()
        rts = run_filter(b, fcfg, sensors=fs, relative=list(rel.values()), smooth=True)
        t_rts = time.perf_counter() - t0
        t0 = time.perf_counter()
        g = run_graph(b, fcfg, sensors=fs, relative=list(rel.values()), graph=gdef)
        t_graph = time.perf_counter() - t0
        a_f, a_r, a_g = _hate(rts.trajectory, tr), _hate(rts.smoothed, tr), _hate(g.trajectory, tr)
        a_i = a_s = math.nan
        if not lean:
            a_i = _hate(run_graph(b, fcfg, sensors=fs, relative=list(rel.values()), graph=indep).trajectory, tr)
            # the same ESKF + RTS with the sonar rows only: does the camera help the filter?
            son = [r for k, r in rel.items() if k.startswith("sonar")]
            a_s = _hate(run_filter(b, fcfg, sensors={"dvl", "depth", "heading", "attitude"} | {r.source for r in son},
                                   relative=son, smooth=True).smoothed, tr)  # fmt: skip
        # Monte-Carlo NEES: both started from the same perturbed truth
        init = perturbed_start(b, fcfg, 1000 + seed)
        tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
        gp = run_graph(b, fcfg, sensors=fs, relative=list(rel.values()), initial=init, graph=gdef)
        nees["graph"].append(state_nees(interpolate_trajectory(gp.trajectory, tq), tr))
        if not lean:
            rp = run_filter(b, fcfg, sensors=fs, relative=list(rel.values()), smooth=True, initial=init)
            nees["rts"].append(state_nees(interpolate_trajectory(rp.smoothed, tq), tr))
        if not lean or indep_nees:
            gi = run_graph(b, fcfg, sensors=fs, relative=list(rel.values()), initial=init, graph=indep)
            nees["graph_indep"].append(state_nees(interpolate_trajectory(gi.trajectory, tq), tr))
        for key in ("rts", "graph", "graph_indep"):  # this seed alone (the 1-run bounds): a cut-short run reports
            if nees[key]:
                _print_nees(f"seed {seed} {key}", nees[key][-1:])
        # the position's one-run NEES reads the start's offset (a gauge) at every epoch: also without it
        off = init.pos_n - initial_state(b, use_truth=True).pos_n
        lo2, hi2 = chi2.ppf([0.025, 0.975], 2)
        offs = [("graph", gp.trajectory)] + ([] if lean else [("rts", rp.smoothed)])
        for key, tj in offs:
            n, zd = _start_offset_nees(interpolate_trajectory(tj, tq), tr, off, fcfg.init_pos_sigma_m)
            print(
                f"seed {seed} {key}: start offset {np.round(off / fcfg.init_pos_sigma_m, 2)} sigma, horizontal z^2 "
                f"{float(off[:2] @ off[:2]) / fcfg.init_pos_sigma_m**2:.2f}; horizontal NEES without it (2 dof) mean "
                f"{n.mean():.2f}, {100 * np.mean((n > lo2) & (n < hi2)):.0f} % inside ({n.size} epochs); down error "
                f"mean {zd.mean():+.2f} sigma (z^2 {np.mean(zd**2):.2f})",
                flush=True,
            )
        if start_draws > 1:  # the M-run average over start draws on this seed's mission (Bar-Shalom's test)
            runs = {"graph": [nees["graph"][-1]], "rts": [nees["rts"][-1]] if nees["rts"] else []}
            for m in range(1, start_draws):
                im = perturbed_start(b, fcfg, 50000 + 100 * seed + m)
                g_m = run_graph(b, fcfg, sensors=fs, relative=list(rel.values()), initial=im, graph=gdef)
                runs["graph"].append(state_nees(interpolate_trajectory(g_m.trajectory, tq), tr))
                if not lean:
                    r_m = run_filter(b, fcfg, sensors=fs, relative=list(rel.values()), smooth=True, initial=im)
                    runs["rts"].append(state_nees(interpolate_trajectory(r_m.smoothed, tq), tr))
            for key, v in runs.items():  # position only: the start draw barely moves the other blocks' errors
                if v:  # (the same sensor draws), so their M runs are not independent and the M-run bounds not theirs
                    M = len(v)
                    avg = np.mean(np.stack(v), axis=0)[:, 0]
                    lo, hi = chi2.ppf([0.025, 0.975], 3 * M) / M
                    print(
                        f"seed {seed} {key}, {M} start draws: position NEES of the {M}-run average mean "
                        f"{avg.mean():.2f}, {100 * np.mean((avg > lo) & (avg < hi)):.0f} % inside its {M}-run bounds",
                        flush=True,
                    )
        print(f"seed {seed} graph: {gp.report.accel_scale_note}", flush=True)
        if "accel_scale" in gp.options:
            print(
                f"seed {seed} graph: accelerometer scale {np.round(gp.options['accel_scale'][0] * 1e6)} +- "
                f"{np.round(gp.report.constants_sigma['accel_scale'] * 1e6)} ppm",
                flush=True,
            )
        nrel = {k: len(v) for k, v in rel.items()}
        down = g.report.downweighted
        rows.append((seed, a_f, a_r, a_g, t_rts, t_graph, t_front, a_i))
        print(
            f"seed {seed}: ATE filter {a_f:.3f} RTS {a_r:.3f} graph {a_g:.3f} m (graph/RTS {a_g / a_r:.2f}; "
            f"graph with independent camera rows {a_i:.3f} m, {a_i / a_r:.2f}; "
            f"RTS with the sonar rows only {a_s:.3f} m); "
            f"rows {nrel}; down-weighted {down}; RTS {t_rts:.1f} s, graph {t_graph:.1f} s "
            f"({g.report.keyframes} keyframes, {g.report.iterations} LM iterations), front ends {t_front:.0f} s",
            flush=True,
        )
        if "dvl_scale" in g.options:  # the velocity's scale, which the graph's ATE follows (docs/benchmarks.md, 15o)
            sig = g.report.constants_sigma.get("dvl_scale", [math.nan])[0]
            print(
                f"seed {seed}: DVL scale RTS {rts.options.get('dvl_scale', [math.nan])[-1]:+.5f}, graph "
                f"{g.options['dvl_scale'][-1]:+.5f} +- {sig:.5f}",
                flush=True,
            )
    a = np.array(rows)
    print()
    print("| estimator | median horizontal ATE (m) | max | ratio to RTS (median over seeds) | seeds |")
    print("|---|---|---|---|---|")
    names = ((1, "ESKF (causal)"), (2, "ESKF + RTS"), (3, "graph (LM)"), (7, "graph, camera rows independent"))
    for j, name in names:
        print(
            f"| {name} | {np.median(a[:, j]):.3f} | {a[:, j].max():.3f} | {np.median(a[:, j] / a[:, 2]):.2f} | "
            f"{len(a)} |"
        )
    print(f"ratio of the median ATEs: graph / RTS {np.median(a[:, 3]) / np.median(a[:, 2]):.2f} (median of the "
          f"per-seed ratios {np.median(a[:, 3] / a[:, 2]):.2f})")  # fmt: skip
    print(f"graph better than RTS in {int((a[:, 3] < a[:, 2]).sum())} of {len(a)} seeds; median time RTS "
          f"{np.median(a[:, 4]):.1f} s, graph {np.median(a[:, 5]):.1f} s")  # fmt: skip
    for key, label in (("rts", "ESKF + RTS"), ("graph", "graph"), ("graph_indep", "graph, camera rows independent")):
        if nees[key]:
            _print_nees(label, nees[key])


def _print_nees(label: str, runs: list) -> None:
    """Mean NEES and the share of epochs inside the 95 % bounds of the M-run average, per state block."""
    from scipy.stats import chi2

    M = len(runs)
    avg = np.mean(np.stack(runs), axis=0)
    parts = []
    for j, (name, dof) in enumerate((("position", 3), ("velocity", 3), ("roll/pitch", 2), ("yaw", 1))):
        lo, hi = chi2.ppf([0.025, 0.975], M * dof) / M
        inside = 100 * np.mean((avg[:, j] > lo) & (avg[:, j] < hi))
        parts.append(f"{name} mean {np.nanmean(avg[:, j]):.2f}, {inside:.0f} % inside")
    print(f"NEES {label}, {M} seeds (95 % bounds of the {M}-run average): " + "; ".join(parts), flush=True)


def _survey_child(path: str, solver: str, which: str) -> None:
    """Run in a fresh process: one estimator on the survey bundle, print timings and the peak RSS as JSON."""
    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph
    from auvnav.fusion.graph.smoother import peak_rss_mb
    from auvnav.io import read_bundle

    # VmHWM (this process image), not ru_maxrss: Linux carries a parent's high-water mark across fork + exec, so
    # ru_maxrss here started at the parent's ~900 MB and hid the estimator's own peak
    b = read_bundle(path)
    rss0 = peak_rss_mb()
    c0 = time.process_time()
    cfg = FusionConfig()
    t0 = time.perf_counter()
    out: dict[str, object] = {}
    if which == "rts":
        r = run_filter(b, cfg, smooth=True)
        traj = r.smoothed
    else:
        r = run_graph(b, cfg, graph=GraphConfig(solver=solver))
        traj = r.trajectory
        out.update(r.report.timings_s)
        out["keyframes"] = r.report.keyframes
        out["iterations"] = r.report.iterations
    out["wall_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0
    out["rss_before_mb"] = rss0
    out["peak_rss_mb"] = peak_rss_mb()
    out["ate_m"] = _hate(traj, b.truth)
    print(json.dumps(out))


def _survey(duration: float, isam2: bool, pin: bool) -> None:
    import tempfile

    from auvnav.io import write_bundle
    from auvnav.sim import make_sim_config, simulate

    tmp = tempfile.mkdtemp(prefix="bench_graph_")
    path = os.path.join(tmp, "survey")
    cfg = make_sim_config(
        {"scenario": "survey", "sonar": {"enabled": False}, "camera": {"enabled": False}}, duration_s=duration
    )
    write_bundle(simulate(cfg, seed=0).bundle, path)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    res = {}
    for which, solver in (("rts", "lm"), ("graph", "lm"), *((("graph", "isam2"),) if isam2 else ())):
        cmd = [sys.executable, __file__, "--survey-child", which, solver, path]
        # one core: single-threaded BLAS/numba, and pinned to a core with --pin (taskset)
        if pin and subprocess.run(["which", "taskset"], capture_output=True).returncode == 0:
            cmd = ["taskset", "-c", "0", *cmd]
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        if p.returncode:
            print(p.stderr[-2000:])
            continue
        res[(which, solver)] = json.loads(p.stdout.strip().splitlines()[-1])
        print(which, solver, res[(which, solver)], flush=True)
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)
    print()
    st = ("init", "build", "solve", "marginals", "report")
    print(
        f"| {duration / 3600:.1f} h survey, one core | wall (s) | process CPU (s) | "
        + " | ".join(f"{k} CPU (s)" for k in st)
        + " | peak RSS (MB) | horizontal ATE (m) |"
    )
    print("|---" * (len(st) + 5) + "|")
    for (which, solver), r in res.items():
        name = "ESKF + RTS" if which == "rts" else f"graph ({solver})"
        parts = " | ".join(f"{r[k + '_cpu']:.2f}" if k + "_cpu" in r else "-" for k in st)
        print(
            f"| {name} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {parts} | {r['peak_rss_mb']:.0f} | {r['ate_m']:.3f} |"
        )
    rts = res.get(("rts", "lm"))
    for key, r in res.items():
        if rts is not None and key[0] == "graph":
            print(
                f"graph ({key[1]}) / ESKF + RTS: CPU {r['cpu_s'] / rts['cpu_s']:.1f}x, wall "
                f"{r['wall_s'] / rts['wall_s']:.1f}x (same run)"
            )


def _marina(path: str) -> None:
    from auvnav.eval import evaluate
    from auvnav.fusion import FusionConfig, interpolate_trajectory, run_filter
    from auvnav.fusion.graph import run_graph
    from auvnav.fusion.mounting import ahrs_yaw_mounting, remount_ahrs
    from auvnav.io.stpere import read_stpere
    from auvnav.types import Trajectory
    from bench_realdata import ellipse_share, gps_noise

    raw, _ = read_stpere(path)
    veh = remount_ahrs(raw, ahrs_yaw_mounting(raw), heading_sigma_deg=1.0)
    ref = veh.reference
    cfg = FusionConfig(init_from_truth=False)
    t0, c0 = time.perf_counter(), time.process_time()
    r = run_filter(veh, cfg, smooth=True)
    t_r, c_r = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    g = run_graph(veh, cfg)  # with its marginals (the joint (x_k, v_k) route of smoother._joint_blocks)
    t_g, c_g = time.perf_counter() - t0, time.process_time() - c0
    sg = gps_noise(ref)
    tm = 0.5 * (ref.t[0] + ref.t[-1])
    print(f"GPS noise from the data: {sg:.2f} m per axis; graph stage CPU s: " + str(
        {k: round(v, 1) for k, v in g.report.timings_s.items() if k.endswith("_cpu")}))  # fmt: skip
    print(
        "| St Pere marina | ATE after SE(2), whole (m) | first half | second half | ATE unaligned (m) "
        "| GPS in 95 % ellipse, whole / first / second | horizontal 1-sigma median / max (m) | time wall / CPU (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, traj, t, c in (("ESKF + RTS", r.smoothed, t_r, c_r), ("graph (LM)", g.trajectory, t_g, c_g)):
        w = evaluate(traj, ref, align="se2").ate_m
        u = evaluate(traj, ref, align="none").ate_m
        halves, shares = [], [ellipse_share(traj, ref, sg)]
        for lo, hi in ((ref.t[0], tm), (tm, ref.t[-1])):
            m = (ref.t >= lo) & (ref.t <= hi)
            sub = Trajectory(ref.t[m], ref.pos_n[m], name="ref")
            tt = traj.t[(traj.t >= lo) & (traj.t <= hi)]
            halves.append(evaluate(interpolate_trajectory(traj, tt), sub, align="se2").ate_m)
            shares.append(ellipse_share(traj, sub, sg))
        sh = " / ".join(f"{100 * x:.0f} %" for x in shares)
        hs = np.sqrt(traj.pos_cov_n[:, 0, 0] + traj.pos_cov_n[:, 1, 1])
        print(
            f"| {name} | {w:.2f} | {halves[0]:.2f} | {halves[1]:.2f} | {u:.2f} | {sh} "
            f"| {np.median(hs):.2f} / {hs.max():.2f} | {t:.1f} / {c:.1f} |"
        )
    print(f"graph down-weighted: {g.report.downweighted}")


def _marina_marginals_check(path: str) -> None:
    """St Pere: the graph's marginals (GTSAM's joint (x_k, v_k) route) against the blocks of ``H^-1`` from an
    independent sparse LU (scipy) of the same Gauss-Newton information, and GTSAM's single-variable route.

    ``gtsam.Marginals`` is wrapped for the one call so that the graph and the solution ``run_graph`` hands it are
    kept; ``H = J^T J`` from ``GaussianFactorGraph.sparseJacobian_`` (columns in key order), Jacobi-scaled.
    """
    import gtsam
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import run_graph
    from auvnav.fusion.mounting import ahrs_yaw_mounting, remount_ahrs
    from auvnav.io.stpere import read_stpere

    raw, _ = read_stpere(path)
    veh = remount_ahrs(raw, ahrs_yaw_mounting(raw), heading_sigma_deg=1.0)
    real, kept = gtsam.Marginals, {}

    def keep(graph, values):
        kept["graph"], kept["values"] = graph, values
        return real(graph, values)

    gtsam.Marginals = keep
    try:
        g = run_graph(veh, FusionConfig(init_from_truth=False))
    finally:
        gtsam.Marginals = real
    graph, values = kept["graph"], kept["values"]
    K = g.report.keyframes
    marg = real(graph, values)
    fails = {"v": 0, "b": 0}
    for c in fails:
        for k in range(K):
            try:
                marg.marginalCovariance(gtsam.symbol(c, k))
            except RuntimeError:
                fails[c] += 1
    print(f"GTSAM single-variable marginalCovariance fails at: {fails} of {K} keyframes")
    keys = sorted(values.keys())
    zero = values.zeroVectors()
    off = np.concatenate([[0], np.cumsum([zero.at(k).size for k in keys])])
    n = int(off[-1])
    ij = graph.linearize(values).sparseJacobian_()
    r, c, v = ij[0].astype(int) - 1, ij[1].astype(int) - 1, ij[2]
    m = c < n  # the last column is the right-hand side
    J = sp.csr_matrix((v[m], (r[m], c[m])), shape=(int(r.max()) + 1, n))
    H = (J.T @ J).tocsc()
    s = 1.0 / np.sqrt(H.diagonal())
    lu = sla.splu((sp.diags(s) @ H @ sp.diags(s)).tocsc())
    worst = 0.0
    for k in sorted({0, 258, 259, K // 2, K - 1}):
        kv = gtsam.KeyVector()
        kv.append(gtsam.symbol("x", k))
        kv.append(gtsam.symbol("v", k))
        jm = marg.jointMarginalCovariance(kv)
        for key in kv:
            i = keys.index(key)
            cols = np.arange(off[i], off[i + 1])
            E = np.zeros((n, cols.size))
            E[cols, np.arange(cols.size)] = s[cols]
            C = (s[:, None] * lu.solve(E))[cols]
            worst = max(worst, float(np.abs(C - jm.at(key, key)).max() / np.abs(C).max()))
    print(f"joint marginals against the sparse-LU H^-1 blocks (keyframes 0, 258, 259, K/2, K-1): {worst:.1e} relative")
    print(f"run_graph's horizontal 1-sigma at the end: {np.sqrt(np.trace(g.trajectory.pos_cov_n[-1, :2, :2])):.2f} m")


def _pose_camera(seeds: list[int], duration: float, fps: float, deviation: bool = True) -> None:
    """Simulated pool, camera + AHRS + compass + depth, no IMU or DVL: the no-IMU pose graph with the camera rows
    conditioned on a roll/pitch variable per frame against the same rows taken as independent (full ``cov``);
    horizontal RMS error against the truth and the horizontal position NEES (2 dof) at the keyframes.
    ``deviation=False`` simulates the compass without its heading-dependent deviation (the pose graph has no
    deviation states: its compass priors take the deviation as white)."""
    from auvnav.config import AuvnavConfig
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_pose_graph
    from auvnav.geometry import interp_vectors
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    sens = ("depth", "heading", "attitude", "altimeter", "camera")
    gs = {"conditioned": GraphConfig(pose_graph_condition_on_attitude=True), "independent": GraphConfig()}
    out = {k: [] for k in gs}
    print("| seed | rows | rows given rp: ATE m | NEES mean (2 dof) | rows independent: ATE m | NEES mean | CPU s |")
    print("|---|---|---|---|---|---|---|")
    for seed in seeds:
        over: dict = {"camera": {"fps": fps}}
        if not deviation:
            over["heading"] = {"deviation_deg": [0.0, 0.0, 0.0, 0.0]}
        b = simulate(make_sim_config(over, duration_s=duration), seed=seed).bundle
        tr = b.truth
        run = run_mission(b, AuvnavConfig(), sensors=sens)
        rel = [r for k, r in run.relative.items() if k.startswith("camera")]
        line = [str(seed), str(sum(len(r) for r in rel))]
        cpu = []
        for k, gc in gs.items():
            c0 = time.process_time()
            g = run_pose_graph(b, FusionConfig(), relative=rel, sensors={"camera", "heading", "attitude", "depth"},
                               graph=gc)  # fmt: skip
            cpu.append(time.process_time() - c0)
            traj = g.trajectory
            e = traj.pos_n[:, :2] - interp_vectors(tr.t, tr.pos_n, traj.t, extrapolate=True)[:, :2]
            nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(traj.pos_cov_n[:, :2, :2]), e)
            out[k].append((_hate(traj, tr), float(nees.mean())))
            line += [f"{out[k][-1][0]:.3f}", f"{out[k][-1][1]:.2f}"]
        print("| " + " | ".join(line) + f" | {cpu[0]:.2f} / {cpu[1]:.2f} |", flush=True)
    for k, v in out.items():
        a = np.array(v)
        print(f"{k}: median ATE {np.median(a[:, 0]):.3f} m, median of the mean NEES {np.median(a[:, 1]):.2f} (2 dof)")


def _subvo(path: str) -> None:
    """SUBVO pool, camera only: the no-IMU pose graph (``run_pose_graph``) against the relative chain (issue 14's
    ``auvnav run`` estimator) on the same camera rows of ``run_mission``; path error after a similarity (sim3)
    alignment, as docs/benchmarks.md's chain row (``auvnav import images ... --mask 0,0,420,60``)."""
    import tempfile
    from pathlib import Path

    from auvnav.config import AuvnavConfig
    from auvnav.eval import evaluate
    from auvnav.fusion.graph import run_pose_graph
    from auvnav.io.bundle import read_bundle
    from auvnav.pipeline import run_mission

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "subvo"
        cli = [sys.executable, "-m", "auvnav", "import", "images", path, "--out", str(out), "--mask", "0,0,420,60"]
        subprocess.run(cli, check=True, capture_output=True)
        bundle = read_bundle(out)
        c0 = time.process_time()
        res = run_mission(bundle, AuvnavConfig())
        c_run = time.process_time() - c0
        rows = list(res.relative.values())
        # the rows conditioned on the roll/pitch (pose_graph_condition_on_attitude, off by default) against the
        # same rows taken as independent with their full covariance (the default)
        fu = res.config.fusion
        on = fu.model_copy(update={"graph": fu.graph.model_copy(update={"pose_graph_condition_on_attitude": True})})
        c0 = time.process_time()
        g = run_pose_graph(res.bundle, on, relative=rows)
        c_g = time.process_time() - c0
        c0 = time.process_time()
        g_off = run_pose_graph(res.bundle, fu, relative=rows)
        c_off = time.process_time() - c0
    ref = res.reference
    chain = res.fusion.trajectory
    print(f"estimator of auvnav run: {res.estimator}; rows: " + ", ".join(f"{r.source} {len(r)}" for r in rows))
    print(
        f"AHRS in the bundle: {res.bundle.attitude is not None}; rows with roll/pitch terms: "
        f"{[r.rp_assumed is not None for r in rows]}; roll/pitch variables of the pose graph: "
        f"{int(g.report.timings_s.get('roll_pitch_variables', 0))}"
    )
    print("| SUBVO camera only | poses | ATE (sim3) | ATE % of path | final error | final % of path | process CPU s |")
    print("|---|---|---|---|---|---|---|")
    for name, traj, cpu in (
        ("relative chain", chain, c_run),
        ("pose graph", g.trajectory, c_g),
        ("pose graph, rows unconditioned", g_off.trajectory, c_off),
    ):
        m = evaluate(traj, ref, align="sim3").to_dict()
        d = ref.distance
        print(
            f"| {name} | {traj.t.size} | {m['ate_m']:.3f} m | {100 * m['ate_m'] / d:.1f} % | "
            f"{m['final_error_m']:.3f} m | {100 * m['final_error_m'] / d:.1f} % | {cpu:.2f} |"
        )
    from auvnav.geometry import interp_vectors

    diff = np.abs(interp_vectors(chain.t, chain.pos_n, g.trajectory.t, extrapolate=True) - g.trajectory.pos_n)[:, :2]
    print(
        f"reference path {ref.distance:.2f} m; graph down-weighted: {g.report.downweighted}; largest horizontal "
        f"difference graph - chain {diff.max():.2e} (units of the floor distance)"
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--survey-child":
        _survey_child(sys.argv[4], sys.argv[3], sys.argv[2])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pool", action="store_true", help="600 s pool accuracy and NEES against the ESKF+RTS")
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--duration", type=float, default=600.0, help="pool mission length, s")
    ap.add_argument("--camera-fps", type=float, default=2.0)
    ap.add_argument(
        "--lean", action="store_true", help="pool: only the ESKF + RTS and the graph (no independent-rows or "
        "sonar-only peers, no RTS NEES): about half the time"
    )  # fmt: skip
    ap.add_argument(
        "--correlate-heights", action="store_true", help="pool: the graph with GraphConfig.correlate_heights on"
    )
    ap.add_argument(
        "--indep-nees", action="store_true", help="pool, with --lean: also the NEES of the graph with the camera rows "
        "independent (GraphConfig(condition_on_attitude=False))"
    )  # fmt: skip
    ap.add_argument(
        "--cache", metavar="DIR", help="pool: keep each seed's bundle and front-end rows in DIR and reuse them "
        "(bench_graph_scale.py's pickles)"
    )  # fmt: skip
    ap.add_argument(
        "--start-draws", type=int, default=0, metavar="M", help="pool: also the position NEES of the M-run average "
        "over M start draws on each seed's mission (the graph; the RTS too without --lean), in the M-run bounds"
    )  # fmt: skip
    ap.add_argument(
        "--accel-scale-ppm", type=float, default=None, metavar="P", help="pool: the graph with an accelerometer "
        "scale variable of prior one-sigma P ppm (GraphConfig.accel_scale_sigma_ppm; default: the figure the "
        "simulated mission declares, imu.accel_scale_ppm, 300 ppm for the simulator's tactical IMU)"
    )  # fmt: skip
    ap.add_argument(
        "--no-accel-scale", action="store_true", help="pool: the graph without the accelerometer scale variable "
        "(GraphConfig(estimate_accel_scale=False)), whatever the mission declares"
    )  # fmt: skip
    ap.add_argument("--survey", action="store_true", help="survey solve time and memory on one core")
    ap.add_argument("--survey-duration", type=float, default=3600.0)
    ap.add_argument("--pin", action="store_true", help="pin each survey run to core 0 (taskset)")
    ap.add_argument("--isam2", action="store_true", help="also time the iSAM2 solver on the survey")
    ap.add_argument("--marina", action="store_true", help="St Pere marina whole log")
    ap.add_argument(
        "--marina-marginals", action="store_true", help="St Pere: the graph's marginals against a sparse LU of H"
    )
    ap.add_argument(
        "--pose-camera", action="store_true", help="no-IMU pose graph, camera + AHRS: rows conditioned or not"
    )
    ap.add_argument(
        "--no-compass-deviation", action="store_true", help="--pose-camera: the compass simulated without deviation"
    )
    ap.add_argument("--subvo", metavar="DIR", help="SUBVO camera-only folder: pose graph against the relative chain")
    ap.add_argument("--data", default="../shared/data/stpere_marina")
    a = ap.parse_args()
    if a.pool:
        _pool(_seeds(a.seeds), a.duration, a.camera_fps, a.lean, a.correlate_heights, a.indep_nees, a.cache,
              a.start_draws, a.accel_scale_ppm, a.no_accel_scale)  # fmt: skip
    if a.survey:
        _survey(a.survey_duration, a.isam2, a.pin)
    if a.marina:
        _marina(a.data)
    if a.marina_marginals:
        _marina_marginals_check(a.data)
    if a.subvo:
        _subvo(a.subvo)
    if a.pose_camera:
        _pose_camera(_seeds(a.seeds), a.duration, a.camera_fps, deviation=not a.no_compass_deviation)


if __name__ == "__main__":
    main()
