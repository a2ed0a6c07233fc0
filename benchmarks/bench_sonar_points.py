"""Where the points' first returns lie, and what the point registration measures, against the simulator's truth.

Two planted-truth parts, each option set against the default placement (the peer) in the same run:

* ``returns``: the simulated pool mission (``bench_sonar.sim_pool``: 120 s at 0.4 m/s, 135 deg sector); each first
  return (:func:`auvnav.sonar.points.scan_point_cloud`) placed with its ping's true pose and compared with the
  pool's walls: the median distance in front of the wall by the beam's incidence on it.
* ``static``: pairs of sweeps rendered from planted static poses in a wall-only pool (25 x 16 m; one sweep left to
  right, the next right to left; 1.4 m forward, +-0.1 m across, +-3 deg) and registered by the point matcher with
  the true motion as the prior: the mean and median error of the measured motion (a bias of the registration
  with no motion compensation involved); ``--objects``: with the pool's boxes, cylinders and pipe; ``--roll``,
  ``--pitch``: the vehicle's attitude (the simulator's fan stays horizontal, the beam's axis tilts with it);
  ``--lateral Y``: every pair heading north along the pool at ``Y +- 0.5`` m across it (3: a wall 3 m to port);
  ``--moving V``: the head moving straight on at ``V`` m/s through both sweeps (the sweep's pings from a moving
  head, each placed with its own pose), as on a mission's straight leg; ``--oracle``: each placement's row again
  with every wall return of both scans moved onto its wall, where its ping's beam axis meets it (the planted
  truth of the placement; the registration unchanged), which parts a bias of the placement from one of the
  registration.
* ``pool``: the simulated pool mission's points (pIC) on the DVL + compass dead reckoning with the altimeter, per
  ``point_elevation`` mode (the model of a return's unknown elevation, :func:`auvnav.sonar.points.elevation_ambiguity`)
  against 'off' (today's placement) in the same run, seeds ``--pool-seeds``: medians, NEES, scale, signed biases;
  ``--pool-modes`` the modes, ``--pool-placements`` rows of the placements above (``OPTIONS``, e.g. "footprint"),
  without the altimeter, against "no altimeter" (today's placement, the bench's "dead reckoning, points (pIC)" row).

The placements (``OPTIONS``): the axis (default), the nearest ray (``point_nearest_ray``) and the footprint
(``point_footprint``: the range moved to where the axis meets the wall the neighbouring returns trace), each also
with the bin-centre edge (``point_edge_interpolate`` off); the footprint also with its variance widened by a
fraction of the beam footprint's range extent (``point_footprint_spread``), with the grazing returns' variance
inflated (``point_footprint_grazing``), and with the matcher's looser line test (``point_line_neighbours``,
``point_line_ratio``).

Run: ``python benchmarks/bench_sonar_points.py [--seed 6] [--pairs 30]`` (about a minute of CPU).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
from scipy.spatial.transform import Rotation

from auvnav.sonar import SonarConfig, build_scans, filter_pings, make_matcher
from auvnav.sonar.points import ScanPoints, scan_point_cloud
from auvnav.types import SonarPings, SonarSpec, Trajectory

OPTIONS = {
    "axis (default)": {},
    "nearest ray": {"point_nearest_ray": True},
    "nearest ray, bin-centre edge": {"point_nearest_ray": True, "point_edge_interpolate": False},
    "footprint": {"point_footprint": True},
    "footprint, bin-centre edge": {"point_footprint": True, "point_edge_interpolate": False},
    "footprint, grazing inflated": {"point_footprint": True, "point_footprint_grazing": "inflate"},
    "footprint, spread 0.2": {"point_footprint": True, "point_footprint_spread": 0.2},
    "footprint, spread 0.3": {"point_footprint": True, "point_footprint_spread": 0.3},
    "footprint, spread 0.4": {"point_footprint": True, "point_footprint_spread": 0.4},
    "footprint, spread 0.3, lines 4 / 0.2": {
        "point_footprint": True,
        "point_footprint_spread": 0.3,
        "point_line_neighbours": 4,
        "point_line_ratio": 0.2,
    },
    "footprint, spread 0.3, lines 4 / 0.15": {
        "point_footprint": True,
        "point_footprint_spread": 0.3,
        "point_line_neighbours": 4,
        "point_line_ratio": 0.15,
    },
    "footprint, lines 4 / 0.2": {"point_footprint": True, "point_line_neighbours": 4, "point_line_ratio": 0.2},
}


def _walls(extent, px, py):
    """Signed distance inside the pool to the nearest wall and that wall's outward normal."""
    n0, n1, e0, e1 = extent
    dd = np.stack([px - n0, n1 - px, py - e0, e1 - py], -1)
    k = np.argmin(dd, axis=1)
    nrm = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])[k]
    return dd[np.arange(k.size), k], nrm


