"""Real-data results: St Pere (fused MTi + DVL vs GPS), EVA (hover drift), SUBVO (camera-only path).

Measures, never asserts. Every section prints a table; timings are against a named peer measured in the same run
(pandas.read_csv parsing the same files for the importers, OpenCV ORB + findHomography on the same image pairs for
the camera registration). The machine is shared with other engineers while this runs: prefer the ratios.

    python benchmarks/bench_realdata.py                 # all three data sets from ../shared/data
    python benchmarks/bench_realdata.py --only stpere
    python benchmarks/bench_realdata.py --only stpere-table    # the defaults' table on both halves
    python benchmarks/bench_realdata.py --only stpere-budget   # what the error is made of
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def _best(f, repeat: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def _row(*cells: object, w: int = 16) -> str:
    return " | ".join(str(c).ljust(w) for c in cells)


def stpere(folder: Path, repeat: int) -> None:
    import pandas as pd

    from auvnav.eval import evaluate
    from auvnav.fusion import FusionConfig, dead_reckoning, run_filter
    from auvnav.io.stpere import read_stpere

    t_ours, (bundle, report) = _best(lambda: read_stpere(folder), repeat)

    def peer() -> list:
        return [
            pd.read_csv(p, sep=r"\s+", comment="%", header=None, encoding="latin-1")
            for p in sorted(folder.glob("*.log"))
            if "SETUP" not in p.name
        ]

    t_peer, _ = _best(peer, repeat)
    print(f"\n## St Pere ({folder})")
    print(
        f"import: read_stpere {t_ours * 1e3:.0f} ms, pandas.read_csv of the same 5 logs {t_peer * 1e3:.0f} ms, "
        f"ratio ours/pandas {t_ours / t_peer:.2f} (ours also validates, converts and builds the streams)"
    )
    ref = bundle.reference
    runs = []
    b_est, _ = read_stpere(folder, estimate_dvl_mount=True)
    yaw = b_est.meta.dvl.mount.rotation_rpy_deg[2]
    variants = (
        (f"MTi AHRS + DVL + depth, DVL mount yaw {yaw:+.1f}", b_est, {"dvl", "attitude", "depth"}),
        (f"MTi + DVL + depth + compass, DVL mount yaw {yaw:+.1f}", b_est, None),
        ("MTi + DVL + depth + DVL compass, as imported", bundle, None),
        ("MTi AHRS + DVL + depth, as imported (no DVL yaw)", bundle, {"dvl", "attitude", "depth"}),
    )
    for label, b, sensors in variants:
        t0 = time.perf_counter()
        res = run_filter(b, FusionConfig(), sensors=sensors)
        runs.append((f"fusion: {label}", res.trajectory, time.perf_counter() - t0, res))
    try:  # the fusion engineer's remounting of the same bundle (docs/fusion.md), for comparison
        from auvnav.fusion.mounting import ahrs_yaw_mounting, remount_ahrs
    except ImportError:
        pass
    else:
        mnt = ahrs_yaw_mounting(bundle)
        b_rm = remount_ahrs(bundle, mnt)
        for scale in (False, True):
            t0 = time.perf_counter()
            res = run_filter(b_rm, FusionConfig(estimate_dvl_scale=scale))
            label = f"fusion: remount_ahrs ({math.degrees(mnt.yaw_rad):+.2f}){', DVL scale' if scale else ''}"
            runs.append((label, res.trajectory, time.perf_counter() - t0, res))
    t0 = time.perf_counter()
    dr = dead_reckoning(bundle)
    runs.append(("dead reckoning (DVL + DVL compass)", dr, time.perf_counter() - t0, None))
    print(_row("estimator", "ATE none m", "ATE se2 m", "final err m", "drift % dist", "run s", w=14))
    for name, traj, secs, r in runs:
        m0 = evaluate(traj, ref, align="none").to_dict()
        m2 = evaluate(traj, ref, align="se2").to_dict()
        print(
            _row(
                name.ljust(44),
                f"{m0['ate_m']:.2f}",
                f"{m2['ate_m']:.2f}",
                f"{m0['final_error_m']:.2f}",
                f"{m0['final_drift_pct']:.2f}",
                f"{secs:.1f}",
                w=14,
            )
        )
        if r is not None:
            print(f"    accepted {r.accepted}, rejected {r.rejected}")
    print(f"GPS path length {ref.distance:.0f} m over {ref.duration:.0f} s")


def _window(traj, t0: float, t1: float):
    """The part of a trajectory in [t0, t1] (positions and their covariances only)."""
    from auvnav.types import Trajectory

    m = (traj.t >= t0) & (traj.t <= t1)
    cov = None if traj.pos_cov_n is None else traj.pos_cov_n[m]
    return Trajectory(traj.t[m], traj.pos_n[m], pos_cov_n=cov, name=traj.name)


def _clip(bundle, t0: float, t1: float):
    """The bundle's streams in [t0, t1] (the IMU, DVL, depth, heading and attitude; the rest as it is)."""
    import dataclasses

    out = {}
    for name in ("imu", "dvl", "depth", "heading", "attitude"):
        s = getattr(bundle, name)
        if s is not None:
            m = (s.t >= t0) & (s.t <= t1)
            out[name] = type(s)(*(getattr(s, f.name)[m] for f in dataclasses.fields(s)))
    return dataclasses.replace(bundle, **out)


