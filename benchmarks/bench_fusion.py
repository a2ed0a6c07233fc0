"""Benchmark: IMU samples per second through the fusion filter (DVL + depth + heading updates), against pyins'
``run_feedback_filter`` timed in the same run on the same data, plus the accuracy of both over the common window;
and (``--accuracy``) the final-drift table of the simulated pool missions (paper Section IV) over several seeds,
followed by their Monte-Carlo consistency (``--consistency`` alone: only that part).

    python benchmarks/bench_fusion.py [--duration 3600] [--rate 200] [--pyins-seconds 60] [--seed 0]
    python benchmarks/bench_fusion.py --accuracy [--duration 600] [--seeds 0-9] [--camera-fps 2]
    python benchmarks/bench_fusion.py --consistency [--duration 600] [--seeds 0-9] [--scheduler tcp://HOST:8786]
    python benchmarks/bench_fusion.py --marina [--data ../shared/data/stpere_marina]
    python benchmarks/bench_fusion.py --reduce-yaw 7 [--duration 600] [--draws 10]
    python benchmarks/bench_fusion.py --rts-loop-leak 8 [--duration 600]
    python benchmarks/bench_fusion.py --rts-pool 0-9 [--duration 600]

``--reduce-yaw SEED`` reduces one seed's smoothed yaw NEES (IMU + DVL + depth + compass + AHRS, no sonar or
camera, the matched model, started as ``bench_graph --pool`` starts): each stream swapped for the noiseless
simulator's (the same draws otherwise; mission.toml still declares the noisy sensors), the compass's white noise
and deviation apart, the gyro scale state off in both backends, and the compass noise redrawn ``--draws`` times
(the ESKF + RTS and the graph on each). ``--rts-loop-leak SEED`` runs the front ends once (all sensors, as
``bench_graph --pool``) and prints the horizontal position one-sigma of the causal filter, the RTS and the graph
against the start's: relative motions cannot make the absolute position better known than the start.
``--rts-pool SEEDS`` runs the same front ends per seed and compares the clone-aware RTS with the RTS as it was
(the smoother given no clone history: the base-state recursion, the clones marginalised) and with the graph on the
same rows: horizontal ATE (started as ``bench_graph --pool``), NEES from the perturbed start, the filter+RTS CPU.

The data come from the auvnav simulator (pool scenario, tactical IMU, sonar and camera off). pyins works on a
WGS-84 Earth, so its run gets the data placed at 42 N and measurement times snapped to IMU samples (it only
uses a measurement at an IMU time); its depth and heading updates are the small ``Measurement`` classes below
(pyins 1.0 has body/NED velocity and position only). pyins is a test-only dependency: imported here only.

The consistency part is two calls of :func:`auvnav.campaign.run_montecarlo` (the engine of ``auvnav
montecarlo``), one with the INS, DVL, depth and compass, one with every sensor (sonar and camera with their loop
closures), each run's filter started from the truth plus a draw of its initial covariance (``start="perturbed"``),
on the local executor or, with ``--scheduler``, a Dask cluster's workers.
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from _seeds import parse_seeds as _seeds


def _simulate(duration: float, rate: float, seed: int):
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config(
        {"sonar": {"enabled": False}, "camera": {"enabled": False}, "imu": {"rate_hz": rate}},
        duration_s=duration,
    )
    return simulate(cfg, seed=seed).bundle


def _crop(bundle, t1: float):
    import dataclasses

    from auvnav.types import DepthSamples, DvlSamples, HeadingSamples, ImuSamples

    def sel(t):
        return t <= t1

    b = bundle
    m = sel(b.imu.t)
    d = sel(b.dvl.t)
    z = sel(b.depth.t)
    h = sel(b.heading.t)
    return dataclasses.replace(
        b,
        imu=ImuSamples(b.imu.t[m], b.imu.gyro_b[m], b.imu.accel_b[m]),
        dvl=DvlSamples(b.dvl.t[d], b.dvl.vel_d[d], b.dvl.valid[d]),
        depth=DepthSamples(b.depth.t[z], b.depth.depth[z]),
        heading=HeadingSamples(b.heading.t[h], b.heading.yaw[h]),
        attitude=None,
        altimeter=None,
    )


def _run_pyins(b, lat0: float = 42.0, lon0: float = 3.0):
    import pandas as pd
    import pymap3d
    from pyins import filters, strapdown
    from pyins.measurements import BodyVelocity, Measurement

    class Depth(Measurement):
        def __init__(self, data, sd):
            super().__init__(data)
            self.R = np.array([[sd**2]])

        def compute_matrices(self, time, pva, error_model):
            if time not in self.data.index:
                return None
            z = np.array([-pva.alt - self.data.loc[time, "depth"]])
            return z, error_model.position_error_jacobian(pva)[2:3], self.R

    class Heading(Measurement):
        def __init__(self, data, sd_deg):
            super().__init__(data)
            self.R = np.array([[sd_deg**2]])

        def compute_matrices(self, time, pva, error_model):
            if time not in self.data.index:
                return None
            z = np.array([(pva.heading - self.data.loc[time, "heading"] + 180.0) % 360.0 - 180.0])
            return z, error_model.transform_to_output(pva)[8:9], self.R

    imu = b.imu
    t = imu.t
    imu_df = pd.DataFrame(
        np.hstack([imu.gyro_b, imu.accel_b]),
        index=t,
        columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"],
    )

    def snap(ts):
        return t[np.clip(np.searchsorted(t, ts), 0, t.size - 1)]

    spec = b.meta.dvl
    ok = b.dvl.valid.all(axis=1)
    v_b = b.dvl.vel_d[ok] @ spec.mount.R_bs.as_matrix().T
    dvl = pd.DataFrame(v_b, index=snap(b.dvl.t[ok]), columns=["VX", "VY", "VZ"])
    dvl = dvl[~dvl.index.duplicated()]
    dep = pd.DataFrame({"depth": b.depth.depth}, index=snap(b.depth.t))
    dep = dep[~dep.index.duplicated()]
    hdg = pd.DataFrame({"heading": np.rad2deg(b.heading.yaw)}, index=snap(b.heading.t))
    hdg = hdg[~hdg.index.duplicated()]
    tr = b.truth
    lat, lon, alt = pymap3d.ned2geodetic(*tr.pos_n[0], lat0, lon0, 0.0)
    rpy = np.rad2deg(tr.rpy[0])
    pva = pd.Series(
        dict(
            lat=lat,
            lon=lon,
            alt=alt,
            VN=tr.vel_n[0, 0],
            VE=tr.vel_n[0, 1],
            VD=tr.vel_n[0, 2],
            roll=rpy[0],
            pitch=rpy[1],
            heading=rpy[2],
        ),
        name=t[0],
    )
    inc = strapdown.compute_increments_from_imu(imu_df, "rate")
    meas = [
        BodyVelocity(dvl, spec.sigma_m_s + 0.01),
        Depth(dep, b.meta.depth.sigma_m),
        Heading(hdg, b.meta.heading.sigma_deg),
    ]
    t0 = time.perf_counter()
    res = filters.run_feedback_filter(pva, 0.1, 0.05, 0.5, 2.0, inc, measurements=meas, time_step=0.1)
    el = time.perf_counter() - t0
    traj = res.trajectory
    n, e, d = pymap3d.geodetic2ned(traj.lat.to_numpy(), traj.lon.to_numpy(), traj.alt.to_numpy(), lat0, lon0, 0.0)
    return el, traj.index.to_numpy(), np.stack([n, e, d], axis=1)


def _true_rows(rm, tr):
    """The truth's motion ``(dx, dy, dyaw)`` over the rows' ``(t0, t1)``, in the level heading frame at ``t0``."""
    from auvnav.geometry import se2_between
    from auvnav.sonar.scans import planar_poses

    return se2_between(planar_poses(tr, rm.t0), planar_poses(tr, rm.t1))


def _row_errors(rm, tr):
    """Median translation (m) and yaw (deg) error of relative-motion rows against the truth, and their mean NEES."""
    e = rm.delta - _true_rows(rm, tr)
    e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(rm.cov), e)
    return float(np.median(np.hypot(e[:, 0], e[:, 1]))), float(np.degrees(np.median(np.abs(e[:, 2])))), nees.mean()


def _synthetic(rel, tr, rng):
    """The front ends' rows (same t0, t1, covariance) with the truth's motion plus a draw of their covariance."""
    from auvnav.types import RelativeMotions

    out = []
    for src, rm in rel.items():
        z = _true_rows(rm, tr) + np.einsum("nij,nj->ni", np.linalg.cholesky(rm.cov), rng.standard_normal((len(rm), 3)))
        out.append(RelativeMotions(rm.t0, rm.t1, z, rm.cov, src))
    return out


def _fusion_config(plain: bool):
    from auvnav.fusion import FusionConfig

    # the simulator's compass has a heading-dependent deviation and its gyros a scale error: the matched model
    # carries them as states (--plain-model: the default configuration, which follows mission.toml); the DVL scale
    # state is on in both, from mission.toml's declared dvl.scale_sigma
    return FusionConfig() if plain else FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)


def _accuracy(duration: float, seeds: list[int], fps: float, plain: bool, save: str | None = None) -> None:
    """Final horizontal error (% of distance) of every estimator, per seed, and the medians; relative-motion NIS per
    source; the same relative rows made consistent (truth + a draw of their covariance). The Monte-Carlo NEES
    follows from :func:`_consistency`."""
    from auvnav.config import AuvnavConfig
    from auvnav.fusion import run_filter
    from auvnav.geometry import interp_vectors
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    fcfg = _fusion_config(plain)
    acfg = AuvnavConfig(fusion=fcfg)
    # the same without the loop closures (odometry rows only): the paper's consecutive-pair measurements
    acfg_odo = AuvnavConfig(fusion=fcfg, vision={"loop_closure": False}, sonar={"loop_closure": False})
    print(f"fusion model: {'default configuration' if plain else 'compass deviation + gyro scale states'}")
    # the AHRS on every row: the camera's floor geometry needs the vehicle's roll and pitch (without an attitude
    # stream it takes the vehicle as level, which biases its rows in every turn), and the base must have it too
    # so that the "+ sonar + camera" rows differ from it only by the relative motions
    base = ("imu", "dvl", "depth", "heading", "attitude")
    full_s = base + ("altimeter", "sonar", "camera")  # the altimeter scales the camera motion
    cols = [
        ("INS+DVL+depth+compass+AHRS", (base, "loops"), "fused"),
        ("  smoothed", (base, "loops"), "smoothed"),
        ("+ sonar + camera odometry", (full_s, "odometry"), "fused"),
        ("  smoothed", (full_s, "odometry"), "smoothed"),
        ("+ sonar + camera with loop closures", (full_s, "loops"), "fused"),
        ("  smoothed", (full_s, "loops"), "smoothed"),
        ("INS only", (base, "loops"), "ins_only"),
        ("constant velocity (Fig. 10)", (base, "loops"), "constant_velocity"),
        ("DVL + compass dead reckoning", (base, "loops"), "dead_reckoning"),
    ]
    table = np.full((len(seeds), len(cols)), np.nan)
    ate = np.full((len(seeds), len(cols)), np.nan)  # horizontal RMS error over the run, m
    synth = np.full((len(seeds), 2), np.nan)
    extra = []
    nis_all: dict[str, list[np.ndarray]] = {}
    fs = {"dvl", "depth", "heading"}
    for i, seed in enumerate(seeds):
        b = simulate(make_sim_config({"camera": {"fps": fps}}, duration_s=duration), seed=seed).bundle
        tr = b.truth
        runs = {
            key: run_mission(b, acfg if key[1] == "loops" else acfg_odo, sensors=key[0], smooth=True)
            for key in {c[1] for c in cols}
        }
        for j, (_, sens, est) in enumerate(cols):
            traj = runs[sens].estimates.get(est)
            if traj is None:
                continue
            pt = interp_vectors(tr.t, tr.pos_n, traj.t, extrapolate=True)
            table[i, j] = 100.0 * np.linalg.norm(traj.pos_n[-1, :2] - pt[-1, :2]) / tr.distance
            ate[i, j] = float(np.sqrt(np.mean(np.sum((traj.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))
        full = runs[(full_s, "loops")]
        fr, rel = full.fusion, full.relative
        for k in ("sonar", "camera", "camera_loop", "sonar_loop"):
            if k in fr.nis:
                nis_all.setdefault(k, []).append(fr.nis[k])
        rng = np.random.default_rng(1000 + seed)
        rs = run_filter(b, fcfg, sensors=fs | set(rel), relative=_synthetic(rel, tr, rng))
        r0s = run_filter(b, fcfg, sensors=fs)
        for j, r in enumerate((r0s, rs)):
            t = r.trajectory
            synth[i, j] = 100 * np.linalg.norm(t.pos_n[-1, :2] - interp_vectors(tr.t, tr.pos_n, t.t[-1:])[0, :2])
            synth[i, j] /= tr.distance
        extra.append(
            f"seed {seed}: distance {tr.distance:.0f} m; relative rows used/refused, NIS mean/median, scale state: "
            + ", ".join(
                f"{k} {fr.accepted.get(k, 0)}/{fr.rejected.get(k, 0)} "
                f"{np.mean(fr.nis.get(k, [np.nan])):.2f}/{np.median(fr.nis.get(k, [np.nan])):.2f} "
                f"{100 * fr.options.get(k + '_scale', np.full(1, np.nan))[-1]:+.2f} %"
                for k in ("sonar", "camera", "camera_loop")
            )
        )
        extra.append(
            f"seed {seed}: rows against the truth (median translation m / yaw deg, mean NEES): "
            + ", ".join(
                f"{k} {len(rm)} rows {e[0]:.4f} / {e[1]:.3f} / {e[2]:.2f}"
                for k, rm in rel.items()
                if len(rm)
                for e in [_row_errors(rm, tr)]
            )
        )
        print(f"seed {seed}: " + " ".join(f"{v:.4f}" for v in table[i]), flush=True)
    if save:
        np.savez(
            save,
            seeds=np.array(seeds),
            table=table,
            ate=ate,
            synth=synth,
            **{f"nis_{k}": np.concatenate(v) for k, v in nis_all.items()},
        )
    print()
    print("| estimator | median final drift (% of distance) | max | median horizontal ATE (m) | seeds |")
    print("|---|---|---|---|---|")
    for j, (name, _, _) in enumerate(cols):
        v = table[:, j]
        print(
            f"| {name.strip()} | {np.nanmedian(v):.4f} | {np.nanmax(v):.4f} | {np.nanmedian(ate[:, j]):.3f} | "
            f"{int(np.isfinite(v).sum())} |"
        )
    print()
    for j, label in ((2, "+ sonar + camera odometry"), (4, "+ sonar + camera with loop closures")):
        worse = table[:, j] > table[:, 0]
        print(
            f"per seed (fused / {label}): "
            + ", ".join(f"{a:.4f}/{c:.4f}" for a, c in zip(table[:, 0], table[:, j], strict=True))
            + f"; worse in {int(worse.sum())} of {len(seeds)} seeds"
            + (f" (by up to {np.max(table[:, j] - table[:, 0]):.4f} points)" if worse.any() else "")
        )
    ws = synth[:, 1] > synth[:, 0]
    print(
        "the same rows made consistent (truth + a draw of their covariance), per seed: "
        + ", ".join(f"{a:.3f}/{c:.3f}" for a, c in synth)
        + f"; median {np.median(synth[:, 0]):.3f} -> {np.median(synth[:, 1]):.3f}, worse in {int(ws.sum())} of "
        f"{len(seeds)}"
    )
    for k, v in nis_all.items():
        a = np.concatenate(v)
        print(
            f"relative NIS {k} (3 dof): mean {a.mean():.2f}, median {np.median(a):.2f} (chi2 median 2.37), n {a.size}"
        )
    print()
    for line in extra:
        print(line)


def _consistency(
    duration: float,
    seeds: list[int],
    fps: float,
    plain: bool,
    scheduler: str | None,
    workers: int,
    out: str | None,
    save: str | None = None,
) -> None:
    """Monte-Carlo NEES consistency of the fused and smoothed estimates over the seeds, by
    :func:`auvnav.campaign.run_montecarlo` (module docstring): per state the mean of the run-averaged NEES and the
    share of epochs inside its two-sided 95 % chi-square bounds, with the runs' median ATE and final drift."""
    import tempfile
    from pathlib import Path

    from auvnav.campaign import run_montecarlo
    from auvnav.config import AuvnavConfig

    cfg = AuvnavConfig(
        fusion=_fusion_config(plain),
        sim={"camera": {"fps": fps}},
        run={"figures": False, "baselines": False},
        eval={"align": "none"},
    )
    base = ("imu", "dvl", "depth", "heading", "attitude")  # every sensor but the altimeter, sonar and camera
    sets = (("INS+DVL+depth+compass+AHRS", base), ("+ sonar + camera with loop closures", None))
    studies = {}
    with tempfile.TemporaryDirectory(prefix="bench_fusion_mc_") as tmp:
        root = Path(out) if out else Path(tmp)
        for k, (label, sensors) in enumerate(sets):
            t0 = time.perf_counter()
            mc = run_montecarlo(
                len(seeds),
                root / f"study-{k}",
                scenario="pool",
                seeds=seeds,
                duration_s=duration,
                config=cfg,
                sensors=sensors,
                scheduler=scheduler,
                workers=workers,
                step_s=2.0,
                start="perturbed",
                overwrite=True,
            )
            studies[label] = mc
            ex = mc.executor
            print(
                f"run_montecarlo {label}: {len(mc.seeds)} runs of {duration:.0f} s on {ex['kind']} "
                f"({ex['workers']} workers) in {time.perf_counter() - t0:.1f} s"
                + (f"; failed {mc.failed}" if mc.failed else ""),
                flush=True,
            )
    print()
    print(
        "| estimate | position (3 dof) | velocity (3 dof) | roll/pitch (2 dof) | yaw (1 dof) | median ATE (m) "
        "| median final drift (% of distance) | runs |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, mc in studies.items():
        for est, states in mc.consistency.items():
            cells = [f"{v['mean']:.2f}, {100 * v['inside']:.0f} %" for v in states.values()]
            ate = [r["metrics"][est]["ate_m"] for r in mc.runs if est in r["metrics"]]
            drift = [r["metrics"][est]["final_drift_pct"] for r in mc.runs if est in r["metrics"]]
            name = label if est == "fused" else "  smoothed"
            print(
                f"| {name.strip()} | " + " | ".join(cells) + f" | {np.median(ate):.3f} | {np.median(drift):.4f} | "
                f"{len(mc.seeds)} |"
            )
    m = len(next(iter(studies.values())).seeds)
    b = next(iter(next(iter(studies.values())).consistency.values()))
    print(
        f"(mean of the {m}-run average NEES over the epochs every 2 s from 1 s, % of epochs inside the 95 % bounds: "
        + ", ".join(f"{k} {v['bounds'][0]:.2f}-{v['bounds'][1]:.2f}" for k, v in b.items())
        + "; ATE 3-D RMS, unaligned)"
    )
    if save:
        np.savez(
            save,
            seeds=np.array(seeds),
            **{f"nees_{k}_{est}": v for k, mc in enumerate(studies.values()) for est, v in mc.nees.items()},
        )


def _marina(path: str) -> None:
    """MTi + DVL (+ depth) on the St Pere marina logs against the DGPS reference (ATE after SE(2) and unaligned)."""
    import dataclasses

    from auvnav.eval import evaluate
    from auvnav.fusion import FusionConfig, dead_reckoning, run_filter
    from auvnav.fusion.mounting import ahrs_yaw_mounting, remount_ahrs
    from auvnav.io.stpere import read_stpere

    raw, _ = read_stpere(path)
    m = ahrs_yaw_mounting(raw)
    print(
        f"MTi mounting yaw (compass - MTi yaw, circular mean): {np.rad2deg(m.yaw_rad):.2f} deg, spread "
        f"{np.rad2deg(m.spread_rad):.2f} deg, yaw-rate gain {m.rate_gain:.2f}, {m.n} compass samples"
    )
    veh = remount_ahrs(raw, m, heading_sigma_deg=1.0)
    ref = raw.reference
    rows = []

    def add(name, traj):
        rows.append((name, evaluate(traj, ref, align="se2").ate_m, evaluate(traj, ref, align="none").ate_m))

    add("DR: DVL + DVL compass", dead_reckoning(dataclasses.replace(raw, attitude=None)))
    add("DR: DVL + MTi yaw (remounted)", dead_reckoning(dataclasses.replace(veh, attitude=None)))
    cfg = FusionConfig(init_from_truth=False)
    r = run_filter(veh, cfg, smooth=True)
    add("fusion MTi+DVL+depth", r.trajectory)
    add("  smoothed", r.smoothed)
    cfg = FusionConfig(init_from_truth=False, estimate_dvl_scale=True)
    r = run_filter(veh, cfg, smooth=True)
    add("fusion + DVL scale state", r.trajectory)
    add("  smoothed", r.smoothed)
    print(f"DVL scale estimate at the end: {r.options['dvl_scale'][-1]:+.4f}")
    print("| estimator | ATE after SE(2) (m) | ATE unaligned (m) |")
    print("|---|---|---|")
    for name, a, u in rows:
        print(f"| {name.strip()} | {a:.2f} | {u:.2f} |")


def _yaw_stats(traj, tq, tr) -> tuple[float, float, float]:
    """Mean yaw NEES, share of epochs inside its 1-run 95 % bounds, RMS yaw error (deg) of ``traj`` at ``tq``."""
    from scipy.stats import chi2

    from auvnav.eval import state_nees
    from auvnav.fusion import interpolate_trajectory
    from auvnav.geometry import interp_rotations

    tj = interpolate_trajectory(traj, tq)
    n = state_nees(tj, tr)[:, 3]
    lo, hi = chi2.ppf([0.025, 0.975], 1)
    e = (interp_rotations(tr.t, tr.att, tq) * tj.att.inv()).as_rotvec()[:, 2]
    return float(n.mean()), float(np.mean((n > lo) & (n < hi))), float(np.degrees(np.sqrt(np.mean(e**2))))


def _reduce_yaw(seed: int, duration: float, draws: int) -> None:
    """The planted-truth reduction of one seed's smoothed yaw NEES (module docstring)."""
    import dataclasses

    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.fusion.graph import run_graph
    from auvnav.geometry import wrap_angle
    from auvnav.sim import make_sim_config, simulate
    from auvnav.types import HeadingSamples

    base = {"sonar": {"enabled": False}, "camera": {"enabled": False}}
    sens = {"dvl", "depth", "heading", "attitude"}
    b = simulate(make_sim_config(base, duration_s=duration), seed=seed).bundle
    tr = b.truth
    tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)

    def clean(over: dict, streams: tuple[str, ...]):
        """``b`` with ``streams`` from the simulator run with ``over`` (mission.toml stays ``b``'s)."""
        b0 = simulate(make_sim_config({**base, **over}, duration_s=duration), seed=seed).bundle
        return dataclasses.replace(b, **{k: getattr(b0, k) for k in streams})

    def row(label: str, bb, graph: bool = True, scale: bool = True) -> tuple[float, float]:
        fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=scale)
        init = perturbed_start(bb, fcfg, 1000 + seed)  # as bench_graph --pool
        r = run_filter(bb, fcfg, sensors=sens, smooth=True, initial=init)
        f, s = _yaw_stats(r.trajectory, tq, tr), _yaw_stats(r.smoothed, tq, tr)
        g = (
            _yaw_stats(run_graph(bb, fcfg, sensors=sens, relative=[], initial=init).trajectory, tq, tr)
            if graph
            else None
        )
        print(
            f"| {label} | {f[0]:.2f} | {s[0]:.2f}, {100 * s[1]:.0f} % ({s[2]:.4f} deg) | "
            + (f"{g[0]:.2f}, {100 * g[1]:.0f} % ({g[2]:.4f} deg) |" if g else "- |"),
            flush=True,
        )
        return s[0], (g[0] if g else np.nan)

    print(f"seed {seed}, {duration:.0f} s: yaw NEES (1 dof), mean and share inside the 1-run 95 % bounds (RMS error)")
    print("| run | fused | ESKF + RTS | graph |")
    print("|---|---|---|---|")
    row("as simulated", b)
    row("gyro scale state off (both backends)", b, scale=False)
    row("IMU noiseless", clean({"imu": {"noiseless": True}}, ("imu",)), graph=False)
    row("compass noiseless (no noise, no deviation)", clean({"heading": {"noiseless": True}}, ("heading",)), False)
    quiet = {"imu": {"noiseless": True}}
    row(
        "IMU noiseless, compass deviation only",
        clean({**quiet, "heading": {"sigma_deg": 0.0}}, ("imu", "heading")),
        False,
    )
    row(
        "IMU noiseless, compass white noise only",
        clean({**quiet, "heading": {"deviation_deg": (0.0, 0.0, 0.0, 0.0)}}, ("imu", "heading")),
        False,
    )
    # the compass's white noise redrawn (the seed's IMU and everything else kept): is the seed's draw the cause?
    b0 = simulate(make_sim_config({**base, "heading": {"sigma_deg": 0.0}}, duration_s=duration), seed=seed).bundle
    sig = np.deg2rad(b.meta.heading.sigma_deg)
    out = []
    for k in range(1, draws + 1):
        rng = np.random.default_rng([seed, 777, k])
        h = HeadingSamples(b0.heading.t, wrap_angle(b0.heading.yaw + rng.standard_normal(len(b0.heading.t)) * sig))
        out.append(row(f"compass noise redrawn ({k})", dataclasses.replace(b, heading=h)))
    a = np.array(out)
    print(
        f"over the {draws} redraws: mean yaw NEES ESKF + RTS {a[:, 0].mean():.2f} (sd {a[:, 0].std():.2f}), graph "
        f"{a[:, 1].mean():.2f} (sd {a[:, 1].std():.2f}); runs under 90 % inside are in the rows above"
    )


