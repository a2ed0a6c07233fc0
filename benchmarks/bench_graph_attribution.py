"""Which factors set the graph's error on the simulated pool: its error split by factor group at the truth (issue 15).

    PYTHONPATH=src python benchmarks/bench_graph_attribution.py --seeds 9 --cache DIR --loops LDIR
    PYTHONPATH=src python benchmarks/bench_graph_attribution.py --seeds 9 --cache DIR --camera-scale-sigma 0.001
    PYTHONPATH=src python benchmarks/bench_graph_attribution.py --seeds 9 --cache DIR --loops LDIR --imu-draws 15
    PYTHONPATH=src python benchmarks/bench_graph_attribution.py --seeds 9 --cache DIR --imu noiseless

Each seed's bundle and front-end rows are ``bench_graph_scale._front``'s (``--cache``); with ``--loops LDIR`` the
camera loops are ``bench_loop_density``'s 2 s set (``LDIR/s{seed}_sp2.pkl``, the graph's default spacing) in place
of the front end's 10 s set. The default graph is run (``--camera-scale-sigma`` sets
``FusionConfig.camera_scale_sigma``, ``--graph K=V,...`` ``GraphConfig`` settings) and its factor graph kept
(``smoother.levenberg_marquardt`` and ``gtsam.CustomFactor`` wrapped for the call). Every factor is then
linearised at a reference that is the truth where the truth is known: the keyframes' poses and velocities from
the truth, the IMU biases and gyro / x-y accelerometer
scales the simulator drew (``SimResult.imu_errors``; the z accelerometer scale times gravity added to the z bias, as
the graph models it), the DVL scale the DVL data realise (``bench_graph_scale.realised_dvl_scale``), the camera
sources' scales 0 (their rows' true scale is within 1-3e-4 of it, ``bench_graph_tracks --scales``); the other
constants (compass deviation, depth offset, sonar scale) at the solution. The Gauss-Newton step from there,
``delta = H^-1 sum_i A_i^T b_i`` over the whitened, kernel-weighted rows, splits into one step per factor group
``delta_i = H^-1 A_i^T b_i`` (``sum_i delta_i = delta``): what each group's errors at the truth do to the estimate.
Groups: ``imu``, the aiding rows by sensor (``dvl``, ``depth``, ``heading``, ``attitude``: the rows of each
keyframe's aiding factor by block), each relative-motion source, and each prior by variable letter (``prior_k``:
the DVL scale's). Per group: its share of the step's squared horizontal position error (projection on the whole
step; the shares sum to 1), the RMS of its own position error, and its push on the DVL scale and the camera scale.
The step is checked against the graph's real error (its ATE and the correlation of the two; near 1 where the
kernels' weights at the truth and at the solution agree). Also the DVL scale's marginal sigma from ``H`` and the
spread of the IMU factors' push on it that the graph's own IMU model predicts (``|A_imu H^-1 e_k|``, the IMU rows'
whitened errors taken as unit white noise): the IMU push over its predicted sigma is that draw's z.

``--imu-draws N``: the IMU re-simulated N times on the seed's trajectory (``simulate_imu`` with
``default_rng(1000 + j)``: white noise, biases and scale factors drawn anew; the other sensors and the rows as
they are) and the same split for each: the IMU push's spread over the draws against its predicted sigma tests the
inertial scale information the graph uses. ``--imu noiseless``: the seed's IMU without any error (the declared
noise kept), the reference's biases and scales 0: what the IMU model's own approximations push.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math

import numpy as np

from _seeds import parse_seeds


@contextlib.contextmanager
def captured():
    """Keep the factor graph and solution of the ``run_graph`` calls inside (``out["graph"]``, ``out["values"]``)
    and each custom factor's error function (``out["err"][id(factor)]``)."""
    import gtsam

    import auvnav.fusion.graph.smoother as sm

    out: dict = {"err": {}, "keep": []}
    lm0, cf0 = sm.levenberg_marquardt, gtsam.CustomFactor

    def lm(graph, values, **kw):
        r = lm0(graph, values, **kw)
        out["graph"], out["values"] = graph, r.values
        return r

    def cf(noise, keys, err):
        f = cf0(noise, keys, err)
        out["keep"].append(f)  # the Python object stays alive, so graph.at(i) hands back this one
        out["err"][id(f)] = err
        return f

    sm.levenberg_marquardt, gtsam.CustomFactor = lm, cf
    try:
        yield out
    finally:
        sm.levenberg_marquardt, gtsam.CustomFactor = lm0, cf0


