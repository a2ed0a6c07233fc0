"""Sonar benchmarks (paper Section III): registration speed and accuracy against OpenCV and scikit-image, simulated
pool odometry with and without motion compensation, real-data cycle closure, and Ping360 import speed.

Run: ``python benchmarks/bench_sonar.py`` (``--quick`` for a shorter simulation). Single-threaded on purpose: the
registration target is "<= 5 ms on one core".
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.ndimage import fourier_shift, gaussian_filter  # noqa: E402

from auvnav.geometry import se2_between, se2_compose, wrap_angle  # noqa: E402
from auvnav.sonar import (  # noqa: E402
    SonarConfig,
    build_scans,
    filter_pings,
    register_polar,
    register_scans,
    register_translation,
    sonar_relative_motions,
)
from auvnav.sonar.scanmatch import cycle_chi2  # noqa: E402
from auvnav.sonar.scans import planar_poses  # noqa: E402
from auvnav.types import SonarPings  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def best_of(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def interleaved(fns, repeat: int, cpu: list | None = None) -> list[float]:
    """Best time of each function over ``repeat`` rounds, every round running each function once (in a
    shuffled order), so that the load of the shared machine falls on all of them alike. With ``cpu`` (a list),
    the best thread CPU time of each is appended to it too (what the call cost its core, waits for the CPU
    excluded: steadier than wall time on a loaded machine)."""
    best = [math.inf] * len(fns)
    best_cpu = [math.inf] * len(fns)
    for f in fns:
        f()
    order = np.random.default_rng(0)
    for _ in range(repeat):
        # a shuffled order each round: whoever runs right after a memory-hungry peer pays its page faults
        for k in order.permutation(len(fns)):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            fns[k]()
            best[k] = min(best[k], time.perf_counter() - t0)
            best_cpu[k] = min(best_cpu[k], time.thread_time() - c0)
    if cpu is not None:
        cpu.extend(best_cpu)
    return best


def planted_image(n: int, rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((n, n))
    m = n // 6
    img[m:-m, m:-m] = gaussian_filter(rng.random((n - 2 * m, n - 2 * m)) ** 6, 1.5)
    return img


def bench_translation(repeat: int, rng: np.random.Generator) -> None:
    import cv2
    from skimage.registration import phase_cross_correlation

    cv2.setNumThreads(1)
    n = 512
    a = planted_image(n, rng)
    true = np.array([7.3, -12.6])
    b = np.real(np.fft.ifft2(fourier_shift(np.fft.fft2(a), true)))
    b = np.clip(b + 0.02 * a.max() * rng.standard_normal(b.shape), 0, None)
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    (cx, cy), _ = cv2.phaseCorrelate(a32, b32)
    sk, _, _ = phase_cross_correlation(a, b, upsample_factor=10)
    sk1, _, _ = phase_cross_correlation(a, b, upsample_factor=1)
    cases = [
        (
            "auvnav register_translation (plain, +-32)",
            lambda: register_translation(a32, b32, max_shift=32),
            register_translation(a32, b32, max_shift=32).shift,
        ),
        (
            "auvnav register_translation (phase, +-32)",
            lambda: register_translation(a32, b32, max_shift=32, method="phase"),
            register_translation(a32, b32, max_shift=32, method="phase").shift,
        ),
        ("cv2.phaseCorrelate", lambda: cv2.phaseCorrelate(a32, b32), np.array([cy, cx])),
        ("skimage phase_cross_correlation (x10)", lambda: phase_cross_correlation(a, b, upsample_factor=10), -sk),
        ("skimage phase_cross_correlation (x1)", lambda: phase_cross_correlation(a, b, upsample_factor=1), -sk1),
    ]
    times = interleaved([c[1] for c in cases], repeat)
    rows = [(name, t, sh) for (name, _, sh), t in zip(cases, times, strict=True)]
    t_ref = rows[0][1]
    print(
        f"\n512x512 Cartesian grid, planted shift {true.tolist()} cells + 2 % noise, one core, "
        f"best of {repeat} interleaved rounds"
    )
    print("(auvnav and OpenCV get the same float32 arrays; scikit-image its native float64)")
    print(f"{'method':44s} {'time ms':>8s} {'error cells':>12s} {'x auvnav':>9s}")
    for name, t, s in rows:
        print(f"{name:44s} {1e3 * t:8.2f} {np.hypot(*(s - true)):12.3f} {t / t_ref:9.2f}")


def sector_pair(nb: int, rng: np.random.Generator, *, k_bear: int = 3, k_rng: int = -7):
    step = 2 * math.pi / 200
    world = np.zeros((200, nb))
    world[10:90, nb // 10 : nb - nb // 10] = gaussian_filter(rng.random((80, nb - 2 * (nb // 10))) ** 6, 1.0) * 200
    rows = np.arange(0, 76)  # 135 deg at 1.8 deg
    pa = np.array([world[r] for r in rows])
    pb = np.array([np.roll(world[(r - k_bear) % 200], k_rng) for r in rows])
    t = np.r_[np.arange(76) * 0.1, 20 + np.arange(76) * 0.1]
    p = SonarPings(t, np.r_[rows, rows] * step, np.r_[pa, pb].astype(np.float32), None, 0.0, 20.0 / nb)
    cfg = SonarConfig(max_gap_s=2.0)
    return build_scans(p, cfg), cfg, step


def rigid_pair(nb: int, d_s, seed: int = 0):
    """Two 135 deg sector scans (76 beams at 1.8 deg) of the scatterer pool from head poses 0 and ``d_s``."""
    from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles

    scene = pool_scene(rng=seed, size_m=(40.0, 30.0), n_objects=60)
    bin_size = 20.0 / nb
    ang = sweep_angles(76, step=math.radians(1.8), sector=math.radians(135), center=0.0)
    p0 = np.array([-4.0, 1.0, 0.2])
    c, s = math.cos(p0[2]), math.sin(p0[2])
    p1 = np.array([p0[0] + c * d_s[0] - s * d_s[1], p0[1] + s * d_s[0] + c * d_s[1], p0[2] + d_s[2]])
    kw = {"n_bins": nb, "bin_size": bin_size, "rng": seed}
    a = render_pings(np.arange(76) * 0.1, ang, (np.array([0.0]), p0[None]), scene, **kw)
    b = render_pings(20 + np.arange(76) * 0.1, ang[::-1], (np.array([0.0]), p1[None]), scene, **kw)
    pings = SonarPings(np.r_[a.t, b.t], np.r_[a.angle, b.angle], np.r_[a.bins, b.bins], None, 0.0, bin_size)
    cfg = SonarConfig(max_gap_s=5.0)
    f, _ = filter_pings(pings, cfg)
    scans = build_scans(f, cfg)
    # the head's trajectory in the frame of pose 0 (a jump between the scans; the body is the head)
    from scipy.spatial.transform import Rotation

    from auvnav.types import Trajectory

    tt = np.array([-1.0, 10.0, 19.0, 30.0])
    poses = np.array([[0, 0, 0], [0, 0, 0], d_s, d_s], dtype=np.float64)
    att = Rotation.from_euler("ZYX", np.column_stack([poses[:, 2], np.zeros(4), np.zeros(4)]))
    truth = Trajectory(tt, np.column_stack([poses[:, :2], np.zeros(4)]), att=att, name="truth")
    return scans, cfg, truth


def bench_polar(repeat: int, rng: np.random.Generator) -> None:
    import cv2

    cv2.setNumThreads(1)
    print(f"\nOne registration of a 135 deg sector at 1.8 deg steps (76 beams), one core, best of {repeat}")
    print(f"{'case':52s} {'time ms':>8s} {'bearing err deg':>16s} {'range err m':>12s}")
    for nb in (200, 500):
        scans, cfg, step = sector_pair(nb, rng)
        cp = cfg.model_copy(update={"method": "polar"})
        m = register_polar(scans[0], scans[1], cp)
        t = best_of(lambda s=scans, c=cp: register_polar(s[0], s[1], c), repeat)
        eb = math.degrees(abs(m.polar_shift[0] - 3 * step))
        er = abs(m.polar_shift[1] + 7 * 20.0 / nb)
        print(f"{'polar (range x bearing), ' + str(nb) + ' bins':52s} {1e3 * t:8.2f} {eb:16.4f} {er:12.4f}")
    d_s = (0.8, -0.3, math.radians(4.0))
    print(
        f"\nRigid motion (0.8, -0.3) m, 4 deg between two such sectors (scatterer pool, speckle), 512x512 grid "
        f"({20.0 / 256:.4f} m cells); prior = truth + (0.03, -0.03) m, +1.5 deg as from an INS; one core, best of "
        f"{repeat} interleaved rounds"
    )
    print(f"{'method':60s} {'time ms':>8s} {'trans err m':>11s} {'rot err deg':>11s} {'x grids':>8s}")
    for nb in (200, 500):
        _rigid_rows(nb, d_s, repeat)


def _rigid_rows(nb: int, d_s, repeat: int) -> None:
    import cv2
    from skimage.registration import phase_cross_correlation

    from auvnav.sonar import register_grids, scan_cartesian

    scans, cfg, truth = rigid_pair(nb, d_s)
    a, b = scans[0], scans[1]
    cell = 20.0 / 256
    ga = scan_cartesian(a, n=512, cell=cell, blur_cells=1.0)
    gb = scan_cartesian(b, n=512, cell=cell, blur_cells=1.0)
    prior = (d_s[0] / cell + 0.38, d_s[1] / cell - 0.38, d_s[2] + math.radians(1.5))
    # b de-rotated by the true rotation for the translation-only peers (content x_b -> R x_b)
    M = cv2.getRotationMatrix2D((255.5, 255.5), math.degrees(d_s[2]), 1.0)
    gb_rot = cv2.warpAffine(gb, M, (512, 512), flags=cv2.INTER_LINEAR)
    ga64, gbr64 = ga.astype(np.float64), gb_rot.astype(np.float64)
    cfg_s = cfg.model_copy(update={"rotation_method": "search"})
    cases = [
        ("register_grids (polar rotation + 1 translation)", lambda: register_grids(ga, gb, prior=prior)),
        ("register_scans, scan pair incl. image formation", lambda: register_scans(a, b, cfg, trajectory=truth)),
        ("register_scans, rotation search (+-10 deg)", lambda: register_scans(a, b, cfg_s, trajectory=truth)),
        ("cv2.phaseCorrelate (translation; b de-rotated by truth)", lambda: cv2.phaseCorrelate(ga, gb_rot)),
        (
            "skimage phase_cross_correlation x10 (same)",
            lambda: phase_cross_correlation(ga64, gbr64, upsample_factor=10),
        ),
    ]
    times = interleaved([f for _, f in cases], repeat)
    res = [f() for _, f in cases]
    g = res[0]
    errs = [
        (math.hypot(*(g.delta[:2] * cell - d_s[:2])), math.degrees(abs(g.delta[2] - d_s[2]))),
        (math.hypot(*(res[1].delta_s[:2] - d_s[:2])), math.degrees(abs(res[1].delta_s[2] - d_s[2]))),
        (math.hypot(*(res[2].delta_s[:2] - d_s[:2])), math.degrees(abs(res[2].delta_s[2] - d_s[2]))),
        # content shift s = -t; OpenCV returns (axis 1, axis 0), skimage returns -s = t
        (math.hypot(-res[3][0][1] * cell - d_s[0], -res[3][0][0] * cell - d_s[1]), float("nan")),
        (math.hypot(res[4][0][0] * cell - d_s[0], res[4][0][1] * cell - d_s[1]), float("nan")),
    ]
    for (name, _), t, (et, er) in zip(cases, times, errs, strict=True):
        print(f"{name + f' [{nb} bins]':60s} {1e3 * t:8.2f} {et:11.3f} {er:11.3f} {t / times[0]:8.2f}")


def circle_pair(d_s, *, seed: int = 0, n_beams: int = 200, n_bins: int = 200, bin_size: float = 0.05):
    """The filtered scans of :func:`auvnav.sonar.synthetic.circle_pair` (two consecutive full circles, Micron
    geometry, the head jumping by ``d_s`` between them), their configuration and the head's trajectory."""
    from auvnav.sonar.synthetic import circle_pair as render_pair

    pings, truth = render_pair(d_s, seed=seed, n_beams=n_beams, n_bins=n_bins, bin_size=bin_size)
    cfg = SonarConfig(max_gap_s=5.0)
    f, _ = filter_pings(pings, cfg)
    return build_scans(f, cfg), cfg, truth


