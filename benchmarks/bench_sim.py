"""Benchmark the simulator: a pool mission with every sensor (camera at 20 fps) written into a bundle folder.

Prints the time split by component (world, truth, IMU, other navigation sensors, sonar, camera, bundle writing) and
two ratios against peers timed in the same run on the same input:

* IMU: ``pyins.sim.generate_imu`` (nmayorov/pyins, spline-based IMU synthesis) from the same truth samples;
* camera: a bare ``cv2.warpPerspective`` of the same floor texture by the same floor homography plus the same JPEG
  encoding (no distortion, water or noise), i.e. the cheapest possible renderer of those frames.

Run: ``python benchmarks/bench_sim.py`` (10-minute mission; ``--duration 60`` for a quick look).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="mission length, s")
    ap.add_argument("--scenario", default="pool", choices=["pool", "survey"])
    ap.add_argument("--camera-fps", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2, help="camera worker processes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--peer-frames", type=int, default=600, help="frames rendered by the camera peer")
    args = ap.parse_args()

    from auvnav.io import BundleWriter
    from auvnav.sim import camera_mount, camera_poses, make_sim_config, simulate
    from auvnav.sim.camera import camera_intrinsics

    cfg = make_sim_config(
        scenario=args.scenario,
        duration_s=args.duration,
        camera={"fps": args.camera_fps, "workers": args.workers},
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bundle"
        t0 = time.perf_counter()
        with BundleWriter(out) as w:
            res = simulate(cfg, seed=args.seed, camera_dir=w.camera_dir)
            t_sim = time.perf_counter() - t0
            w.write_meta(res.bundle.meta)
            for name, stream in res.bundle.streams().items():
                w.write(name, stream)
            res.world.save(w.camera_dir.parent / "world.npz")
        t_total = time.perf_counter() - t0
        size_mb = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6
    t_write = t_total - t_sim
    b = res.bundle
    rows = [(k, v, res.cpu_timings.get(k, float("nan"))) for k, v in res.timings.items()]
    rows.append(("write bundle", t_write, float("nan")))
    print(
        f"auvnav simulate: {args.scenario}, {args.duration:g} s, camera {args.camera_fps:g} fps "
        f"({len(b.camera) if b.camera else 0} frames, {args.workers} workers), {len(b.sonar)} sonar pings, "
        f"{len(b.imu)} IMU samples; bundle {size_mb:.0f} MB; cpus {os.cpu_count()}, "
        f"load {os.getloadavg()[0]:.1f}"
    )
    print(f"| {'component':<12} | {'wall s':>7} | {'share':>6} | {'CPU s':>7} |")
    print(f"|{'-' * 14}|{'-' * 9}|{'-' * 8}|{'-' * 9}|")
    for k, v, c in rows:
        print(f"| {k:<12} | {v:7.2f} | {100 * v / t_total:5.1f}% | {c:7.2f} |")
    print(f"| {'total':<12} | {t_total:7.2f} | {100.0:5.1f}% | {sum(res.cpu_timings.values()):7.2f} |")

    # --- peer 1: pyins IMU synthesis on the same truth samples
    try:
        import pyins.sim

        tr = res.truth
        t = b.imu.t
        s = tr.state(t)
        import pyins.transform

        lat0 = 43.0
        lla = pyins.transform.perturb_lla(np.tile([lat0, 5.0, 0.0], (t.size, 1)), s.pos_n)
        rph = np.degrees(s.rpy)
        rph[:, 2] = np.degrees(np.unwrap(s.rpy[:, 2])) % 360.0
        t1 = time.perf_counter()
        _, imu_peer = pyins.sim.generate_imu(t, lla, rph, s.vel_n, sensor_type="rate")
        t_peer = time.perf_counter() - t1
        from auvnav.sim.nav import simulate_imu

        t1 = time.perf_counter()
        simulate_imu(tr, cfg.imu, np.random.default_rng(0))
        t_ours = time.perf_counter() - t1
        gyro_peer = imu_peer[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
        w_ie = 7.292115e-5 * np.array([np.cos(np.radians(lat0)), 0.0, -np.sin(np.radians(lat0))])
        dev = np.linalg.norm(gyro_peer - s.att.inv().apply(w_ie) - s.omega_b, axis=1)[100:-100]
        print(
            f"IMU ({len(t)} samples): auvnav {t_ours:.2f} s (exact truth + errors), pyins.generate_imu "
            f"{t_peer:.2f} s (noise-free): ratio pyins/auvnav {t_peer / t_ours:.2f}; max gyro difference "
            f"{np.degrees(dev.max()) * 3600:.3f} deg/h after removing the Earth rate"
        )
    except ImportError:
        print("IMU peer: pyins not installed")

    # --- peer 2: bare warpPerspective + JPEG of the same frames
    if b.camera is not None and res.world.flat_floor_down is not None:
        cam = cfg.camera
        n = min(args.peer_frames, len(b.camera))
        K = camera_intrinsics(cam)
        r_bc, R_bc = camera_mount(cam)
        s = res.truth.state(b.camera.t[:n])
        C, R_nc = camera_poses(s.pos_n, s.att, r_bc, R_bc)
        world = res.world
        zf = world.flat_floor_down
        t1, c1 = time.perf_counter(), time.process_time()
        for i in range(n):
            P = R_nc[i].as_matrix()
            top = (zf - C[i, 2]) * P[:2] + np.outer(C[i, :2], P[2])
            Hm = np.vstack([top, P[2]])
            Hxy = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1.0]]) @ np.diag([1 / world.texture_res] * 2 + [1]) @ Hm
            img = cv2.warpPerspective(
                world.texture, Hxy @ np.linalg.inv(K), (cam.width, cam.height), flags=cv2.WARP_INVERSE_MAP
            )
            cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, cam.jpeg_quality])
        t_peer = (time.perf_counter() - t1) / n
        c_peer = (time.process_time() - c1) / n
        t_ours = res.timings["camera"] / len(b.camera)
        c_ours = res.cpu_timings["camera"] / len(b.camera)
        print(
            f"camera per frame: auvnav {1e3 * c_ours:.1f} CPU-ms ({1e3 * t_ours:.1f} ms wall with {args.workers} "
            f"workers; render + JPEG), bare cv2.warpPerspective + JPEG {1e3 * c_peer:.1f} CPU-ms "
            f"({1e3 * t_peer:.1f} ms wall): CPU ratio auvnav/peer {c_ours / c_peer:.2f}"
        )


if __name__ == "__main__":
    main()
