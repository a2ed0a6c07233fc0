"""First-run compile time of the fusion kernels on a fresh numba cache, for four sensor combinations in a row.

Each combination runs in a new Python process with ``NUMBA_CACHE_DIR`` pointing at one fresh folder: the first
process pays the compilation, the next ones show whether another combination compiles again (before issue 14,
a new combination recompiled for 49-90 s). Per process: the seconds of the first ``estimate`` (compile or cache
load + run) and of a second identical call in the same process (the run alone).

    python benchmarks/bench_compile.py [--duration 60] [--separate]

    python benchmarks/bench_compile.py --kernels [--against OTHER/src] [--rounds 2]

    python benchmarks/bench_compile.py --results FILE.npz

``--separate`` gives every combination its own fresh cache instead: each row is then a user's first run.
On an install with the fusion kernels built ahead of time (:mod:`auvnav.fusion._aot`, ``pip install``) the
combinations run on that path; ``AUVNAV_AOT=0`` measures numba's JIT instead. ``--kernels`` always times the JIT
warm-ups (the fallback path).
``--kernels`` compiles the fusion warm-up (:func:`auvnav.fusion.warmup.warm_fusion_kernels`), the fusion parts'
warm-up alone (:func:`auvnav.fusion.warmup.warm_fusion_parts`, with the smoother's clone-aware pass), the camera
kernels (:func:`auvnav.vision.warm_up_kernels`, every kernel of :mod:`auvnav.vision._kernels` on tiny inputs) and
the sonar kernels (:func:`auvnav.sonar.warmup.warm_sonar_kernels`, one planted pair of scans),
each in a new process on a fresh cache, and prints the process CPU time, the wall time and the seconds of each
compiled function, from numba's event API (``numba.core.event``); then the fusion warm-up again with
:func:`auvnav.fusion.warmup.warm_fusion_parts` started at the same time in a second process on one fresh cache, as
``auvnav run`` does on a fresh install (the CPU and wall of each process and the wall until both ended).
``--against`` names the ``src`` folder of another checkout (e.g. ``git archive COMMIT src | tar -x -C /tmp/old``):
its compile is measured in turn with ours, alternating for ``--rounds`` rounds, so that both see the same load; the
CPU ratio is printed.

``--results`` is the check that a change of the kernels' arithmetic keeps the results: it filters and smooths
three simulated 60 s missions (USBL fixes, two relative-motion sources; once with every optional state on) and
saves every array of the results (108) to the file when it does not exist, else prints the largest difference
from the saved arrays, relative to each array's largest absolute value. Run it with the other tree first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time
from auvnav.fusion import build_problem, estimate
from auvnav.sim import make_sim_config, simulate
from auvnav.types import RelativeMotions
import numpy as np
sensors, smooth, rel, duration, backend = json.loads(sys.argv[1])
cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}, "usbl": {"enabled": True}},
                      duration_s=duration)
b = simulate(cfg, seed=0).bundle
rels = []
if rel:
    tr = b.truth
    k = np.arange(0, len(tr), max(1, len(tr) // 8))
    rels = [RelativeMotions(tr.t[k[:-1]], tr.t[k[1:]], np.zeros((k.size - 1, 3)),
                            np.tile(np.diag([1.0, 1.0, 0.1]), (k.size - 1, 1, 1)), source="camera")]
    sensors = sensors + ["camera"]
out = []
for _ in range(2):
    t0 = time.perf_counter()
    p = build_problem(b, sensors=sensors, relative=rels, smooth=smooth)
    if rel:
        import dataclasses
        p = dataclasses.replace(p, relative=tuple(rels), sensors=p.sensors + ("camera",))
    estimate(p, backend)
    out.append(time.perf_counter() - t0)
print(json.dumps(out))
"""