def _rts_loop_leak(seed: int, duration: float) -> None:
    """Horizontal position one-sigma against the start's with relative motions only (module docstring)."""
    from scipy.stats import chi2

    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.config import AuvnavConfig
    from auvnav.eval import state_nees
    from auvnav.fusion import FusionConfig, interpolate_trajectory, run_filter
    from auvnav.fusion.graph import run_graph
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    b = simulate(make_sim_config({"camera": {"fps": 2.0}}, duration_s=duration), seed=seed).bundle
    tr = b.truth
    sens = ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera")
    rel = run_mission(b, AuvnavConfig(fusion=fcfg), sensors=sens, smooth=True).relative
    init = perturbed_start(b, fcfg, 1000 + seed)
    d0 = init.pos_n - np.array([np.interp(init.t, tr.t, tr.pos_n[:, i]) for i in range(3)])
    s0 = fcfg.init_pos_sigma_m
    print(f"seed {seed}: start position drawn {np.round(d0, 3)} m off the truth (sigma {s0} m; horizontal NEES "
          f"{float(d0[:2] @ d0[:2]) / s0**2:.2f}, 2 dof)")  # fmt: skip
    tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
    lo, hi = chi2.ppf([0.025, 0.975], 3)
    print("| rows | estimate | smallest horizontal one-sigma (m) | epochs under the start's | position NEES, inside |")
    print("|---|---|---|---|---|")
    base = {"dvl", "depth", "heading", "attitude"}
    loops = [v for k, v in rel.items() if k.endswith("_loop")]
    odo = [v for k, v in rel.items() if not k.endswith("_loop")]
    for label, rows in (("odometry", odo), ("loop closures", loops), ("all", list(rel.values()))):
        use = base | {x.source for x in rows}
        r = run_filter(b, fcfg, sensors=use, relative=rows, smooth=True, initial=init)
        g = run_graph(b, fcfg, sensors=use, relative=rows, initial=init)
        for name, traj in (("ESKF", r.trajectory), ("ESKF + RTS", r.smoothed), ("graph", g.trajectory)):
            s = np.sqrt(np.linalg.eigvalsh(traj.pos_cov_n[:, :2, :2])[:, 0])
            n = state_nees(interpolate_trajectory(traj, tq), tr)[:, 0]
            print(
                f"| {label} | {name} | {s.min():.4f} | {100 * np.mean(s < s0 - 1e-6):.0f} % | {n.mean():.2f}, "
                f"{100 * np.mean((n > lo) & (n < hi)):.0f} % |",
                flush=True,
            )