def _imu(seed: int, how: str | int | None):
    """The seed's IMU samples and the simulator's IMU errors: as simulated (``None``), a new draw ``default_rng(1000
    + how)`` (an int), or ``"noiseless"``."""
    from auvnav.sim import make_sim_config
    from auvnav.sim.core import _WORLD_SEED_SLOT, _rng, build_world, plan_truth
    from auvnav.sim.nav import simulate_imu

    cfg = make_sim_config({"camera": {"fps": 2}}, duration_s=600)
    truth = plan_truth(cfg, build_world(cfg, _rng(seed, _WORLD_SEED_SLOT)))
    if how == "noiseless":
        return simulate_imu(truth, cfg.imu.model_copy(update={"noiseless": True}), _rng(seed, 1))[::2]
    rng = _rng(seed, 1) if how is None else np.random.default_rng(1000 + int(how))
    return simulate_imu(truth, cfg.imu, rng)[::2]


def reference(graph_values, b, tk, imu_errors, sources: list[str]):
    """The truth where it is known (module docstring), the solution's values elsewhere."""
    import gtsam

    import auvnav.fusion.graph.smoother as sm
    from auvnav.geometry import interp_rotations, interp_vectors
    from bench_graph_scale import realised_dvl_scale

    tr = b.truth
    ref = gtsam.Values(graph_values)
    p, v = interp_vectors(tr.t, tr.pos_n, tk), interp_vectors(tr.t, tr.vel_n, tk)
    R = interp_rotations(tr.t, tr.att, tk).as_matrix()
    ti = b.imu.t
    for k in range(tk.size):
        ref.update(sm.X(k), gtsam.Pose3(gtsam.Rot3(R[k]), p[k]))
        ref.update(sm.V(k), v[k])
        i = int(np.searchsorted(ti, tk[k]))
        ab = imu_errors.accel_bias_b[i].copy()
        ab[2] -= 9.80 * imu_errors.accel_scale[2]  # the z scale times the specific force (-g along z): a z bias
        ref.update(sm.B(k), gtsam.imuBias.ConstantBias(ab, imu_errors.gyro_bias_b[i]))
    if ref.exists(sm.GSCALE):
        ref.update(sm.GSCALE, np.asarray(imu_errors.gyro_scale, np.float64))
    if ref.exists(sm.ASCALE):
        ref.update(sm.ASCALE, np.asarray(imu_errors.accel_scale[:2], np.float64))
    if ref.exists(sm.DSCALE):
        ref.update(sm.DSCALE, np.array([realised_dvl_scale(b)]))
    for i, s in enumerate(sources):
        if s.startswith("camera") and ref.exists(sm.S(i)):
            ref.update(sm.S(i), np.zeros(1))
    return ref, R