def _icp_svd(a_xy, b_xy, init, *, max_iter: int = 40, max_dist: float = 0.5):
    """Textbook point-to-point ICP (nearest neighbour by scipy's cKDTree, closed-form SVD step: Arun et al. 1987)
    as a scipy-based peer; pose of b's frame in a's, ``a ~ R b + t``."""
    from scipy.spatial import cKDTree

    tree = cKDTree(a_xy)
    q = np.array(init, dtype=np.float64)
    for _ in range(max_iter):
        c, s = math.cos(q[2]), math.sin(q[2])
        R = np.array([[c, -s], [s, c]])
        moved = b_xy @ R.T + q[:2]
        d, i = tree.query(moved, distance_upper_bound=max_dist)
        ok = np.isfinite(d)
        if ok.sum() < 3:
            break
        pa, pb = a_xy[i[ok]], b_xy[ok]
        ma, mb = pa.mean(0), pb.mean(0)
        U, _, Vt = np.linalg.svd((pb - mb).T @ (pa - ma))
        D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
        q_new = np.array([*(ma - R @ mb), math.atan2(R[1, 0], R[0, 0])])
        done = np.all(np.abs(q_new - q) < [1e-5, 1e-5, 1e-6])
        q = q_new
        if done:
            break
    return q


def bench_points(repeat: int) -> None:
    """Point-based and correlation registration of a 200-bin full-circle pair, each against a peer."""
    import cv2

    from auvnav.sonar import make_matcher, prepare_pair, register_grids, scan_cartesian
    from auvnav.sonar.matching import PointMatcher
    from auvnav.sonar.scanmatch import CorrelationMatcher

    cv2.setNumThreads(1)
    d_s = np.array([0.5, -0.3, math.radians(8.0)])
    scans, cfg, truth = circle_pair(d_s)
    a, b = scans
    prior_err = np.array([0.05, -0.05, math.radians(1.0)])
    q0 = d_s + prior_err
    wide = cfg.model_copy(update={"rotation_range": "wide"})
    pair = prepare_pair(a, b, wide, points=True)  # no trajectory: the head still during each scan
    ca, cb = pair.cloud_a, pair.cloud_b
    pm, pm_wide = PointMatcher(cfg), PointMatcher(wide)
    cm, cm_wide = CorrelationMatcher(cfg), CorrelationMatcher(wide)
    cm_full = CorrelationMatcher(cfg.model_copy(update={"correlation_decimation": 1}))  # one full correlation
    pts3 = []
    try:
        import open3d as o3d

        for cl in (ca, cb):
            pc = o3d.geometry.PointCloud()
            pc.points = o3d.utility.Vector3dVector(np.column_stack([cl.xy, np.zeros(len(cl))]))
            pts3.append(pc)
        T0 = np.eye(4)
        T0[:2, :2] = [[math.cos(q0[2]), -math.sin(q0[2])], [math.sin(q0[2]), math.cos(q0[2])]]
        T0[:2, 3] = q0[:2]
        est = o3d.pipelines.registration.TransformationEstimationPointToPoint()
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=40)

        def o3d_icp():
            return o3d.pipelines.registration.registration_icp(pts3[1], pts3[0], 0.5, T0, est, crit)

    except ImportError:
        o3d_icp = None
    # the correlation pair at the same prior (a trajectory moved by the prior error)
    from scipy.spatial.transform import Rotation

    from auvnav.types import Trajectory

    tt = np.array([-1.0, 7.97, 7.99, 30.0])  # as circle_pair's
    poses = np.array([[0, 0, 0], [0, 0, 0], q0, q0])
    att = Rotation.from_euler("ZYX", np.column_stack([poses[:, 2], np.zeros(4), np.zeros(4)]))
    prior_traj = Trajectory(tt, np.column_stack([poses[:, :2], np.zeros(4)]), att=att, name="prior")
    # the correlation rows with a prior as sonar_relative_motions registers under an outside trajectory (the
    # returns in float32, prepare_pair's float32_returns)
    pair_p = prepare_pair(a, b, cfg, trajectory=prior_traj, points=True, float32_returns=True)
    cell = pair_p.cell
    ga = scan_cartesian(a, n=pair_p.n, cell=cell, blur_cells=1.0)
    gb = scan_cartesian(b, n=pair_p.n, cell=cell, blur_cells=1.0)
    M = cv2.getRotationMatrix2D(((pair_p.n - 1) / 2, (pair_p.n - 1) / 2), math.degrees(d_s[2]), 1.0)
    gb_rot = cv2.warpAffine(gb, M, (pair_p.n, pair_p.n), flags=cv2.INTER_LINEAR)
    grid_prior = (q0[0] / cell, q0[1] / cell, q0[2])
    auto = make_matcher(cfg.model_copy(update={"matcher": "auto"}))

    def fresh(fn, p):
        p.forget()  # a prepared pair keeps what the matchers derived (polar coordinates, masks): start without
        return fn(p)

    # a chain of consecutive pairs: one matcher, the pairs a -> b and b -> a in turn, so that each pair finds
    # the scan it shares with the one before formed already (ScanCache) and forms the other one
    chain = make_matcher(cfg)
    turn = [0]

    def chain_pair():
        turn[0] ^= 1
        x, y = (a, b) if turn[0] else (b, a)
        return chain.match_scans(x, y, trajectory=prior_traj, float32_returns=True)

    cases = [
        ("pIC on prepared points (prior +5 cm, +1 deg)", lambda: fresh(pm.match, pair_p), "points"),
        ("pIC, scan pair incl. point extraction", lambda: pm.match_scans(a, b, trajectory=prior_traj), "points"),
        ("pIC wide yaw, no prior (multi-start)", lambda: fresh(pm_wide.match, pair), "points"),
        ("textbook ICP, scipy cKDTree + SVD (same points)", lambda: _icp_svd(ca.xy, cb.xy, q0), "q"),
    ]
    if o3d_icp is not None:
        cases.append(("Open3D registration_icp point-to-point", o3d_icp, "o3d"))
    cases += [
        ("correlation on the prepared pair (prior)", lambda: fresh(cm.match, pair_p), "match"),
        ("  the same, full-resolution correlations (decimation 1)", lambda: fresh(cm_full.match, pair_p), "match"),
        (
            "correlation, scan pair incl. image formation",
            lambda: make_matcher(cfg).match_scans(a, b, trajectory=prior_traj, float32_returns=True),
            "match",
        ),
        ("correlation, consecutive pairs (shared scan formed once)", chain_pair, "chain"),
        ("correlation wide yaw, no prior", lambda: fresh(cm_wide.match, pair), "match"),
        ("register_grids (polar rotation + 1 translation)", lambda: register_grids(ga, gb, prior=grid_prior), "grid"),
        ("cv2.phaseCorrelate (translation; b de-rotated by truth)", lambda: cv2.phaseCorrelate(ga, gb_rot), "cv2"),
        (
            "auto (correlation first), scan pair, prior",
            lambda: auto.match_scans(a, b, trajectory=prior_traj, float32_returns=True),
            "match",
        ),
    ]
    cpu: list[float] = []
    times = interleaved([f for _, f, _ in cases], repeat, cpu)
    print(
        f"\nFull-circle pair, 200 beams x 200 bins (0.05 m, Micron geometry), planted motion (0.5, -0.3) m, 8 deg; "
        f"{len(ca)} and {len(cb)} per-beam returns; one core, best of {repeat} interleaved rounds"
    )
    print("x peer: point rows against the scipy cKDTree + SVD ICP, correlation rows against cv2.phaseCorrelate")
    print("cpu ms: best thread CPU time (waits for the core excluded); x peer cpu: its ratio")
    print(
        f"{'method':58s} {'time ms':>8s} {'trans err m':>11s} {'rot err deg':>11s} {'x peer':>7s} "
        f"{'cpu ms':>7s} {'x peer cpu':>10s}"
    )
    # peers: the scipy-based textbook ICP for the point rows (Open3D, when installed, is listed beside it), and
    # cv2.phaseCorrelate (translation only, on the de-rotated grid) for the correlation rows
    peer_pts, peer_pts_cpu = times[3], cpu[3]
    peer_corr, peer_corr_cpu = times[-2], cpu[-2]
    for k, ((name, fn, kind), t) in enumerate(zip(cases, times, strict=True)):
        r = chain.match_scans(a, b, trajectory=prior_traj, float32_returns=True) if kind == "chain" else fn()
        if kind in ("points", "match", "chain"):
            q = r.delta_s if r else np.full(3, np.nan)
        elif kind == "q":
            q = r
        elif kind == "o3d":
            T = r.transformation
            q = np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
        elif kind == "grid":
            q = np.array([r.delta[0] * cell, r.delta[1] * cell, r.delta[2]])
        else:
            q = np.array([-r[0][1] * cell, -r[0][0] * cell, d_s[2]])
        et = math.hypot(*(q[:2] - d_s[:2]))
        er = math.degrees(abs(wrap_angle(q[2] - d_s[2]))) if kind != "cv2" else float("nan")
        pts_row = k < (5 if o3d_icp is not None else 4)
        ratio = t / (peer_pts if pts_row else peer_corr)
        ratio_cpu = cpu[k] / (peer_pts_cpu if pts_row else peer_corr_cpu)
        print(f"{name:58s} {1e3 * t:8.2f} {et:11.3f} {er:11.3f} {ratio:7.2f} {1e3 * cpu[k]:7.2f} {ratio_cpu:10.2f}")