def naive_dr(bundle, mount_yaw_rad: float):
    """Naive dead reckoning: DVL velocity (x forward, y port as logged) rotated by the MTi yaw plus its mounting yaw,
    integrated trapezoidally in 2-D at the DVL times; lost lock holds the last velocity. No filter, no gyro."""
    from auvnav.types import Trajectory

    dvl, att = bundle.dvl, bundle.attitude
    yaw_m = np.unwrap(att.rpy[:, 2])
    yaw = np.interp(dvl.t, att.t, yaw_m) + mount_yaw_rad
    v = np.array(dvl.vel_d[:, :2], dtype=float)
    v[:, 1] = -v[:, 1]  # SonTek y to port -> FRD y to starboard
    ok = dvl.valid[:, :2].all(axis=1)
    for k in range(len(v)):
        if not ok[k]:
            v[k] = v[k - 1] if k else 0.0
    c, s = np.cos(yaw), np.sin(yaw)
    vn = np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])
    p = np.zeros((len(v), 3))
    p[1:, :2] = np.cumsum(0.5 * (vn[1:] + vn[:-1]) * np.diff(dvl.t)[:, None], axis=0)
    return Trajectory(dvl.t.copy(), p, name="naive_dr")


def gps_noise(ref) -> float:
    """GPS noise one-sigma per horizontal axis from the data: second differences of the 1 Hz fixes (a smooth track
    plus white noise sigma has var(second difference) = 6 sigma^2; the track's own curvature makes this an upper
    bound), median-based so that jumps do not dominate."""
    d2 = np.diff(ref.pos_n[:, :2], n=2, axis=0)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) * 1.4826
    return float(np.sqrt(np.mean(mad**2) / 6.0))


def ellipse_share(traj, ref, sigma_gps: float) -> float:
    """Share of GPS fixes inside the estimate's 95 % horizontal ellipse (its covariance plus the GPS noise)."""
    from auvnav.fusion.filter import interpolate_trajectory

    m = (ref.t >= traj.t[0]) & (ref.t <= traj.t[-1])
    if traj.pos_cov_n is None or not m.any():
        return float("nan")
    est = interpolate_trajectory(traj, ref.t[m])
    d = ref.pos_n[m, :2] - est.pos_n[:, :2]
    C = est.pos_cov_n[:, :2, :2] + np.eye(2) * sigma_gps**2
    q = np.einsum("ni,nij,nj->n", d, np.linalg.inv(C), d)
    return float(np.mean(q <= 5.991))  # chi-square(2) 95 %


