"""Where the graph's velocity scale comes from on the simulated pool: planted exact camera rows (issue 15).

    PYTHONPATH=src python benchmarks/bench_graph_scale.py --seeds 0-9            # per seed, planted rows
    PYTHONPATH=src python benchmarks/bench_graph_scale.py --seeds 5 --imu-draws 10   # one trajectory, IMU re-drawn
    ... --cache DIR    # keep the front ends' rows per seed (about a minute of CPU each) and reuse them
    ... --dvl-scale draw   # the DVL's scale error drawn per seed from its declared prior (not +0.002 on all)
    PYTHONPATH=src python benchmarks/bench_graph_scale.py --seeds 0-19 --cache DIR --ab camera_scale_sigma=0.001
    ... --ab camera_scale_sigma=0.001 --peer-too   # the RTS given the same camera prior (FusionConfig's)

Each seed's camera rows (``camera``, ``camera_loop``) come from the pipeline's front ends as in ``bench_graph.py
--pool``; then every row's ``delta`` is replaced by its exact value given the AHRS it was made with,
``h_true + rp_jacobian (rp_assumed - rp_true)`` (the truth's relative motion and roll/pitch at the row's two
times), so that the rows carry no error at all in the model the graph conditions them on; their declared
covariances, Jacobians and times are kept. The sonar rows are left out (they have their own errors). With these
rows the graph's velocity scale can only be wrong through the other sensors and the priors.

Per seed: the graph (rows conditioned on its attitude, the default), the graph with the rows independent
(``condition_on_attitude=False``) and the peer, the ESKF + RTS, on the same bundle and rows: horizontal ATE, the
surge velocity error over the mission as a fraction of the speed and in the graph's own sigma, the DVL and camera
scale estimates with their marginal sigmas (``GraphReport.constants_sigma``). Then the graph without the DVL: the
camera's scale variable is then fixed only by the IMU (and the priors), so its estimate against 0 (the planted
rows' scale) in its sigma measures the inertial scale information and its honesty.

``--dvl-scale draw``: the simulator gives the DVL a fixed scale error, +0.002, and declares that size as the
one-sigma of its prior, so the prior is off by +1 sigma the same way on every seed; this rescales the DVL readings
to an error drawn per seed from that prior instead (or to a given fraction), the declared prior unchanged.

``--imu-draws N``: one seed's trajectory and planted rows; the IMU alone re-drawn with the random streams of seeds
0..N-1 (``sim.core._rng(j, 1)``, the IMU's slot); the graph without the DVL each time: the spread of the camera
scale over the draws against the sigma the graph declares. ``--rng-base B`` draws from
``numpy.random.default_rng(B + j)`` instead; ``--imu-model white`` simulates the IMU with its white noise only (the
biases and scale factors of the simulator zeroed, the declared ``ImuSpec`` unchanged), to tell the white noise's
share of the spread from the biases' and the unmodelled accelerometer scale factors'. ``--imu-dvl`` keeps the DVL
in (its data as simulated, the same in every draw): the camera and DVL scales then share the velocity scale the
draw leaves, and their spread over the draws against the graph's marginal sigma tests that sigma with the
conditioned rows and the DVL both in.

``--ab K=V,...`` (repeatable): the front end's real rows, all sources, as ``bench_graph.py --pool``: per seed the
ESKF + RTS, the default graph and the graph with each set of ``GraphConfig`` settings, ATE from the truth's start and
NEES (% inside the one-run bounds) from the perturbed start, the DVL and camera scales, the camera rows' true scale
(least squares of their translations on the exact ones); then the median of the per-seed graph / RTS ratios and
the ratio of the median ATEs. With ``--peer-too`` a variant's ``camera_scale_sigma`` is set as
``FusionConfig.camera_scale_sigma``, which the ESKF and the graph both read, and the ESKF + RTS is run again with it:
each variant's ratios are then given against the default RTS and against the RTS with the same prior (like for
like).

``--honesty``: per seed, the bundle without images and odometry rows planted exact and stiff from the truth (the
conditioned camera rows' size, no roll/pitch terms; ``_honesty``): the camera scale is then the graph's
velocity-scale error, and its z over the seeds tests the marginal sigma of the scale every ATE follows.

``--row-errors``: per seed, the camera odometry rows' errors given the AHRS (front-end row less its planted exact
value), whitened by ``cov_given_rp``: their lag correlations between rows, the variance of sums of 1-64 consecutive
rows against the independent rows' prediction, and the correlation that the heights' shared altimeter samples
predict (``GraphConfig.correlate_heights``' model, ``smoother._height_terms``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from _seeds import parse_seeds


def _hate(traj, tr) -> float:
    from auvnav.geometry import interp_vectors

    pt = interp_vectors(tr.t, tr.pos_n, traj.t, extrapolate=True)
    return float(np.sqrt(np.mean(np.sum((traj.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))


def planted_rows(rel: dict, truth, attitude) -> dict:
    """The camera rows of ``rel`` with ``delta`` = their exact value given the AHRS (module docstring); the
    roll/pitch assumed is re-read from ``attitude`` at the rows' times (as the front end reads it)."""
    from scipy.spatial.transform import Slerp

    from auvnav.geometry import interp_vectors

    out = {}
    slerp = Slerp(truth.t, truth.att)
    for src, rm in rel.items():
        if not src.startswith("camera") or rm.rp_assumed is None:
            continue
        p0, p1 = interp_vectors(truth.t, truth.pos_n, rm.t0), interp_vectors(truth.t, truth.pos_n, rm.t1)
        e0, e1 = slerp(rm.t0).as_euler("ZYX"), slerp(rm.t1).as_euler("ZYX")
        c, s = np.cos(e0[:, 0]), np.sin(e0[:, 0])
        dn = p1 - p0
        h = np.column_stack(
            [c * dn[:, 0] + s * dn[:, 1], -s * dn[:, 0] + c * dn[:, 1], np.angle(np.exp(1j * (e1[:, 0] - e0[:, 0])))]
        )
        rp_true = np.column_stack([e0[:, 2], e0[:, 1], e1[:, 2], e1[:, 1]])
        at = attitude
        rpa = np.column_stack(
            [np.interp(tt, at.t, at.rpy[:, a]) for tt in (rm.t0, rm.t1) for a in (0, 1)]
        )  # (roll0, pitch0, roll1, pitch1)
        z = h + np.einsum("nij,nj->ni", rm.rp_jacobian, rpa - rp_true)
        out[src] = dataclasses.replace(rm, delta=z, rp_assumed=rpa)
    return out