# the pose fit's window for a DVL + compass dead reckoning (a noisy compass in every sample, which the three-scan
# cubic averages: docs/benchmarks.md, 17z); the default (the scan itself) is for the pipeline's aided-INS prior
DR_FIT = {"pose_fit_window": 3.0}


def sim_pool(duration: float, seed: int, speed: float):
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config(
        {"camera": {"enabled": False}, "trajectory": {"speed_m_s": speed, "turn_speed_m_s": min(speed, 0.4)}},
        duration_s=duration,
    )
    res = simulate(cfg, seed=seed)
    b = res.bundle
    dr = None
    try:  # a realistic prior: DVL + compass dead reckoning of the same simulated mission
        from auvnav.fusion import dead_reckoning

        dr = dead_reckoning(b)
    except Exception as exc:  # the benchmark reports and goes on
        print(f"(dead reckoning unavailable: {exc})")
    if b.sonar is None:  # older simulator: call its sonar directly
        from auvnav.sim.sonar import simulate_sonar

        pings, spec = simulate_sonar(res.truth, res.world, cfg.sonar, np.random.default_rng(seed))
        return pings, spec, b.truth, dr, b.altimeter, b.meta.altimeter
    return b.sonar, b.meta.sonar, b.truth, dr, b.altimeter, b.meta.altimeter