def stpere_table(folder: Path) -> None:
    """One table: naive DR, auvnav DR, fused, smoothed on the tuning half, the other half and the whole."""
    from auvnav.eval import evaluate
    from auvnav.fusion import FusionConfig, dead_reckoning, run_filter
    from auvnav.fusion.mounting import ahrs_yaw_mounting
    from auvnav.io.stpere import read_stpere

    bundle, report = read_stpere(folder)
    ref = bundle.reference
    mnt = ahrs_yaw_mounting(read_stpere(folder, estimate_dvl_mount=False)[0])
    t0 = time.perf_counter()
    res = run_filter(bundle, FusionConfig(), smooth=True)
    secs = time.perf_counter() - t0
    ests = {
        "naive DR (DVL + MTi yaw)": naive_dr(bundle, mnt.yaw_rad),
        "auvnav DR (defaults)": dead_reckoning(bundle),
        "fused (defaults)": res.trajectory,
        "smoothed (defaults)": res.smoothed,
    }
    sg = gps_noise(ref)
    halves = (("tuning 0-750 s", -np.inf, 750.0), ("other 750-1500 s", 750.0, np.inf), ("whole", -np.inf, np.inf))
    print(f"\n## St Pere, defaults (`read_stpere` + `run_filter(FusionConfig())`, fusion {secs:.1f} s)")
    print(
        f"GPS noise from the data (second differences of the fixes): {sg:.2f} m per axis; "
        f"MTi yaw mounting {np.degrees(mnt.yaw_rad):+.2f} deg (ahrs_yaw_mounting, for the naive DR)"
    )
    dm, hc = report.settings.get("dvl_mount_yaw", {}), report.settings.get("heading_choice", {})
    if dm:
        print(f"import: DVL mount yaw {dm['yaw_deg']:+.2f} +- {dm['sigma_deg']:.2f} deg (applied: {dm['applied']})")
    if hc:
        print(
            f"import: heading = {hc['chosen']} ({hc['decided_by']}); 10-s RMS against the gyro: MTi "
            f"{hc['mti']['window_rms_deg']:.2f} deg, DVL compass {hc['dvl_compass']['window_rms_deg']:.2f} deg; "
            f"declared sigma {bundle.meta.heading.sigma_deg:.2f} deg"
        )
    if hc.get("offset_rw_deg_sqrt_h"):
        print(
            f"import: compass offset wander {hc['offset_rw_deg_sqrt_h']:.1f} deg/sqrt(h) per compass (variogram of "
            "the two compasses' difference, 3-100 s; reported, not declared)"
        )
    from auvnav.fusion.observability import dvl_scale_observability, dvl_yaw_observability

    for wname, a, b in (("tuning 0-750 s", -np.inf, 750.0), ("whole", -np.inf, np.inf)):
        obs = dvl_scale_observability(_clip(bundle, a, b))
        print(
            f"DVL scale observability ({wname}): planted +-{100 * obs.delta:.0f} %, recovered gain {obs.gain:+.2f} "
            f"(estimates {100 * obs.s_plus:+.1f} % / {100 * obs.s_minus:+.1f} %): "
            + ("observable" if obs.observable else "not observable, so no scale state by default")
        )
        oy = dvl_yaw_observability(_clip(bundle, a, b))
        print(
            f"DVL mounting yaw observability ({wname}): planted +-{math.degrees(oy.delta):.0f} deg, recovered gain "
            f"{oy.gain:+.2f}: " + ("observable" if oy.observable else "not observable, so no misalignment state")
        )
    print(f"lock-outs: {[(round(lk.t, 1), lk.sensor, lk.action) for lk in res.lockouts][:8]}")
    print(f"accepted {res.accepted}, rejected {res.rejected}")
    print("| estimator | window | ATE se2 m | ATE none m | final err m | x naive DR (se2) | in 95 % ellipse |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for wname, a, b in halves:
        rw = _window(ref, a, b)
        base = None
        for name, tr in ests.items():
            tw = _window(tr, a, b)
            m2 = evaluate(tw, rw, align="se2").to_dict()
            m0 = evaluate(tw, rw, align="none").to_dict()
            base = m2["ate_m"] if base is None else base
            share = ellipse_share(tw, rw, sg)
            print(
                f"| {name} | {wname} | {m2['ate_m']:.2f} | {m0['ate_m']:.2f} | {m0['final_error_m']:.2f} | "
                f"{m2['ate_m'] / base:.2f} | {'' if np.isnan(share) else f'{100 * share:.0f} %'} |"
            )


def _fit2(est: np.ndarray, ref: np.ndarray) -> tuple[float, float, float, float]:
    """Closed-form 2-D alignment of ``est`` onto ``ref`` (N, 2): rotation deg, scale, SE(2) and Sim(2) RMS, m."""
    zg, ze = ref[:, 0] + 1j * ref[:, 1], est[:, 0] + 1j * est[:, 1]
    zg, ze = zg - zg.mean(), ze - ze.mean()
    k = (np.conj(ze) @ zg) / (np.conj(ze) @ ze)
    se2 = float(np.sqrt(np.mean(np.abs(zg - k / abs(k) * ze) ** 2)))
    sim2 = float(np.sqrt(np.mean(np.abs(zg - k * ze) ** 2)))
    return math.degrees(float(np.angle(k))), float(abs(k)), se2, sim2


def stpere_budget(folder: Path, draws: int = 300) -> None:
    """Error budget of the default smoothed St Pere track against the GPS: scale, constant heading, and what an
    integrated white DVL noise alone (sized from the GPS - DR variogram) gives as ATE(SE2) on the same path."""
    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.fusion.mounting import ahrs_yaw_mounting
    from auvnav.io.stpere import read_stpere

    bundle, _ = read_stpere(folder)
    ref = bundle.reference
    res = run_filter(bundle, FusionConfig(), smooth=True)
    dr = naive_dr(bundle, ahrs_yaw_mounting(read_stpere(folder, estimate_dvl_mount=False)[0]).yaw_rad)
    rng = np.random.default_rng(0)
    print("\n## St Pere error budget (smoothed defaults and naive DR against the GPS)")
    print(
        "| window | est | rotation deg | scale | ATE se2 m | ATE sim2 m | GPS-DR walk m/sqrt(s) "
        "| ATE se2 of that walk alone m (10-90 %) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for wname, a, b in (("tuning 0-750 s", 0.0, 750.0), ("other 750-1500 s", 750.0, 1500.0)):
        m = (ref.t >= max(a, dr.t[0])) & (ref.t < min(b, dr.t[-1]))
        t, g = ref.t[m], ref.pos_n[m, :2]
        # per-axis random walk of GPS - DR from lags 10-60 s (its variogram grows as sqrt(lag): a white velocity error)
        r = g - np.column_stack([np.interp(t, dr.t, dr.pos_n[:, k]) for k in range(2)])
        lags = np.array([10.0, 20.0, 30.0, 60.0])
        v = [np.mean((r[np.searchsorted(t, t + L)[t + L <= t[-1]]] - r[t + L <= t[-1]]) ** 2) / 2.0 for L in lags]
        q = float(np.sqrt(np.polyfit(lags, v, 1)[0]))
        walk = []
        for _ in range(draws):
            e = np.cumsum(rng.standard_normal((t.size, 2)) * q * np.sqrt(np.diff(t, prepend=t[0]))[:, None], axis=0)
            walk.append(_fit2(g + e, g)[2])
        lo, hi = np.percentile(walk, [10, 90])
        for name, tr in (("smoothed", res.smoothed), ("naive DR", dr)):
            est = np.column_stack([np.interp(t, tr.t, tr.pos_n[:, k]) for k in range(2)])
            rot, sc, se2, sim2 = _fit2(est, g)
            print(
                f"| {wname} | {name} | {rot:+.2f} | {sc:.3f} | {se2:.2f} | {sim2:.2f} | {q:.3f} | "
                f"{np.median(walk):.2f} ({lo:.2f}-{hi:.2f}) |"
            )


def eva(folder: Path, repeat: int) -> None:
    import pandas as pd

    from auvnav.fusion import FusionConfig, run_filter
    from auvnav.io.roscsv import load_map, read_roscsv
    from auvnav.types import Mount

    t_ours, (bundle, report) = _best(lambda: read_roscsv(folder, "eva_auv"), repeat)
    files = ["EVA_VMES_IMU.txt", "EVA_VMES_DVL.txt", "EVA_VMES_PRESSURE.txt"]
    t_peer, _ = _best(lambda: [pd.read_csv(folder / f) for f in files], repeat)
    print(f"\n## EVA ({folder})")
    print(
        f"import: read_roscsv {t_ours * 1e3:.0f} ms, pandas.read_csv of the same 3 files {t_peer * 1e3:.0f} ms, "
        f"ratio ours/pandas {t_ours / t_peer:.2f} (ours also runs the DVL bottom-track and tilt checks)"
    )
    # what the DVL says about itself (auvnav.io.roscsv.bottom_track_check / dvl_yaw_from_tilt, in the report)
    chk, tilt = report.settings["dvl_bottom_check"], report.settings["dvl_tilt_yaw"]
    print(
        f"DVL (bottom-track record, {chk['n_used']} samples, all valid): velocity along the bottom plane of its four "
        f"beam ranges {chk['speed_along_m_s']:.3f} m/s, across it {chk['normal_velocity_m_s']:+.4f} m/s; "
        f"altitude {chk['altitude_change_m']:+.3f} m while the depth changed {chk['depth_change_m']:+.3f} m "
        f"(seabed below the DVL {chk['seabed_change_m']:+.3f} m): the vehicle moved "
        f"{chk['displacement_along_m']:.1f} m over the bottom"
    )
    print(
        f"DVL yaw in the IMU frame from the tilt both see: {tilt['yaw_deg']:+.1f} deg (R^2 {tilt['r2']:.2f}); "
        f"map mount yaw {bundle.meta.dvl.mount.rotation_rpy_deg[2]:g} deg, DVL time offset "
        f"{bundle.meta.dvl.mount.time_offset_s:+.3f} s (echo time field.dt2)"
    )
    # seabed depth under each beam footprint with the accelerometer's tilt: depth + r_i (u_i . g_d), g_d = R_db g_b
    from scipy.spatial.transform import Rotation

    from auvnav.io.roscsv import read_topic_csv

    m = load_map("eva_auv")
    topic = read_topic_csv(folder / m.dvl.file)
    ranges = np.column_stack([topic.numbers(c) for c in m.dvl.beam_ranges])
    a, az = math.radians(m.dvl.beam_angle_deg), np.radians(m.dvl.beam_azimuths_deg)
    u = np.column_stack([np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), np.full(az.size, math.cos(a))])
    f = bundle.imu.accel_b
    g_b = -f / np.linalg.norm(f, axis=1, keepdims=True)
    t_d = bundle.dvl.t
    g_at = np.column_stack(
        [np.interp(t_d, bundle.imu.t, np.convolve(g_b[:, k], np.ones(31) / 31, "same")) for k in range(3)]
    )
    dep = np.interp(t_d, bundle.depth.t, bundle.depth.depth)
    for yaw in (bundle.meta.dvl.mount.rotation_rpy_deg[2], 0.0):
        g_d = Rotation.from_euler("z", -yaw, degrees=True).apply(g_at)
        seabed = dep[:, None] + ranges * (g_d @ u.T)
        mean = seabed.mean(axis=1)
        first, last = mean[t_d <= t_d[0] + 8.0].mean(), mean[t_d >= t_d[-1] - 8.0].mean()
        print(
            f"seabed depth under the 4 footprints (accelerometer tilt, DVL yaw {yaw:g} deg): beams agree to "
            f"{np.ptp(seabed.mean(axis=0)):.3f} m (mean per beam), 4-beam mean {first:.3f} m in the first 8 s and "
            f"{last:.3f} m in the last ({last - first:+.3f} m)"
        )
    # the vehicle's controller and the DVL: 1-s means of the twelve thruster references against the DVL's y velocity
    motors = read_topic_csv(folder / "EVA_VMES_MOTORS.txt")
    t_m = (motors.stamps_ns("field.header.stamp") - int(bundle.meta.mission.start_unix_s) * 1_000_000_000) / 1e9
    refs = np.column_stack([motors.numbers(f"field.motor_refs{k}.ref") for k in range(12)])
    edges = np.arange(math.floor(t_d[0]), t_d[-1], 1.0)
    thrust = np.array([np.abs(refs[(t_m >= e) & (t_m < e + 1)]).sum(axis=1).mean() for e in edges])
    vy = np.array([bundle.dvl.vel_d[(t_d >= e) & (t_d < e + 1), 1].mean() for e in edges])
    ok = np.isfinite(thrust) & np.isfinite(vy)
    thrust, vy = thrust[ok], vy[ok]
    corr = {
        lag: float(
            np.corrcoef(thrust[max(0, -lag) : thrust.size - max(0, lag)], vy[max(0, lag) : vy.size - max(0, -lag)])[
                0, 1
            ]
        )
        for lag in (-2, -1, 0, 1, 2)
    }
    print(
        "thruster references vs DVL y velocity (1-s means, sum of |ref| of 12 thrusters): correlation "
        + ", ".join(f"{c:+.2f} at {lag:+d} s" for lag, c in corr.items())
        + f" (|ref| <= {np.abs(refs).max():.2f}: not saturated)"
    )
    ident = m.model_copy(update={"dvl": m.dvl.model_copy(update={"mount": Mount()})})
    b_ident, _ = read_roscsv(folder, ident)
    print(_row("estimator", "max |p-p0| m", "final |p-p0| m", "depth span m", "DVL acc/rej", w=16))
    for label, b, sensors in (
        ("fusion IMU+DVL+depth", bundle, None),
        ("same, DVL mount identity", b_ident, None),
        ("fusion IMU+depth (no DVL)", bundle, {"depth"}),
    ):
        res = run_filter(b, FusionConfig(), sensors=sensors)
        p = res.trajectory.pos_n
        d = np.linalg.norm(p[:, :2] - p[0, :2], axis=1)
        acc = f"{res.accepted.get('dvl', 0)}/{res.rejected.get('dvl', 0)}"
        print(_row(label.ljust(28), f"{d.max():.2f}", f"{d[-1]:.2f}", f"{np.ptp(p[:, 2]):.3f}", acc, w=16))
    v = bundle.dvl.vel_d
    print(
        f"DVL mean velocity in its frame {np.round(np.nanmean(v, axis=0), 3).tolist()} m/s over "
        f"{bundle.dvl.duration:.1f} s: {np.linalg.norm(np.nanmean(v[:, :2], axis=0)) * bundle.dvl.duration:.1f} m "
        "of horizontal motion according to the DVL; the 0.5 m hover target is not what these data show"
    )


def _subvo_path(folder: Path, height_m: float, hfov_deg: float) -> tuple:
    """Camera-only SE(2) path of the SUBVO frames for one assumed field of view and height."""
    import cv2
    from scipy.spatial.transform import Rotation

    from auvnav.io.images import read_image_folder
    from auvnav.types import AltimeterSamples, Mount, Trajectory
    from auvnav.vision import camera_relative_motions

    mask_rect = (0, 0, 180, 16)
    bundle, _ = read_image_folder(folder, mask=mask_rect, nominal_hfov_deg=hfov_deg)
    spec = bundle.meta.camera
    t = bundle.camera.t
    mask = np.ones((spec.height, spec.width), dtype=bool)
    mask[: mask_rect[3], : mask_rect[2]] = False
    alt = AltimeterSamples(t, np.full(len(t), height_m))
    R_level = Rotation.from_matrix(np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]))  # forward camera, c -> FRD

    def mounted(tilt_deg: float):
        ypr = (Rotation.from_euler("y", -tilt_deg, degrees=True) * R_level).as_euler("ZYX", degrees=True)
        return spec.model_copy(update={"mount": Mount(rotation_rpy_deg=(ypr[2], ypr[1], ypr[0]))})

    # pass 1 (any tilt: the homographies do not depend on it) -> the floor normal from each homography
    rel, rep = camera_relative_motions(bundle.camera, mounted(25.0), altimeter=alt, every=1, mask=mask)
    tilts = []
    for k in np.flatnonzero(rep.ok):
        _, Rs, _, Ns = cv2.decomposeHomographyMat(rep.H_21[k], spec.K)
        best = min(zip(Rs, Ns, strict=True), key=lambda rn: math.acos(max(-1.0, min(1.0, (np.trace(rn[0]) - 1) / 2))))
        n = best[1].ravel() * (1 if best[1].ravel()[1] >= 0 else -1)
        tilts.append(math.degrees(math.atan2(n[2], n[1])))
    tilt = float(np.median(tilts))
    t0 = time.perf_counter()  # the second pass is timed: the first one also pays for numba's compilation
    rel, rep = camera_relative_motions(bundle.camera, mounted(tilt), altimeter=alt, every=1, mask=mask)
    t_ours = time.perf_counter() - t0
    x = y = yaw = 0.0
    path = [(t[0], 0.0, 0.0)]
    for k in range(len(rel)):
        dx, dy, dyaw = rel.delta[k]
        x += math.cos(yaw) * dx - math.sin(yaw) * dy
        y += math.sin(yaw) * dx + math.cos(yaw) * dy
        yaw += dyaw
        path.append((rel.t1[k], x, y))
    p = np.array(path)
    est = Trajectory(p[:, 0], np.column_stack([p[:, 1], p[:, 2], np.zeros(len(p))]), name="camera")
    return bundle, est, rep, tilt, len(tilts), t_ours, mask


