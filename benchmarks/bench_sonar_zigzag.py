"""The zigzag of a back-and-forth sector's opposite passes on a real Ping360 log, per hypothesis-correction.

``sonar.odometry.alternating_pairs`` names the consecutive pairs whose translation rates zigzag beyond their
covariance. On Ping360 ``20210829-002738420-11.bin`` four translation-only pairs do, with or without the sonar's
self-compensation. Each row here registers the log's consecutive pairs unaided (no trajectory, no compensation;
the same matcher as ``bench_sonar.py``'s real-scan table) after one correction of a cause that would distort the
two sweep directions oppositely, and reports the alternation statistic on the result:

* ``offset D``: every ping's bearing moved by ``D`` deg times its sweep's direction (a head lag, or a bearing
  stamped at the start or end of the transducer's step: one step is 0.9 deg on this log);
* ``yaw W``: the vehicle yawing at ``W`` deg/s during each sweep (bearings moved by ``W (t - t_mid)``);
* ``trim N``: the first and last ``N`` pings of each sweep zeroed (the turnaround's end beams);
* ``hold``: per pair, the translation registered with the rotation held at -8 and +8 deg in place of zero (the
  translation-only fit absorbing a small real rotation), as ``d t / d theta``;
* ``model``: on the uncompensated pairs, a weighted least-squares fit of the translation rates to a motion
  linear in time, with and without a constant rate bias of alternating sign (a per-direction offset of any
  cause): the chi-square of each fit and the bias's size;
* ``same``: each ``k -> k+2`` pair (two sweeps of one direction, which a per-direction distortion shifts alike)
  registered directly, against the chain of the two opposite-pass pairs.

Run: ``OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/bench_sonar_zigzag.py`` (``--log`` another log of
``../shared/data/ping360``, ``--only`` a comma list of the parts above, ``--self`` adds the self-compensated
odometry's own test).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import math  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from auvnav.geometry import se2_compose  # noqa: E402
from auvnav.io.ping360 import read_ping360  # noqa: E402
from auvnav.sonar import SonarConfig, build_scans, filter_pings, make_matcher, sonar_relative_motions  # noqa: E402
from auvnav.sonar.odometry import alternating_pairs  # noqa: E402
from auvnav.sonar.scanmatch import cycle_chi2  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ping360"


def _row(label: str, matches, scans) -> None:
    alt = alternating_pairs(matches, scans)
    ok = sum(bool(m) for m in matches)
    t_only = sum(bool(m) and not m.rotation_observed for m in matches)
    med = float(np.median([c for *_, c in alt])) if alt else float("nan")
    named = ", ".join(f"{i}->{j} ({c:.0f})" for i, j, c in alt) or "none"
    print(f"{label:24s} {ok:>2d}/{len(matches):<2d} {t_only:>6d} {len(alt):>5d} {med:>8.0f}  {named}")
    t = "  ".join("-" if not m else f"({m.delta_s[0]:+.2f},{m.delta_s[1]:+.2f})" for m in matches)
    print(f"{'':24s} t m: {t}")


def _pairs(matcher, scans) -> list:
    return [matcher.match_scans(a, b) for a, b in zip(scans[:-1], scans[1:], strict=True)]


def _moved(f, scans0, cfg, sid, fn):
    g = copy.deepcopy(f)
    for s in scans0:
        fn(g, s)
    return build_scans(g, cfg, settings_id=sid)


def offset_model(matches, scans) -> None:
    """Fit the longest run of consecutive accepted opposite-pass pairs' translation rates ``r_k`` (head frame) to
    ``v0 + v1 tau_k`` and to ``v0 + v1 tau_k + s_k f`` (``s_k`` the sign of pair ``k``'s first scan's direction,
    ``f`` a rate bias: a per-direction offset ``e`` of each scan gives ``f = 2 e / dt``), weighted by the pairs'
    covariances."""
    runs, cur = [], []
    for k, m in enumerate(matches):
        if m and scans[k].direction != scans[k + 1].direction and scans[k].direction != 0:
            cur.append(k)
        else:
            runs.append(cur)
            cur = []
    runs.append(cur)
    run = max(runs, key=len)
    if len(run) < 4:
        print("model: fewer than 4 consecutive opposite-pass pairs")
        return
    tm = np.array([0.5 * (matches[k].t0 + matches[k].t1) for k in run])
    tau = tm - tm.mean()
    rows, ys, ws = [], [], []
    for k, t in zip(run, tau, strict=True):
        m = matches[k]
        dt = m.t1 - m.t0
        y = m.delta_s[:2] / dt
        w = np.linalg.inv(m.cov_s[:2, :2] / dt**2)
        s = float(scans[k].direction)
        rows.append(np.array([[1, 0, t, 0, s, 0], [0, 1, 0, t, 0, s]], dtype=float))
        ys.append(y)
        ws.append(w)
    for label, cols in (("motion linear in time", 4), ("+ alternating bias", 6)):
        a_tw_a = sum(r[:, :cols].T @ w @ r[:, :cols] for r, w in zip(rows, ws, strict=True))
        a_tw_y = sum(r[:, :cols].T @ w @ y for r, w, y in zip(rows, ws, ys, strict=True))
        x = np.linalg.solve(a_tw_a, a_tw_y)
        res = [(y - r[:, :cols] @ x, w) for r, w, y in zip(rows, ws, ys, strict=True)]
        chi = sum(float(e @ w @ e) for e, w in res)
        dof = 2 * len(run) - cols
        extra = ""
        if cols == 6:
            dt = float(np.mean([matches[k].t1 - matches[k].t0 for k in run]))
            sd = np.sqrt(np.diag(np.linalg.inv(a_tw_a)))[4:]
            extra = (
                f"; bias f = ({x[4]:+.3f} +- {sd[0]:.3f}, {x[5]:+.3f} +- {sd[1]:.3f}) m/s, "
                f"per-scan offset e = f dt / 2 = ({x[4] * dt / 2:+.2f}, {x[5] * dt / 2:+.2f}) m"
            )
        print(f"model, pairs {run[0]}..{run[-1]}, {label}: chi2 {chi:.0f} on {dof} dof{extra}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--log", default="20210829-002738420-11.bin")
    ap.add_argument("--only", default="base,offset,yaw,trim,hold,model,same")
    ap.add_argument("--offsets", default="-3,-0.9,-0.45,0.45,0.9,3", help="deg times the sweep direction")
    ap.add_argument("--yaw-rates", default="-1.5,-0.75,0.75,1.5", help="deg/s during each sweep")
    ap.add_argument("--trims", default="3,8", help="pings zeroed at each end of each sweep")
    ap.add_argument("--self", action="store_true", help="also the self-compensated odometry's own test")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    pings, rep = read_ping360(DATA / args.log)
    sid = rep.settings.settings_id()
    cfg = SonarConfig()
    f, _ = filter_pings(pings, cfg)
    scans0 = build_scans(f, cfg, settings_id=sid)
    matcher = make_matcher(cfg)
    print(f"load average at start: {os.getloadavg()[0]:.1f}; {args.log}: {len(scans0)} scans")
    print(f"{'correction':24s} {'pairs':>5s} {'t-only':>6s} {'named':>5s} {'med chi2':>8s}  named pairs (chi2)")
    base = _pairs(matcher, scans0)
    if "base" in parts:
        _row("none (unaided)", base, scans0)
    if args.self:
        _, orep = sonar_relative_motions(pings, None, cfg, settings_id=sid)
        _row("self-compensated", orep.matches, orep.scans)
    for d in [float(v) for v in args.offsets.split(",")] if "offset" in parts else []:

        def shift(g, s, d=d):
            g.angle[s.start : s.stop] += math.radians(d) * s.direction

        sc = _moved(f, scans0, cfg, sid, shift)
        _row(f"offset {d:+.2f} deg", _pairs(matcher, sc), sc)
    for w in [float(v) for v in args.yaw_rates.split(",")] if "yaw" in parts else []:

        def turn(g, s, w=w):
            t = g.t[s.start : s.stop]
            g.angle[s.start : s.stop] += math.radians(w) * (t - 0.5 * (t[0] + t[-1]))

        sc = _moved(f, scans0, cfg, sid, turn)
        _row(f"yaw {w:+.2f} deg/s", _pairs(matcher, sc), sc)
    for n in [int(v) for v in args.trims.split(",")] if "trim" in parts else []:

        def trim(g, s, n=n):
            g.bins[s.start : s.start + n] = 0
            g.bins[s.stop - n : s.stop] = 0

        sc = _moved(f, scans0, cfg, sid, trim)
        _row(f"trim {n} pings", _pairs(matcher, sc), sc)
    if "hold" in parts:
        print("hold: pair, d t / d theta (m/rad) from the rotation held at -8 and +8 deg, |t| at 0 (m)")
        for k, m in enumerate(base):
            if not m or m.rotation_observed:
                continue
            ts = []
            for th in (-8.0, 8.0):
                g = copy.deepcopy(f)
                b = scans0[k + 1]
                g.angle[b.start : b.stop] += math.radians(th)
                sc = build_scans(g, cfg, settings_id=sid)
                mt = matcher.match_scans(sc[k], sc[k + 1])
                ts.append(mt.delta_s[:2] if mt and not mt.rotation_observed else None)
            if any(t is None for t in ts):
                print(f"  {k}->{k + 1}: not translation-only at +-8 deg")
                continue
            j = (ts[1] - ts[0]) / math.radians(16.0)
            print(f"  {k}->{k + 1}: ({j[0]:+.2f}, {j[1]:+.2f}), |t| {np.hypot(*m.delta_s[:2]):.2f}")
    if "model" in parts:
        offset_model(base, scans0)
    if "same" in parts:
        print("same: k -> k+2 registered directly (two sweeps of one direction: no opposite distortion) against the")
        print("chain k -> k+1 -> k+2 of the opposite-pass pairs; cycle chi-square (2 or 3 dof)")
        for k in range(len(base) - 1):
            if not (base[k] and base[k + 1]):
                continue
            m02 = matcher.match_scans(scans0[k], scans0[k + 2])
            chain = se2_compose(base[k].delta_s, base[k + 1].delta_s)
            if not m02:
                print(f"  {k}->{k + 2}: declined ({m02.reason[:60]}); chain ({chain[0]:+.2f}, {chain[1]:+.2f})")
                continue
            _, chi, dof = cycle_chi2(base[k], base[k + 1], m02)
            print(
                f"  {k}->{k + 2}: direct ({m02.delta_s[0]:+.2f}, {m02.delta_s[1]:+.2f}) m, "
                f"chain ({chain[0]:+.2f}, {chain[1]:+.2f}) m, cycle chi2 {chi:.2f} ({dof} dof)"
            )


if __name__ == "__main__":
    main()