def _exact_axis(cloud: ScanPoints, scan, traj: Trajectory, spec: SonarSpec, cfg: SonarConfig, extent) -> ScanPoints:
    """``cloud`` with each wall return (within 0.6 m of a wall) moved to where its ping's beam axis meets that wall
    (the oracle of ``--oracle``; the head frame at the scan's mid-time, zero lever arm)."""
    from auvnav.sonar.scans import ping_transforms, planar_poses

    ref = planar_poses(traj, np.array([scan.t_mid]))[0]
    c0, s0 = math.cos(ref[2]), math.sin(ref[2])
    fit = {"pose_fit_degree": cfg.pose_fit_degree, "pose_fit_window": cfg.pose_fit_window}  # the cloud's own fit
    T = ping_transforms(scan, spec=spec, trajectory=traj, **fit)[cloud.ping]
    hx, hy = ref[0] + c0 * T[:, 0] - s0 * T[:, 1], ref[1] + s0 * T[:, 0] + c0 * T[:, 1]
    psi = ref[2] + T[:, 2] + np.asarray(scan.pings.angle, dtype=np.float64)[cloud.ping]
    px = ref[0] + c0 * cloud.xy[:, 0] - s0 * cloud.xy[:, 1]
    py = ref[1] + s0 * cloud.xy[:, 0] + c0 * cloud.xy[:, 1]
    n0, n1, e0, e1 = extent
    dd = np.stack([px - n0, n1 - px, py - e0, e1 - py], -1)
    k = np.argmin(dd, axis=1)
    gap = np.choose(k, [hx - n0, n1 - hx, hy - e0, e1 - hy])  # the head's distance to that wall
    beta = np.array([math.pi, 0.0, -0.5 * math.pi, 0.5 * math.pi])[k]  # its outward normal's bearing
    inc = np.angle(np.exp(1j * (psi - beta)))
    ok = (dd[np.arange(k.size), k] < 0.6) & (np.abs(inc) < math.radians(85.0))
    rr = gap / np.cos(np.where(ok, inc, 0.0))
    qx, qy = np.where(ok, hx + rr * np.cos(psi), px), np.where(ok, hy + rr * np.sin(psi), py)
    dx, dy = qx - ref[0], qy - ref[1]
    return ScanPoints(np.column_stack([c0 * dx + s0 * dy, -s0 * dx + c0 * dy]), cloud.cov, cloud.w, cloud.ping)


