"""Error-state (indirect, feedback) Kalman filter: INS propagation corrected by DVL, depth, heading, AHRS, ZUPT
and relative-motion (stochastic-cloning) updates, with per-sensor chi-square gating.

State and error state (Groves 2013, Section 14.2; Sola, "Quaternion kinematics for the error-state Kalman
filter", 2017, Section 7):

=========  =======  ======================================================================
index      name     error
=========  =======  ======================================================================
0:3        ``p``    position error in ``n``, m
3:6        ``v``    velocity error in ``n``, m/s
6:9        ``att``  attitude error, small rotation in ``n`` (``R_true = Exp(phi) R``), rad
9:12       ``ba``   accelerometer bias error (subtracted from the output), m/s^2
12:15      ``bg``   gyro bias error (subtracted from the output), rad/s
15...      options  DVL scale factor (1), DVL misalignment (3), compass offset (1), as configured
then       clones   (position, attitude) error copies at the start times of pending relative motions
=========  =======  ======================================================================

Propagation is one step per segment between *epochs* (the times of measurements, clone times and a regular grid of
``max_segment_s``) with the increments preintegrated for all segments at once (:mod:`auvnav.ins.strapdown`), so
the covariance is propagated at the aiding rate with the segment's transition matrix, never per IMU sample.
Updates use the Joseph form (Bucy & Joseph 1968; Grewal & Andrews, *Kalman Filtering*, 4th ed., eq. 4.23); the
covariance is symmetrised after every update and its Cholesky factor checked every ``check_every`` epochs. The
error is fed back into the nominal state after every update and reset to zero (the reset Jacobian is taken as the
identity, a standard first-order approximation: Sola 2017 eq. 287). Bias errors are first-order Gauss-Markov with
the mission's bias instability as steady-state sigma and its correlation time.

Relative motions ``(dx, dy, dyaw)`` between ``t0`` and ``t1`` are delayed-state measurements by stochastic
cloning (Roumeliotis & Burdick, "Stochastic cloning: a generalized framework for processing relative state
measurements", ICRA 2002): at ``t0`` the (position, attitude) error is copied into the state with its full
cross-covariance, at ``t1`` the measurement relates the clone and the current state, then the clone is dropped.

Late or out-of-order measurements: every stream is merged into one time-ordered buffer before the run, and a
relative motion whose ``t0`` lies in the past is served by its clone, so no measurement is used at a wrong time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from ..errors import EstimationError
from ..geometry import interp_rotations, interp_vectors, skew, wrap_angle
from ..ins import earth_rate_n, gravity_n, imu_in_body, preintegrate
from ..ins.strapdown import exp_so3
from ..sensors.jacobians import depth_model, dvl_model, heading_model, relative_motion_model, roll_pitch_model
from ..types import DvlSpec, ImuSpec, MissionBundle, RelativeMotions, Trajectory
from ..units import DEG, DEG_PER_HOUR, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, MG
from .config import FusionConfig

__all__ = ["FusionResult", "InitialState", "initial_state", "interpolate_trajectory", "run_filter"]

F64 = NDArray[np.float64]
_I3 = np.eye(3)
ALL_SENSORS = frozenset({"imu", "dvl", "depth", "heading", "attitude", "zupt", "sonar", "camera", "relative"})


@dataclass(frozen=True, eq=False)
class InitialState:
    """Where the filter starts: time, state and how it was found.

    Attributes
    ----------
    t : float
        Start time, s.
    pos_n, vel_n : ndarray, shape (3,)
        Position (m) and velocity (m/s) in ``n``.
    att : Rotation
        Attitude ``R_nb``.
    source : str
        ``"truth"`` or a description of the sensors used.
    """

    t: float
    pos_n: F64
    vel_n: F64
    att: Rotation
    source: str


@dataclass(frozen=True, eq=False)
class FusionResult:
    """Output of :func:`run_filter`.

    Attributes
    ----------
    trajectory : Trajectory
        Causal filter estimate at every epoch, with position, velocity and attitude covariances.
    smoothed : Trajectory or None
        Rauch-Tung-Striebel smoothed estimate at the same times (when ``smooth=True``).
    nis : dict of str to ndarray
        Normalised innovation squared of every measurement considered, per sensor (rejected ones included).
    nis_t : dict of str to ndarray
        Times of the ``nis`` entries, s.
    nis_dof : dict of str to ndarray
        Degrees of freedom of each ``nis`` entry.
    accepted : dict of str to int
        Measurements used, per sensor.
    rejected : dict of str to int
        Measurements refused, per sensor (chi-square gate, outside the IMU span, no clone).
    reasons : dict of str to dict of str to int
        Why, per sensor: ``"gate"``, ``"outside_imu"``, ``"no_clone"``; ``"no_lock"`` counts DVL samples without
        bottom lock (no measurement at all, not a rejection).
    accel_bias_b, gyro_bias_b : ndarray, shape (N, 3)
        Filter bias estimates at the trajectory times (m/s^2, rad/s).
    options : dict of str to ndarray
        Optional states at the trajectory times: ``"dvl_scale"`` (N,), ``"dvl_misalignment"`` (N, 3) rad,
        ``"heading_offset"`` (N,) rad, for those configured.
    initial : InitialState
        The start state and where it came from.
    epochs : int
        Number of filter epochs.
    """

    trajectory: Trajectory
    smoothed: Trajectory | None
    nis: dict[str, F64]
    nis_t: dict[str, F64]
    nis_dof: dict[str, NDArray[np.int64]]
    accepted: dict[str, int]
    rejected: dict[str, int]
    reasons: dict[str, dict[str, int]]
    accel_bias_b: F64
    gyro_bias_b: F64
    options: dict[str, F64] = field(default_factory=dict)
    initial: InitialState | None = None
    epochs: int = 0

    def at(self, t: ArrayLike, *, smoothed: bool = False) -> Trajectory:
        """The estimate interpolated at extra times ``t`` (M,), s; the estimate itself is never changed."""
        traj = self.smoothed if smoothed and self.smoothed is not None else self.trajectory
        return interpolate_trajectory(traj, t)


def interpolate_trajectory(traj: Trajectory, t: ArrayLike) -> Trajectory:
    """Linear (position, velocity, covariances) and slerp (attitude) interpolation of ``traj`` at ``t`` (M,), s.

    Times outside the trajectory hold the end values.
    """
    tq = np.atleast_1d(np.asarray(t, dtype=np.float64))

    def lin(a: F64 | None) -> F64 | None:
        if a is None:
            return None
        flat = a.reshape(a.shape[0], -1)
        return interp_vectors(traj.t, flat, tq, extrapolate=True).reshape((tq.size,) + a.shape[1:])

    att = None if traj.att is None else interp_rotations(traj.t, traj.att, tq, extrapolate=True)
    return Trajectory(
        tq,
        lin(traj.pos_n),
        att,
        vel_n=lin(traj.vel_n),
        pos_cov_n=lin(traj.pos_cov_n),
        vel_cov_n=lin(traj.vel_cov_n),
        att_cov=lin(traj.att_cov),
        name=traj.name,
    )


def initial_state(bundle: MissionBundle, *, use_truth: bool = True) -> InitialState:
    """Initial navigation state at the first IMU time.

    From the truth's first sample when the bundle has a truth and ``use_truth``; otherwise roll and pitch from the
    first AHRS sample (or by levelling the mean specific force of the first second: ``roll = atan2(-f_y, -f_z)``,
    ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``, Groves 2013 eq. 5.101), yaw from the first heading (or AHRS yaw),
    the horizontal position at the origin, the down position from the first depth sample (minus the sensor's
    lever-arm term), and the velocity from the first valid DVL sample within 2 s (else zero).
    """
    imu = bundle.imu
    if imu is None:
        raise EstimationError("run_filter: the bundle has no IMU stream")
    t0 = float(imu.t[0])
    tr = bundle.truth
    if use_truth and tr is not None and tr.att is not None and len(tr) >= 2:
        p = interp_vectors(tr.t, tr.pos_n, [t0], extrapolate=True)[0]
        if tr.vel_n is not None:
            v = interp_vectors(tr.t, tr.vel_n, [t0], extrapolate=True)[0]
        else:
            v = (tr.pos_n[1] - tr.pos_n[0]) / (tr.t[1] - tr.t[0])
        att = interp_rotations(tr.t, tr.att, [t0], extrapolate=True)[0]
        return InitialState(t0, p, v, att, "truth")
    src = []
    meta = bundle.meta
    imu_spec = meta.imu or ImuSpec()
    gyro, accel = imu_in_body(imu, imu_spec.mount.R_bs)
    yaw = None
    if bundle.attitude is not None:
        roll, pitch = float(bundle.attitude.rpy[0, 0]), float(bundle.attitude.rpy[0, 1])
        src.append("attitude roll/pitch")
        if np.isfinite(bundle.attitude.rpy[0, 2]):
            yaw = float(bundle.attitude.rpy[0, 2])
    else:
        sel = imu.t <= t0 + 1.0
        f = accel[sel].mean(axis=0)
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        src.append("levelled accelerometer")
    if bundle.heading is not None:
        yaw = float(bundle.heading.yaw[0])
        src.append("heading")
    elif yaw is not None:
        src.append("attitude yaw")
    else:
        yaw = 0.0
        src.append("yaw 0 (no compass)")
    att = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    R = att.as_matrix()
    p = np.zeros(3)
    if bundle.depth is not None:
        r = meta.depth.mount.r_b if meta.depth is not None else np.zeros(3)
        p[2] = float(bundle.depth.depth[0]) - float((R @ r)[2])
        src.append("depth")
    v = np.zeros(3)
    if bundle.dvl is not None:
        ok = np.flatnonzero(bundle.dvl.valid.all(axis=1) & (bundle.dvl.t <= t0 + 2.0))
        if ok.size:
            spec = meta.dvl or DvlSpec()
            v = R @ (spec.mount.R_bs.as_matrix() @ bundle.dvl.vel_d[ok[0]])
            src.append("dvl")
    return InitialState(t0, p, v, att, ", ".join(src))


class _Counter:
    def __init__(self) -> None:
        self.accepted: dict[str, int] = {}
        self.reasons: dict[str, dict[str, int]] = {}
        self.nis: dict[str, list[float]] = {}
        self.nis_t: dict[str, list[float]] = {}
        self.dof: dict[str, list[int]] = {}

    def reason(self, sensor: str, why: str, n: int = 1) -> None:
        d = self.reasons.setdefault(sensor, {})
        d[why] = d.get(why, 0) + n

    def ok(self, sensor: str) -> None:
        self.accepted[sensor] = self.accepted.get(sensor, 0) + 1

    def record(self, sensor: str, t: float, nis: float, dof: int) -> None:
        self.nis.setdefault(sensor, []).append(nis)
        self.nis_t.setdefault(sensor, []).append(t)
        self.dof.setdefault(sensor, []).append(dof)


def _epoch_index(t_epochs: F64, t: F64) -> NDArray[np.int64]:
    """Index of the epoch nearest to each time ``t`` (epochs contain every measurement time)."""
    j = np.clip(np.searchsorted(t_epochs, t), 1, t_epochs.size - 1)
    return np.where(np.abs(t_epochs[j - 1] - t) <= np.abs(t_epochs[j] - t), j - 1, j)


def _merge_times(t: F64, tol: float) -> F64:
    t = np.unique(t)
    if t.size < 2:
        return t
    keep = np.concatenate([[True], np.diff(t) > tol])
    return t[keep]


def run_filter(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    relative: list[RelativeMotions] | tuple[RelativeMotions, ...] = (),
    sensors: set[str] | frozenset[str] | None = None,
    smooth: bool = False,
    name: str = "fusion",
) -> FusionResult:
    """Run the error-state filter over a mission bundle (paper Section IV, Fig. 1, and beyond).

    Parameters
    ----------
    bundle : MissionBundle
        Needs ``imu``; uses ``dvl``, ``depth``, ``heading``, ``attitude`` where present and selected. Noise
        figures and mountings come from ``bundle.meta`` (defaults of :mod:`auvnav.types.mission` when a section
        is missing).
    config : FusionConfig, optional
        Filter settings (defaults when None).
    relative : sequence of RelativeMotions
        Relative-motion measurements (sonar, camera); each is used when its ``source`` (or ``"relative"``) is in
        ``sensors``.
    sensors : set of str, optional
        Aiding sensors to use among ``{"dvl", "depth", "heading", "attitude", "zupt", "sonar", "camera",
        "relative"}``; None uses every stream present (ZUPT only when ``config.zupt``).
    smooth : bool
        Also run the RTS smoother (stores the filter history: about 5 kB per epoch).
    name : str
        Name of the output trajectory.

    Returns
    -------
    FusionResult

    Raises
    ------
    EstimationError
        No IMU, or the covariance lost positive definiteness.
    """
    cfg = config or FusionConfig()
    imu = bundle.imu
    if imu is None or len(imu) < 2:
        raise EstimationError("run_filter: the bundle has no IMU stream (at least 2 samples are needed)")
    meta = bundle.meta
    use = set(ALL_SENSORS - {"zupt"} | ({"zupt"} if cfg.zupt else set())) if sensors is None else set(sensors)
    cnt = _Counter()
    t_start, t_end = float(imu.t[0]), float(imu.t[-1])

    # ---------------- noise and mountings ----------------
    ispec = meta.imu or ImuSpec()
    sg = ispec.gyro_arw_deg_sqrt_h * DEG_PER_SQRT_H * cfg.noise_scale
    sa = ispec.accel_vrw_m_s_sqrt_h * M_PER_S_PER_SQRT_H * cfg.noise_scale
    sbg = max(ispec.gyro_bias_instability_deg_h * DEG_PER_HOUR, 1e-9)
    sba = max(ispec.accel_bias_instability_mg * MG, 1e-9)
    tau = ispec.bias_correlation_time_s
    sbg0 = max(ispec.gyro_turn_on_bias_deg_h * DEG_PER_HOUR, sbg)
    sba0 = max(ispec.accel_turn_on_bias_mg * MG, sba)
    gyro_b, accel_b = imu_in_body(imu, ispec.mount.R_bs)
    lat = None if meta.mission.origin_lat_deg is None else meta.mission.origin_lat_deg * DEG
    g_n = gravity_n(lat if cfg.latitude_gravity else None, meta.mission.origin_alt_m)
    om = earth_rate_n(lat) if (cfg.earth_rotation and lat is not None) else None
    if cfg.earth_rotation and lat is None:
        raise EstimationError("run_filter: fusion.earth_rotation needs mission.origin_lat_deg in mission.toml")

    # ---------------- state layout ----------------
    n = 15
    i_s = i_mu = i_c = -1
    if cfg.estimate_dvl_scale:
        i_s, n = n, n + 1
    if cfg.estimate_dvl_misalignment:
        i_mu, n = n, n + 3
    if cfg.estimate_heading_offset:
        i_c, n = n, n + 1
    NB = n

    # ---------------- measurement streams -> epoch times ----------------
    times = [np.array([t_start, t_end])]

    def inside(t: F64, sensor: str) -> NDArray[np.bool_]:
        m = (t >= t_start) & (t <= t_end)
        if (~m).any():
            cnt.reason(sensor, "outside_imu", int((~m).sum()))
        return m

    dvl = bundle.dvl if "dvl" in use else None
    if dvl is not None:
        anyv = dvl.valid.any(axis=1)
        if (~anyv).any():
            cnt.reason("dvl", "no_lock", int((~anyv).sum()))
        m = inside(dvl.t, "dvl") & anyv
        dvl_i = np.flatnonzero(m)
        times.append(dvl.t[dvl_i])
        dspec = meta.dvl or DvlSpec()
        r_bd = dspec.mount.r_b
        R_bd0 = dspec.mount.R_bs.as_matrix()
    dep = bundle.depth if "depth" in use else None
    if dep is not None:
        dep_i = np.flatnonzero(inside(dep.t, "depth"))
        times.append(dep.t[dep_i])
        sd = (meta.depth.sigma_m if meta.depth else 0.02) * cfg.depth_sigma_scale
        r_dep = meta.depth.mount.r_b if meta.depth else np.zeros(3)
    hdg = bundle.heading if "heading" in use else None
    if hdg is not None:
        hdg_i = np.flatnonzero(inside(hdg.t, "heading"))
        times.append(hdg.t[hdg_i])
        sh = (meta.heading.sigma_deg if meta.heading else 1.0) * DEG * cfg.heading_sigma_scale
    att = bundle.attitude if ("attitude" in use and cfg.use_attitude) else None
    if att is not None:
        att_i = np.flatnonzero(inside(att.t, "attitude"))
        times.append(att.t[att_i])
        aspec = meta.attitude
        s_rp = (aspec.sigma_deg if aspec else 0.2) * DEG
        s_ay = (aspec.yaw_sigma_deg if aspec else 1.0) * DEG * cfg.heading_sigma_scale
        att_yaw = hdg is None
    rel: list[RelativeMotions] = []
    for rm in relative:
        if len(rm) and (rm.source in use or "relative" in use):
            rel.append(rm)
    rel_rows = []  # (t0, t1, delta, cov, source)
    for rm in rel:
        m = (rm.t0 >= t_start) & (rm.t1 <= t_end)
        if (~m).any():
            cnt.reason(rm.source, "outside_imu", int((~m).sum()))
        for j in np.flatnonzero(m):
            rel_rows.append((float(rm.t0[j]), float(rm.t1[j]), rm.delta[j], rm.cov[j], rm.source))
        times.append(rm.t0[m])
        times.append(rm.t1[m])
    zupt_t = np.zeros(0)
    if "zupt" in use:
        zupt_t = _stationary_times(imu.t, gyro_b, accel_b, float(g_n[2]), cfg)
        times.append(zupt_t)
    tt = np.concatenate(times)
    span = t_end - t_start
    nseg = max(1, int(math.ceil(span / cfg.max_segment_s)))
    times.append(np.linspace(t_start, t_end, nseg + 1))
    T = _merge_times(np.concatenate([tt] + times[-1:]), 1e-6)
    T[0], T[-1] = t_start, t_end
    pre = preintegrate(imu, T, gyro_b=gyro_b, accel_b=accel_b)
    S = len(pre)

    # per-epoch event lists, as sorted epoch indices
    def ep(t: F64) -> NDArray[np.int64]:
        return _epoch_index(T, t)

    ev_dvl = ep(dvl.t[dvl_i]) if dvl is not None else np.zeros(0, np.int64)
    ev_dep = ep(dep.t[dep_i]) if dep is not None else np.zeros(0, np.int64)
    ev_hdg = ep(hdg.t[hdg_i]) if hdg is not None else np.zeros(0, np.int64)
    ev_att = ep(att.t[att_i]) if att is not None else np.zeros(0, np.int64)
    ev_zupt = ep(zupt_t)
    has_dvl = np.zeros(S + 1, bool)
    has_dvl[ev_dvl] = True
    any_ev = np.zeros(S + 1, bool)
    for e in (ev_dvl, ev_dep, ev_hdg, ev_att, ev_zupt):
        any_ev[e] = True
    rel_by_t1: dict[int, list[int]] = {}
    clone_at: dict[int, int] = {}  # epoch -> number of rows needing a clone there
    rel_ep0 = []
    for r, row in enumerate(rel_rows):
        e0, e1 = int(ep(np.array([row[0]]))[0]), int(ep(np.array([row[1]]))[0])
        rel_ep0.append(e0)
        if e1 <= e0:
            cnt.reason(row[4], "too_short")
            continue
        rel_by_t1.setdefault(e1, []).append(r)
        clone_at[e0] = clone_at.get(e0, 0) + 1
        any_ev[e0] = any_ev[e1] = True

    thr = {m: float(chi2.ppf(cfg.gate_probability, m)) for m in range(1, 16)}

    # ---------------- initial state ----------------
    init = initial_state(bundle, use_truth=cfg.init_from_truth)
    p = np.array(init.pos_n, dtype=np.float64)
    v = np.array(init.vel_n, dtype=np.float64)
    R = init.att.as_matrix()
    ba = np.zeros(3)
    bg = np.zeros(3)
    dvl_s = 0.0
    R_bd = R_bd0.copy() if dvl is not None else _I3.copy()
    hoff = 0.0
    P = np.zeros((NB, NB))
    P[0:3, 0:3] = np.eye(3) * cfg.init_pos_sigma_m**2
    P[3:6, 3:6] = np.eye(3) * cfg.init_vel_sigma_m_s**2
    P[6, 6] = P[7, 7] = (cfg.init_tilt_sigma_deg * DEG) ** 2
    P[8, 8] = (cfg.init_yaw_sigma_deg * DEG) ** 2
    P[9:12, 9:12] = np.eye(3) * sba0**2
    P[12:15, 12:15] = np.eye(3) * sbg0**2
    if i_s >= 0:
        P[i_s, i_s] = cfg.dvl_scale_sigma**2
    if i_mu >= 0:
        P[i_mu : i_mu + 3, i_mu : i_mu + 3] = np.eye(3) * (cfg.dvl_misalignment_sigma_deg * DEG) ** 2
    if i_c >= 0:
        P[i_c, i_c] = (cfg.heading_offset_sigma_deg * DEG) ** 2

    # clones: list of [epoch, p0, R0, remaining uses]; their errors sit at NB + 6 * position
    clones: list[list] = []

    # ---------------- outputs ----------------
    out_p = np.empty((S + 1, 3))
    out_v = np.empty((S + 1, 3))
    out_R = np.empty((S + 1, 3, 3))
    out_ba = np.empty((S + 1, 3))
    out_bg = np.empty((S + 1, 3))
    out_P = np.empty((S + 1, 9, 9))
    out_opt = np.zeros((S + 1, 5))
    hist = None
    if smooth:
        hist = {
            "Pp": np.empty((S + 1, NB, NB)),
            "Pm": np.empty((S + 1, NB, NB)),
            "Phi": np.empty((S, NB, NB)),
            "xm": np.empty((S + 1, 12)),
            "Rm": np.empty((S + 1, 3, 3)),
            "xo": np.zeros((S + 1, NB - 15)),
        }

    def store(k: int) -> None:
        out_p[k], out_v[k], out_R[k], out_ba[k], out_bg[k] = p, v, R, ba, bg
        out_P[k] = st["P"][0:9, 0:9]
        if i_s >= 0:
            out_opt[k, 0] = dvl_s
        if i_mu >= 0:
            out_opt[k, 1:4] = Rotation.from_matrix(R_bd0.T @ R_bd).as_rotvec()
        if i_c >= 0:
            out_opt[k, 4] = hoff
        if hist is not None:
            hist["Pp"][k] = st["P"][:NB, :NB]
            xo = []
            if i_s >= 0:
                xo.append([dvl_s])
            if i_mu >= 0:
                xo.append(out_opt[k, 1:4])
            if i_c >= 0:
                xo.append([hoff])
            if xo:
                hist["xo"][k] = np.concatenate(xo)

    # Closures over the mutable state use a small namespace for speed and clarity.
    st = {"P": P}

    def correct(dx: F64) -> None:
        nonlocal p, v, R, ba, bg, dvl_s, R_bd, hoff
        p = p + dx[0:3]
        v = v + dx[3:6]
        R = exp_so3(dx[6:9]) @ R
        ba = ba + dx[9:12]
        bg = bg + dx[12:15]
        if i_s >= 0:
            dvl_s += dx[i_s]
        if i_mu >= 0:
            R_bd = R_bd @ exp_so3(dx[i_mu : i_mu + 3])
        if i_c >= 0:
            hoff += dx[i_c]
        for c, cl in enumerate(clones):
            o = NB + 6 * c
            cl[1] = cl[1] + dx[o : o + 3]
            cl[2] = exp_so3(dx[o + 3 : o + 6]) @ cl[2]

    def update(sensor: str, t: float, r: F64, H: F64, Rm: F64) -> bool:
        P = st["P"]
        PHt = P @ H.T
        Sm = H @ PHt + Rm
        try:
            L = np.linalg.cholesky(Sm)
        except np.linalg.LinAlgError:
            cnt.reason(sensor, "singular")
            return False
        y = np.linalg.solve(L, r)
        nis = float(y @ y)
        m = r.shape[0]
        cnt.record(sensor, t, nis, m)
        if cfg.gate and nis > thr[m]:
            cnt.reason(sensor, "gate")
            return False
        K = np.linalg.solve(Sm, PHt.T).T
        A = -K @ H
        A[np.diag_indices_from(A)] += 1.0
        P = A @ P @ A.T + K @ Rm @ K.T
        st["P"] = 0.5 * (P + P.T)
        correct(K @ r)
        cnt.ok(sensor)
        return True

    Q1 = np.zeros((NB, NB))
    Q1[3:6, 3:6] = np.eye(3) * sa**2
    Q1[6:9, 6:9] = np.eye(3) * sg**2
    Q2 = np.zeros((NB, NB))
    Q2[0:3, 3:6] = Q2[3:6, 0:3] = np.eye(3) * sa**2 / 2.0
    Q3 = np.zeros((NB, NB))
    Q3[0:3, 0:3] = np.eye(3) * sa**2 / 3.0
    Qb = np.zeros((NB, NB))
    Qb[9:12, 9:12] = np.eye(3) * sba**2
    Qb[12:15, 12:15] = np.eye(3) * sbg**2
    Qg1 = np.zeros((NB, NB))
    Qg1[3:6, 3:6] = np.eye(3) * cfg.gap_accel_sigma**2
    Qg1[6:9, 6:9] = np.eye(3) * cfg.gap_rate_sigma**2
    Qg3 = np.zeros((NB, NB))
    Qg3[0:3, 0:3] = np.eye(3) * cfg.gap_accel_sigma**2 / 3.0
    Qg2 = np.zeros((NB, NB))
    Qg2[0:3, 3:6] = Qg2[3:6, 0:3] = np.eye(3) * cfg.gap_accel_sigma**2 / 2.0
    Phi = np.eye(NB)
    om_x = skew(om) if om is not None else None
    iD = iH = iA = iZ = 0
    nD, nH, nA, nZ = ev_dep.size, ev_hdg.size, ev_att.size, ev_zupt.size
    iV, nV = 0, ev_dvl.size
    dvl_pos = {int(e): int(j) for e, j in zip(ev_dvl, dvl_i, strict=True)} if dvl is not None else {}
    store(0)
    if hist is not None:
        hist["Pm"][0] = st["P"][:NB, :NB]
        hist["Rm"][0] = R
        hist["xm"][0] = np.concatenate([p, v, ba, bg])
    # clones requested at epoch 0
    if 0 in clone_at:
        _add_clone(st, clones, 0, p, R, clone_at[0], NB)
    gap_thr = cfg.imu_gap_s
    for k in range(S):
        # ---- propagate over segment k ----
        dt = pre.dt[k]
        R0 = R
        dRb = pre.dR[k] @ exp_so3(pre.J_Rg[k] @ bg)
        dvn = R0 @ (pre.dv[k] + pre.J_va[k] @ ba + pre.J_vg[k] @ bg)
        dpn = R0 @ (pre.dp[k] + pre.J_pa[k] @ ba + pre.J_pg[k] @ bg)
        R = R0 @ dRb
        v1 = v + g_n * dt + dvn
        p = p + v * dt + (0.5 * dt * dt) * g_n + dpn
        if om is not None:
            R = exp_so3(-om * dt) @ R
            v1 = v1 - 2.0 * np.cross(om, v + 0.5 * (g_n * dt + dvn)) * dt - 0.5 * np.cross(om, dvn) * dt
            p = p - np.cross(om, v) * dt * dt
        v = v1
        e = math.exp(-dt / tau)
        ba = ba * e
        bg = bg * e
        Phi[0:3, 3:6] = _I3 * dt
        Phi[0:3, 6:9] = -skew(dpn)
        Phi[0:3, 9:12] = R0 @ pre.J_pa[k]
        Phi[0:3, 12:15] = R0 @ pre.J_pg[k]
        Phi[3:6, 6:9] = -skew(dvn)
        Phi[3:6, 9:12] = R0 @ pre.J_va[k]
        Phi[3:6, 12:15] = R0 @ pre.J_vg[k]
        Phi[6:9, 12:15] = R @ pre.J_Rg[k]
        Phi[9:12, 9:12] = _I3 * e
        Phi[12:15, 12:15] = _I3 * e
        if om_x is not None:
            Phi[3:6, 3:6] = _I3 - 2.0 * om_x * dt
            Phi[6:9, 6:9] = _I3 - om_x * dt
        Q = Q1 * dt + Q2 * (dt * dt) + Q3 * (dt * dt * dt) + Qb * (1.0 - e * e)
        if pre.max_interval[k] > gap_thr:
            Q = Q + Qg1 * dt + Qg2 * (dt * dt) + Qg3 * (dt * dt * dt)
        P = st["P"]
        if P.shape[0] == NB:
            P = Phi @ P @ Phi.T + Q
        else:
            Pxx = Phi @ P[:NB, :NB] @ Phi.T + Q
            Pxc = Phi @ P[:NB, NB:]
            P = P.copy()
            P[:NB, :NB] = Pxx
            P[:NB, NB:] = Pxc
            P[NB:, :NB] = Pxc.T
        st["P"] = P
        k1 = k + 1
        tk = float(T[k1])
        if hist is not None:
            hist["Phi"][k] = Phi
            hist["Pm"][k1] = P[:NB, :NB]
            hist["Rm"][k1] = R
            hist["xm"][k1] = np.concatenate([p, v, ba, bg])
        # ---- updates at epoch k + 1 ----
        if any_ev[k1]:
            nT = st["P"].shape[0]
            if has_dvl[k1]:
                j = dvl_pos[k1]
                valid = dvl.valid[j]
                w_b = pre.gyro[k1] - bg
                h, Hv, Ha, Hbg, Hs, Hmu = dvl_model(v, R, w_b, r_bd, R_bd, dvl_s)
                z = dvl.vel_d[j]
                sig = dspec.sigma_m_s + dspec.sigma_per_speed * float(np.linalg.norm(h))
                sig *= cfg.dvl_sigma_scale
                H = np.zeros((3, nT))
                H[:, 3:6] = Hv
                H[:, 6:9] = Ha
                H[:, 12:15] = Hbg
                if i_s >= 0:
                    H[:, i_s] = Hs
                if i_mu >= 0:
                    H[:, i_mu : i_mu + 3] = Hmu
                rr = z - h
                if not valid.all():
                    H = H[valid]
                    rr = rr[valid]
                    cnt.reason("dvl", "partial_lock")
                update("dvl", tk, rr, H, np.eye(rr.shape[0]) * sig * sig)
                iV += 1
            while iD < nD and ev_dep[iD] == k1:
                h, Hp, Ha = depth_model(p, R, r_dep)
                H = np.zeros((1, st["P"].shape[0]))
                H[0, 0:3] = Hp
                H[0, 6:9] = Ha
                update("depth", tk, np.array([dep.depth[dep_i[iD]] - h]), H, np.array([[sd * sd]]))
                iD += 1
            while iH < nH and ev_hdg[iH] == k1:
                h, Ha = heading_model(R, hoff)
                H = np.zeros((1, st["P"].shape[0]))
                H[0, 6:9] = Ha
                if i_c >= 0:
                    H[0, i_c] = 1.0
                r1 = float(wrap_angle(hdg.yaw[hdg_i[iH]] - h))
                update("heading", tk, np.array([r1]), H, np.array([[sh * sh]]))
                iH += 1
            while iA < nA and ev_att[iA] == k1:
                jj = att_i[iA]
                rp, Ha = roll_pitch_model(R)
                H = np.zeros((2, st["P"].shape[0]))
                H[:, 6:9] = Ha
                rr = wrap_angle(att.rpy[jj, :2] - rp)
                update("attitude", tk, rr, H, np.eye(2) * s_rp * s_rp)
                if att_yaw and np.isfinite(att.rpy[jj, 2]):
                    h, Ha = heading_model(R, hoff)
                    H = np.zeros((1, st["P"].shape[0]))
                    H[0, 6:9] = Ha
                    if i_c >= 0:
                        H[0, i_c] = 1.0
                    r1 = float(wrap_angle(att.rpy[jj, 2] - h))
                    update("heading", tk, np.array([r1]), H, np.array([[s_ay * s_ay]]))
                iA += 1
            while iZ < nZ and ev_zupt[iZ] == k1:
                H = np.zeros((3, st["P"].shape[0]))
                H[:, 3:6] = _I3
                update("zupt", tk, -v, H, np.eye(3) * cfg.zupt_sigma_m_s**2)
                iZ += 1
            if k1 in rel_by_t1:
                for r_i in rel_by_t1[k1]:
                    t0r, t1r, delta, cov, src = rel_rows[r_i]
                    e0 = rel_ep0[r_i]
                    ci = next((c for c, cl in enumerate(clones) if cl[0] == e0), -1)
                    if ci < 0:
                        cnt.reason(src, "no_clone")
                        continue
                    cl = clones[ci]
                    h, H0p, H0a, H1p, H1a = relative_motion_model(cl[1], cl[2], p, R)
                    H = np.zeros((3, st["P"].shape[0]))
                    o = NB + 6 * ci
                    H[:, o : o + 3] = H0p
                    H[:, o + 3 : o + 6] = H0a
                    H[:, 0:3] = H1p
                    H[:, 6:9] = H1a
                    rr = np.asarray(delta) - h
                    rr[2] = float(wrap_angle(rr[2]))
                    update(src, tk, rr, H, np.asarray(cov))
                    cl[3] -= 1
                # drop clones no longer needed
                for ci in range(len(clones) - 1, -1, -1):
                    if clones[ci][3] <= 0:
                        _drop_clone(st, clones, ci, NB)
            if k1 in clone_at:
                _add_clone(st, clones, k1, p, R, clone_at[k1], NB)
            del nT
        if k1 % cfg.check_every == 0 or k1 == S:
            _check_pd(st["P"], tk)
        P = st["P"]
        store(k1)
    _ = iV, nV

    rpy_att = Rotation.from_matrix(out_R)
    traj = Trajectory(
        T.copy(),
        out_p,
        rpy_att,
        vel_n=out_v,
        pos_cov_n=out_P[:, 0:3, 0:3],
        vel_cov_n=out_P[:, 3:6, 3:6],
        att_cov=out_P[:, 6:9, 6:9],
        name=name,
    )
    smoothed = None
    if hist is not None:
        from .smoother import rts_smooth

        smoothed = rts_smooth(
            T,
            out_p,
            out_v,
            out_R,
            out_ba,
            out_bg,
            hist["xo"],
            hist["Pp"],
            hist["Pm"],
            hist["Phi"],
            hist["xm"],
            hist["Rm"],
            name=name + "_smoothed",
        )
    options: dict[str, F64] = {}
    if i_s >= 0:
        options["dvl_scale"] = out_opt[:, 0].copy()
    if i_mu >= 0:
        options["dvl_misalignment"] = out_opt[:, 1:4].copy()
    if i_c >= 0:
        options["heading_offset"] = out_opt[:, 4].copy()
    sensors_seen = set(cnt.accepted) | set(cnt.reasons) | set(cnt.nis)
    rejected = {
        s: sum(c for why, c in cnt.reasons.get(s, {}).items() if why not in ("no_lock", "partial_lock"))
        for s in sensors_seen
    }
    return FusionResult(
        trajectory=traj,
        smoothed=smoothed,
        nis={s: np.asarray(x) for s, x in cnt.nis.items()},
        nis_t={s: np.asarray(x) for s, x in cnt.nis_t.items()},
        nis_dof={s: np.asarray(x, dtype=np.int64) for s, x in cnt.dof.items()},
        accepted={s: cnt.accepted.get(s, 0) for s in sensors_seen},
        rejected=rejected,
        reasons={s: dict(cnt.reasons.get(s, {})) for s in sensors_seen},
        accel_bias_b=out_ba,
        gyro_bias_b=out_bg,
        options=options,
        initial=init,
        epochs=S + 1,
    )


def _add_clone(st: dict, clones: list, epoch: int, p: F64, R: F64, uses: int, NB: int) -> None:
    P = st["P"]
    n = P.shape[0]
    idx = np.r_[0:3, 6:9]
    Pn = np.empty((n + 6, n + 6))
    Pn[:n, :n] = P
    Pn[n:, :n] = P[idx, :]
    Pn[:n, n:] = P[:, idx]
    Pn[n:, n:] = P[np.ix_(idx, idx)]
    st["P"] = Pn
    clones.append([epoch, p.copy(), R.copy(), uses])


def _drop_clone(st: dict, clones: list, ci: int, NB: int) -> None:
    o = NB + 6 * ci
    keep = np.r_[0:o, o + 6 : st["P"].shape[0]]
    st["P"] = st["P"][np.ix_(keep, keep)]
    del clones[ci]


def _check_pd(P: F64, t: float) -> None:
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise EstimationError(f"run_filter: covariance lost positive definiteness at t = {t:.3f} s") from None
    if not np.all(np.isfinite(P)):
        raise EstimationError(f"run_filter: covariance is not finite at t = {t:.3f} s")


def _stationary_times(t: F64, gyro: F64, accel: F64, g: float, cfg: FusionConfig) -> F64:
    """End times of IMU windows of ``zupt_window_s`` in which the vehicle is stationary (rates and |f| steady)."""
    if t.size < 2:
        return np.zeros(0)
    edges = np.arange(t[0], t[-1], cfg.zupt_window_s)
    if edges.size < 2:
        return np.zeros(0)
    b = np.searchsorted(edges, t, side="right") - 1
    wn = np.linalg.norm(gyro, axis=1)
    fn = np.abs(np.linalg.norm(accel, axis=1) - g)
    nb = edges.size
    wmax = np.zeros(nb)
    fmax = np.zeros(nb)
    np.maximum.at(wmax, b, wn)
    np.maximum.at(fmax, b, fn)
    ok = (wmax < cfg.zupt_gyro_threshold) & (fmax < cfg.zupt_accel_threshold)
    ends = edges + cfg.zupt_window_s
    ok &= ends <= t[-1]
    return ends[ok]
