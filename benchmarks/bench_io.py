"""Benchmark bundle I/O: 1 h of 200 Hz IMU + 50,000 sonar pings, written then read with every check.

Compares auvnav's strict reader of ``imu.csv`` against peers parsing the same file in the same run:
``numpy.loadtxt``, the standard ``csv`` module with ``float()`` and a plain ``pandas.read_csv`` (no checks), and
prints the ratio of each to auvnav. Run: ``python benchmarks/bench_io.py`` (``--hours 0.1`` for a quick look).
"""

from __future__ import annotations

import argparse
import csv
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from auvnav.io import SCHEMAS, read_bundle, read_table, write_bundle
from auvnav.types import (
    DvlSamples,
    DvlSpec,
    ImuSamples,
    ImuSpec,
    MissionBundle,
    MissionMeta,
    SonarPings,
    SonarSpec,
)


def make(hours: float, pings: int, bins: int, seed: int) -> MissionBundle:
    rng = np.random.default_rng(seed)
    n = round(hours * 3600 * 200)
    t = np.arange(n) / 200.0
    imu = ImuSamples(t, rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.05, (n, 3)) + [0.0, 0.0, -9.80665])
    m = round(hours * 3600 * 5)
    td = np.arange(m) / 5.0
    ok = rng.random((m, 1)) > 0.05
    dvl = DvlSamples(td, np.where(ok, rng.normal(0, 0.3, (m, 3)), np.nan), np.repeat(ok, 3, axis=1))
    tp = np.linspace(0.0, hours * 3600, pings, endpoint=False)
    sonar = SonarPings(
        tp,
        np.mod(np.arange(pings) * 0.0314159, 2 * np.pi),
        rng.integers(0, 256, (pings, bins)).astype(np.float32),
        np.full(pings, bins),
        np.zeros(pings),
        np.full(pings, 0.1),
    )
    meta = MissionMeta(imu=ImuSpec(rate_hz=200.0), dvl=DvlSpec(), sonar=SonarSpec(n_bins=bins))
    return MissionBundle(meta, imu=imu, dvl=dvl, sonar=sonar)


def timed(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def csv_module(path: Path) -> np.ndarray:
    with open(path, newline="") as f:
        r = csv.reader(f)
        next(r)
        return np.array([[float(x) for x in row] for row in r])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="IMU duration at 200 Hz (default 1 h)")
    ap.add_argument("--pings", type=int, default=50_000, help="sonar pings (default 50,000)")
    ap.add_argument("--bins", type=int, default=500, help="bins per ping (default 500)")
    ap.add_argument("--repeat", type=int, default=1, help="repetitions, best time kept")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="auvnav-bench-io-"))
    try:
        b = make(args.hours, args.pings, args.bins, args.seed)
        t_write, _ = timed(lambda: write_bundle(b, tmp / "b"), 1)
        imu_csv = tmp / "b" / "imu.csv"
        size = {p.name: p.stat().st_size / 1e6 for p in (tmp / "b").iterdir() if p.is_file()}
        t_bundle, r = timed(lambda: read_bundle(tmp / "b"), args.repeat)
        assert isinstance(r, MissionBundle) and len(r.imu) == len(b.imu) and len(r.sonar) == args.pings
        np.testing.assert_array_equal(r.imu.accel_b, b.imu.accel_b)

        import pandas as pd

        rows: list[tuple[str, float]] = []
        t_ours, ours = timed(lambda: read_table(imu_csv, SCHEMAS["imu"]), args.repeat)
        rows.append(("auvnav read_table (strict, every check)", t_ours))
        t, x = timed(lambda: pd.read_csv(imu_csv).to_numpy(), args.repeat)
        rows.append(("pandas.read_csv (no checks)", t))
        t, y = timed(lambda: np.loadtxt(imu_csv, delimiter=",", skiprows=1), args.repeat)
        rows.append(("numpy.loadtxt", t))
        np.testing.assert_array_equal(y[:, 0], ours["t_s"])
        t, z = timed(lambda: csv_module(imu_csv), args.repeat)
        rows.append(("csv module + float()", t))
        np.testing.assert_array_equal(z[:, 1], ours["gyro_x_rad_s"])

        n_imu = len(b.imu)
        print(
            f"bundle: {n_imu:,} IMU rows ({args.hours:g} h at 200 Hz), {len(b.dvl):,} DVL rows, "
            f"{args.pings:,} sonar pings x {args.bins} bins"
        )
        print("files (MB): " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(size.items())))
        print(f"write_bundle: {t_write:.2f} s    read_bundle (all streams, all checks): {t_bundle:.2f} s")
        print()
        print(f"imu.csv ({size['imu.csv']:.0f} MB, {n_imu:,} rows x 7)")
        print(f"{'reader':44s} {'time s':>8s} {'Mrows/s':>8s} {'x auvnav':>9s}")
        for name, t in rows:
            print(f"{name:44s} {t:8.2f} {n_imu / t / 1e6:8.2f} {t / t_ours:9.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