def bench_returns(seed: int) -> None:
    from auvnav.geometry import rotation_from_rpy
    from auvnav.sim import make_sim_config, simulate

    # the mission of bench_sonar.sim_pool(120, seed, 0.4), built here for its world and truth
    traj_cfg = {"speed_m_s": 0.4, "turn_speed_m_s": 0.4}
    cfg = make_sim_config({"camera": {"enabled": False}, "trajectory": traj_cfg}, duration_s=120.0)
    res = simulate(cfg, seed=seed)
    sc, truth, world = cfg.sonar, res.truth, res.world
    spec = res.bundle.meta.sonar
    tilt = math.radians(sc.tilt_deg)
    R_bs = rotation_from_rpy(np.radians(np.array(sc.rotation_rpy_deg)))
    bands = list(range(0, 80, 10))
    print(f"\nFirst returns against the pool's walls (seed {seed}, 120 s): median distance in front of the wall, m")
    print(f"{'placement':32s} " + " ".join(f"{b:>2d}-{b + 10:<3d}" for b in bands) + "    all      n")
    for name, upd in OPTIONS.items():
        scfg = SonarConfig(**upd)
        scans = build_scans(filter_pings(res.bundle.sonar, scfg)[0], scfg)
        rows = []
        for s in scans:
            cl = scan_point_cloud(s, scfg, spec=spec)  # no trajectory: in each ping's own head frame
            ii = cl.ping
            r, phi = np.hypot(*cl.xy.T), np.arctan2(cl.xy[:, 1], cl.xy[:, 0])
            ax = np.asarray(s.pings.angle)[ii]
            st = truth.state(np.asarray(s.pings.t)[ii])
            pos = st.pos_n + st.att.apply(np.array(sc.lever_arm_m))
            R = st.att * R_bs

            def azimuth(a, R=R):
                u = R.apply(
                    np.stack(
                        [np.cos(a) * math.cos(tilt), np.sin(a) * math.cos(tilt), np.full(a.size, math.sin(tilt))], -1
                    )
                )
                return np.arctan2(u[:, 1], u[:, 0])

            psi, psi_ax = azimuth(phi), azimuth(ax)
            dist, nrm = _walls(world.extent, pos[:, 0] + r * np.cos(psi), pos[:, 1] + r * np.sin(psi))
            inc = np.degrees(np.arccos(np.clip(np.cos(psi_ax) * nrm[:, 0] + np.sin(psi_ax) * nrm[:, 1], -1, 1)))
            rows.append(np.column_stack([dist, inc]))
        A = np.concatenate(rows)
        A = A[A[:, 0] < 0.6]  # on a wall (the rest: objects, floor)
        med = [np.median(A[(A[:, 1] >= b) & (A[:, 1] < b + 10), 0]) for b in bands]
        print(f"{name:32s} " + " ".join(f"{m:6.3f}" for m in med) + f" {np.median(A[:, 0]):6.3f} {len(A):6d}")