def split(graph, ref, err: dict, sources: list[str]):
    """The whitened rows at ``ref`` as a sparse ``A``, ``b``, each row's group, and each variable's first column."""
    import gtsam
    import scipy.sparse as sp

    import auvnav.fusion.graph._models as M

    blocks = {M.BLOCK_DVL: "dvl", M.BLOCK_DEPTH: "depth", M.BLOCK_HEADING: "heading", M.BLOCK_ATT: "attitude"}

    def letter(key):
        return chr(gtsam.Symbol(key).chr())

    col: dict[int, int] = {}
    n = 0
    ri, ci, vi, bs, grp = [], [], [], [], []
    r0 = 0
    for i in range(graph.size()):
        f = graph.at(i)
        keys = list(f.keys())
        cs = [letter(k) for k in keys]
        A, bb = f.linearize(ref).jacobian()
        m = A.shape[0]
        if len(keys) == 1:
            g = ["prior_" + cs[0]] * m
        elif "s" in cs:
            g = [sources[gtsam.Symbol(keys[cs.index("s")]).index()]] * m
        elif cs.count("x") == 2:
            g = ["imu"] * m
        else:  # a keyframe's aiding factor: its rows by block
            cells = err[id(f)].__closure__ or ()
            evaluate = next(c.cell_contents for c in cells if getattr(c.cell_contents, "__name__", "") == "evaluate")
            g = [""] * m
            for ty, st, dof in evaluate(ref)[2]:
                g[int(st) : int(st) + int(dof)] = [blocks[int(ty)]] * int(dof)
        off = 0
        for k in keys:
            d = 6 if letter(k) in "xb" else ref.atVector(k).size
            if k not in col:
                col[k], n = n, n + d
            blk = A[:, off : off + d]
            nz = np.nonzero(blk)
            ri.append(nz[0] + r0)
            ci.append(nz[1] + col[k])
            vi.append(blk[nz])
            off += d
        bs.append(bb)
        grp.extend(g)
        r0 += m
    A = sp.csr_matrix((np.concatenate(vi), (np.concatenate(ri), np.concatenate(ci))), shape=(r0, n))
    return A, np.concatenate(bs), np.array(grp), col