def realised_dvl_scale(b) -> float:
    """The DVL data's own scale error against the truth: weighted least squares of the readings on the truth's DVL
    velocity ``R_db (R_bn v_n + omega_b x r_bd)`` at the sample times, each weighted by its noise at the true speed
    (the simulator's +0.002 plus what its noise draw leaves, about 2e-4; 15u's section of docs/benchmarks.md)."""
    from auvnav.geometry import interp_rotations, interp_vectors
    from auvnav.sensors import dvl_velocity

    d, tr, m = b.dvl, b.truth, b.meta.dvl
    ok = d.valid.all(axis=1)
    t = d.t[ok]
    R = interp_rotations(tr.t, tr.att, t, extrapolate=True)
    h = 1e-3  # the body rate from the truth's attitude a millisecond on
    w = (R.inv() * interp_rotations(tr.t, tr.att, t + h, extrapolate=True)).as_rotvec() / h
    vt = dvl_velocity(interp_vectors(tr.t, tr.vel_n, t), R, w, np.asarray(m.mount.r_b), m.mount.R_bs)
    wt = 1.0 / (m.sigma_m_s + m.sigma_per_speed * np.linalg.norm(vt, axis=1, keepdims=True)) ** 2
    return float(np.sum(wt * d.vel_d[ok] * vt) / np.sum(wt * vt * vt)) - 1.0


def _surge(traj, tr) -> tuple[float, float]:
    """Mean surge velocity error over the run as a fraction of the speed, and in the trajectory's own sigma."""
    from auvnav.fusion import interpolate_trajectory
    from auvnav.geometry import interp_vectors

    tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
    o = interpolate_trajectory(traj, tq)
    vt = interp_vectors(tr.t, tr.vel_n, tq)
    ev = o.vel_n - vt
    c, s = np.cos(o.rpy[:, 2]), np.sin(o.rpy[:, 2])
    e = c * ev[:, 0] + s * ev[:, 1]
    sp = np.maximum(np.linalg.norm(vt[:, :2], axis=1), 0.05)
    if o.vel_cov_n is None:
        return float(np.mean(e / sp)), math.nan
    C = o.vel_cov_n
    v = c * c * C[:, 0, 0] + 2 * c * s * C[:, 0, 1] + s * s * C[:, 1, 1]
    return float(np.mean(e / sp)), float(np.mean(e / np.sqrt(v)))