def errors(rm, truth, spec):
    out = []
    for k in range(len(rm)):
        pp = planar_poses(truth, np.array([rm.t0[k], rm.t1[k]]))
        d = se2_between(pp[0], pp[1])
        e = rm.delta[k] - d
        e[2] = wrap_angle(e[2])
        out.append(
            (
                math.hypot(e[0], e[1]),
                math.hypot(d[0], d[1]),
                math.degrees(abs(e[2])),
                float(e @ np.linalg.solve(rm.cov[k], e)),
            )
        )
    return np.array(out).reshape(-1, 4)


def bench_sim(duration: float, seed: int, speed: float) -> None:
    t0 = time.perf_counter()
    pings, spec, truth, dr, alt, alt_spec = sim_pool(duration, seed, speed)
    print(
        f"\nSimulated pool (auvnav.sim, seed {seed}, {duration:g} s at {speed} m/s, {len(pings)} pings, "
        f"135 deg sector at {spec.step_deg} deg, {spec.max_range_m:g} m): simulated in {time.perf_counter() - t0:.1f} s"
    )
    print("scale = least-squares slope of the measured on the true displacements over the run (1 = unbiased)")
    print(
        f"{'motion compensation':40s} {'pairs':>7s} {'med trans err m':>15s} {'target m':>9s} "
        f"{'med rot err deg':>15s} {'p90 trans m':>11s} {'NEES mean':>9s} {'scale':>7s} {'time s':>7s}"
    )
    before = SonarConfig(footprint="off", rotation_method="search", pose_fit_degree=None)
    cases = [
        ("none (paper)", SonarConfig(motion_compensation=False), None, None),
        ("sonar's own constant twist", SonarConfig(), None, None),
        ("truth trajectory (perfect INS)", SonarConfig(), truth, None),
        ("truth, whole images (before the fix)", before, truth, None),
    ]
    if alt is not None:
        cases.append(("truth + altimeter slant-range fix", SonarConfig(), truth, alt))
    if dr is not None:
        cases.append(("DVL+compass dead reckoning", SonarConfig(**DR_FIT), dr, None))
        cases.append(("dead reckoning, points (pIC)", SonarConfig(matcher="points", **DR_FIT), dr, None))
        cases.append(("dead reckoning, auto", SonarConfig(matcher="auto", **DR_FIT), dr, None))
        cases.append(("dead reckoning, +-10 deg window", SonarConfig(rotation_range="window", **DR_FIT), dr, None))
        cases.append(("dead reckoning, before the fix", before, dr, None))
        if alt is not None:
            cases.append(("dead reckoning + altimeter", SonarConfig(**DR_FIT), dr, alt))
            cases.append(("dead reckoning + altimeter, points (pIC)", SonarConfig(matcher="points", **DR_FIT), dr, alt))
    for name, cfg, traj, altitude in cases:
        t0 = time.perf_counter()
        rm, rep = sonar_relative_motions(
            pings, spec, cfg, trajectory=traj, altitude=altitude, altimeter=alt_spec if altitude is not None else None
        )
        dt = time.perf_counter() - t0
        e = errors(rm, truth, spec)
        if not len(e):
            print(f"{name:40s} {rep.n_accepted:3d}/{rep.n_pairs:<3d} (no accepted pair)")
            continue
        target = 0.05 + 0.02 * float(np.median(e[:, 1]))
        print(
            f"{name:40s} {rep.n_accepted:3d}/{rep.n_pairs:<3d} {np.median(e[:, 0]):15.3f} {target:9.3f} "
            f"{np.median(e[:, 2]):15.3f} {np.percentile(e[:, 0], 90):11.3f} {np.mean(e[:, 3]):9.2f} "
            f"{scale_of(rm, truth):7.4f} {dt:7.1f}"
        )


def scale_of(rm, truth) -> float:
    """Least-squares scale of the measured translations on the true ones."""
    d = np.array([se2_between(*planar_poses(truth, np.array([a, b]))) for a, b in zip(rm.t0, rm.t1, strict=True)])
    return float(np.sum(rm.delta[:, :2] * d[:, :2]) / np.sum(d[:, :2] ** 2))


# 95 % chi-square bounds by degrees of freedom
CHI2_95 = {2: 5.991, 3: 7.815}


# the heads' horizontal -3 dB beam widths, deg, for ``--beam-width datasheet`` (the logs carry no spec): the Tritech
# Micron's spec sheet (700 kHz: 3 deg horizontal, 35 deg vertical) and the Ping360's (Blue Robotics: 2 deg, as
# auvnav.io.ping360.ping360_spec)
DATASHEET_BEAM_H_DEG = {"micron": 3.0, "ping360": 2.0}