def subvo(folder: Path, height_m: float, hfov_deg: float, sweep: tuple[float, ...]) -> None:
    import cv2

    from auvnav.eval import evaluate

    bundle, est, rep, tilt, n_tilts, t_ours, mask = _subvo_path(folder, height_m, hfov_deg)
    t = bundle.camera.t

    # peer: OpenCV ORB + RANSAC findHomography on the same consecutive pairs
    orb = cv2.ORB_create(2000)
    t0 = time.perf_counter()
    n_ok = 0
    for i in range(len(t) - 1):
        a = cv2.imread(str(bundle.camera.path(i)), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(str(bundle.camera.path(i + 1)), cv2.IMREAD_GRAYSCALE)
        m8 = mask.astype(np.uint8) * 255
        ka, da = orb.detectAndCompute(a, m8)
        kb, db = orb.detectAndCompute(b, m8)
        if da is None or db is None:
            continue
        matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
        if len(matches) >= 8:
            pa = np.float32([ka[mm.queryIdx].pt for mm in matches])
            pb = np.float32([kb[mm.trainIdx].pt for mm in matches])
            H, inl = cv2.findHomography(pa, pb, cv2.RANSAC, 3.0)
            n_ok += int(H is not None and inl.sum() >= 8)
    t_peer = time.perf_counter() - t0

    ref = bundle.reference
    print(f"\n## SUBVO ({folder})")
    print(
        f"ASSUMED, not in the data: horizontal field of view {hfov_deg:g} deg (the shipped calibration is not "
        f"usable: fx 12572 px would be a 5.8 deg view) and camera height {height_m:g} m above the floor (nothing "
        "in the data gives it). MEASURED: the camera tilt, "
        f"{tilt:.1f} deg below horizontal (median floor normal of {n_tilts} pair homographies, "
        "cv2.decomposeHomographyMat). The height only scales the path: the sim3 row removes it, the unaligned row "
        "rests on it entirely."
    )
    print(
        f"pairs: {int(rep.ok.sum())} of {len(rep.ok)} registered; auvnav camera_relative_motions {t_ours:.1f} s, "
        f"OpenCV ORB+findHomography {t_peer:.1f} s ({n_ok} pairs with >= 8 inliers), ratio ours/OpenCV "
        f"{t_ours / t_peer:.1f}"
    )
    m = evaluate(est, ref, align="sim3").to_dict()
    m0 = evaluate(est, ref, align="none").to_dict()
    print(_row("alignment", "ATE m", "final err m", "GT path m", w=14))
    print(_row("sim3", f"{m['ate_m']:.3f}", f"{m['final_error_m']:.3f}", f"{ref.distance:.3f}", w=14))
    print(_row("none", f"{m0['ate_m']:.3f}", f"{m0['final_error_m']:.3f}", f"{ref.distance:.3f}", w=14))
    print(
        f"camera path {est.distance:.3f} m against the ground truth's {ref.distance:.3f} m: the ground truth's scale "
        f"implies a camera height of {height_m * ref.distance / est.distance:.2f} m for the {hfov_deg:g} deg view"
    )
    if sweep:
        print("sensitivity to the assumed field of view (same height; tilt re-measured for each):")
        print(_row("hfov deg", "tilt deg", "pairs ok", "sim3 ATE m", "implied h m", w=12))
        for fov in sweep:
            b2, e2, r2, tl2, _, _, _ = _subvo_path(folder, height_m, fov)
            ms = evaluate(e2, b2.reference, align="sim3").to_dict()
            h_imp = height_m * b2.reference.distance / e2.distance
            print(
                _row(
                    f"{fov:g}",
                    f"{tl2:.1f}",
                    f"{int(r2.ok.sum())}/{len(r2.ok)}",
                    f"{ms['ate_m']:.3f}",
                    f"{h_imp:.2f}",
                    w=12,
                )
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA, help="shared data folder")
    ap.add_argument(
        "--only", choices=("stpere", "stpere-table", "stpere-budget", "eva", "subvo"), help="run one data set"
    )
    ap.add_argument("--repeat", type=int, default=3, help="timing repetitions (best of)")
    ap.add_argument("--subvo-height-m", type=float, default=1.0, help="assumed camera height (scale is aligned)")
    ap.add_argument("--subvo-hfov-deg", type=float, default=70.0, help="assumed horizontal field of view, deg")
    ap.add_argument(
        "--subvo-fov-sweep",
        type=float,
        nargs="*",
        default=[50.0, 60.0, 80.0, 90.0],
        help="other fields of view to rerun for the sensitivity table (none: skip)",
    )
    a = ap.parse_args()
    if a.only in (None, "stpere", "stpere-table"):
        stpere_table(a.data / "stpere_marina")
    if a.only in (None, "stpere", "stpere-budget"):
        stpere_budget(a.data / "stpere_marina")
    if a.only in (None, "stpere"):
        stpere(a.data / "stpere_marina", a.repeat)
    if a.only in (None, "eva"):
        eva(a.data / "eva_auv", a.repeat)
    if a.only in (None, "subvo"):
        subvo(a.data / "subvo_pool", a.subvo_height_m, a.subvo_hfov_deg, tuple(a.subvo_fov_sweep))


if __name__ == "__main__":
    main()