def bench_static(
    n_pairs: int,
    seed: int,
    objects: bool = False,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    lateral: float | None = None,
    moving: float = 0.0,
    oracle: bool = False,
) -> None:
    from dataclasses import replace

    from auvnav.sim.config import PoolConfig, SonarSimConfig
    from auvnav.sim.sonar import head_angles, render_pings
    from auvnav.sim.world import make_pool
    from auvnav.sonar.scanmatch import prepare_pair

    world = make_pool(
        PoolConfig(length_m=25.0, width_m=16.0, n_boxes=3 * objects, n_cylinders=2 * objects, pipe=objects),
        np.random.default_rng(seed),
    )
    sc = SonarSimConfig()
    m = int(round(sc.sector_deg / sc.step_deg))
    ang = head_angles(2 * m, sc)
    bs = sc.max_range_m / sc.n_bins
    spec = SonarSpec(file="sonar.npz", beam_width_h_deg=sc.beam_width_h_deg, max_range_m=sc.max_range_m)
    rng = np.random.default_rng(seed + 1)
    cases = []
    for _ in range(n_pairs):
        if lateral is None:
            pa = np.array([rng.uniform(5, 20), rng.uniform(4, 12), 1.5])
            ya = rng.uniform(-math.pi, math.pi)
        else:  # along the pool's length, lateral +- 0.5 m across it, heading within +-3 deg of north
            pa = np.array([rng.uniform(5, 18), lateral + rng.uniform(-0.5, 0.5), 1.5])
            ya = rng.uniform(-0.05, 0.05)
        mot = np.array([1.4, rng.uniform(-0.1, 0.1), math.radians(rng.uniform(-3, 3))])
        c, s = math.cos(ya), math.sin(ya)
        pb = pa + np.array([c * mot[0] - s * mot[1], s * mot[0] + c * mot[1], 0.0])
        pos = np.vstack([np.tile(pa, (m, 1)), np.tile(pb, (m, 1))])
        yaw = np.r_[np.full(m, ya), np.full(m, ya + mot[2])]
        if moving > 0:  # straight on at ``moving`` m/s through both sweeps, no gap, heading ya
            mot = np.array([moving * 0.047 * m, 0.0, 0.0])
            pos = pa + moving * 0.047 * np.arange(2 * m)[:, None] * np.array([c, s, 0.0])
            yaw = np.full(2 * m, ya)
            pb = pa + mot[0] * np.array([c, s, 0.0])
        # the vehicle's roll (either side) and pitch, the same through both sweeps (a steady turn or climb)
        roll = math.radians(roll_deg) * (1.0 if rng.uniform() < 0.5 else -1.0)
        pitch = math.radians(pitch_deg) * rng.uniform(-1.0, 1.0)
        eul = np.column_stack([yaw, np.full(2 * m, pitch), np.full(2 * m, roll)])
        bins = render_pings(world, pos, Rotation.from_euler("ZYX", eul), ang, sc, rng)
        t = 0.047 * np.arange(2 * m) + (0.0 if moving > 0 else np.r_[np.zeros(m), np.ones(m)])
        pings = SonarPings(t, ang, bins, None, np.full(2 * m, 0.5 * bs), np.full(2 * m, bs))
        cases.append((pings, pa, pb, ya, mot, roll, pitch))
    run = f", moving at {moving:g} m/s through both sweeps" if moving else ""
    print(
        f"\nStatic sweep pairs in a {'pool with boxes, cylinders and a pipe' if objects else 'wall-only pool'} "
        f"({n_pairs} planted pairs, 1.4 m forward{run}, roll +-{roll_deg:g} deg, pitch up to +-{pitch_deg:g} deg, "
        "the true motion as the prior): error of the point matcher's motion"
    )
    print("wall returns: distance in front of the wall of the first sweep's returns, p10 / median / p90, m")
    print(
        f"{'placement':32s} {'pairs':>5s} {'mean x m':>9s} {'mean y m':>9s} {'mean th deg':>11s} {'med |t| m':>9s} "
        f"{'wall returns p10 / med / p90 m':>23s}"
    )
    for name, upd in OPTIONS.items():
        cfg = SonarConfig(matcher="points", **upd)
        E, D, X = [], [], []
        for pings, pa, pb, ya, mot, roll, pitch in cases:
            scans = build_scans(filter_pings(pings, cfg)[0], cfg)
            if len(scans) != 2:
                continue
            a, b = scans
            tt = np.array([a.t_start - 1, a.t_end + 0.01, b.t_start - 0.01, b.t_end + 1])
            yy = np.array([ya, ya, ya + mot[2], ya + mot[2]])
            att = Rotation.from_euler("ZYX", np.column_stack([yy, np.full(4, pitch), np.full(4, roll)]))
            traj = Trajectory(tt, np.array([pa, pa, pb, pb]), att=att, name="truth")
            if moving > 0:  # the straight run's poses, and its motion between the scans' mid-times
                tt = np.linspace(a.t_start - 1, b.t_end + 1, 200)
                uu = np.array([math.cos(ya), math.sin(ya), 0.0])
                att = Rotation.from_euler(
                    "ZYX", np.column_stack([np.full(200, ya), np.full(200, pitch), np.full(200, roll)])
                )
                traj = Trajectory(tt, pa + moving * tt[:, None] * uu, att=att, name="truth")
                mot = np.array([moving * (b.t_mid - a.t_mid), 0.0, 0.0])
            cl = scan_point_cloud(a, cfg, spec=spec, trajectory=traj)  # a's returns against the walls
            c, s = math.cos(ya), math.sin(ya)
            d, _ = _walls(
                world.extent, pa[0] + c * cl.xy[:, 0] - s * cl.xy[:, 1], pa[1] + s * cl.xy[:, 0] + c * cl.xy[:, 1]
            )
            D.append(d[d < 0.6])
            matcher = make_matcher(cfg)
            pair = prepare_pair(a, b, cfg, spec=spec, trajectory=traj, points=True, grids=False)
            mts = [(E, matcher.match(pair))]
            if oracle:  # the same pair with its wall returns on the walls (each on its beam's axis)
                ca = _exact_axis(pair.cloud_a, a, traj, spec, cfg, world.extent)
                cb = _exact_axis(pair.cloud_b, b, traj, spec, cfg, world.extent)
                mts.append((X, make_matcher(cfg).match(replace(pair, cloud_a=ca, cloud_b=cb))))
            for out, mt in mts:
                if mt:
                    e = np.asarray(mt.delta_s, dtype=np.float64) - mot
                    e[2] = math.atan2(math.sin(e[2]), math.cos(e[2]))
                    out.append(e)
        D = np.concatenate(D) if D else np.full(1, np.nan)
        for label, rows in ((name, E), (f"{name}, walls exact", X))[: 1 + oracle]:
            R = np.array(rows).reshape(-1, 3)
            print(
                f"{label:32s} {len(R):5d} {R[:, 0].mean():+9.4f} {R[:, 1].mean():+9.4f} "
                f"{math.degrees(R[:, 2].mean()):+11.3f} {np.median(np.hypot(R[:, 0], R[:, 1])):9.4f} "
                + (
                    f"{np.percentile(D, 10):+7.3f} {np.median(D):+7.3f} {np.percentile(D, 90):+7.3f}"
                    if label == name
                    else ""
                )
            )


