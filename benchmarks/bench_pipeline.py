"""End-to-end benchmark: simulate a survey (or pool) mission with every sensor, run the whole chain, time the stages.

Prints the seconds per stage and the real-time factor (mission seconds per wall second) of ``auvnav run``
(the simulation is timed apart: it is not part of navigating a mission), then times our ATE against the evo
command-line tool (``evo_ape``, the named peer) on the same TUM files of the fused trajectory.

    python benchmarks/bench_pipeline.py --scenario survey --duration 3600 --camera-fps 4
    python benchmarks/bench_pipeline.py --scenario pool --duration 300          # the demo's mission
    python benchmarks/bench_pipeline.py --keep /tmp/b --duration 600            # keep the bundle, then
    python benchmarks/bench_pipeline.py --bundle /tmp/b/bundle --workers 1 2    # time worker counts on it

The machine is shared with other work while this runs: prefer the ratios.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", choices=("pool", "survey"), default="survey")
    ap.add_argument("--duration", type=float, default=3600.0, help="mission length, s")
    ap.add_argument("--camera-fps", type=float, default=4.0, help="simulated camera rate, frames/s")
    ap.add_argument(
        "--camera-rate", type=float, default=None, help="frames/s the run uses for odometry ([run] camera_rate_hz)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the bundle and run folder here")
    ap.add_argument(
        "--bundle", type=Path, default=None, help="run this existing bundle (e.g. a kept one) instead of simulating"
    )
    ap.add_argument(
        "--workers", type=int, nargs="+", default=[0], help="[run] workers values to time in turn (0: one per core)"
    )
    args = ap.parse_args()

    from auvnav.config import AuvnavConfig
    from auvnav.eval import evaluate, read_tum, write_tum
    from auvnav.io import BundleWriter, read_bundle
    from auvnav.report import run_to_folder
    from auvnav.sim import simulate

    work = Path(tempfile.mkdtemp(prefix="bench_pipeline_")) if args.keep is None else args.keep
    work.mkdir(parents=True, exist_ok=True)
    data = AuvnavConfig().model_dump()
    data["sim"].update(scenario=args.scenario, duration_s=args.duration)
    data["sim"]["camera"]["fps"] = args.camera_fps
    data["general"]["seed"] = args.seed
    if args.camera_rate is not None:
        data["run"]["camera_rate_hz"] = args.camera_rate
    cfg = AuvnavConfig.model_validate(data)

    t_sim = None
    bdir = args.bundle
    if bdir is None:
        bdir = work / "bundle"
        t0 = time.perf_counter()
        with BundleWriter(bdir) as w:
            sim = simulate(cfg.sim, seed=args.seed, camera_dir=w.camera_dir)
            w.write_meta(sim.bundle.meta)
            for name, stream in sim.bundle.streams().items():
                w.write(name, stream)
        t_sim = time.perf_counter() - t0
        del sim
    t0 = time.perf_counter()
    bundle = read_bundle(bdir)
    t_read = time.perf_counter() - t0
    duration = float(bundle.imu.t[-1] - bundle.imu.t[0])
    n = {k: len(v) for k, v in bundle.streams().items()}
    print(
        f"mission: {bundle.meta.mission.name}, {duration:.0f} s, odometry camera at {cfg.run.camera_rate_hz:g} "
        f"frames/s, streams {n}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start"
    )
    if t_sim is not None:
        print(f"simulate + write bundle: {t_sim:8.2f} s (not part of the run)")
    res = None
    for nw in args.workers:
        data["run"]["workers"] = nw
        cfg = AuvnavConfig.model_validate(data)
        t0 = time.perf_counter()
        res = run_to_folder(bundle, work / f"run_w{nw}", config=cfg)
        t_run = time.perf_counter() - t0
        par = res.parallel
        print(
            f"\n[run] workers = {nw} -> {par.get('workers')} process(es), {par.get('camera_chunks', 0)} camera chunks "
            f"of {par.get('camera_chunk_pairs', 0)} pairs; load average {os.getloadavg()[0]:.1f} at the end"
        )
        print(f"{'stage':<14}{'seconds':>10}{'x real time':>14}{'busy s':>10}")
        busy = par.get("busy_s", {})
        for k, v in [("read_bundle", t_read), *res.timings.items()]:
            b = f"{busy[k]:>10.2f}" if k in busy else ""
            print(f"{k:<14}{v:>10.2f}{duration / max(v, 1e-9):>14.1f}{b}")
        total = t_read + t_run
        print(f"{'run total':<14}{total:>10.2f}{duration / total:>14.1f}   (wall; target >= 10)")
        print(f"numba (fusion kernels, this process so far): {_numba_compiles()}")
    if res is None:
        return
    if res.evaluation is not None:
        for m in res.evaluation.metrics:
            print(
                f"  {m.name:<18} ATE {m.ate_m:8.3f} m   final {m.final_error_m:8.3f} m   "
                f"drift {m.final_drift_pct:6.2f} %"
            )
    for note in res.notes:
        print(f"  note: {note}")

    # peer: evo_ape on the same TUM files (evo is GPL: run as a program, never imported)
    evo = shutil.which("evo_ape")
    if evo is None or res.reference is None:
        print("evo_ape not installed (or no truth): peer timing skipped")
        return
    ref_f, est_f = write_tum(res.reference, work / "ref.tum"), write_tum(res.main, work / "est.tum")
    est, ref = read_tum(est_f), read_tum(ref_f)
    t0 = time.perf_counter()
    ours = evaluate(est, ref, align="se3", at="estimate")
    t_ours = time.perf_counter() - t0
    env = dict(os.environ, HOME=str(work), MPLBACKEND="Agg")
    t0 = time.perf_counter()
    out = subprocess.run(
        [evo, "tum", str(ref_f), str(est_f), "-a", "--no_warnings"], capture_output=True, text=True, env=env
    )
    t_evo = time.perf_counter() - t0
    rmse = next((ln.split()[-1] for ln in out.stdout.splitlines() if ln.strip().startswith("rmse")), "?")
    print(
        f"ATE (se3) of {len(est)} poses: auvnav {ours.ate_m:.6f} m in {t_ours:.3f} s; "
        f"evo_ape {rmse} m in {t_evo:.3f} s (process incl.); ratio evo/auvnav {t_evo / max(t_ours, 1e-9):.1f}x"
    )
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


def _numba_compiles() -> str:
    """What numba did for the fusion kernels in this process so far (compiled = a cache miss, in the timings)."""
    import auvnav.fusion._kernel as k

    out = []
    for name in ("filter_loop", "rts_loop"):
        st = getattr(k, name).stats
        miss, hit = sum(st.cache_misses.values()), sum(st.cache_hits.values())
        out.append(f"{name} " + ("compiled" if miss else "loaded from the on-disk cache" if hit else "not called"))
    return ", ".join(out)


if __name__ == "__main__":
    main()