KERNELS = r"""
import json, resource, sys, time
from collections import defaultdict
from numba.core import event

class Times(event.Listener):
    # exclusive seconds per compiled function (nested compiles of callees subtracted), numba's event API
    def __init__(self):
        self.stack, self.excl, self.n = [], defaultdict(float), defaultdict(int)
    def on_start(self, ev):
        f = ev.data["dispatcher"].py_func
        self.stack.append([f"{f.__module__}.{f.__qualname__}", time.perf_counter(), 0.0])
    def on_end(self, ev):
        name, t0, child = self.stack.pop()
        dt = time.perf_counter() - t0
        self.excl[name] += dt - child
        self.n[name] += 1
        if self.stack:
            self.stack[-1][2] += dt

times = Times()
event.register("numba:compile", times)
if sys.argv[1] == "fusion":
    from auvnav.fusion.warmup import warm_fusion_kernels as warm
elif sys.argv[1] == "parts":
    from auvnav.fusion.warmup import warm_fusion_parts as warm
elif sys.argv[1] == "sonar":
    from auvnav.sonar.warmup import warm_sonar_kernels as warm
else:
    from auvnav.vision import warm_up_kernels as warm
ru0 = resource.getrusage(resource.RUSAGE_SELF)
t0 = time.perf_counter()
warm()
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_SELF)
top = sorted(times.excl.items(), key=lambda kv: -kv[1])
cpu = ru.ru_utime + ru.ru_stime - ru0.ru_utime - ru0.ru_stime
print(json.dumps({"wall": wall, "cpu": cpu, "compile": sum(times.excl.values()),
                  "top": [(k, v, times.n[k]) for k, v in top[:12]]}))
"""

COMBOS = (
    ("imu+dvl+depth+heading", ["imu", "dvl", "depth", "heading"], False, False, None),
    ("imu+attitude+position, smoothed", ["imu", "attitude", "position"], True, False, None),
    (
        "imu+dvl+depth+heading+attitude+camera relative, smoothed",
        ["imu", "dvl", "depth", "heading", "attitude"],
        True,
        True,
        None,
    ),
    ("dvl+depth+heading, no IMU (dead reckoning)", ["dvl", "depth", "heading"], False, False, "dead_reckoning"),
)


def _env(src: str | None) -> dict[str, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="auvnav-numba-"))
    if src is not None:
        env["PYTHONPATH"] = os.path.abspath(src)
    return env


def _result(p: subprocess.Popen) -> dict:
    out, err = p.communicate()
    if p.returncode != 0:
        raise SystemExit(err)
    return json.loads(out.strip().splitlines()[-1])