ELEVATION = ("off", "spread", "mean", "both")


def bench_pool(seeds: list[int], modes: tuple[str, ...] = ELEVATION, placements: tuple[str, ...] = ()) -> None:
    """The simulated pool mission (``bench_sonar.sim_pool``), points (pIC) on the DVL + compass dead reckoning with
    the altimeter's height, per ``point_elevation`` mode; 'off' is today's placement (the peer), and 'no altimeter'
    the bench's "dead reckoning, points (pIC)" row (the model's fallback). ``placements``: rows of ``OPTIONS`` too,
    without the altimeter (each against 'no altimeter', the same call with today's placement)."""
    from auvnav.geometry import se2_between
    from auvnav.sonar import sonar_relative_motions
    from auvnav.sonar.scans import planar_poses
    from bench_sonar import DR_FIT, errors, scale_of, sim_pool

    print(
        "\nSimulated pool, points (pIC) on DVL + compass dead reckoning with the altimeter's height, by point_elevation"
        " (120 s at 0.4 m/s); signed medians: along / across the true motion, m, and rotation, deg"
    )
    print(
        f"{'mode':12s} {'seed':>4s} {'pairs':>6s} {'med t m':>8s} {'med rot deg':>11s} {'p90 t m':>8s} "
        f"{'NEES':>6s} {'scale':>7s} {'along':>7s} {'across':>7s} {'rot':>7s}"
    )
    rows: dict[str, list] = {}
    for seed in seeds:
        pings, spec, truth, dr, alt, alt_spec = sim_pool(120.0, seed, 0.4)
        for mode in ("no altimeter", *modes, *placements):
            if mode in placements:
                cfg = SonarConfig(matcher="points", **OPTIONS[mode], **DR_FIT)
                kw = {"altitude": alt, "altimeter": alt_spec} if cfg.point_elevation != "off" else {}
            else:
                elev = "off" if mode == "no altimeter" else mode
                cfg = SonarConfig(matcher="points", point_elevation=elev, **DR_FIT)
                kw = {} if mode == "no altimeter" else {"altitude": alt, "altimeter": alt_spec}
            rm, rep = sonar_relative_motions(pings, spec, cfg, trajectory=dr, **kw)
            e = errors(rm, truth, spec)
            sg = []
            for k in range(len(rm)):
                pp = planar_poses(truth, np.array([rm.t0[k], rm.t1[k]]))
                d = se2_between(pp[0], pp[1])
                ee = rm.delta[k] - d
                u = d[:2] / max(float(np.hypot(d[0], d[1])), 1e-9)
                sg.append((ee[:2] @ u, u[0] * ee[1] - u[1] * ee[0], math.degrees(math.remainder(ee[2], 2 * math.pi))))
            sm = np.median(np.array(sg).reshape(-1, 3), axis=0)
            r = (
                np.median(e[:, 0]),
                np.median(e[:, 2]),
                np.percentile(e[:, 0], 90),
                np.mean(e[:, 3]),
                scale_of(rm, truth),
            )
            rows.setdefault(mode, []).append(r)
            print(
                f"{mode[:12]:12s} {seed:4d} {rep.n_accepted:2d}/{rep.n_pairs:<3d} {r[0]:8.3f} {r[1]:11.3f} {r[2]:8.3f} "
                f"{r[3]:6.2f} {r[4]:7.4f} {sm[0]:+7.3f} {sm[1]:+7.3f} {sm[2]:+7.3f}"
            )
    print(f"{'mode':12s} {'mean med t':>10s} {'max med t':>9s} {'max med rot':>11s} {'seeds > 0.05 m or 0.3 deg':>26s}")
    for mode, rr in rows.items():
        a = np.array(rr)
        bad = [sd for sd, x in zip(seeds, a, strict=True) if x[0] > 0.05 or x[1] > 0.3]
        print(f"{mode[:12]:12s} {a[:, 0].mean():10.4f} {a[:, 0].max():9.3f} {a[:, 1].max():11.3f} {str(bad):>26s}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=6)
    ap.add_argument("--pairs", type=int, default=30, help="planted static pairs")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: returns,static,pool")
    ap.add_argument("--pool-seeds", default="0,1,2,3,4,5,6,7,8,9", help="pool part: comma list of seeds")
    ap.add_argument("--objects", action="store_true", help="static part: the pool's boxes, cylinders and pipe too")
    ap.add_argument("--roll", type=float, default=0.0, help="static part: roll of each pair, deg (either side)")
    ap.add_argument("--pitch", type=float, default=0.0, help="static part: largest pitch of a pair, deg")
    ap.add_argument("--moving", type=float, default=0.0, help="static part: move straight on at this speed, m/s")
    ap.add_argument(
        "--lateral",
        type=float,
        default=None,
        help="static part: the pairs' across position, m (0-16; 3: a wall to port)",
    )
    ap.add_argument("--pool-modes", default=",".join(ELEVATION), help="pool part: comma list of point_elevation modes")
    ap.add_argument(
        "--pool-placements",
        default="",
        help="pool part: semicolon list of placements (OPTIONS' names), each without the altimeter",
    )
    ap.add_argument("--oracle", action="store_true", help="static part: each row again with the wall returns exact")
    ap.add_argument("--options", default="", help="JSON of extra SonarConfig updates for every placement")
    args = ap.parse_args()
    if args.options:
        extra = json.loads(args.options)
        for k in OPTIONS:
            OPTIONS[k] = {**extra, **OPTIONS[k]}
    skip = set(filter(None, args.skip.split(",")))
    if "returns" not in skip:
        bench_returns(args.seed)
    if "static" not in skip:
        bench_static(args.pairs, args.seed, args.objects, args.roll, args.pitch, args.lateral, args.moving, args.oracle)
    if "pool" not in skip:
        bench_pool(
            [int(x) for x in args.pool_seeds.split(",") if x],
            tuple(filter(None, args.pool_modes.split(","))),
            tuple(filter(None, args.pool_placements.split(";"))),
        )


if __name__ == "__main__":
    main()
