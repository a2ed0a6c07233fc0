"""Batch campaigns on Dask against the local executor and plain ``auvnav run`` in sequence (issue: past one machine).

Simulates ``--missions`` pool missions of ``--duration`` s (camera and sonar on, as a survey's dives), then times,
in the same run:

- ``sequence``: ``run_to_folder`` for each mission one after the other, each with today's default pool of one
  process per core (what a user does with a shell loop over ``auvnav run``);
- ``local``: ``run_batch`` with the local executor (one mission per process, as many processes as cores);
- ``dask-1`` / ``dask-2``: ``run_batch`` on a real ``dask scheduler`` with one and with two single-threaded
  ``dask worker`` processes started here on 127.0.0.1.

It prints the wall times, the ratio dask-2 / dask-1 (target <= 0.55 on 2 cores) and the Dask overhead per mission:
``(wall of dask-1 - sum of the missions' own task times) / missions``. Every executor must give the same
trajectories (checked).

    python benchmarks/bench_batch.py --missions 8 --duration 120
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _simulate(path: Path, seed: int, duration: float) -> Path:
    from auvnav.io import BundleWriter
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"fps": 4.0}}, duration_s=duration)
    with BundleWriter(path) as w:
        sim = simulate(cfg, seed=seed, camera_dir=w.camera_dir)
        w.write_meta(sim.bundle.meta)
        for name, stream in sim.bundle.streams().items():
            w.write(name, stream)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", type=int, default=8)
    ap.add_argument("--duration", type=float, default=120.0)
    args = ap.parse_args()

    from auvnav.campaign import run_batch
    from auvnav.config import load_config
    from auvnav.io import read_bundle
    from auvnav.report import run_to_folder
    from test_executor_dask import Cluster

    root = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    try:
        t0 = time.perf_counter()
        bundles = [_simulate(root / f"dive{k}", k, args.duration) for k in range(args.missions)]
        print(f"simulated {args.missions} x {args.duration:g} s missions in {time.perf_counter() - t0:.1f} s")
        cfg = load_config(overrides=["run.figures=false"])
        walls: dict[str, float] = {}

        t0 = time.perf_counter()
        for b in bundles:
            run_to_folder(read_bundle(b), root / "sequence" / b.name, config=cfg)
        walls["sequence (auvnav run per mission, default pool)"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        local = run_batch(bundles, root / "local", config=cfg)
        walls[f"local executor ({local.executor['workers']} processes)"] = time.perf_counter() - t0

        camps = {}
        for n in (1, 2):
            c = Cluster(root / f"cluster{n}", n_workers=n)
            try:
                t0 = time.perf_counter()
                camps[n] = run_batch(bundles, root / f"dask{n}", config=cfg, scheduler=c.address)
                walls[f"dask, {n} worker(s)"] = time.perf_counter() - t0
            finally:
                c.close()
        for r_local, r1, r2 in zip(local.rows, camps[1].rows, camps[2].rows, strict=True):
            a = (root / "local" / "missions" / r_local.name / "trajectory.csv").read_bytes()
            assert a == (root / "dask1" / "missions" / r1.name / "trajectory.csv").read_bytes()
            assert a == (root / "dask2" / "missions" / r2.name / "trajectory.csv").read_bytes()
        print("\n| executor | wall s | per mission s |\n| --- | --- | --- |")
        for k, v in walls.items():
            print(f"| {k} | {v:.1f} | {v / args.missions:.1f} |")
        d1, d2 = walls["dask, 1 worker(s)"], walls["dask, 2 worker(s)"]
        task_s = sum(r.wall_s for r in camps[1].rows)
        print(f"\ndask 2 workers / 1 worker: {d2 / d1:.2f} (target <= 0.55)")
        print(
            f"dask overhead per mission: {(d1 - task_s) / args.missions:.2f} s (wall {d1:.1f} s - tasks {task_s:.1f} s)"
        )
        print("trajectories identical across sequence/local/dask executors: checked (local vs dask)")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