def bench_real(max_scans: int, first_scan: int = 0, beam_width: str = "step") -> None:
    """The real-scan table; ``beam_width="datasheet"``: the points take each head's datasheet beam width
    (``point_beam_width_deg``, :data:`DATASHEET_BEAM_H_DEG`) instead of the bearing step (the default: no spec)."""
    from auvnav.io.micron import read_micron_bag
    from auvnav.io.ping360 import read_ping360

    print(
        f"\nReal scans ({max_scans} scans of each log from scan {first_scan}): consecutive-pair motion and cycle "
        "closure k->k+1->k+2 vs k->k+2 (chi-square on the observed dof: 3, 95 % bound 7.81; or 2 on the translation, "
        "bound 5.99, when a match of the cycle holds its rotation at the prior's; a rejected k->k+2 counts as a "
        "cycle that does not close)"
    )
    print("2-dof = pairs whose rotation was ambiguous (held at the prior's, declared unobserved); NEES0 = median")
    print("NEES of the accepted pairs against zero motion, on their observed dof (a static head: near the dof)")
    print(
        f"{'log':34s} {'scans':>5s} {'pairs ok':>8s} {'2-dof':>5s} {'med |t| m':>9s} {'med |dyaw| deg':>14s} "
        f"{'NEES0':>6s} {'cycles 3+2':>10s} {'med chi2':>8s} {'in 95 %':>7s}"
    )
    logs = []
    mb = DATA / "micron_bags"
    if mb.exists():
        for f in sorted(mb.glob("*.bag")):
            logs.append((f.name, lambda f=f: (read_micron_bag(f)[0], None), "micron"))
    pd = DATA / "ping360"
    if pd.exists():
        for name in ("20210829-002738420-11.bin", "20200926-110158491.bin"):
            if (pd / name).exists():

                def load(f=pd / name):
                    p, r = read_ping360(f)
                    return p, r.settings.settings_id()

                logs.append((name, load, "ping360"))
    # BENCH_SONAR_CFG='{"max_rotation_deg": 30}' tries other settings on every log
    base = SonarConfig(**json.loads(os.environ.get("BENCH_SONAR_CFG", "{}")))
    variants = [
        ("", base),
        (", +-10 deg window", base.model_copy(update={"rotation_range": "window"})),
        (", points", base.model_copy(update={"matcher": "points"})),
        (", auto", base.model_copy(update={"matcher": "auto"})),
    ]
    for name, load, head in logs:
        pings, sid = load()
        for tag, cfg in variants:
            if beam_width == "datasheet" and base.point_beam_width_deg is None:
                cfg = cfg.model_copy(update={"point_beam_width_deg": DATASHEET_BEAM_H_DEG[head]})
            from auvnav.sonar import make_matcher

            matcher = make_matcher(cfg)
            f, _ = filter_pings(pings, cfg)
            scans = build_scans(f, cfg, settings_id=sid)[first_scan : first_scan + max_scans]
            m = [matcher.match_scans(a, b) for a, b in zip(scans[:-1], scans[1:], strict=True)]
            chi = []
            for k in range(len(scans) - 2):
                if m[k] and m[k + 1]:
                    m02 = matcher.match_scans(scans[k], scans[k + 2])
                    # a cycle whose k -> k+2 registration is rejected does not close
                    chi.append(cycle_chi2(m[k], m[k + 1], m02)[1:] if m02 else (math.inf, 3))
            _closure_row(name if not tag else f"  same{tag}", len(scans), m, chi)
            if not tag:
                m_corr = m
            elif cfg.matcher == "points":
                _agreement_row(f"  same{tag}, against the correlation", m, m_corr)
            if not tag:
                # the same consecutive pairs; each k -> k+2 registered about the chain m01 o m12 (its composed
                # covariance as the prior's spread, no gate, no motion compensation): the cycle check a consumer
                # of the odometry would run
                chi_c = []
                for k in range(len(scans) - 2):
                    if m[k] and m[k + 1]:
                        m02 = _chain_match(cfg, scans[k], scans[k + 2], m[k], m[k + 1])
                        chi_c.append(cycle_chi2(m[k], m[k + 1], m02)[1:] if m02 else (math.inf, 3))
                _closure_row("  same, k->k+2 about the chain", len(scans), m, chi_c)
            if scans:
                _self_compensated_row(f"  same{tag}, self-compensated", pings, sid, scans, cfg)


def _agreement_row(label, m, m_ref) -> None:
    """Where a pair is accepted by both ``m`` and the reference ``m_ref`` (the correlation, which closes 7 of 8
    cycles on the second Micron bag): how many, and the median and largest difference of their translations and
    the median difference of their rotations. A pair count alone does not say whether the pairs are right."""
    both = [(x, y) for x, y in zip(m, m_ref, strict=True) if x and y]
    if not both:
        print(f"{label:34s} no pair accepted by both")
        return
    dt = np.array([math.hypot(*(x.delta_s[:2] - y.delta_s[:2])) for x, y in both])
    dr = np.degrees(np.abs([wrap_angle(x.delta_s[2] - y.delta_s[2]) for x, y in both]))
    print(
        f"{label:34s} {len(both)} pairs accepted by both: |dt| median {np.median(dt):.3f} m, max {dt.max():.2f} m; "
        f"|dyaw| median {np.median(dr):.2f} deg"
    )


def _chain_match(cfg, a, c, m01, m12):
    """Register scan ``c`` onto ``a`` about the composed motion ``m01 o m12``: a trajectory through it for the
    prior (no motion compensation, no gates), the prior's spread from the composed covariance."""
    from scipy.spatial.transform import Rotation

    from auvnav.sonar import make_matcher
    from auvnav.types import Trajectory

    comp = se2_compose(m01.delta_s, m12.delta_s)
    th, d = m01.delta_s[2], m12.delta_s
    cs, sn = math.cos(th), math.sin(th)
    J1 = np.array([[1, 0, -sn * d[0] - cs * d[1]], [0, 1, cs * d[0] - sn * d[1]], [0, 0, 1]])
    J2 = np.array([[cs, -sn, 0], [sn, cs, 0], [0, 0, 1]])
    S = J1 @ m01.cov_s @ J1.T + J2 @ m12.cov_s @ J2.T
    sig_m = math.sqrt(float(np.linalg.eigvalsh(S[:2, :2])[-1]))
    sig_deg = math.degrees(math.sqrt(S[2, 2]))
    tt = np.array([a.t_start - 1.0, a.t_mid, c.t_mid, c.t_end + 1.0])
    P = np.array([[0, 0, 0], [0, 0, 0], comp, comp], dtype=np.float64)
    att = Rotation.from_euler("ZYX", np.column_stack([P[:, 2], np.zeros(4), np.zeros(4)]))
    traj = Trajectory(tt, np.column_stack([P[:, :2], np.zeros(4)]), att=att, name="chain")
    upd = {
        "motion_compensation": False,
        "prior_gate_m": None,
        "prior_gate_deg": None,
        "prior_sigma_m": max(sig_m, 0.05),
        "prior_sigma_deg": max(sig_deg, 0.5),
        "max_shift_m": max(cfg.max_shift_m, 3.0 * sig_m),
    }
    return make_matcher(cfg.model_copy(update=upd)).match_scans(a, c, trajectory=traj)


