"""Camera loop closures on a simulated 600 s lawnmower: opposite-lane closures, final drift and ATE per seed.

For each seed: the simulator's mission (``--scenario``: the pool, whose lawnmower flies every leg both ways from
its second cycle on; or the open-seabed survey, with ``--survey-size`` to bring the legs back within the mission),
camera at ``--fps`` (every frame an odometry frame), sonar off. The prior is the aided INS (INS + DVL + depth +
compass + AHRS), as in ``auvnav run``. The camera odometry is registered once; the loop pairs are found on the
prior by two rules and registered (``camera_relative_motions(pair_frames=...)``, invariant path when the prior
turns, checked against the prior); then the fusion filter (the same aiding plus the camera rows) runs with

* ``odometry only``: the frame-to-frame camera rows, no loop closure,
* ``loops, old rule``: + the closures of the previous rule (same heading within 15 deg, centre distance),
* ``loops, any heading``: + the closures of the default rule (footprint overlap at any heading).

Final horizontal drift (% of the distance flown) and horizontal ATE (RMS) against the truth; the loop columns
give the candidates, the rows kept (and how many of them join opposite headings, > 90 deg) and the matcher paths;
``ms/pair`` is the registration time per pair (odometry or loop pair: decoding, detection, metric motion included).

    python benchmarks/bench_vision_survey.py --seeds 0,1,...,9 [--scenario pool] [--duration 600] [--fps 2]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from auvnav.fusion import FusionConfig, run_filter  # noqa: E402
from auvnav.geometry import interp_vectors  # noqa: E402
from auvnav.sim import make_sim_config, simulate  # noqa: E402
from auvnav.types import CameraSpec  # noqa: E402
from auvnav.vision import VisionConfig, camera_loop_pairs, camera_relative_motions  # noqa: E402
from auvnav.vision.loops import loop_prior_motion  # noqa: E402

AIDING = {"dvl", "depth", "heading", "attitude"}
RULES = {
    "loops, old rule": VisionConfig(loop_max_yaw_deg=15.0, loop_min_overlap=0.0),
    "loops, any heading": VisionConfig(),
}


def errors(traj, truth) -> tuple[float, float]:
    """Final horizontal drift (% of the distance) and horizontal ATE (m) of a trajectory against the truth."""
    pt = interp_vectors(truth.t, truth.pos_n, traj.t, extrapolate=True)
    drift = 100.0 * float(np.linalg.norm(traj.pos_n[-1, :2] - pt[-1, :2])) / truth.distance
    ate = float(np.sqrt(np.mean(np.sum((traj.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))
    return drift, ate


def one_seed(seed: int, args) -> list[tuple[str, int, int, int, str, float, float, float]]:
    over: dict = {"camera": {"fps": args.fps}, "sonar": {"enabled": False}}
    if args.scenario == "survey" and args.survey_size:
        over["survey"] = {"size_m": args.survey_size}
    b = simulate(make_sim_config(over, scenario=args.scenario, duration_s=args.duration), seed=seed).bundle
    spec = b.meta.camera or CameraSpec()
    amount = b.meta.altimeter.mount if b.meta.altimeter is not None else None
    kw = dict(altimeter=b.altimeter, attitude=b.attitude, altimeter_mount=amount)
    prior = run_filter(b, FusionConfig(), sensors=AIDING, name="prior").trajectory
    t0 = time.perf_counter()
    odo, _ = camera_relative_motions(b.camera, spec, config=VisionConfig(), every=1, **kw)
    odo_ms = 1e3 * (time.perf_counter() - t0) / max(len(odo), 1)
    rows = []
    rel = {"odometry only": ([odo], 0, 0, 0, "", odo_ms)}
    for name, vc in RULES.items():
        pf = camera_loop_pairs(b.camera.t, prior, spec, altimeter=b.altimeter, config=vc)
        if not len(pf):
            rel[name] = ([odo], 0, 0, 0, "", 0.0)
            continue
        pm = loop_prior_motion(b.camera.t, prior, pf)
        t0 = time.perf_counter()
        loops, rep = camera_relative_motions(
            b.camera, spec, config=vc, pair_frames=pf, source="camera_loop", prior_rotation_rad=pm[:, 2],
            prior_motion=pm, **kw,
        )  # fmt: skip
        ms = 1e3 * (time.perf_counter() - t0) / len(pf)
        opp = int(np.sum(np.abs(np.angle(np.exp(1j * loops.delta[:, 2]))) > np.pi / 2)) if len(loops) else 0
        paths = ", ".join(f"{k} {v}" for k, v in sorted(rep.path_counts().items()))
        rel[name] = ([odo, loops] if len(loops) else [odo], len(pf), len(loops), opp, paths, ms)
    for name, (rl, cand, kept, opp, paths, ms) in rel.items():
        res = run_filter(b, FusionConfig(), sensors=AIDING | {"camera", "camera_loop"}, relative=rl, name=name)
        drift, ate = errors(res.trajectory, b.truth)
        rows.append((name, cand, kept, opp, paths, ms, drift, ate))
    d, a = errors(prior, b.truth)
    rows.insert(0, ("no camera (the prior)", 0, 0, 0, "", 0.0, d, a))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scenario", choices=("pool", "survey"), default="pool")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--fps", type=float, default=2.0, help="camera frame rate (every frame is an odometry frame)")
    ap.add_argument("--survey-size", type=float, default=0.0, help="side of the survey area, m (0: the default)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    seeds = [int(s) for s in args.seeds.split(",")]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"## camera loop closures, simulated {args.scenario} lawnmower, {args.duration:.0f} s, camera {args.fps:g} "
          f"fps, load {load:.1f}")  # fmt: skip
    print("| seed | configuration | loop candidates | kept (opposite heading) | paths | ms/pair | final drift % "
          "| ATE m |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    out: dict[str, list[tuple[float, float]]] = {}
    for seed in seeds:
        for name, cand, kept, opp, paths, ms, drift, ate in one_seed(seed, args):
            out.setdefault(name, []).append((drift, ate))
            loop = "-" if name in ("no camera (the prior)", "odometry only") else f"{cand} | {kept} ({opp}) | {paths}"
            if loop == "-":
                loop = "- | - | -"
            print(f"| {seed} | {name} | {loop} | {ms:.0f} | {drift:.4f} | {ate:.3f} |", flush=True)
    print("\n| configuration | median final drift % | median ATE m | seeds better than odometry only (drift / ATE) |")
    print("|---|---|---|---|")
    ref = np.array(out["odometry only"])
    for name, v in out.items():
        a = np.array(v)
        better = f"{int(np.sum(a[:, 0] < ref[:, 0]))} / {int(np.sum(a[:, 1] < ref[:, 1]))} of {len(a)}"
        print(f"| {name} | {np.median(a[:, 0]):.4f} | {np.median(a[:, 1]):.3f} | {better} |")


if __name__ == "__main__":
    main()
