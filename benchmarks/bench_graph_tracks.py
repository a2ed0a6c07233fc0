"""How much could multi-frame camera constraints give the graph? Headroom bounds on the simulated pool.

    PYTHONPATH=src python benchmarks/bench_graph_tracks.py --seeds 0-9 --cache DIR --variants real,yaw,exact
    PYTHONPATH=src python benchmarks/bench_graph_tracks.py --seeds 0-9 --cache DIR --variants real,stiff,stiff-real
    PYTHONPATH=src python benchmarks/bench_graph_tracks.py --seeds 5 --cache DIR --kf-dir KDIR --every 2 \
        --variants real,kf,kf-yaw
    PYTHONPATH=src python benchmarks/bench_graph_tracks.py --seeds 10-19 --cache DIR --variants floor --nees

Features tracked over many frames (landmarks) give a camera constraint that does not random-walk pair by pair; what
they can remove from the camera odometry rows is the part of each row's error that is not common to the frames of a
track: the pixel noise, not the altimeter heights (each frame's floor points are scaled by its camera height, and
the heights are a 5 s line fit, common to a track's frames). Rather than build the landmarks first, this bench bounds
what they could give: it replaces the camera odometry rows (source ``camera``; the loop closures and the sonar rows
as they are) by rows no multi-frame model can beat, and runs the default graph and the ESKF + RTS on each. Each
seed's rows are ``bench_graph_scale._front`` (the same calls as ``bench_graph.py --pool``; ``--cache``).

Variants (``--variants``):

- ``real``: the front end's rows (``bench_graph.py --pool``'s run);
- ``yaw``: the rows' yaw increment exact given the AHRS (``bench_graph_scale.planted_rows``), their xy as measured:
  all the images' yaw error gone (the part of the error tracks address), the heights' along-track error kept;
- ``exact``: the rows exact given the AHRS (no error but the AHRS's, through the rows' own roll/pitch terms);
- ``stiff``: ``exact`` with the pixel part of the declared covariance (``cov_given_rp`` less the heights'
  ``G_h S G_h^T``, ``smoother._height_terms``) times ``--stiff`` (0.2: a track of about five frames), the heights'
  part kept: exact rows that the estimators also weigh more;
- ``stiff-real``: the measured rows (yaw exact) with ``stiff``'s covariance: the heights' error is real and stays;
- ``yawcal``: the measured rows with the yaw's given-roll/pitch sigma times ``--yaw-f`` (the AHRS term kept);
- ``noyaw``: the measured rows with their yaw made uninformative (variance 1e2 rad^2): no camera yaw at all;
- ``floor``: the measured rows with each frame's camera height taken from the floor as one landmark (its depth: the
  robust mean over every altimeter sample of the depth sensor's body depth plus the sample's body height above the
  floor; the pool's floor is one plane) less the depth sensor's body depth (a line over +-1 s of its samples) and the
  camera's lever arm, in place of the front end's altimeter fit: ``delta + G_h (h_floor - h_front)`` with the
  covariance's heights' part ``G_h S G_h^T`` (``_height_terms``) replaced by the depth fits' (``S`` from their
  weights and the depth sensor's sigma; the floor depth's own error, common to all rows, left out: 0.4 mm). The
  depth samples then enter both the rows and the estimators' depth factors, a correlation not modelled here (the
  proper form conditions the rows on the estimator's own depth, as the graph's on its roll/pitch); a real seabed is
  not one plane;
- ``kf``: the rows of frame pairs ``--every`` frames apart (``--kf-dir``: made here when missing, the same images
  and inputs as the pool's front end: ``simulate`` with the sonar off draws every other stream as with it) in
  place of the consecutive pairs; ``kf-yaw``: the consecutive pairs' xy (yaw variance 1e2) with the longer pairs'
  yaw only (xy variance 1e2, source ``camera_kf``): the images' yaw once, from the longer pairs.

Per seed: the RTS ATE on the real rows, then per variant the RTS and graph ATE (horizontal RMS against the truth from
the truth's start), the graph over the RTS on the real rows (the issue's ratio: the RTS cannot use what the variant
stands for) and over the RTS on the same rows (like for like); the medians over the seeds at the end.

``--loops LDIR``: the graph is given the 2 s camera loops of ``bench_loop_density.py`` (``LDIR/s{seed}_sp2.pkl``,
its ``--registered-at 2`` set; the graph's default spacing) in place of the front end's 10 s set, which the RTS
keeps (as ``bench_loop_density.py`` and the pipeline run them). ``--scales``: per variant also the graph's DVL scale
against the DVL data's realised scale (``bench_graph_scale.realised_dvl_scale``) in its marginal sigma, and its
camera scale against the camera rows' true scale (least squares of the measured translations on the exact ones; 0
for ``exact``). At the end, per variant, the RMS over the seeds of the graph's ATE and the seeds on which it is
above the first variant's, against what an honest estimator would show: if a variant's rows remove a part of the
error independent of the rest, with ``a^2`` the variant's mean square ATE and ``b^2`` the first variant's less it,
a seed gets worse (``|a + b| < |a|`` read the other way) with probability ``1/2 - asin(b / sqrt(4 a^2 + b^2)) / pi``
(the ATE taken as one error's size: a scalar reading of a path's RMS).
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

VARIANTS = ("real", "yaw", "exact", "stiff", "stiff-real", "yawcal", "noyaw", "floor", "kf", "kf-yaw")
BIG = 1e2  # the variance (m^2, rad^2) of an axis a row is made to carry no information on


def _only(rm, keep: tuple[int, ...], source: str | None = None):
    """The rows with every axis but ``keep`` made uninformative (variance BIG, no correlation)."""

    def f(C):
        C = C.copy()
        for i in range(3):
            if i not in keep:
                C[:, i, :] = 0.0
                C[:, :, i] = 0.0
                C[:, i, i] = BIG
        return C

    return dataclasses.replace(
        rm, cov=f(rm.cov), cov_given_rp=f(rm.cov_given_rp), source=source or rm.source, height_t=None,
        height_w=None, height_jacobian=None, height=None,
    )  # fmt: skip


def _stiff(rm, F: float):
    """``rm``'s covariances with the pixel part (given roll/pitch, less the heights' part) times ``F``."""
    from auvnav.fusion.graph.smoother import _height_terms

    C = rm.cov_given_rp
    Cn = np.empty_like(C)
    for j in range(len(rm.t0)):
        pix, _ = _height_terms(C[j], rm.height_jacobian[j], rm.height_t[j], rm.height_w[j])
        Cn[j] = (C[j] - pix) + F * pix + np.diag([1e-10, 1e-10, 1e-12])
    return Cn, rm.cov - C + Cn  # (given roll/pitch, with the AHRS term)


def _floor_rows(rm, b):
    """The camera rows with their heights from the floor landmark and the depth sensor (``floor``, docstring)."""
    from auvnav.fusion.graph.smoother import _height_terms
    from auvnav.vision.config import VisionConfig
    from auvnav.vision.egomotion import _R_lb_batch, _R_lb_matrix, body_heights, robust_floor_fit

    m, cfg = b.meta, VisionConfig()
    al, at, dp = b.altimeter, b.attitude, b.depth

    def rp(t):
        return np.interp(t, at.t, at.rpy[:, 0]), np.interp(t, at.t, at.rpy[:, 1])

    ta, hb = body_heights(al, at, m.altimeter.mount)  # the body origin's height at each valid sample
    zb = dp.depth - (_R_lb_batch(*rp(dp.t)) @ np.asarray(m.depth.mount.r_b))[:, 2]  # the body origin's depth
    zf = np.interp(ta, dp.t, zb) + hb  # the floor's depth at each altimeter sample
    med, keep = float(np.median(zf)), np.ones(zf.size, bool)
    for _ in range(10):  # objects on the floor give shorter ranges: a 3-sigma clip about the median
        s = 1.4826 * float(np.median(np.abs(zf - med)))
        keep = np.abs(zf - med) < 3.0 * s
        med = float(np.median(zf[keep]))
    zfloor = float(np.mean(zf[keep]))
    r_bc = np.asarray(m.camera.mount.r_b)
    sd = float(m.depth.sigma_m)

    def heights(t):
        lever = (_R_lb_matrix(*(float(x) for x in rp(t))) @ r_bc)[2]
        f = robust_floor_fit(ta, hb, t, window_s=cfg.altitude_window_s, sigma_m=m.altimeter.sigma_m,
                             degree=cfg.altitude_fit_degree)  # fmt: skip
        w = np.flatnonzero(np.abs(dp.t - t) <= 1.0)
        V = np.column_stack([np.ones(w.size), dp.t[w] - t])
        wt = np.linalg.pinv(V)[0]  # the line's value at t, linear in the samples
        return f.height - lever, zfloor - float(wt @ zb[w]) - lever, w, wt

    d, C, Cf = rm.delta.copy(), rm.cov_given_rp.copy(), rm.cov.copy()
    for j in range(len(rm.t0)):
        f0, n0, w0, a0 = heights(float(rm.t0[j]))
        f1, n1, w1, a1 = heights(float(rm.t1[j]))
        Gh = rm.height_jacobian[j]
        d[j] += Gh @ np.array([n0 - f0, n1 - f1])
        pix, _ = _height_terms(C[j], Gh, rm.height_t[j], rm.height_w[j])
        _, i0, i1 = np.intersect1d(w0, w1, return_indices=True)
        S = sd**2 * np.array([[a0 @ a0, a0[i0] @ a1[i1]], [a0[i0] @ a1[i1], a1 @ a1]])
        new = pix + Gh @ S @ Gh.T
        Cf[j] += new - C[j]
        C[j] = new
    return dataclasses.replace(
        rm, delta=d, cov_given_rp=C, cov=Cf, height_t=None, height_w=None, height_jacobian=None, height=None
    )


def _kf_rows(seed: int, every: int, duration: float, fps: float, kdir: str):
    """The camera rows of frame pairs ``every`` apart for ``seed`` (cached in ``kdir``), as the pool's front end."""
    path = os.path.join(kdir, f"s{seed}_every{every}.pkl")
    if os.path.exists(path):
        with open(path, "rb") as f:
            return pickle.load(f)["rel"]
    from auvnav.config import AuvnavConfig
    from auvnav.fusion import FusionConfig
    from auvnav.pipeline.frontends import camera_job
    from auvnav.sim import make_sim_config, simulate
    from auvnav.vision import camera_pair_frames, camera_relative_motions, merge_camera_motions

    t0 = time.perf_counter()
    over = {"camera": {"fps": fps}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=duration), seed=seed).bundle
    job = camera_job(b, AuvnavConfig(fusion=FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)))
    kw = dict(
        altimeter=job.altimeter, attitude=job.attitude, altimeter_mount=job.altimeter_mount, config=job.config,
        attitude_sigma_rad=job.attitude_sigma_rad, altitude_sigma_m=job.altitude_sigma_m, every=every,
    )  # fmt: skip
    P = len(camera_pair_frames(len(job.frames), every))
    parts = [
        camera_relative_motions(job.frames, job.spec, pairs=slice(a, min(a + job.chunk, P)), **kw)
        for a in range(0, P, job.chunk)
    ]  # the pipeline's chunks (each starts without the previous pair's homography)
    rel, rep = merge_camera_motions(parts)
    os.makedirs(kdir, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump({"rel": rel, "report": rep}, f)
    print(f"  (seed {seed}: {len(rel.t0)} rows of {P} pairs {every} frames apart, {time.perf_counter() - t0:.0f} s)")
    return rel


def _rows(v: str, rel: dict, ex, a, seed: int, b):
    """The relative rows of variant ``v`` (``ex``: the exact camera rows)."""
    cam = rel["camera"]
    if v == "real":
        return rel
    if v in ("yaw", "stiff-real"):
        d = cam.delta.copy()
        d[:, 2] = ex.delta[:, 2]
        c = dataclasses.replace(cam, delta=d)
        if v == "stiff-real":
            cg, cf = _stiff(cam, a.stiff)
            c = dataclasses.replace(c, cov_given_rp=cg, cov=cf)
        return {**rel, "camera": c}
    if v == "exact":
        return {**rel, "camera": ex}
    if v == "stiff":
        cg, cf = _stiff(cam, a.stiff)
        return {**rel, "camera": dataclasses.replace(ex, cov_given_rp=cg, cov=cf)}
    if v == "floor":
        return {**rel, "camera": _floor_rows(cam, b)}
    if v == "noyaw":
        return {**rel, "camera": _only(cam, (0, 1))}
    if v == "yawcal":
        D = np.diag([1.0, 1.0, a.yaw_f])
        cg = D @ cam.cov_given_rp @ D
        return {**rel, "camera": dataclasses.replace(cam, cov=cam.cov - cam.cov_given_rp + cg, cov_given_rp=cg)}
    if a.kf_dir is None:
        raise SystemExit(f"--variants {v} needs --kf-dir")
    kf = _kf_rows(seed, a.every, a.duration, a.camera_fps, a.kf_dir)
    if v == "kf":
        return {**rel, "camera": kf}
    return {**rel, "camera": _only(cam, (0, 1)), "camera_kf": _only(kf, (2,), "camera_kf")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--camera-fps", type=float, default=2.0)
    ap.add_argument("--cache", help="bench_graph_scale's front-end pickles (made when missing)")
    ap.add_argument("--variants", default="real,yaw,exact", help="comma list of " + ",".join(VARIANTS))
    ap.add_argument("--stiff", type=float, default=0.2, help="stiff: the pixel part of the covariance times this")
    ap.add_argument("--yaw-f", type=float, default=0.5, help="yawcal: the yaw's given-roll/pitch sigma times this")
    ap.add_argument("--kf-dir", help="kf, kf-yaw: the longer pairs' rows (made when missing)")
    ap.add_argument("--every", type=int, default=2, help="kf, kf-yaw: frames between a longer pair's two images")
    ap.add_argument("--nees", action="store_true", help="also each variant's graph from bench_graph's perturbed start: "
                    "its NEES, per seed (one run) and over the seeds")  # fmt: skip
    ap.add_argument("--loops", help="the graph's 2 s camera loops (bench_loop_density.py's LDIR, s{seed}_sp2.pkl)")
    ap.add_argument("--scales", action="store_true", help="also the graph's DVL and camera scales against their truths")
    a = ap.parse_args()

    from auvnav.fusion import run_filter
    from auvnav.fusion.graph import run_graph
    from bench_graph_scale import _front, _hate, _scale, planted_rows, realised_dvl_scale

    variants = a.variants.split(",")
    print("| seed | RTS ATE m, real rows | " + " | ".join(f"{v}: RTS, graph ATE m; graph / RTS real, / RTS same rows"
                                                         for v in variants) + " |")  # fmt: skip
    print("|---" * (2 + len(variants)) + "|")
    out = []
    nees: dict[str, list] = {v: [] for v in variants}
    for seed in parse_seeds(a.seeds):
        t0 = time.perf_counter()
        b, rel, fcfg = _front(seed, a.duration, a.camera_fps, a.cache)
        tr = b.truth
        ex = planted_rows(rel, tr, b.attitude)["camera"]
        loops = None
        if a.loops is not None:
            from bench_loop_density import subset

            with open(os.path.join(a.loops, f"s{seed}_sp2.pkl"), "rb") as f:
                loops = subset(pickle.load(f), 2.0)[0]
        if a.scales:
            xy = ex.delta[:, :2]
            s_cam = float(np.sum(rel["camera"].delta[:, :2] * xy) / np.sum(xy * xy)) - 1.0
            k_real = realised_dvl_scale(b)
            print(f"  (seed {seed}: the DVL data's scale {k_real:+.5f}, the camera rows' {s_cam:+.5f})")
        res = []
        for v in variants:
            rs = _rows(v, rel, ex, a, seed, b)
            fs = {"dvl", "depth", "heading", "attitude"} | set(rs)
            rl = list(rs.values())
            r = _hate(run_filter(b, fcfg, sensors=fs, relative=rl, smooth=True).smoothed, tr)
            rg = rl if loops is None else list({**rs, "camera_loop": loops}.values())
            gr = run_graph(b, fcfg, sensors=fs, relative=rg)
            g = _hate(gr.trajectory, tr)
            res.append((r, g))
            if a.scales:
                k, ks = _scale(gr, "dvl_scale")
                c, cs = _scale(gr, "camera_scale")
                c0 = 0.0 if v == "exact" else s_cam
                zk, zc = (k - k_real) / ks, (c - c0) / cs
                print(f"  (seed {seed} {v}: graph DVL scale {k:+.5f} +- {ks:.5f} ({zk:+.2f} sigma off the data's), "
                      f"camera scale {c:+.5f} +- {cs:.5f} ({zc:+.2f} sigma off the rows')")  # fmt: skip
            if a.nees:
                from auvnav.campaign.montecarlo import perturbed_start
                from auvnav.eval import state_nees
                from auvnav.fusion import interpolate_trajectory
                from bench_graph import _print_nees

                init = perturbed_start(b, fcfg, 1000 + seed)  # bench_graph.py --pool's draw
                gp = run_graph(b, fcfg, sensors=fs, relative=rg, initial=init)
                tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
                nees[v].append(state_nees(interpolate_trajectory(gp.trajectory, tq), tr))
                _print_nees(f"seed {seed} graph, {v}", nees[v][-1:])
        r0 = (
            res[variants.index("real")][0]
            if "real" in variants
            else _hate(
                run_filter(b, fcfg, sensors={"dvl", "depth", "heading", "attitude"} | set(rel),
                           relative=list(rel.values()), smooth=True).smoothed, tr,
            )
        )  # fmt: skip
        cells = [f"{r:.4f}, {g:.4f}; {g / r0:.2f}, {g / r:.2f}" for r, g in res]
        print(f"| {seed} | {r0:.4f} | " + " | ".join(cells) + f" |  ({time.perf_counter() - t0:.0f} s)", flush=True)
        out.append([r0] + [x for rg in res for x in rg])
    m = np.array(out)
    print()
    print("| variant | median per-seed graph / RTS real | ratio of the medians | median per-seed graph / RTS same "
          "rows | median RTS same rows / RTS real | seeds |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for i, v in enumerate(variants):
        r, g = m[:, 1 + 2 * i], m[:, 2 + 2 * i]
        print(f"| {v} | {np.median(g / m[:, 0]):.2f} | {np.median(g) / np.median(m[:, 0]):.2f} | "
              f"{np.median(g / r):.2f} | {np.median(r / m[:, 0]):.2f} | {len(m)} |")  # fmt: skip
    print()
    print("| variant | RMS over the seeds of the graph ATE m | of the RTS ATE m (same rows) | seeds where the graph "
          f"is worse than on {variants[0]} | an honest estimator's expectation |")  # fmt: skip
    print("|---|---|---|---|---|")
    g0 = m[:, 2]
    for i, v in enumerate(variants):
        r, g = m[:, 1 + 2 * i], m[:, 2 + 2 * i]
        a2, b2 = float(np.mean(g**2)), max(float(np.mean(g0**2) - np.mean(g**2)), 0.0)
        p = 0.5 - math.asin(math.sqrt(b2 / (4.0 * a2 + b2))) / math.pi
        rr = math.sqrt(float(np.mean(r**2)))
        worse, exp = (f"{int(np.sum(g > g0))} of {len(g)}", f"{p * len(g):.1f}") if i else ("-", "-")
        print(f"| {v} | {math.sqrt(a2):.4f} | {rr:.4f} | {worse} | {exp} |")
    for v in variants:
        if nees[v]:
            from bench_graph import _print_nees

            _print_nees(f"graph, {v}", nees[v])


if __name__ == "__main__":
    main()