def _rts_pool(seeds: list[int], duration: float) -> None:
    """The clone-aware RTS against the base-state RTS (clones marginalised) and the graph on the pool's runs."""
    from unittest import mock

    from scipy.stats import chi2

    from auvnav.campaign.montecarlo import perturbed_start
    from auvnav.config import AuvnavConfig
    from auvnav.eval import state_nees
    from auvnav.fusion import FusionConfig, interpolate_trajectory, run_filter
    from auvnav.fusion.graph import run_graph
    from auvnav.geometry import interp_vectors
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    def hate(traj, tr) -> float:
        pt = interp_vectors(tr.t, tr.pos_n, traj.t, extrapolate=True)
        return float(np.sqrt(np.mean(np.sum((traj.pos_n[:, :2] - pt[:, :2]) ** 2, axis=1))))

    fcfg = FusionConfig(estimate_compass_deviation=True, estimate_gyro_scale=True)
    sens = ("imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera")
    print("| seed | RTS ATE, clones marginalised (m) | clone-aware (m) | graph (m) | graph / RTS before | after | "
          "position NEES mean, inside before | after | velocity before | after | yaw before | after | "
          "RTS CPU before / after (s) |")  # fmt: skip
    print("|---" * 13 + "|")
    res = []
    nees: dict[str, list] = {"before": [], "after": []}
    for seed in seeds:
        b = simulate(make_sim_config({"camera": {"fps": 2.0}}, duration_s=duration), seed=seed).bundle
        tr = b.truth
        rel = run_mission(b, AuvnavConfig(fusion=fcfg), sensors=sens, smooth=True).relative
        fs = {"dvl", "depth", "heading", "attitude"} | set(rel)
        rows = list(rel.values())
        init = perturbed_start(b, fcfg, 1000 + seed)  # as bench_graph --pool
        tq = np.arange(10.0, tr.t[-1] - 1.0, 2.0)
        out = {}
        for key in ("before", "after"):
            # "before": the smoother given no clone history, the base-state recursion (the clones marginalised)
            patch = mock.patch("auvnav.fusion.smoother.clone_history", lambda *a, **k: None)
            with patch if key == "before" else contextlib.nullcontext():
                c0 = time.process_time()
                r = run_filter(b, fcfg, sensors=fs, relative=rows, smooth=True)
                cpu = time.process_time() - c0
                rp = run_filter(b, fcfg, sensors=fs, relative=rows, smooth=True, initial=init)
            n = state_nees(interpolate_trajectory(rp.smoothed, tq), tr)
            nees[key].append(n)
            out[key] = (hate(r.smoothed, tr), n, cpu)
        g = hate(run_graph(b, fcfg, sensors=fs, relative=rows).trajectory, tr)

        def cell(n, j, dof):
            lo, hi = chi2.ppf([0.025, 0.975], dof)
            return f"{np.mean(n[:, j]):.2f}, {100 * np.mean((n[:, j] > lo) & (n[:, j] < hi)):.0f} %"

        a0, n0, c0_ = out["before"]
        a1, n1, c1_ = out["after"]
        res.append((seed, a0, a1, g))
        print(
            f"| {seed} | {a0:.3f} | {a1:.3f} | {g:.3f} | {g / a0:.2f} | {g / a1:.2f} | {cell(n0, 0, 3)} | "
            f"{cell(n1, 0, 3)} | {cell(n0, 1, 3)} | {cell(n1, 1, 3)} | {cell(n0, 3, 1)} | {cell(n1, 3, 1)} | "
            f"{c0_:.1f} / {c1_:.1f} |",
            flush=True,
        )
    a = np.array(res)
    print(
        f"median ATE: RTS before {np.median(a[:, 1]):.3f}, after {np.median(a[:, 2]):.3f}, graph "
        f"{np.median(a[:, 3]):.3f} m; median graph / RTS: before {np.median(a[:, 3] / a[:, 1]):.2f}, after "
        f"{np.median(a[:, 3] / a[:, 2]):.2f} ({len(a)} seeds)"
    )
    M = len(a)
    for key in ("before", "after"):
        avg = np.mean(np.stack(nees[key]), axis=0)
        parts = []
        for j, (name, dof) in enumerate((("position", 3), ("velocity", 3), ("roll/pitch", 2), ("yaw", 1))):
            lo, hi = chi2.ppf([0.025, 0.975], M * dof) / M
            inside = 100 * np.mean((avg[:, j] > lo) & (avg[:, j] < hi))
            parts.append(f"{name} mean {np.nanmean(avg[:, j]):.2f}, {inside:.0f} % inside")
        print(f"NEES of the RTS {key}, {M} seeds (95 % bounds of the {M}-run average): " + "; ".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated mission length, s")
    ap.add_argument("--rate", type=float, default=200.0, help="IMU rate, Hz")
    ap.add_argument("--pyins-seconds", type=float, default=60.0, help="length of the common window run by pyins, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-pyins", action="store_true", help="skip the peer")
    ap.add_argument("--accuracy", action="store_true", help="run the accuracy table instead of the speed one")
    ap.add_argument("--seeds", default="0-9", help="seeds of the accuracy table, e.g. 0-9 or 0,3,5")
    ap.add_argument("--camera-fps", type=float, default=2.0, help="camera frame rate of the accuracy missions")
    ap.add_argument(
        "--plain-model", action="store_true", help="accuracy with the default filter configuration (no extra states)"
    )
    ap.add_argument("--save", default=None, help="also write the accuracy arrays to this .npz file")
    ap.add_argument("--consistency", action="store_true", help="only the Monte-Carlo consistency part of --accuracy")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler of the Monte-Carlo runs, e.g. tcp://HOST:8786")
    ap.add_argument("--workers", type=int, default=0, help="local processes of the Monte-Carlo runs (0: per core)")
    ap.add_argument("--mc-out", default=None, help="keep the Monte-Carlo studies in this folder (default: a temporary)")
    ap.add_argument("--marina", action="store_true", help="run the St Pere marina comparison")
    ap.add_argument("--data", default="../shared/data/stpere_marina", help="St Pere marina folder")
    ap.add_argument("--reduce-yaw", type=int, default=None, metavar="SEED", help="the yaw reduction of one seed")
    ap.add_argument("--draws", type=int, default=10, help="compass-noise redraws of --reduce-yaw")
    ap.add_argument("--rts-loop-leak", type=int, default=None, metavar="SEED", help="position one-sigma, one seed")
    ap.add_argument("--rts-pool", default=None, metavar="SEEDS", help="the clone-aware RTS on the pool, e.g. 0-9")
    args = ap.parse_args()
    if args.rts_pool is not None:
        _rts_pool(_seeds(args.rts_pool), args.duration if args.duration != 3600.0 else 600.0)
        return
    if args.reduce_yaw is not None or args.rts_loop_leak is not None:
        duration = args.duration if args.duration != 3600.0 else 600.0
        if args.reduce_yaw is not None:
            _reduce_yaw(args.reduce_yaw, duration, args.draws)
        if args.rts_loop_leak is not None:
            _rts_loop_leak(args.rts_loop_leak, duration)
        return
    if args.marina:
        _marina(args.data)
        return
    if args.accuracy or args.consistency:
        duration = args.duration if args.duration != 3600.0 else 600.0
        seeds = _seeds(args.seeds)
        if args.accuracy:
            _accuracy(duration, seeds, args.camera_fps, args.plain_model, args.save)
            print()
        save = args.save and (args.save[:-4] if args.save.endswith(".npz") else args.save) + "_nees.npz"
        _consistency(
            duration, seeds, args.camera_fps, args.plain_model, args.scheduler, args.workers, args.mc_out, save
        )
        return

    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.geometry import interp_vectors

    t0 = time.perf_counter()
    b = _simulate(args.duration, args.rate, args.seed)
    t_sim = time.perf_counter() - t0
    sensors = {"dvl", "depth", "heading"}
    cfg = FusionConfig()
    small = _crop(b, min(args.pyins_seconds, args.duration))
    t0 = time.perf_counter()
    run_filter(small, cfg, sensors=sensors)  # compiles the kernel on a first, cold run (cached on disk)
    t_warm = time.perf_counter() - t0
    n = len(b.imu)
    t0 = time.perf_counter()
    r = run_filter(b, cfg, sensors=sensors)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    rs = run_filter(small, cfg, sensors=sensors)
    t_small = time.perf_counter() - t0

    def herr(tt, pos):
        pt = interp_vectors(b.truth.t, b.truth.pos_n, tt, extrapolate=True)
        return np.linalg.norm(pos[:, :2] - pt[:, :2], axis=1)

    rows = [
        ("auvnav run_filter", args.duration, n, t_ours, herr(r.trajectory.t, r.trajectory.pos_n)[-1]),
        (
            "auvnav run_filter",
            small.imu.t[-1] - small.imu.t[0],
            len(small.imu),
            t_small,
            herr(rs.trajectory.t, rs.trajectory.pos_n)[-1],
        ),
    ]
    if not args.no_pyins:
        el, tt, pos = _run_pyins(small)
        rows.append(
            ("pyins run_feedback_filter", small.imu.t[-1] - small.imu.t[0], len(small.imu), el, herr(tt, pos)[-1])
        )
    print(
        f"simulated {args.duration:.0f} s at {args.rate:.0f} Hz in {t_sim:.1f} s; first (cold) filter call "
        f"{t_warm:.1f} s; epochs {r.epochs}"
    )
    print(
        f"{'estimator':28s} {'span s':>8s} {'IMU samples':>12s} {'time s':>8s} {'samples/s':>11s} {'final err m':>12s}"
    )
    for name, span, ns, el, fe in rows:
        print(f"{name:28s} {span:8.0f} {ns:12d} {el:8.2f} {ns / el:11.0f} {fe:12.3f}")
    if not args.no_pyins:
        ratio = (rows[1][2] / rows[1][3]) / (rows[2][2] / rows[2][3])
        print(f"speed ratio auvnav / pyins on the same window: {ratio:.0f}x")


if __name__ == "__main__":
    main()
