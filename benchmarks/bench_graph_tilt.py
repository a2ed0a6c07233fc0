"""Where the graph's roll/pitch and velocity NEES come from on the simulated pool (issue 15).

    PYTHONPATH=src python benchmarks/bench_graph_tilt.py --seeds 0,1,10 --cache DIR
    PYTHONPATH=src python benchmarks/bench_graph_tilt.py --seeds 0 --cache DIR --variants none,rows,planted

Each seed's front end is ``bench_graph_scale._front``'s (``bench_graph.py --pool``'s bundle and rows; cached with
``--cache``). The graph runs from ``perturbed_start(1000 + seed)`` (as the NEES of ``bench_loop_density.py``) with
the IMU, DVL, depth, compass and AHRS, and per variant these relative rows:

* ``none``: no relative rows;
* ``rows``: the camera odometry rows as the front end made them;
* ``planted``: the same rows made exact given the AHRS (``bench_graph_scale.planted_rows``) plus one independent
  draw of their declared ``cov_given_rp`` (``default_rng(700 + seed)``): rows that are what the graph's model says
  they are;
* ``planted-no-rp``: as ``planted`` but exact given the true attitude, their roll/pitch Jacobian zeroed (rows with
  no roll/pitch terms at all, so whatever roll/pitch information they bring comes through the motion);
* ``heights``: the real rows with ``GraphConfig.correlate_heights`` (their heights' shared altimeter samples).

Per variant, at the output epochs (every 2 s from 10 s; keyframe times, so no interpolation): the attitude error in
the body frame (``R_est^T log(R_true R_est^-1)``) per axis, roll (x) and pitch (y): its 1-dof NEES mean, the median
marginal sigma and the error RMS (microradians), and the pitch error's mean over the mission; the velocity's 3-dof
NEES mean and its surge and sway 1-dof means (body frame) with their median sigmas.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from _seeds import parse_seeds

VARIANTS = ("none", "rows", "planted", "planted-no-rp", "heights")


def _rows(variant: str, rel: dict, b, seed: int) -> tuple[dict, dict]:
    """The relative rows and the ``GraphConfig`` settings of one variant (module docstring)."""
    from scipy.spatial.transform import Slerp

    from bench_graph_scale import planted_rows

    cam = rel["camera"]
    if variant == "none":
        return {}, {}
    if variant == "rows":
        return {"camera": cam}, {}
    if variant == "heights":
        return {"camera": cam}, {"correlate_heights": True}
    p = planted_rows({"camera": cam}, b.truth, b.attitude)["camera"]
    z = p.delta
    G = p.rp_jacobian
    if variant == "planted-no-rp":
        sl = Slerp(b.truth.t, b.truth.att)
        e0, e1 = sl(p.t0).as_euler("ZYX"), sl(p.t1).as_euler("ZYX")
        rp_true = np.column_stack([e0[:, 2], e0[:, 1], e1[:, 2], e1[:, 1]])
        z = z - np.einsum("nij,nj->ni", G, p.rp_assumed - rp_true)
        G = np.zeros_like(G)
    elif variant != "planted":
        raise SystemExit(f"unknown variant {variant!r} (one of {', '.join(VARIANTS)})")
    L = np.linalg.cholesky(p.cov_given_rp)
    z = z + np.einsum("nij,nj->ni", L, np.random.default_rng(700 + seed).standard_normal((len(p), 3)))
    return {"camera": dataclasses.replace(p, delta=z, rp_jacobian=G)}, {}


def _line(seed: int, variant: str, o, tr) -> str:
    """One variant's figures (module docstring)."""
    from auvnav.geometry import interp_rotations, interp_vectors

    Rm = o.att.as_matrix()
    ea = (interp_rotations(tr.t, tr.att, o.t) * o.att.inv()).as_rotvec()
    eb = np.einsum("nji,nj->ni", Rm, ea)
    Cb = np.einsum("nji,njk,nkl->nil", Rm, o.att_cov, Rm)
    ev = o.vel_n - interp_vectors(tr.t, tr.vel_n, o.t)
    evb = np.einsum("nji,nj->ni", Rm, ev)
    Cv = np.einsum("nji,njk,nkl->nil", Rm, o.vel_cov_n, Rm)
    nv = np.einsum("ni,nij,nj->n", ev, np.linalg.inv(o.vel_cov_n), ev)
    att = " ".join(
        f"{nm} NEES {np.mean(eb[:, a] ** 2 / Cb[:, a, a]):.2f} sigma {1e6 * np.median(np.sqrt(Cb[:, a, a])):.1f} "
        f"rms {1e6 * np.sqrt(np.mean(eb[:, a] ** 2)):.1f};"
        for a, nm in ((0, "roll"), (1, "pitch"))
    )
    vel = " ".join(
        f"{nm} {np.mean(evb[:, a] ** 2 / Cv[:, a, a]):.2f} ({1e3 * np.median(np.sqrt(Cv[:, a, a])):.2f} mm/s)"
        for a, nm in ((0, "surge"), (1, "sway"))
    )
    return (
        f"| {seed} | {variant} | {att} pitch mean {1e6 * eb[:, 1].mean():+.1f} urad | velocity NEES {nv.mean():.2f}, "
        f"{vel} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,10")
    ap.add_argument("--cache", required=True, help="bench_graph_scale._front's per-seed front ends (read or made)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {', '.join(VARIANTS)}")
    a = ap.parse_args()
    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.fusion import interpolate_trajectory
    from auvnav.fusion.graph import GraphConfig, run_graph
    from bench_graph_scale import _front

    print("| seed | rows | roll, pitch (body axes; NEES 1 dof, median sigma and error RMS in urad) | velocity |")
    print("|---|---|---|---|")
    for seed in parse_seeds(a.seeds):
        b, rel, fcfg = _front(seed, 600.0, 2.0, a.cache)
        init = perturbed_start(b, fcfg, 1000 + seed)
        tq = np.arange(10.0, b.truth.t[-1] - 1.0, 2.0)
        for variant in a.variants.split(","):
            rows, gkw = _rows(variant, rel, b, seed)
            fs = {"dvl", "depth", "heading", "attitude"} | set(rows)
            g = run_graph(b, fcfg, sensors=fs, relative=list(rows.values()), initial=init, graph=GraphConfig(**gkw))
            print(_line(seed, variant, interpolate_trajectory(g.trajectory, tq), b.truth), flush=True)


if __name__ == "__main__":
    main()