def _self_compensated_row(label, pings, sid, scans, cfg) -> None:
    """The same scans through sonar_relative_motions without a trajectory (the sonar's own constant-twist
    compensation); each cycle's k -> k+2 registration goes through the odometry's own self-compensated
    registration (``odometry._register_self_compensated``) seeded with the mean twist of its two pairs: about it,
    else about its own uncompensated registration, else that registration (what a pair of the odometry gets)."""
    from auvnav.sonar.odometry import _register_self_compensated, _self_compensation_matchers, twist_of_motion

    start, stop = scans[0].start, scans[-1].stop
    sub = pings.select(slice(start, stop))
    _, rep = sonar_relative_motions(sub, None, cfg, settings_id=None if sid is None else sid[start:stop])
    m = rep.matches
    sc = rep.scans
    full, sector = _self_compensation_matchers(cfg)
    chi = []
    for k in range(len(m) - 1):
        if m[k] and m[k + 1]:
            rate = 0.5 * (
                twist_of_motion(m[k].delta_s, m[k].t1 - m[k].t0)
                + twist_of_motion(m[k + 1].delta_s, m[k + 1].t1 - m[k + 1].t0)
            )
            a, c = sc[k], sc[k + 2]
            sm = full if (a.kind == "full" and c.kind == "full") else sector
            m02 = _register_self_compensated(a, c, sm, None, None, rate, cfg.self_compensation_iterations)
            chi.append(cycle_chi2(m[k], m[k + 1], m02)[1:] if m02 else (math.inf, 3))
    _closure_row(label, len(sc), m, chi)


def _closure_row(label, n_scans, m, chi) -> None:
    """One table row: scans, accepted pairs (of which 2-dof), median |translation| and |rotation| (observed
    rotations only), median NEES against zero motion, cycles (3-dof + 2-dof) and their chi-square."""
    ok = [x for x in m if x]
    obs = [x for x in ok if getattr(x, "rotation_observed", True)]
    tr = np.hypot(*np.array([x.delta_s[:2] for x in ok]).T) if ok else np.array([np.nan])
    rot = np.degrees(np.abs([x.delta_s[2] for x in obs])) if obs else np.array([np.nan])
    nees0 = []
    for x in ok:
        k = slice(0, 3 if getattr(x, "rotation_observed", True) else 2)
        nees0.append(float(x.delta_s[k] @ np.linalg.solve(x.cov_s[k, k], x.delta_s[k])))
    n3 = sum(1 for _, d in chi if d == 3)
    inside = [c < CHI2_95[d] for c, d in chi]
    med_chi = np.median([c for c, _ in chi]) if chi else float("nan")
    print(
        f"{label:34s} {n_scans:5d} {len(ok):4d}/{len(m):<3d} {len(ok) - len(obs):5d} {np.median(tr):9.3f} "
        f"{np.median(rot):14.2f} {np.median(nees0) if nees0 else float('nan'):6.2f} "
        f"{f'{n3}+{len(chi) - n3}':>10s} {med_chi:8.2f} {np.mean(inside) if chi else float('nan'):7.2f}"
    )


def bench_import(repeat: int) -> None:
    from auvnav.io.ping360 import read_ping360

    f = DATA / "ping360" / "dakhel_inside-base.bin"
    if not f.exists():
        print("\n(Ping360 data absent: import benchmark skipped)")
        return
    t = best_of(lambda: read_ping360(f), repeat)
    _, rep = read_ping360(f)
    print(
        f"\nPing360 import: {f.name} ({f.stat().st_size / 1e6:.1f} MB, {rep.n_records} records, {rep.n_pings} pings): "
        f"{t:.3f} s (best of {repeat}; target < 1 s)"
    )


def _loop_truth(rm, truth) -> np.ndarray:
    """True body motions ``(dx, dy, dyaw)`` between the rows' times, (K, 3)."""
    out = np.zeros((len(rm), 3))
    for k in range(len(rm)):
        pp = planar_poses(truth, np.array([rm.t0[k], rm.t1[k]]))
        out[k] = se2_between(pp[0], pp[1])
    return out


def _fused_errors(e: np.ndarray, cov: np.ndarray, ep: np.ndarray) -> np.ndarray:
    """Errors of the information-weighted mean of each loop row (error ``e``, covariance ``cov``) and the prior's
    relative pose (error ``ep``, covariance the sample covariance of ``ep``), (K, 3)."""
    p_inv = np.linalg.inv(np.cov(ep.T) + np.diag([1e-8, 1e-8, 1e-10]))
    out = np.zeros_like(e)
    for k in range(len(e)):
        c_inv = np.linalg.inv(cov[k])
        out[k] = np.linalg.solve(p_inv + c_inv, p_inv @ ep[k] + c_inv @ e[k])
    return out


def _planted_rows(scans, prior, b, max_distance: float, every: int = 6) -> None:
    """How far a loop match follows an error planted in the prior's relative pose (the prior's pose of the later
    scan moved rigidly by 0.2 m or 1 deg): median change of the estimate over every ``every``-th loop pair."""
    from auvnav.sonar.loops import _recentred, loop_candidates, sonar_loop_closures
    from auvnav.sonar.register import ScanMatch, _prior_s

    cfg0 = SonarConfig(loop_closure=True, loop_max_distance_m=max_distance)
    cands = loop_candidates(scans, prior, cfg0)
    pairs = [(c[0], k) for k, c in enumerate(cands) if c][::every]
    spec = b.meta.sonar
    kw = {"altitude": b.altimeter, "altimeter": b.meta.altimeter}
    plants = {"0.2 m forward": (0.2, 0, 0), "0.2 m lateral": (0, 0.2, 0), "+1 deg": (0, 0, 1), "-1 deg": (0, 0, -1)}
    print(f"\nPlanted prior error: change of the loop estimate, median over {len(pairs)} loop pairs (body-motion rows)")
    print(f"{'method':<7} " + " ".join(f"{k:>22}" for k in plants))
    for method in ("search", "polar"):
        cfg = cfg0.model_copy(update={"loop_rotation_method": method})
        base, moved = [], {k: [] for k in plants}
        for j, k in pairs:
            a, bb = scans[j], scans[k]
            ps = _prior_s(a, bb, spec, prior)
            m0, _ = sonar_loop_closures([a, bb], prior, spec, cfg.model_copy(update={"loop_min_gap_s": 1.0}), **kw)
            if not len(m0):
                continue
            row = {}
            for name, (dx, dy, dz) in plants.items():
                fake = ScanMatch(
                    True,
                    "",
                    a.index,
                    bb.index,
                    a.t_mid,
                    bb.t_mid,
                    ps + [dx, dy, math.radians(dz)],
                    np.eye(3),
                    1.0,
                    1.0,
                    0.0,
                    "x",
                )
                tr2 = _recentred(prior, a, bb, fake, spec)
                m1, _ = sonar_loop_closures([a, bb], tr2, spec, cfg.model_copy(update={"loop_min_gap_s": 1.0}), **kw)
                row[name] = m1.delta[0] - m0.delta[0] if len(m1) else None
            if all(v is not None for v in row.values()):
                base.append(m0.delta[0])
                for name in plants:
                    moved[name].append(row[name])
        cells = []
        for name in plants:
            d = np.array(moved[name]).reshape(-1, 3)
            cells.append(
                f"{np.median(np.hypot(d[:, 0], d[:, 1])):>9.3f} m {np.degrees(np.median(abs(d[:, 2]))):>6.2f} deg"
            )
        print(f"{method:<7} " + " ".join(f"{c:>22}" for c in cells) + f"   ({len(base)} pairs)")


