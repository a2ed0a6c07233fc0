"""Faults and short missions on the simulator: the fused track against DVL + compass dead reckoning.

Measures, never asserts. The peer is auvnav's DVL + compass dead reckoning (`auvnav.fusion.dead_reckoning`) on
the same bundle; every row prints the ratio fused / DR of the unaligned ATE (below 1: fusion wins).

    python benchmarks/bench_faults.py                     # the three faults on a 120 s pool mission (seed 0)
    python benchmarks/bench_faults.py --pool 60 300 --seeds 10   # short pool missions, seeds 0-9
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np


def _sim(duration: float, seed: int):
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"sonar": {"enabled": False}, "camera": {"enabled": False}}, duration_s=duration)
    return simulate(cfg, seed=seed).bundle


def _ate(traj, ref) -> float:
    from auvnav.eval import evaluate

    return float(evaluate(traj, ref, align="none").to_dict()["ate_m"])


def _row(label: str, b) -> tuple[float, float, float]:
    from auvnav.fusion import FusionConfig, dead_reckoning, run_filter

    t0 = time.perf_counter()
    r = run_filter(b, FusionConfig(), smooth=True)
    secs = time.perf_counter() - t0
    f, s, d = _ate(r.trajectory, b.truth), _ate(r.smoothed, b.truth), _ate(dead_reckoning(b), b.truth)
    lks = "; ".join(f"{lk.sensor} {lk.t:.1f} s {lk.action}" for lk in r.lockouts[:4])
    print(
        f"{label:34s} | {f:7.3f} | {s:7.3f} | {d:7.3f} | {f / d:5.2f} | {s / d:5.2f} | {secs:5.1f} | "
        f"{r.rejected.get('dvl', 0):4d} | {r.rejected.get('heading', 0):4d} | {lks}"
    )
    _LAST.clear()
    _LAST.append(r)
    return f, s, d


_LAST: list = []  # the last _row's FusionResult (for the pool's heading breakdown)


def _heading_why(b, r) -> str:
    """Mean / RMS heading error of the compass (2-s means: what DR uses) and of the fused / smoothed yaw against the
    truth, deg, and the fused yaw's own mean one-sigma: a shared, unobservable compass deviation shows as errors of
    the same size."""
    from auvnav.geometry import interp_rotations

    def yaw_err(t, att):
        ty = interp_rotations(b.truth.t, b.truth.att, t).as_euler("ZYX")[:, 0]
        return np.degrees(np.angle(np.exp(1j * (att.as_euler("ZYX")[:, 0] - ty))))

    h = b.heading
    ty = interp_rotations(b.truth.t, b.truth.att, h.t).as_euler("ZYX")[:, 0]
    ce = np.degrees(np.angle(np.exp(1j * (h.yaw - ty))))
    n = max(1, int(round(2.0 * b.meta.heading.rate_hz)))
    ce = np.convolve(ce, np.ones(n) / n, "same")  # 2-s means: the white noise DR averages away
    fe, se = yaw_err(r.trajectory.t, r.trajectory.att), yaw_err(r.smoothed.t, r.smoothed.att)
    sd = np.degrees(np.sqrt(r.trajectory.att_cov[:, 2, 2]))

    def ms(e):
        return f"{e.mean():+5.2f} / {np.sqrt(np.mean(e**2)):4.2f}"

    return f"{ms(ce)} | {ms(fe)} | {ms(se)} | {sd.mean():5.2f}"


def _header() -> None:
    print(f"{'case':34s} | fused m | smooth m | DR m   | f/DR  | s/DR  | run s | rej DVL | rej hdg | lock-outs")


def faults(seed: int) -> None:
    from auvnav.types import HeadingSamples, ImuSamples

    b = _sim(120.0, seed)
    print(f"\n## three faults, simulated pool 120 s, seed {seed} (IMU + DVL + depth + compass + MRU)")
    _header()
    _row("none", b)
    imu, h = b.imu, b.heading
    g = np.array(imu.gyro_b)
    g[int(np.searchsorted(imu.t, 60.0)), 2] = 30.0
    _row("one gyro sample 30 rad/s at 60 s", dataclasses.replace(b, imu=ImuSamples(imu.t, g, imu.accel_b)))
    keep = (imu.t < 45.0) | (imu.t > 75.0)
    _row(
        "IMU gap 45-75 s",
        dataclasses.replace(b, imu=ImuSamples(imu.t[keep], imu.gyro_b[keep], imu.accel_b[keep])),
    )
    for label, mask in (
        ("compass +180 deg, one sample", np.arange(len(h)) == int(np.searchsorted(h.t, 60.0))),
        ("compass +180 deg, 60-70 s", (h.t > 60.0) & (h.t < 70.0)),
        ("compass +180 deg from 60 s on", h.t > 60.0),
    ):
        y = np.array(h.yaw)
        y[mask] = np.angle(np.exp(1j * (y[mask] + np.pi)))
        _row(label, dataclasses.replace(b, heading=HeadingSamples(h.t, y)))


def pool(durations: list[float], seeds: int) -> None:
    for dur in durations:
        print(f"\n## simulated pool {dur:g} s, seeds 0-{seeds - 1} (IMU + DVL + depth + compass + MRU)")
        _header()
        worse_f = worse_s = 0
        why = []
        for seed in range(seeds):
            b = _sim(dur, seed)
            f, s, d = _row(f"seed {seed}", b)
            worse_f += f > d
            worse_s += s > d
            why.append(f"seed {seed:2d} | {_heading_why(b, _LAST[0])}")
        print(f"seeds with fused > DR: {worse_f} of {seeds}; smoothed > DR: {worse_s} of {seeds}")
        print("heading error against the truth, mean / RMS, deg (compass in 2-s means = what DR uses):")
        print("seed    | compass       | fused         | smoothed      | fused yaw 1-sigma")
        print("\n".join(why))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="simulator seed of the fault mission")
    ap.add_argument("--pool", type=float, nargs="*", default=[], help="also run short pool missions of these lengths")
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 of the pool missions")
    ap.add_argument("--no-faults", action="store_true", help="skip the fault mission")
    a = ap.parse_args()
    if not a.no_faults:
        faults(a.seed)
    if a.pool:
        pool(a.pool, a.seeds)


if __name__ == "__main__":
    main()