def _kernels(src: str | None, split: bool = False) -> dict[str, dict]:
    """The fusion and camera warm-ups, each in a new process on a fresh cache (``src``: another checkout's).

    ``"parts"`` is :func:`auvnav.fusion.warmup.warm_fusion_parts` alone in its own process (every piece, the
    smoother's loop and its clone-aware pass compiled there). ``split``: also the fusion warm-up with the parts'
    warm-up started at the same time in a second process on the same fresh cache (what ``auvnav run`` does on a
    fresh install), as ``"split"`` (the kernels' process) and ``"split_parts"``, with ``"split_wall"`` the wall
    time until both ended.
    """
    out = {}
    # (a checkout from before the sonar warm-up has none to measure)
    sonar = src is None or os.path.exists(os.path.join(src, "auvnav", "sonar", "warmup.py"))
    # (nor, from before the two fusion workers, a parts' warm-up)
    parts = src is None or "def warm_fusion_parts" in open(os.path.join(src, "auvnav", "fusion", "warmup.py")).read()
    for what in ("fusion", "parts", "vision", "sonar"):
        if (what == "sonar" and not sonar) or (what == "parts" and not parts):
            continue
        p = subprocess.Popen(
            [sys.executable, "-c", KERNELS, what],
            env=_env(src),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        out[what] = _result(p)
    if split:
        env = _env(src)
        t0 = time.perf_counter()
        ps = [
            subprocess.Popen(
                [sys.executable, "-c", KERNELS, w], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            for w in ("parts", "fusion")
        ]
        out["split_parts"], out["split"] = _result(ps[0]), _result(ps[1])
        out["split_wall"] = {"wall": time.perf_counter() - t0}
    return out


def _print_kernels(label: str, res: dict[str, dict]) -> None:
    for what, title in (
        ("fusion", "fusion warm-up (filter + smoother)"),
        ("parts", "fusion parts' warm-up alone (warm_fusion_parts, with the clone-aware pass)"),
        ("vision", "camera kernels"),
        ("sonar", "sonar kernels (planted pair, with and without a prior)"),
    ):
        if what not in res:
            continue
        r = res[what]
        print(
            f"{label}{title} on a fresh cache: process CPU {r['cpu']:.1f} s, wall {r['wall']:.1f} s, "
            f"in numba's compile events {r['compile']:.1f} s; the largest (exclusive of nested compiles):"
        )
        for name, sec, n in r["top"]:
            print(f"  {sec:7.2f} s  {name}" + (f"  ({n} compiles)" if n > 1 else ""))
    if "split" in res:
        k, q = res["split"], res["split_parts"]
        print(
            f"{label}fusion warm-up with its parts compiled in a second process at the same time, one fresh cache: "
            f"the kernels' process CPU {k['cpu']:.1f} s, wall {k['wall']:.1f} s; the parts' process CPU "
            f"{q['cpu']:.1f} s, wall {q['wall']:.1f} s; both ended after {res['split_wall']['wall']:.1f} s; "
            f"CPU of both {k['cpu'] + q['cpu']:.1f} s"
        )


def _mission_arrays() -> dict:
    """Every array of three filtered and smoothed 60 s missions (see ``--results``)."""
    import numpy as np

    from auvnav.fusion.config import FusionConfig
    from auvnav.fusion.filter import run_filter
    from auvnav.sim import make_sim_config, simulate
    from auvnav.types import RelativeMotions

    sim = {
        "camera": {"enabled": False},
        "sonar": {"enabled": False},
        "usbl": {"enabled": True},
        "pool": {"texture_res_m": 0.2, "height_res_m": 1.0},
    }
    b = simulate(make_sim_config(sim, duration_s=60.0), seed=3).bundle
    tr = b.truth
    rng = np.random.default_rng(1)
    yaw = tr.att.as_euler("ZYX")[:, 0]

    def rel(k, source):
        i0, i1 = k[:-1], k[1:]
        d = tr.pos_n[i1] - tr.pos_n[i0]
        c, s = np.cos(yaw[i0]), np.sin(yaw[i0])
        dyaw = (yaw[i1] - yaw[i0] + np.pi) % (2 * np.pi) - np.pi
        delta = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], dyaw], 1)
        delta += rng.normal(0.0, [0.05, 0.05, 0.01], delta.shape)
        cov = np.tile(np.diag([0.05**2, 0.05**2, 0.01**2]), (len(i0), 1, 1))
        return RelativeMotions(t0=tr.t[i0], t1=tr.t[i1], delta=delta, cov=cov, source=source)

    k = np.arange(0, len(tr), max(1, len(tr) // 40))
    rels = [rel(k, "camera"), rel(k[::3], "sonar")]
    every = FusionConfig(
        estimate_dvl_scale=True,
        estimate_dvl_misalignment=True,
        estimate_heading_offset=True,
        estimate_depth_bias=True,
        estimate_compass_deviation=True,
        estimate_gyro_scale=True,
        estimate_relative_scale=True,
    )
    out = {}
    for tag, cfg, rr in (("a", None, rels), ("b", every, rels), ("c", None, [])):
        r = run_filter(b, cfg, relative=rr, smooth=True, name=tag)
        for which in ("trajectory", "smoothed"):
            t = getattr(r, which)
            for f in ("t", "pos_n", "vel_n", "pos_cov_n", "vel_cov_n", "att_cov"):
                if getattr(t, f) is not None:
                    out[f"{tag}.{which}.{f}"] = np.asarray(getattr(t, f))
            out[f"{tag}.{which}.att"] = t.att.as_matrix()
        for group in ("nis", "nis_t", "options", "rejected_t"):
            for key, a in getattr(r, group).items():
                out[f"{tag}.{group}.{key}"] = np.asarray(a, dtype=float)
        out[f"{tag}.ba"], out[f"{tag}.bg"] = r.accel_bias_b, r.gyro_bias_b
        out[f"{tag}.accepted"] = np.array([r.accepted[s] for s in sorted(r.accepted)], dtype=float)
    return out


def _results(path: str) -> None:
    import numpy as np

    out = _mission_arrays()
    if not os.path.exists(path):
        np.savez(path, **out)
        print(f"{len(out)} arrays saved to {path}")
        return
    ref = np.load(path)
    if set(ref.files) != set(out):
        raise SystemExit(f"different arrays: {sorted(set(ref.files) ^ set(out))}")
    worst, where = 0.0, ""
    for key in ref.files:
        a, b = ref[key], out[key]
        fa, fb = np.isfinite(a), np.isfinite(b)
        if a.shape != b.shape or not (fa == fb).all():
            raise SystemExit(f"{key}: shape or non-finite entries differ")
        if fa.any():
            d = np.abs(a[fa] - b[fa]).max() / max(np.abs(a[fa]).max(), 1e-300)
            if d > worst:
                worst, where = d, key
    print(f"{len(out)} arrays; largest difference {worst:.3g} of the array's largest absolute value ({where})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument(
        "--separate", action="store_true", help="a fresh cache for every combination (each one a user's first run)"
    )
    ap.add_argument(
        "--kernels",
        action="store_true",
        help="instead: compile the fusion warm-up and the camera kernels on a fresh cache and print the seconds "
        "per compiled function",
    )
    ap.add_argument("--against", metavar="SRC", help="with --kernels: also measure this other checkout's src folder")
    ap.add_argument("--rounds", type=int, default=1, help="with --against: alternating rounds")
    ap.add_argument("--results", metavar="FILE", help="instead: save (or compare with) the results of three missions")
    a = ap.parse_args()
    if a.results:
        _results(a.results)
        return
    if a.kernels:
        if a.against is None:
            _print_kernels("", _kernels(None, split=True))
            return
        cpu: dict[str, dict[str, list[float]]] = {
            "ours": {"fusion": [], "parts": [], "vision": []},
            "other": {"fusion": [], "parts": [], "vision": []},
        }
        split: list[float] = []
        for k in range(a.rounds):
            for who, src in (("other", a.against), ("ours", None)):
                res = _kernels(src, split=who == "ours")
                _print_kernels(f"[round {k + 1}, {who}] ", res)
                for what in ("fusion", "parts", "vision"):
                    if what in res:
                        cpu[who][what].append(res[what]["cpu"])
                if who == "ours":
                    split.append(res["split"]["cpu"])
        for what in ("fusion", "parts", "vision"):
            o, t = cpu["ours"][what], cpu["other"][what]
            if not t:
                continue
            print(
                f"{what}: process CPU ours {' '.join(f'{x:.1f}' for x in o)} s, {a.against}: "
                f"{' '.join(f'{x:.1f}' for x in t)} s; ratio of the sums {sum(o) / sum(t):.2f}"
            )
        t = cpu["other"]["fusion"]
        print(
            f"fusion, the kernels' process with the parts in a second one: CPU "
            f"{' '.join(f'{x:.1f}' for x in split)} s; ratio to {a.against}'s one-process warm-up "
            f"{sum(split) / sum(t):.2f}"
        )
        return
    cache = tempfile.mkdtemp(prefix="auvnav-numba-")
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    print(f"fresh numba cache: {cache}" + (" (a new one per combination)" if a.separate else ""))
    for label, sensors, smooth, rel, backend in COMBOS:
        if a.separate:
            env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="auvnav-numba-"))
        arg = json.dumps([sensors, smooth, rel, a.duration, backend])
        r = subprocess.run([sys.executable, "-c", CHILD, arg], env=env, capture_output=True, text=True, check=True)
        first, second = json.loads(r.stdout.strip().splitlines()[-1])
        print(f"{label:60s} first call {first:7.1f} s, second {second:5.2f} s, compile/load ~{first - second:6.1f} s")


if __name__ == "__main__":
    main()