def bench_loops(
    seeds: list[int],
    sectors: list[float],
    duration: float,
    max_distance: float,
    *,
    planted: bool = True,
    fusion: bool = False,
) -> None:
    """Sonar loop closure on the simulated pool, against the prior it is searched with (the aided-INS pass of the
    pipeline: DVL, depth, compass heading and attitude, compass deviation and gyro scale estimated): the loop
    rows' error, the prior's own relative-pose error on the same pairs, and the NEES of the rows."""
    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.sim import make_sim_config, simulate
    from auvnav.sonar.loops import sonar_loop_closures

    print(
        f"\nSonar loop closure, simulated pool ({duration:g} s, camera off), prior = aided-INS pass; loops within "
        f"{max_distance:g} m and 10 deg of an earlier scan >= 30 s before; errors against the truth, median "
        "(p90); NEES on 3 dof (chi-square(3): mean 3, median 2.37); fused = each loop row combined with the "
        "prior's relative pose weighted by the rows' covariance and the prior errors' sample covariance (an "
        "oracle for the prior's uncertainty: what a filter could gain, not a filter run)"
    )
    hdr = (
        f"{'sector':>6} {'seed':>4} {'method':<7} {'loops':>7} {'loop err m':>12} {'deg':>6} {'prior err m':>12} "
        f"{'deg':>6} {'NEES mean':>9} {'med':>6} {'fused m':>8} {'deg':>6} {'time s':>6}"
    )
    print(hdr)
    fused_rows = []
    for sector in sectors:
        for seed in seeds:
            sim = make_sim_config({"camera": {"enabled": False}, "sonar": {"sector_deg": sector}}, duration_s=duration)
            b = simulate(sim, seed=seed).bundle
            fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
            prior = run_filter(b, fcfg, sensors={"dvl", "depth", "heading", "attitude"}, name="prior").trajectory
            kw = {"altitude": b.altimeter, "altimeter": b.meta.altimeter}
            odo, rep = sonar_relative_motions(b.sonar, b.meta.sonar, SonarConfig(), trajectory=prior, **kw)
            if planted and sector == sectors[0] and seed == seeds[0]:
                _planted_rows(rep.scans, prior, b, max_distance)
            for method in ("search", "polar"):
                cfg = SonarConfig(loop_closure=True, loop_max_distance_m=max_distance, loop_rotation_method=method)
                t0 = time.perf_counter()
                rm, lrep = sonar_loop_closures(rep.scans, prior, b.meta.sonar, cfg, **kw)
                dt = time.perf_counter() - t0
                if fusion:
                    fused_rows.append((sector, seed, method, _fusion_check(b, fcfg, odo, rm)))
                if not len(rm):
                    print(f"{sector:>6g} {seed:>4d} {method:<7} {lrep.n_accepted:>3d}/{lrep.n_tried:<3d}")
                    continue
                true = _loop_truth(rm, b.truth)
                pp0, pp1 = planar_poses(prior, rm.t0), planar_poses(prior, rm.t1)
                e = rm.delta - true
                ep = np.array([se2_between(x, y) for x, y in zip(pp0, pp1, strict=True)]) - true
                e[:, 2], ep[:, 2] = wrap_angle(e[:, 2]), wrap_angle(ep[:, 2])
                nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(rm.cov), e)
                et, ept = np.hypot(e[:, 0], e[:, 1]), np.hypot(ep[:, 0], ep[:, 1])
                yaw, yaw_p = np.degrees(np.median(abs(e[:, 2]))), np.degrees(np.median(abs(ep[:, 2])))
                ef = _fused_errors(e, rm.cov, ep)
                eft, yaw_f = np.median(np.hypot(ef[:, 0], ef[:, 1])), np.degrees(np.median(abs(ef[:, 2])))
                print(
                    f"{sector:>6g} {seed:>4d} {method:<7} {lrep.n_accepted:>3d}/{lrep.n_tried:<3d} "
                    f"{np.median(et):>5.3f} ({np.percentile(et, 90):.2f}) {yaw:>6.2f} "
                    f"{np.median(ept):>5.3f} ({np.percentile(ept, 90):.2f}) {yaw_p:>6.2f} "
                    f"{nees.mean():>9.2f} {np.median(nees):>6.2f} {eft:>8.3f} {yaw_f:>6.2f} {dt:>6.1f}"
                )

    if fusion:
        print(
            "\nFusion filter (run_filter, compass deviation and gyro scale estimated), base = DVL + depth + heading "
            "+ attitude; final horizontal drift, % of the distance, and ATE (RMS horizontal error), m; loop rows' NIS"
        )
        print(
            f"{'sector':>6} {'seed':>4} {'method':<7} {'base %':>7} {'+sonar':>7} {'+s+loops':>8} {'+loops':>7} "
            f"{'ATE base':>8} {'+sonar':>7} {'+s+loops':>8} {'+loops':>7} {'NIS mean':>8} {'med':>5} {'acc/rej':>8}"
        )
        for sector, seed, method, (fe, ate, nis, acc, rej) in fused_rows:
            print(
                f"{sector:>6g} {seed:>4d} {method:<7} {fe[0]:>7.4f} {fe[1]:>7.4f} {fe[2]:>8.4f} {fe[3]:>7.4f} "
                f"{ate[0]:>8.3f} {ate[1]:>7.3f} {ate[2]:>8.3f} {ate[3]:>7.3f} {np.mean(nis):>8.2f} "
                f"{np.median(nis):>5.2f} {acc:>4d}/{rej:<3d}"
            )


def _fusion_check(b, fcfg, odo, loops):
    """Final drift (% of distance) and ATE (m) of the filter with base sensors, + sonar odometry, + odometry and
    loops, + loops only; the loop rows' NIS, accepted and rejected counts."""
    from auvnav.fusion import run_filter
    from auvnav.geometry import interp_vectors

    tr = b.truth
    base = {"dvl", "depth", "heading", "attitude"}
    runs = [
        run_filter(b, fcfg, sensors=base),
        run_filter(b, fcfg, sensors=base | {"sonar"}, relative=[odo]),
        run_filter(b, fcfg, sensors=base | {"sonar", "sonar_loop"}, relative=[odo, loops]),
        run_filter(b, fcfg, sensors=base | {"sonar_loop"}, relative=[loops]),
    ]
    fe, ate = [], []
    for r in runs:
        t = r.trajectory
        p = interp_vectors(tr.t, tr.pos_n, t.t)
        fe.append(100.0 * float(np.linalg.norm(t.pos_n[-1, :2] - p[-1, :2])) / tr.distance)
        ate.append(float(np.sqrt(np.mean(np.sum((t.pos_n[:, :2] - p[:, :2]) ** 2, axis=1)))))
    r2 = runs[2]
    nis = np.asarray(r2.nis.get("sonar_loop", [np.nan]))
    return fe, ate, nis, int(r2.accepted.get("sonar_loop", 0)), int(r2.rejected.get("sonar_loop", 0))