def _scale(g, key: str) -> tuple[float, float]:
    v = g.options.get(key)
    s = g.report.constants_sigma.get(key)
    return (math.nan if v is None else float(v[0])), (math.nan if s is None else float(s[0]))


def _front(seed: int, duration: float, fps: float, cache: str | None = None):
    """The seed's bundle (without images and pings) and the front ends' rows, as ``bench_graph.py --pool`` makes
    them; with ``cache`` kept in ``cache/s{seed}_{duration}_{fps}.pkl`` (read back when it exists)."""
    import os
    import pickle

    from auvnav.config import AuvnavConfig
    from auvnav.fusion import FusionConfig
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    path = None if cache is None else os.path.join(cache, f"s{seed}_{duration:g}_{fps:g}.pkl")
    if path is not None and os.path.exists(path):
        with open(path, "rb") as f:
            d = pickle.load(f)
        return d["bundle"], d["rel"], fcfg
    sens = ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera")
    b = simulate(make_sim_config({"camera": {"fps": fps}}, duration_s=duration), seed=seed).bundle
    run = run_mission(b, AuvnavConfig(fusion=fcfg), sensors=sens, smooth=True)
    b = dataclasses.replace(b, camera=None, sonar=None)
    if path is not None:
        os.makedirs(cache, exist_ok=True)
        with open(path, "wb") as f:
            pickle.dump({"bundle": b, "rel": run.relative}, f)
    return b, run.relative, fcfg


def _dvl_scaled(b, seed: int, how: str | None):
    """The bundle with its DVL's scale error set to ``how`` (a fraction, or ``draw``: N(0, declared sigma) from
    ``default_rng(500 + seed)``) in place of the simulator's fixed +0.002; the declared prior is kept."""
    if how is None:
        return b, math.nan
    s0 = float(b.meta.dvl.scale_sigma)  # the simulator's error is its declared size
    e = float(np.random.default_rng(500 + seed).normal(0.0, s0)) if how == "draw" else float(how)
    dvl = dataclasses.replace(b.dvl, vel_d=b.dvl.vel_d * ((1.0 + e) / (1.0 + s0)))
    return dataclasses.replace(b, dvl=dvl), e