def attribute(seed: int, b, rel: dict, fcfg, gcfg, imu_errors) -> dict:
    """One seed's split (module docstring); prints it and returns the IMU push on the DVL scale and its sigma."""
    from scipy.sparse.linalg import splu

    import auvnav.fusion.graph.smoother as sm
    from auvnav.fusion.graph import run_graph
    from bench_graph_scale import _hate

    fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
    with captured() as cap:
        g = run_graph(b, fcfg, sensors=fs, relative=list(rel.values()), graph=gcfg)
    sources = sorted(s for s, rm in rel.items() if len(rm))
    tk = g.trajectory.t
    ref, R = reference(cap["values"], b, tk, imu_errors, sources)
    A, bv, grp, col = split(cap["graph"], ref, cap["err"], sources)
    lu = splu((A.T @ A).tocsc())
    step = lu.solve(A.T @ bv)

    def pos(dx):
        c = np.array([col[sm.X(k)] for k in range(tk.size)])
        return np.einsum("kij,kj->ki", R, dx[c[:, None] + np.arange(3, 6)])[:, :2]

    E = pos(step)
    pt = np.interp(tk, b.truth.t, b.truth.pos_n[:, 0]), np.interp(tk, b.truth.t, b.truth.pos_n[:, 1])
    Eg = g.trajectory.pos_n[:, :2] - np.column_stack(pt)
    ck = col[sm.DSCALE]
    cc = col.get(sm.S(sources.index("camera"))) if "camera" in sources else None
    e_k = np.zeros(A.shape[1])
    e_k[ck] = 1.0
    h_k = lu.solve(e_k)
    imu = grp == "imu"
    sd_imu = float(np.linalg.norm(A[imu] @ h_k))
    rms, rms_g = np.sqrt(np.mean(np.sum(E**2, 1))), np.sqrt(np.mean(np.sum(Eg**2, 1)))
    print(
        f"seed {seed}: graph ATE {_hate(g.trajectory, b.truth):.4f} m; the step from the reference: position RMS "
        f"{rms:.4f} m at the keyframes (the graph's {rms_g:.4f}; "
        f"correlation {np.sum(E * Eg) / np.sqrt(np.sum(E**2) * np.sum(Eg**2)):.3f}); DVL scale: reference "
        f"{ref.atVector(sm.DSCALE)[0]:+.5f}, graph {cap['values'].atVector(sm.DSCALE)[0]:+.5f}, marginal sigma "
        f"{math.sqrt(h_k[ck]):.5f}; the IMU rows' mean square whitened error at the reference "
        f"{np.mean(bv[imu] ** 2):.3f} ({int(imu.sum())} rows)",
        flush=True,
    )
    tot = float(np.sum(E * E))
    out = {}
    for name in sorted(set(grp)):
        d = lu.solve(A.T @ np.where(grp == name, bv, 0.0))
        e = pos(d)
        share = float(np.sum(e * E)) / tot
        out[name] = d[ck]
        if abs(share) < 0.005 and abs(d[ck]) < 1e-5:
            continue
        cam = "" if cc is None else f", camera scale {d[cc] * 1e3:+.3f}e-3"
        print(f"  {name:12s} share {share:+.3f}, own position RMS {np.sqrt(np.mean(np.sum(e**2, 1))) * 1e3:6.2f} mm; "
              f"push on the DVL scale {d[ck] * 1e3:+.3f}e-3{cam}")  # fmt: skip
    z = out["imu"] / sd_imu
    print(f"  the IMU's push on the DVL scale {out['imu'] * 1e3:+.3f}e-3 against its predicted sigma "
          f"{sd_imu * 1e3:.3f}e-3: z {z:+.2f}", flush=True)  # fmt: skip
    return {"push": out["imu"], "sd": sd_imu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="9")
    ap.add_argument("--cache", required=True, help="bench_graph_scale._front's per-seed front ends (read or made)")
    ap.add_argument("--loops", help="bench_loop_density's loop sets: the graph gets the 2 s set (s{seed}_sp2.pkl)")
    ap.add_argument("--camera-scale-sigma", type=float, help="FusionConfig.camera_scale_sigma (both camera sources)")
    ap.add_argument("--graph", default="", help="GraphConfig settings K=V,... (true/false, numbers, kernel names)")
    ap.add_argument("--imu-draws", type=int, default=0, help="re-draw the IMU this many times per seed")
    ap.add_argument("--imu", choices=("real", "noiseless"), default="real")
    a = ap.parse_args()
    from auvnav.fusion.graph import GraphConfig
    from bench_graph_scale import _front
    from bench_loop_density import register, subset

    kw: dict = {}
    for item in filter(None, a.graph.split(",")):
        k, v = item.split("=", 1)
        low = v.strip().lower()
        kw[k.strip()] = {"true": True, "false": False}.get(low, v if low in ("none", "huber", "cauchy") else float(v))
    gcfg = GraphConfig(**kw) if kw else None
    for seed in parse_seeds(a.seeds):
        b, rel, fcfg = _front(seed, 600.0, 2.0, a.cache)
        if a.loops:
            rel = {**rel, "camera_loop": subset(register(seed, a.loops, 2.0), 2.0)[0]}
        if a.camera_scale_sigma is not None:
            fcfg = fcfg.model_copy(update={"camera_scale_sigma": a.camera_scale_sigma})
        imu, errs = _imu(seed, "noiseless" if a.imu == "noiseless" else None)
        if a.imu == "noiseless":
            b = dataclasses.replace(b, imu=imu)
        elif not np.array_equal(imu.accel_b, b.imu.accel_b):
            raise SystemExit(f"seed {seed}: the re-simulated IMU differs from the cached bundle's")
        attribute(seed, b, rel, fcfg, gcfg, errs)
        pushes = []
        for j in range(a.imu_draws):
            imu, errs = _imu(seed, j)
            print(f"seed {seed}, IMU draw {j}:")
            pushes.append(attribute(seed, dataclasses.replace(b, imu=imu), rel, fcfg, gcfg, errs))
        if pushes:
            p = np.array([x["push"] for x in pushes])
            s = np.array([x["sd"] for x in pushes])
            print(f"seed {seed}, {p.size} IMU draws: the IMU's push on the DVL scale has mean "
                  f"{p.mean() * 1e3:+.3f}e-3, spread (std) {p.std(ddof=1) * 1e3:.3f}e-3 against the predicted "
                  f"{np.median(s) * 1e3:.3f}e-3 (ratio {p.std(ddof=1) / np.median(s):.2f}); mean z^2 "
                  f"{np.mean((p / s) ** 2):.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
