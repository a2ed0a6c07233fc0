"""The factor graph against the ESKF + RTS with the loop closures off, and per relative source, on the simulated pool.

    PYTHONPATH=src python benchmarks/bench_graph_loops.py --seeds 0,1,5,8 --cache DIR
    PYTHONPATH=src python benchmarks/bench_graph_loops.py --seeds 5 --cache DIR --subsets nolo --variants eskf-like,...

A batch smoother over the same linearised model as an RTS smoother should give the same estimate (the difference far
inside the smoothed covariances), so with the loops off the graph should not lose to the RTS; where it does, some
factor or state of the graph differs from the ESKF's model. Each seed's front-end rows are ``bench_graph_scale._front``
(the same calls as ``bench_graph.py --pool``; cached with ``--cache``). Subsets of the relative rows (``--subsets``):

- ``all``: every source, loops included (``bench_graph.py --pool``'s run);
- ``nolo``: the loop closures (sources ending in ``_loop``) off; ``nolo-cam``: and the sonar rows off (camera rows
  only); ``nolo-son``: and the camera rows off (sonar rows only); ``none``: no relative rows (IMU, DVL, depth,
  compass, AHRS); ``cam`` / ``son``: one sensor with its loops.

Graph variants (``--variants``; GraphConfig settings from the default): ``default``; ``eskf-like`` (the ESKF's model:
camera rows with their AHRS term, ``condition_on_attitude=False``, no accelerometer scale variable, no robust kernels
on the aiding and odometry rows); and single switches ``indep`` (``condition_on_attitude=False``), ``noas``
(``estimate_accel_scale=False``), ``nokern`` (``aiding_kernel`` and ``odometry_kernel`` ``none``), ``noloopkern``
(``loop_kernel`` ``none``), ``loopk4`` (``loop_kernel_k=4``), ``kf05`` (``keyframe_s=0.5``). Per run: horizontal
ATE (m), and for the graph its difference from the RTS path at the graph's keyframes: the horizontal RMS (m) and the
mean horizontal Mahalanobis^2 in the RTS's smoothed covariance less the start prior (2 dof, ``_diff``; "agree" is far
below 2), the DVL and relative scales.

``--plant exact|noisy`` replaces the camera rows by rows made from the truth (``_planted``): ``h(truth) + G (rp -
q(truth))`` with the rows' own AHRS roll/pitch terms ``G`` (``--plant-g zero``: none), plus nothing (``exact``) or a
draw from ``cov_given_rp`` (``noisy``); with ``--plant-cov tight`` both estimators take ``cov_given_rp`` as the rows'
covariance (no roll/pitch terms: the RTS then has the graph's row information). ``--vrw-scale X`` declares the
accelerometer's velocity random walk X times the mission's to both estimators; ``--dvl-error E`` sets the DVL data's
scale error to E (``bench_graph_scale._dvl_scaled``; the simulator's is +0.002, its declared sigma); ``--resim-imu
F=V`` simulates the seed's bundle again with those IMU figures (data and declaration; the same draws otherwise, camera
and sonar off, so only with ``--plant``). ``--loops``
prints, per seed, each loop source's rows that the default graph (all rows) down-weighted and their whitened error at
the truth (``_loops``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _seeds import parse_seeds

SUBSETS = {
    "all": lambda k: True,
    "nolo": lambda k: not k.endswith("_loop"),
    "nolo-cam": lambda k: k == "camera",
    "nolo-son": lambda k: k == "sonar",
    "none": lambda k: False,
    "cam": lambda k: k.startswith("camera"),
    "son": lambda k: k.startswith("sonar"),
}

VARIANTS = {
    "default": {},
    "eskf-like": {
        "condition_on_attitude": False,
        "estimate_accel_scale": False,
        "aiding_kernel": "none",
        "odometry_kernel": "none",
    },
    "indep": {"condition_on_attitude": False},
    "noas": {"estimate_accel_scale": False},
    "nokern": {"aiding_kernel": "none", "odometry_kernel": "none"},
    "noloopkern": {"loop_kernel": "none"},
    "loopk4": {"loop_kernel_k": 4.0},
    "kf05": {"keyframe_s": 0.5},
}


def _hate(traj, tr) -> float:
    from auvnav.geometry import interp_vectors

    pt = interp_vectors(tr.t, tr.pos_n, traj.t, extrapolate=True)
    return float(np.sqrt(np.mean(np.sum((traj.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))


def _diff(g, r, sigma0: float) -> tuple[float, float]:
    """Graph - RTS at the graph's keyframes: horizontal RMS (m), and the mean horizontal Mahalanobis^2 (2 dof) in
    the RTS's smoothed covariance less the start's prior ``sigma0^2 I``.

    The pool has no absolute horizontal aiding, so the horizontal position is ``x_0 + r_k`` with the start a gauge
    that both smoothers share (``bench_graph._start_offset_nees``); the RTS's covariance of ``r_k`` alone is
    ``P_k - sigma0^2 I`` (epochs where that is not positive definite, at the start, are skipped).
    """
    from auvnav.geometry import interp_vectors

    m = (g.t >= r.t[0]) & (g.t <= r.t[-1])
    s = interp_vectors(r.t, r.pos_n, g.t[m])
    sc = interp_vectors(r.t, r.pos_cov_n.reshape(-1, 9), g.t[m]).reshape(-1, 3, 3)[:, :2, :2] - sigma0**2 * np.eye(2)
    d = (g.pos_n[m] - s)[:, :2]
    ok = np.linalg.eigvalsh(sc)[:, 0] > 1e-10
    m2 = np.einsum("ni,nij,nj->n", d[ok], np.linalg.inv(sc[ok]), d[ok])
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1)))), float(np.mean(m2))


def _planted(rm, tr, how: str, g: str, cov: str, seed: int):
    """The camera rows made from the truth (see the module docstring); the same times, covariances and terms."""
    import dataclasses

    from auvnav.geometry import interp_rotations, interp_vectors
    from auvnav.sensors.attitude import roll_pitch_model
    from auvnav.sensors.relative import relative_motion_model

    p0, p1 = interp_vectors(tr.t, tr.pos_n, rm.t0), interp_vectors(tr.t, tr.pos_n, rm.t1)
    R0 = interp_rotations(tr.t, tr.att, rm.t0).as_matrix()
    R1 = interp_rotations(tr.t, tr.att, rm.t1).as_matrix()
    M = len(rm.t0)
    h, q = np.empty((M, 3)), np.empty((M, 4))
    for j in range(M):
        h[j] = relative_motion_model(p0[j], R0[j], p1[j], R1[j])[0]
        q[j, :2], q[j, 2:] = roll_pitch_model(R0[j])[0], roll_pitch_model(R1[j])[0]
    has_rp = rm.rp_jacobian is not None
    G = rm.rp_jacobian.copy() if (has_rp and g != "zero") else np.zeros((M, 3, 4))
    rp_a = rm.rp_assumed if has_rp else q
    n = np.zeros((M, 3))
    if how == "noisy":
        L = np.linalg.cholesky(rm.cov_given_rp)
        n = np.einsum("nij,nj->ni", L, np.random.default_rng(900 + seed).standard_normal((M, 3)))
    z = h + np.einsum("nij,nj->ni", G, rp_a - q) + n
    if cov == "tight":
        return dataclasses.replace(
            rm, delta=z, cov=rm.cov_given_rp.copy(), rp_assumed=None, rp_jacobian=None, cov_given_rp=None,
            height_t=None, height_w=None, height_jacobian=None, height=None,
        )  # fmt: skip
    return dataclasses.replace(rm, delta=z, rp_jacobian=G if has_rp else None)


def _vrw(b, x: float):
    """The bundle with its declared accelerometer VRW times ``x`` (mission.toml's figure, not the data)."""
    import dataclasses

    isp = b.meta.imu.model_copy(update={"accel_vrw_m_s_sqrt_h": b.meta.imu.accel_vrw_m_s_sqrt_h * x})
    meta = (
        dataclasses.replace(b.meta, imu=isp)
        if dataclasses.is_dataclass(b.meta)
        else b.meta.model_copy(update={"imu": isp})
    )
    return dataclasses.replace(b, meta=meta)


def _loops(seed: int, b, rel, fcfg) -> None:
    """Loops on, default graph: per loop source, its rows, those the kernel down-weighted, and each row's whitened
    error at the truth (3 dof, the covariance the graph gave it: ``cov_given_rp`` at the true roll/pitch where it
    conditions, else ``cov``) against the 0.9999 chi-square point (21.1)."""
    from auvnav.fusion.graph import GraphConfig, run_graph

    rows = list(rel.values())
    fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
    gc = GraphConfig()
    g = run_graph(b, fcfg, sensors=fs, relative=rows, graph=gc)
    for src, rm in rel.items():
        rep = g.report.factors.get(src)
        if rep is None or not src.endswith("_loop"):
            continue
        cond = gc.condition_on_attitude and rm.rp_assumed is not None
        pl = _planted(rm, b.truth, "exact", "asis" if cond else "zero", "asis", seed)  # the model at the truth
        e = rm.delta - pl.delta
        e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
        C = rm.cov_given_rp if cond else rm.cov
        nis = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
        down = rep.downweighted(gc.downweight_below)
        idx = [int(np.flatnonzero((np.abs(rm.t1 - t1) < 1e-9) & (np.abs(rm.t0 - t0) < 1e-9))[0])
               for t1, t0 in zip(rep.t, rep.t0, strict=True)]  # fmt: skip
        nd = nis[idx]
        print(
            f"seed {seed} {src}: {len(rm)} rows found, {len(idx)} in the graph, {int(down.sum())} down-weighted "
            f"(truth NIS of those {np.round(nd[down], 1).tolist()}, weights {np.round(rep.weight[down], 2).tolist()}); "
            f"kept rows with truth NIS > 21.1: {int(((nd > 21.1) & ~down).sum())}; median truth NIS "
            f"{np.median(nis):.2f}",
            flush=True,
        )


def _scales(opts: dict, last: bool = True) -> str:
    out = []
    for k in sorted(opts):
        if k.endswith("_scale") and k not in ("gyro_scale", "accel_scale"):
            v = np.asarray(opts[k])
            out.append(f"{k.removesuffix('_scale')} {float(v.reshape(v.shape[0], -1)[-1, 0]):+.5f}")
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,5,8")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--camera-fps", type=float, default=2.0)
    ap.add_argument("--cache", help="bench_graph_scale's front-end pickles (made when missing)")
    ap.add_argument("--subsets", default="all,nolo,nolo-cam,nolo-son,none", help="comma list of " + ",".join(SUBSETS))
    ap.add_argument("--plant", choices=("exact", "noisy"), help="camera rows made from the truth (_planted)")
    ap.add_argument("--plant-g", choices=("asis", "zero"), default="asis", help="--plant: the rows' G or none")
    ap.add_argument("--plant-cov", choices=("asis", "tight"), default="asis", help="--plant: cov_given_rp to both")
    ap.add_argument("--vrw-scale", type=float, help="declared accelerometer VRW times this, both estimators")
    ap.add_argument("--dvl-error", help="the DVL data's scale error set to this (bench_graph_scale._dvl_scaled)")
    ap.add_argument(
        "--resim-imu", metavar="F=V,...", help="with --plant: the bundle simulated again (camera and sonar off; the "
        "same draws) with these [imu] figures, e.g. accel_vrw_m_s_sqrt_h=0.01 (the data and the declaration)"
    )  # fmt: skip
    ap.add_argument("--loops", action="store_true", help="only the loop closures' down-weighting check")
    ap.add_argument("--variants", default="default,eskf-like", help="comma list of " + ",".join(VARIANTS))
    a = ap.parse_args()

    from auvnav.fusion import run_filter
    from auvnav.fusion.graph import GraphConfig, run_graph
    from bench_graph_scale import _front

    subsets = a.subsets.split(",")
    variants = a.variants.split(",")
    print("| seed | rows | RTS ATE m | " + " | ".join(f"graph {v}: ATE m (/RTS), diff rms m, mahal^2" for v in variants)
          + " | RTS scales; graph " + variants[0] + " down-weighted |")  # fmt: skip
    print("|---" * (4 + len(variants)) + "|")
    for seed in parse_seeds(a.seeds):
        b, rel, fcfg = _front(seed, a.duration, a.camera_fps, a.cache)
        tr = b.truth
        if a.loops:
            _loops(seed, b, rel, fcfg)
            continue
        if a.resim_imu:
            from auvnav.sim import make_sim_config, simulate

            if not a.plant:
                raise SystemExit("--resim-imu needs --plant (the front ends' rows are of the original bundle)")
            imu = {k: float(v) for k, v in (kv.split("=") for kv in a.resim_imu.split(","))}
            over = {"camera": {"enabled": False}, "sonar": {"enabled": False}, "imu": imu}
            b = simulate(make_sim_config(over, duration_s=a.duration), seed=seed).bundle
            tr = b.truth
        if a.plant:
            rel = {**rel, "camera": _planted(rel["camera"], tr, a.plant, a.plant_g, a.plant_cov, seed)}
        if a.vrw_scale:
            b = _vrw(b, a.vrw_scale)
        if a.dvl_error is not None:
            from bench_graph_scale import _dvl_scaled

            b, _ = _dvl_scaled(b, seed, a.dvl_error)
        for sub in subsets:
            keep = {k: v for k, v in rel.items() if SUBSETS[sub](k)}
            fs = {"dvl", "depth", "heading", "attitude"} | set(keep)
            rows = list(keep.values())
            t0 = time.perf_counter()
            rts = run_filter(b, fcfg, sensors=fs, relative=rows, smooth=True)
            t_r = time.perf_counter() - t0
            a_r = _hate(rts.smoothed, tr)
            cells, times, down = [], [], {}
            for v in variants:
                t0 = time.perf_counter()
                g = run_graph(b, fcfg, sensors=fs, relative=rows, graph=GraphConfig(**VARIANTS[v]))
                times.append(time.perf_counter() - t0)
                a_g = _hate(g.trajectory, tr)
                d, m2 = _diff(g.trajectory, rts.smoothed, fcfg.init_pos_sigma_m)
                cells.append(f"{a_g:.4f} ({a_g / a_r:.2f}), {d:.4f}, {m2:.2f}; {_scales(g.options)}")
                if not down:
                    down = {k: n for k, n in g.report.downweighted.items() if n}
            nrow = "+".join(f"{k} {len(v)}" for k, v in keep.items()) or "-"
            print(f"| {seed} {sub} | {nrow} | {a_r:.4f} | " + " | ".join(cells) + f" | {_scales(rts.options)}; "
                  f"down {down}; RTS rejected {dict(rts.rejected)}; s RTS {t_r:.0f} graph "
                  f"{'/'.join(f'{x:.0f}' for x in times)} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