def _seeds(seeds: list[int], duration: float, fps: float, cache: str | None, dvl_scale: str | None = None) -> None:
    from auvnav.fusion import run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph

    print("| seed | RTS ATE (m) | graph ATE | graph, rows independent | graph surge error / speed (in its sigma) | "
          "graph DVL scale (truth +0.0020 unless --dvl-scale) | graph camera scale | no DVL: camera scale (z) | "
          "no DVL ATE |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    zs, ratio = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        b, rel, fcfg = _front(seed, duration, fps, cache)
        b, e_dvl = _dvl_scaled(b, seed, dvl_scale)
        if dvl_scale is not None:
            print(f"  (seed {seed}: DVL scale error {e_dvl:+.5f})")
        rows = planted_rows(rel, b.truth, b.attitude)
        base = {"dvl", "depth", "heading", "attitude"}
        fs = base | set(rows)
        rl = list(rows.values())
        rts = run_filter(b, fcfg, sensors=fs, relative=rl, smooth=True)
        g = run_graph(b, fcfg, sensors=fs, relative=rl)
        gi = run_graph(b, fcfg, sensors=fs, relative=rl, graph=GraphConfig(condition_on_attitude=False))
        gn = run_graph(b, fcfg, sensors=fs - {"dvl"}, relative=rl)
        sf, sz = _surge(g.trajectory, b.truth)
        ds, dss = _scale(g, "dvl_scale")
        cs, css = _scale(g, "camera_scale")
        ns, nss = _scale(gn, "camera_scale")
        zs.append(ns / nss)
        ratio.append(_hate(g.trajectory, b.truth) / _hate(rts.smoothed, b.truth))
        print(
            f"| {seed} | {_hate(rts.smoothed, b.truth):.4f} | {_hate(g.trajectory, b.truth):.4f} | "
            f"{_hate(gi.trajectory, b.truth):.4f} | {sf:+.2e} ({sz:+.2f}) | {ds:+.4f} +- {dss:.4f} | "
            f"{cs:+.4f} +- {css:.4f} | {ns:+.4f} +- {nss:.4f} ({ns / nss:+.2f}) | "
            f"{_hate(gn.trajectory, b.truth):.4f} |",
            flush=True,
        )
        print(f"  (seed {seed}: {time.perf_counter() - t0:.0f} s wall)", flush=True)
    z = np.array(zs)
    print(f"median graph / RTS {np.median(ratio):.2f}; graph better on {int(np.sum(np.array(ratio) < 1))} of {z.size}")
    print(f"no DVL, camera scale / sigma over {z.size} seeds: mean {z.mean():+.2f}, mean z^2 {np.mean(z**2):.2f}")


def _variant(text: str) -> dict:
    """``"camera_scale_sigma=0.001,correlate_heights=true"`` -> GraphConfig keyword arguments."""
    out: dict = {}
    for part in filter(None, text.split(",")):
        k, v = part.split("=")
        out[k.strip()] = {"true": True, "false": False}.get(v.strip().lower(), None)
        if out[k.strip()] is None:
            out[k.strip()] = float(v)
    return out


def _ab(
    seeds: list[int], duration: float, fps: float, cache: str | None, variants: list[str], peer_too: bool = False
) -> None:
    """The front end's real rows (all sources, as ``bench_graph.py --pool``): the ESKF + RTS, the default graph and
    each variant on the same bundle and rows; ATE from the truth's start, NEES from ``perturbed_start(1000 + seed)``
    (% of epochs inside the one-run 95 % bounds, position / velocity / roll-pitch / yaw).

    ``peer_too``: a variant's ``camera_scale_sigma`` is given as ``FusionConfig.camera_scale_sigma`` instead, which
    the ESKF and the graph both read, and the ESKF + RTS is run again with it: the variant's graph / RTS ratio is
    then against the RTS with the same prior (and against the default RTS too)."""
    from scipy.stats import chi2

    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.eval import state_nees
    from auvnav.fusion import interpolate_trajectory, run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph

    names = ["default"] + variants
    cfgs, fsig = [GraphConfig()], [None]
    for v in variants:
        kw = _variant(v)
        fsig.append(kw.pop("camera_scale_sigma", None) if peer_too else None)
        cfgs.append(GraphConfig(**kw))
    bounds = [chi2.ppf([0.025, 0.975], d) for d in (3, 3, 2, 1)]
    ate: dict[str, list[float]] = {n: [] for n in ["rts"] + names}
    ate_rts = {n: ate["rts"] for n in names}  # each graph's own peer: the RTS with the same camera prior
    for n, fs_ in zip(names, fsig, strict=True):
        if fs_ is not None:
            ate_rts[n] = []
    for seed in seeds:
        b, rel, fcfg = _front(seed, duration, fps, cache)
        tr = b.truth
        fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
        rl = list(rel.values())
        rts = run_filter(b, fcfg, sensors=fs, relative=rl, smooth=True)
        ate["rts"].append(_hate(rts.smoothed, tr))
        # the camera rows' true scale: their translations against the exact ones given the AHRS (least squares)
        ex = planted_rows(rel, tr, b.attitude)["camera"].delta[:, :2]
        s_true = float(np.sum(rel["camera"].delta[:, :2] * ex) / np.sum(ex * ex)) - 1.0
        print(
            f"seed {seed}: the camera rows' true scale {s_true:+.5f}; RTS camera scale "
            f"{rts.options.get('camera_scale', [math.nan])[-1]:+.5f}, DVL scale "
            f"{rts.options.get('dvl_scale', [math.nan])[-1]:+.5f} (truth +0.00200)",
            flush=True,
        )
        init = perturbed_start(b, fcfg, 1000 + seed)
        tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
        for name, gc, fs_ in zip(names, cfgs, fsig, strict=True):
            c0 = time.process_time()
            fc = fcfg if fs_ is None else fcfg.model_copy(update={"camera_scale_sigma": fs_})
            if fs_ is not None:
                rv = run_filter(b, fc, sensors=fs, relative=rl, smooth=True)
                ate_rts[name].append(_hate(rv.smoothed, tr))
                print(
                    f"seed {seed} {name}: RTS with fusion.camera_scale_sigma={fs_:g}: ATE {ate_rts[name][-1]:.4f} m "
                    f"(default RTS {ate['rts'][-1]:.4f}); camera scale {rv.options['camera_scale'][-1]:+.5f}, DVL "
                    f"scale {rv.options.get('dvl_scale', [math.nan])[-1]:+.5f}",
                    flush=True,
                )
            g = run_graph(b, fc, sensors=fs, relative=rl, graph=gc)
            a = _hate(g.trajectory, tr)
            ate[name].append(a)
            gp = run_graph(b, fc, sensors=fs, relative=rl, initial=init, graph=gc)
            n = state_nees(interpolate_trajectory(gp.trajectory, tq), tr)
            ins = "/".join(f"{100 * np.mean((n[:, i] > lo) & (n[:, i] < hi)):.0f}" for i, (lo, hi) in enumerate(bounds))
            ds, dss = _scale(g, "dvl_scale")
            cs, css = _scale(g, "camera_scale")
            print(
                f"seed {seed} {name}: ATE RTS {ate_rts[name][-1]:.4f} graph {a:.4f} m "
                f"(graph / RTS {a / ate_rts[name][-1]:.2f}); "
                f"NEES % inside {ins} (means {'/'.join(f'{m:.2f}' for m in n.mean(axis=0))}); DVL scale {ds:+.5f} +- "
                f"{dss:.5f}, camera scale {cs:+.5f} +- {css:.5f}; {time.process_time() - c0:.0f} s CPU",
                flush=True,
            )
    print(
        "| graph | RTS | seeds | median of per-seed graph / RTS | median graph ATE / median RTS ATE (m) | better on |"
    )
    print("|---|---|---|---|---|---|")
    for name in names:
        a = np.array(ate[name])
        for peer in dict.fromkeys(["rts", name]):  # the default RTS, then the RTS with the same prior
            if peer != "rts" and ate_rts[name] is ate["rts"]:
                continue
            r = np.array(ate["rts"] if peer == "rts" else ate_rts[name])
            print(
                f"| {name} | {'default' if peer == 'rts' else 'same prior'} | {','.join(map(str, seeds))} | "
                f"{np.median(a / r):.2f} | {np.median(a):.4f} / {np.median(r):.4f} "
                f"= {np.median(a) / np.median(r):.2f} | {int(np.sum(a < r))} of {a.size} |"
            )


_IMU_ERRORS = ("gyro_bias_instability_deg_h", "gyro_turn_on_bias_deg_h", "gyro_scale_ppm",
               "accel_bias_instability_mg", "accel_turn_on_bias_mg", "accel_scale_ppm")  # fmt: skip


def _imu_draws(
    seed: int,
    n: int,
    duration: float,
    fps: float,
    cache: str | None,
    model: str = "full",
    rng_base: int | None = None,
    with_dvl: bool = False,
) -> None:
    from auvnav.fusion.graph import run_graph
    from auvnav.sim import make_sim_config
    from auvnav.sim.core import _WORLD_SEED_SLOT, _rng, build_world, plan_truth
    from auvnav.sim.nav import simulate_imu

    b, rel, fcfg = _front(seed, duration, fps, cache)
    rows = planted_rows(rel, b.truth, b.attitude)
    cfg = make_sim_config({"camera": {"fps": fps}}, duration_s=duration)
    truth = plan_truth(cfg, build_world(cfg, _rng(seed, _WORLD_SEED_SLOT)))
    icfg = cfg.imu if model == "full" else cfg.imu.model_copy(update=dict.fromkeys(_IMU_ERRORS, 0.0))
    fs = {"depth", "heading", "attitude"} | set(rows) | ({"dvl"} if with_dvl else set())
    est, sig, kz = [], [], []
    for j in range(n):
        rng = _rng(j, 1) if rng_base is None else np.random.default_rng(rng_base + j)
        imu = simulate_imu(truth, icfg, rng)[0]  # the bundle's declared ImuSpec is kept
        g = run_graph(dataclasses.replace(b, imu=imu), fcfg, sensors=fs, relative=list(rows.values()))
        s, ss = _scale(g, "camera_scale")
        est.append(s)
        sig.append(ss)
        ate = _hate(g.trajectory, b.truth)
        dvl = ""
        if with_dvl:
            k, ks = _scale(g, "dvl_scale")
            kz.append(k)
            dvl = f"; DVL scale {k:+.5f} +- {ks:.5f}"
        print(f"IMU draw {j}: camera scale {s:+.5f} +- {ss:.5f} ({s / ss:+.2f}){dvl}; ATE {ate:.4f} m", flush=True)
    e, s = np.array(est), np.array(sig)
    sd = e.std(ddof=1)
    if with_dvl:
        print(f"DVL scale over the draws: mean {np.mean(kz):+.5f}, spread (std) {np.std(kz, ddof=1):.5f}")
    wd = "with" if with_dvl else "no"
    print(f"seed {seed}'s trajectory, {n} IMU draws ({model}), {wd} DVL: camera scale mean {e.mean():+.5f}, "
          f"spread (std) {sd:.5f} against the declared sigma {np.median(s):.5f} (ratio {sd / np.median(s):.2f}); "
          f"mean z^2 {np.mean((e / s) ** 2):.2f}")  # fmt: skip


def _row_errors(seeds: list[int], duration: float, fps: float, cache: str | None) -> None:
    """The camera odometry rows' errors given the AHRS, whitened: correlation between rows (module docstring)."""
    from auvnav.fusion.graph.smoother import _height_terms

    lags = (1, 2, 3, 5, 10)
    for seed in seeds:
        b, rel, _ = _front(seed, duration, fps, cache)
        rm = rel["camera"]
        o = np.argsort(rm.t0)
        e = (rm.delta - planted_rows(rel, b.truth, b.attitude)["camera"].delta)[o]
        e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
        C = rm.cov_given_rp[o]
        s = np.sqrt(np.einsum("nii->ni", C))
        w = e / s
        # the heights' model: each row's height error A n over the altimeter samples it shares with its neighbours
        hj, ht, hw = rm.height_jacobian[o], rm.height_t[o], rm.height_w[o]
        terms = [_height_terms(C[j], hj[j], ht[j], hw[j])[1] for j in range(o.size)]

        def model(i: int, j: int, a: int, terms=terms, s=s) -> float:
            _, ii, jj = np.intersect1d(terms[i][0], terms[j][0], return_indices=True)
            return float(terms[i][1][a, ii] @ terms[j][1][a, jj]) / (s[i, a] * s[j, a])

        for a, name in ((0, "along (x)"), (1, "across (y)"), (2, "yaw")):
            meas = [float(np.mean(w[:-L, a] * w[L:, a])) for L in lags]
            mod = [float(np.mean([model(i, i + L, a) for i in range(0, o.size - L)])) for L in lags]
            sums = []
            for k in (1, 4, 16, 64):
                m = (o.size // k) * k
                sums.append(float(w[:m, a].reshape(-1, k).sum(1).var() / k))
            print(
                f"seed {seed} camera rows, {name}: mean z^2 {np.mean(w[:, a] ** 2):.2f}; whitened covariance at lags "
                f"{lags}: measured {np.round(meas, 2)}, heights' model {np.round(mod, 2)}; var(sum of k rows) / k "
                f"for k = 1, 4, 16, 64: {np.round(sums, 2)} (independent rows: 1)",
                flush=True,
            )


def _stiff_rows(b, sigma: tuple[float, float, float], dt: float = 0.5):
    """Odometry rows planted exact from the truth every ``dt`` from 2 s (``relative_motion_model`` of the truth, no
    noise, no roll/pitch terms), source ``camera``, covariance ``diag(sigma^2)``."""
    from auvnav.geometry import interp_rotations, interp_vectors
    from auvnav.sensors.relative import relative_motion_model
    from auvnav.types import RelativeMotions

    tr = b.truth
    t = np.arange(2.0, tr.t[-1] - 1.0, dt)
    t0, t1 = t[:-1], t[1:]
    p0, p1 = interp_vectors(tr.t, tr.pos_n, t0), interp_vectors(tr.t, tr.pos_n, t1)
    R0, R1 = (interp_rotations(tr.t, tr.att, x).as_matrix() for x in (t0, t1))
    h = np.array([relative_motion_model(p0[j], R0[j], p1[j], R1[j])[0] for j in range(t0.size)])
    return RelativeMotions(t0, t1, h, np.tile(np.diag(np.square(sigma)), (t0.size, 1, 1)), "camera")


def _honesty(seeds: list[int], duration: float) -> None:
    """The velocity scale's honesty with the path's shape given: per seed the bundle without images (the same
    world, truth and navigation streams as the pool's), rows planted exact and stiff (the conditioned camera rows'
    size: 2.1 / 0.4 mm, 0.07 mrad per 0.5 s), the default graph. The rows' scale truth is 0, so the camera scale is
    the graph's velocity-scale error; with an honest model its error over the seeds is inside its marginal sigma
    (mean z^2 near 1, below it by the rows' own share, which exact rows remove)."""
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph
    from auvnav.sim import make_sim_config, simulate

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    over = {"camera": {"enabled": False}, "sonar": {"enabled": False}}
    zc, zk = [], []
    print("| seed | graph ATE m | camera scale = velocity-scale error (z) | DVL scale (data's realised; z) |")
    print("|---|---|---|---|")
    for seed in seeds:
        b = simulate(make_sim_config(over, duration_s=duration), seed=seed).bundle
        rows = _stiff_rows(b, (2.1e-3, 0.4e-3, 7e-5))
        fs = {"dvl", "depth", "heading", "attitude", "camera"}
        g = run_graph(b, fcfg, sensors=fs, relative=[rows], graph=GraphConfig(odometry_kernel="none"))
        c, cs = _scale(g, "camera_scale")
        k, ks = _scale(g, "dvl_scale")
        kr = realised_dvl_scale(b)
        zc.append(c / cs)
        zk.append((k - kr) / ks)
        print(f"| {seed} | {_hate(g.trajectory, b.truth):.4f} | {c:+.5f} +- {cs:.5f} ({zc[-1]:+.2f}) | "
              f"{k:+.5f} +- {ks:.5f} ({kr:+.5f}; {zk[-1]:+.2f}) |", flush=True)  # fmt: skip
    z, w = np.array(zc), np.array(zk)
    print(
        f"{z.size} seeds: camera scale z mean {z.mean():+.2f}, mean z^2 {np.mean(z**2):.2f}, |z| > 2 on "
        f"{int(np.sum(np.abs(z) > 2))}; DVL scale z mean {w.mean():+.2f}, mean z^2 {np.mean(w**2):.2f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="5")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--camera-fps", type=float, default=2.0)
    ap.add_argument("--imu-draws", type=int, default=0, help="re-draw the IMU N times on the first seed's trajectory")
    ap.add_argument(
        "--dvl-scale",
        help="set the DVL's scale error (a fraction, or 'draw': one per seed from the declared prior) instead of "
        "the simulator's +0.002 on every seed",
    )
    ap.add_argument("--cache", help="keep each seed's bundle and front-end rows here (pickles) and reuse them")
    ap.add_argument(
        "--imu-model",
        choices=("full", "white"),
        default="full",
        help="--imu-draws: the simulator's "
        "whole IMU model, or its white noise only (biases and scale factors zeroed; declared spec kept)",
    )
    ap.add_argument("--rng-base", type=int, help="--imu-draws: draw j from numpy.random.default_rng(BASE + j)")
    ap.add_argument("--row-errors", action="store_true", help="the camera rows' error correlation per seed")
    ap.add_argument("--imu-dvl", action="store_true", help="--imu-draws: with the DVL in (its data as simulated)")
    ap.add_argument("--honesty", action="store_true", help="per seed, exact stiff planted rows: the velocity scale's z")
    ap.add_argument(
        "--ab",
        action="append",
        metavar="K=V,...",
        help="the real rows: the RTS, the default graph and the graph with these GraphConfig settings (repeatable), "
        "ATE and NEES per seed and the two ratios",
    )
    ap.add_argument(
        "--peer-too",
        action="store_true",
        help="--ab: a variant's camera_scale_sigma goes to FusionConfig (both estimators read it) and the ESKF + RTS "
        "is run with it too: like for like",
    )
    a = ap.parse_args()
    seeds = parse_seeds(a.seeds)
    if a.ab:
        _ab(seeds, a.duration, a.camera_fps, a.cache, a.ab, a.peer_too)
    elif a.honesty:
        _honesty(seeds, a.duration)
    elif a.row_errors:
        _row_errors(seeds, a.duration, a.camera_fps, a.cache)
    elif a.imu_draws:
        _imu_draws(seeds[0], a.imu_draws, a.duration, a.camera_fps, a.cache, a.imu_model, a.rng_base, a.imu_dvl)
    else:
        _seeds(seeds, a.duration, a.camera_fps, a.cache, a.dvl_scale)


if __name__ == "__main__":
    main()