def bench_prior_odometry(seeds: list[int], duration: float, windows: list[float], *, fusion: bool = False) -> None:
    """The pipeline's sonar odometry on the simulated pool, compensated as the pipeline compensates it: with the prior
    aided-INS pass (``run_filter`` on the run's aiding sensors, the default ``[fusion]``, as
    ``pipeline.frontends`` runs it), for each ``[sonar] pose_fit_window`` in ``windows``. Each row's error against
    the truth (``se2_between`` of the true poses at the scans' mid-times), on all rows and on the turning ones (the
    true rotation over the pair above 2 deg); the rows' NEES on their covariance; the pairs the odometry rejected;
    with ``fusion`` the rows the filter's gate rejected and the filter's ATE."""
    from auvnav.config import AuvnavConfig
    from auvnav.fusion import run_filter
    from auvnav.geometry import interp_vectors
    from auvnav.pipeline.frontends import fusion_sensors
    from auvnav.pipeline.stages import select
    from auvnav.sim import make_sim_config, simulate

    print(
        f"\nSonar odometry, simulated pool ({duration:g} s, camera off), compensated with the prior aided-INS pass "
        "(the pipeline's); errors against the truth, median; turning = rows whose true rotation exceeds 2 deg; NEES "
        "mean on 3 dof; rejected = pairs the odometry did not register or gated"
        + ("; filter = the rows' NIS gate's rejections and the filter's ATE, m" if fusion else "")
    )
    hdr = (
        f"{'seed':>4} {'window':>6} {'rows':>7} {'med t m':>8} {'deg':>6} {'turn t m':>8} {'deg':>6} {'n turn':>6} "
        f"{'NEES':>6} {'turn':>6} {'rejected':>8}"
    )
    print(hdr + (f" {'filter rej':>10} {'ATE m':>6}" if fusion else ""))
    acfg = AuvnavConfig()
    for seed in seeds:
        sim = make_sim_config({"camera": {"enabled": False}}, duration_s=duration)
        whole = simulate(sim, seed=seed).bundle
        sel = select(whole, acfg, None, None)
        b = sel.bundle
        prior = run_filter(b, acfg.fusion, sensors=fusion_sensors(sel.used, relative=False), name="prior").trajectory
        kw = {"altitude": b.altimeter, "altimeter": b.meta.altimeter}
        for w in windows:
            cfg = acfg.sonar.model_copy(update={"pose_fit_window": w})
            rm, rep = sonar_relative_motions(b.sonar, b.meta.sonar, cfg, trajectory=prior, **kw)
            e = errors(rm, b.truth, b.meta.sonar)
            true_rot = np.array(
                [
                    abs(se2_between(*planar_poses(b.truth, np.array([t0, t1]))))[2]
                    for t0, t1 in zip(rm.t0, rm.t1, strict=True)
                ]
            )
            turn = np.degrees(true_rot) > 2.0
            line = (
                f"{seed:>4d} {w:>6g} {rep.n_accepted:>3d}/{rep.n_pairs:<3d} {np.median(e[:, 0]):>8.4f} "
                f"{np.median(e[:, 2]):>6.3f} {np.median(e[turn, 0]) if turn.any() else np.nan:>8.4f} "
                f"{np.median(e[turn, 2]) if turn.any() else np.nan:>6.3f} {int(turn.sum()):>6d} "
                f"{np.mean(e[:, 3]):>6.2f} {np.mean(e[turn, 3]) if turn.any() else np.nan:>6.2f} "
                f"{rep.n_pairs - rep.n_accepted:>8d}"
            )
            if fusion:
                r = run_filter(
                    b, acfg.fusion, sensors=fusion_sensors(sel.used, relative=False) | {"sonar"}, relative=[rm]
                )
                t, tr = r.trajectory, b.truth
                p = interp_vectors(tr.t, tr.pos_n, t.t)
                ate = float(np.sqrt(np.mean(np.sum((t.pos_n[:, :2] - p[:, :2]) ** 2, axis=1))))
                line += f" {int(r.rejected.get('sonar', 0)):>4d}/{len(rm):<5d} {ate:>6.3f}"
            print(line, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=7, help="timing repeats (best of)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=120.0, help="simulated mission length, s")
    ap.add_argument("--speed", type=float, default=0.4, help="simulated cruise speed, m/s")
    ap.add_argument("--scans", type=int, default=12, help="real scans per log for the cycle check")
    ap.add_argument("--first-scan", type=int, default=0, help="real scans: start at this scan of each log")
    ap.add_argument(
        "--beam-width",
        choices=("step", "datasheet"),
        default="step",
        help="real scans: the points' beam width, the bearing step (no spec) or each head's datasheet width",
    )
    ap.add_argument("--quick", action="store_true", help="short simulation, fewer scans")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: timing,points,sim,real,import")
    ap.add_argument("--loops", action="store_true", help="only the loop-closure table (600 s missions, slow)")
    ap.add_argument("--loop-seeds", default="0,1,2", help="comma list of seeds for --loops")
    ap.add_argument("--loop-sectors", default="135,360", help="comma list of sonar sectors (deg) for --loops")
    ap.add_argument("--loop-duration", type=float, default=600.0, help="mission length for --loops, s")
    ap.add_argument("--loop-distance", type=float, default=6.0, help="loop_max_distance_m for --loops")
    ap.add_argument("--no-planted", action="store_true", help="--loops without the planted-prior-error table")
    ap.add_argument("--loop-fusion", action="store_true", help="--loops: also run the fusion filter with the rows")
    ap.add_argument(
        "--prior-odometry",
        action="store_true",
        help="only the odometry compensated with the prior aided-INS pass, by pose_fit_window",
    )
    ap.add_argument("--prior-seeds", default="0,1,2,3", help="comma list of seeds for --prior-odometry")
    ap.add_argument("--prior-windows", default="3,1", help="comma list of pose_fit_window for --prior-odometry")
    ap.add_argument("--prior-duration", type=float, default=300.0, help="mission length for --prior-odometry, s")
    ap.add_argument("--prior-fusion", action="store_true", help="--prior-odometry: also run the filter with the rows")
    args = ap.parse_args()
    if args.prior_odometry:
        print(f"load average at start: {os.getloadavg()[0]:.1f}")
        bench_prior_odometry(
            [int(v) for v in args.prior_seeds.split(",")],
            args.prior_duration,
            [float(v) for v in args.prior_windows.split(",")],
            fusion=args.prior_fusion,
        )
        return
    if args.loops:
        print(f"load average at start: {os.getloadavg()[0]:.1f}")
        seeds = [int(v) for v in args.loop_seeds.split(",")]
        sectors = [float(v) for v in args.loop_sectors.split(",")]
        bench_loops(
            seeds, sectors, args.loop_duration, args.loop_distance, planted=not args.no_planted, fusion=args.loop_fusion
        )
        return
    if args.quick:
        args.duration, args.scans, args.repeat = 60.0, 6, 3
    skip = set(filter(None, args.skip.split(",")))
    rng = np.random.default_rng(args.seed)
    print(f"load average at start: {os.getloadavg()[0]:.1f} (the machine is shared; compare the ratios)")
    if "timing" not in skip:
        bench_translation(args.repeat, rng)
        bench_polar(args.repeat, rng)
    if "points" not in skip:
        bench_points(args.repeat)
    if "import" not in skip:
        bench_import(args.repeat)
    if "sim" not in skip:
        bench_sim(args.duration, args.seed, args.speed)
    if "real" not in skip:
        bench_real(args.scans, args.first_scan, args.beam_width)


if __name__ == "__main__":
    main()
