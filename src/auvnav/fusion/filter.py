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
15...      options  DVL scale (1), DVL misalignment (3), compass offset (1), depth bias (1), compass deviation
                    B, C, D, E (4), gyro scale (3), relative scales (one per source)
then       clones   (position, attitude) error copies at the start times of pending relative motions
=========  =======  ======================================================================

Propagation is one step per segment between *epochs* (the times of measurements and clone times; a gap longer
than ``max_segment_s`` is split into equal parts no longer than it) with the increments preintegrated for all
segments at once (:mod:`auvnav.ins.strapdown`), so the covariance is propagated at the aiding rate with the
segment's transition matrix, never per IMU sample.
Updates use the Joseph form (Bucy & Joseph 1968; Grewal & Andrews, *Kalman Filtering*, 4th ed., eq. 4.23); the
covariance is symmetrised after every update and its Cholesky factor checked every ``check_every`` epochs. The
error is fed back into the nominal state after every update and reset to zero (the reset Jacobian is taken as the
identity, a standard first-order approximation: Sola 2017 eq. 287). IMU biases are by default a turn-on constant
plus a random walk driven by the Gauss-Markov part's white noise ``2 sigma^2 / tau`` (one state per axis that never
decays; prior variance ``turn_on^2 + sigma^2``); ``bias_model = "gauss_markov"`` keeps the single first-order
Gauss-Markov state with the bias instability as steady-state sigma.

Relative motions ``(dx, dy, dyaw)`` between ``t0`` and ``t1`` are delayed-state measurements by stochastic
cloning (Roumeliotis & Burdick, "Stochastic cloning: a generalized framework for processing relative state
measurements", ICRA 2002): at ``t0`` the (position, attitude) error is copied into the state with its full
cross-covariance, at ``t1`` the measurement relates the clone and the current state, then the clone is dropped.

Late or out-of-order measurements: every stream is merged into one time-ordered buffer before the run, and a
relative motion whose ``t0`` lies in the past is served by its clone, so no measurement is used at a wrong time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from ..errors import EstimationError
from ..geometry import interp_rotations, interp_vectors
from ..ins import earth_rate_n, gravity_n, imu_in_body, preintegrate
from ..types import DvlSpec, ImuSpec, MissionBundle, MissionMeta, PositionFixes, RelativeMotions, Trajectory
from ..units import DEG, DEG_PER_HOUR, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, MG
from . import _kernel as K
from ._aot import kernels
from .config import FusionConfig
from .layout import dvl_scale_prior, eskf_layout, relative_scale_prior

__all__ = [
    "FusionResult",
    "InitialState",
    "Lockout",
    "SensorDiagnostics",
    "initial_state",
    "interpolate_trajectory",
    "run_filter",
]

F64 = NDArray[np.float64]
_I3 = np.eye(3)
ALL_SENSORS = frozenset(
    {
        "imu",
        "dvl",
        "depth",
        "heading",
        "attitude",
        "position",
        "zupt",
        "sonar",
        "camera",
        "sonar_loop",
        "camera_loop",
        "relative",
    }
)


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


@dataclass(frozen=True)
class SensorDiagnostics:
    """How one sensor's measurements fared in an estimator.

    Attributes
    ----------
    sensor : str
        Sensor (or relative-motion source) name.
    accepted : int
        Measurements used.
    gated : int
        Measurements the chi-square (or robust) gate refused.
    rejected : int
        All refusals (gated, outside the IMU span, no clone, singular).
    nis_mean : float
        Mean normalised innovation squared of the measurements considered (NaN when none).
    nis_dof_mean : float
        Mean degrees of freedom of those measurements (a consistent estimator has ``nis_mean`` close to it).
    reasons : dict of str to int
        Counts by reason (see :attr:`FusionResult.reasons`).
    """

    sensor: str
    accepted: int
    gated: int
    rejected: int
    nis_mean: float
    nis_dof_mean: float
    reasons: dict[str, int]


_LOCK_ACTIONS = {
    K.LK_LOST: "recovered_attitude_velocity",
    K.LK_VELOCITY: "recovered_velocity",
    K.LK_DROP: "dropped_inconsistent",
    K.LK_DEPTH: "recovered_depth",
    K.LK_TILT: "recovered_tilt",
    K.LK_BACK: "accepted_again",
}


@dataclass(frozen=True)
class Lockout:
    """One gate lock-out of a trusted aid, or the end of one (``action == "accepted_again"``).

    Attributes
    ----------
    t : float
        Time of the ``lockout_refusals``-th refusal in a row (or of the first acceptance after a drop), s.
    sensor : str
        ``"dvl"``, ``"depth"``, ``"heading"`` or ``"attitude"``.
    action : str
        ``"recovered_attitude_velocity"`` (yaw and velocity re-initialised from the aids: the filter was lost),
        ``"recovered_velocity"``, ``"recovered_depth"``, ``"recovered_tilt"``, ``"dropped_inconsistent"`` (the
        other aids agree with the filter, so the aid is refused until it agrees again) or ``"accepted_again"``.
    """

    t: float
    sensor: str
    action: str

    def to_dict(self) -> dict[str, float | str]:
        """JSON-ready form."""
        return {"t": self.t, "sensor": self.sensor, "action": self.action}


@dataclass(frozen=True, eq=False)
class FusionResult:
    """Output of every estimator backend (:func:`run_filter` is the ESKF one); :attr:`diagnostics` summarises
    the per-sensor counts and NIS.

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
        bottom lock (no measurement at all, not a rejection); ``"forced"`` counts measurements accepted without
        gating after ``gate_max_consecutive`` refusals in a row (recovery from a lost filter; they are in
        ``accepted``, not in ``rejected``).
    accel_bias_b, gyro_bias_b : ndarray, shape (N, 3)
        Filter bias estimates at the trajectory times (m/s^2, rad/s).
    options : dict of str to ndarray
        Optional states at the trajectory times: ``"dvl_scale"`` (N,), ``"dvl_misalignment"`` (N, 3) rad,
        ``"heading_offset"`` (N,) rad, ``"depth_bias"`` (N,) m, ``"compass_deviation"`` (N, 4) rad (B, C, D, E),
        ``"gyro_scale"`` (N, 3) (fraction), ``"<source>_scale"`` (N,) of each relative-motion source, for those
        configured.
    rejected_t : dict of str to ndarray
        Times of the measurements the chi-square gate refused, per sensor, s.
    initial : InitialState
        The start state and where it came from.
    epochs : int
        Number of filter epochs.
    lockouts : tuple of Lockout
        Gate lock-outs of the trusted aids and what the filter did (``config.lockout_refusals``); ``reasons``
        counts the measurements taken after a re-initialisation as ``"recovered"``.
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
    rejected_t: dict[str, F64] = field(default_factory=dict)
    initial: InitialState | None = None
    epochs: int = 0
    lockouts: tuple[Lockout, ...] = ()

    @property
    def diagnostics(self) -> dict[str, SensorDiagnostics]:
        """Per-sensor accepted / gated / rejected counts and NIS summary, whatever the backend."""
        out = {}
        for s in sorted(set(self.accepted) | set(self.rejected) | set(self.nis)):
            nis = np.asarray(self.nis.get(s, np.zeros(0)), dtype=np.float64)
            dof = np.asarray(self.nis_dof.get(s, np.zeros(0)), dtype=np.float64)
            fin = np.isfinite(nis)
            out[s] = SensorDiagnostics(
                sensor=s,
                accepted=int(self.accepted.get(s, 0)),
                gated=int(self.reasons.get(s, {}).get("gate", 0)),
                rejected=int(self.rejected.get(s, 0)),
                nis_mean=float(nis[fin].mean()) if fin.any() else math.nan,
                nis_dof_mean=float(dof[fin].mean()) if fin.any() else math.nan,
                reasons=dict(self.reasons.get(s, {})),
            )
        return out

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
    ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``, Groves 2013 eq. 5.101), yaw from the circular mean of the first
    second of compass headings, each turned back to the start by the gyro's yaw change (or the first AHRS yaw),
    the horizontal position at the origin, the down position from the first depth sample (minus the sensor's
    lever-arm term), and the velocity from the first valid DVL sample within 2 s (else zero).
    """
    imu = bundle.imu
    if imu is None:
        raise EstimationError("run_filter: the bundle has no IMU stream")
    t0 = float(imu.t[0])
    tr = bundle.truth
    if use_truth and tr is not None and tr.att is not None and len(tr) >= 2:
        j = int(np.clip(np.searchsorted(tr.t, t0), 1, len(tr) - 1))
        sl = slice(j - 1, j + 1)
        p = interp_vectors(tr.t[sl], tr.pos_n[sl], [t0], extrapolate=True)[0]
        if tr.vel_n is not None:
            v = interp_vectors(tr.t[sl], tr.vel_n[sl], [t0], extrapolate=True)[0]
        else:
            v = (tr.pos_n[j] - tr.pos_n[j - 1]) / (tr.t[j] - tr.t[j - 1])
        att = interp_rotations(tr.t[sl], tr.att[sl], [t0], extrapolate=True)[0]
        return InitialState(t0, p, v, att, "truth")
    src = []
    meta = bundle.meta
    imu_spec = meta.imu or ImuSpec()
    gyro, accel = imu_in_body(imu, imu_spec.mount.R_bs, imu_spec.mount.r_b)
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
        # coarse alignment: the compass samples of the first second, each turned back to t0 by the gyro's yaw
        # change (body rates through roll/pitch, Euler-rate kinematics), circular mean: noise / sqrt(n), no turn lag
        h = bundle.heading
        k = np.flatnonzero(h.t <= h.t[0] + 1.0)
        rate = (gyro[:, 1] * math.sin(roll) + gyro[:, 2] * math.cos(roll)) / math.cos(pitch)
        psi = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(imu.t))])
        dpsi = np.interp(h.t[k], imu.t, psi) - psi[0]
        yaw = float(np.angle(np.mean(np.exp(1j * (np.asarray(h.yaw)[k] - dpsi)))))
        src.append(f"heading (mean of {k.size} in 1 s)")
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


def _segment_grid(t: F64, max_s: float) -> F64:
    """Times that split each gap of the sorted epochs ``t`` longer than ``max_s`` into equal parts.

    Only the gaps are split, so that no added epoch falls a rounding away from a measurement's epoch (a regular
    grid from the first IMU sample drifts against the sensors' clocks and gave near-duplicate epochs, a few
    microseconds apart, in the output trajectory); an added epoch is at least ``max_s / 2`` from its neighbours.
    """
    gaps = np.diff(t)
    parts = np.maximum(np.ceil(gaps / max_s), 1.0).astype(np.int64)
    long = np.flatnonzero(parts > 1)
    extra = parts[long] - 1
    gap = np.repeat(long, extra)
    k = np.arange(1, extra.sum() + 1) - np.repeat(np.cumsum(extra) - extra, extra)
    return t[gap] + gaps[gap] * (k / parts[gap])


def run_filter(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    relative: list[RelativeMotions] | tuple[RelativeMotions, ...] = (),
    sensors: set[str] | frozenset[str] | None = None,
    smooth: bool = False,
    initial: InitialState | None = None,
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
        Also run the RTS smoother. It stores the filter history, three ``(n, n)`` float64 arrays per epoch (``n``
        the base state's size), and smooths into a fourth: 8 kB per epoch at ``n = 16`` (St Pere), 18 kB at
        ``n = 24`` (the simulated survey: 0.66 GB per hour at its 10 epochs/s).
    initial : InitialState, optional
        Start state at the first IMU time (default :func:`initial_state`: the truth's first sample, else the
        first heading/attitude/depth/DVL samples); its uncertainty is ``config.init_*``.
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
    gon = ispec.gyro_turn_on_bias_deg_h * DEG_PER_HOUR
    aon = ispec.accel_turn_on_bias_mg * MG
    if cfg.bias_model == "random_walk":
        # bias = turn-on constant + Gauss-Markov: one state per axis that never decays (the constant stays), prior
        # variance on^2 + sigma^2, driven by the Gauss-Markov's white noise 2 sigma^2 / tau as a random walk
        sbg0, sba0 = math.hypot(gon, sbg), math.hypot(aon, sba)
        q_bg, q_ba = 2.0 * sbg**2 / tau, 2.0 * sba**2 / tau
        tau_k = math.inf
    else:
        sbg0, sba0 = max(gon, sbg), max(aon, sba)
        q_bg = q_ba = 0.0
        tau_k = tau
    gyro_b, accel_b = imu_in_body(imu, ispec.mount.R_bs, ispec.mount.r_b)
    lat = None if meta.mission.origin_lat_deg is None else meta.mission.origin_lat_deg * DEG
    g_n = gravity_n(lat if cfg.latitude_gravity else None, meta.mission.origin_alt_m)
    om = earth_rate_n(lat) if (cfg.earth_rotation and lat is not None) else None
    if cfg.earth_rotation and lat is None:
        raise EstimationError("run_filter: fusion.earth_rotation needs mission.origin_lat_deg in mission.toml")

    # ---------------- state layout ----------------
    dev_decl = meta.heading.deviation_sigma_deg if meta.heading is not None else 0.0
    dev_sigma = cfg.compass_deviation_sigma_deg or (dev_decl if dev_decl > 0 else 1.0)
    gs_decl = ispec.gyro_scale_ppm
    gs_sigma = cfg.gyro_scale_sigma_ppm or (gs_decl if gs_decl > 0 else 200.0)
    layout = eskf_layout(
        meta,
        cfg,
        depth="depth" in use and bundle.depth is not None,
        heading="heading" in use and bundle.heading is not None,
        relative_sources=_relative_sources(relative, use),
        dvl="dvl" in use and bundle.dvl is not None,
    )
    i_s, i_mu, i_c = layout.start("dvl_scale"), layout.start("dvl_misalignment"), layout.start("heading_offset")
    i_db, i_dev, i_gs = layout.start("depth_bias"), layout.start("compass_deviation"), layout.start("gyro_scale")
    NB = layout.size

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
    pos = bundle.position if "position" in use else None
    if pos is not None:
        pos_i = np.flatnonzero(inside(pos.t, "position"))
        times.append(pos.t[pos_i])
    rel = [rm for rm in relative if len(rm) and (rm.source in use or "relative" in use)]
    rel_rows = []  # (t0, t1, delta, cov, source)
    for rm in rel:
        m = (rm.t0 >= t_start) & (rm.t1 <= t_end)
        if (~m).any():
            cnt.reason(rm.source, "outside_imu", int((~m).sum()))
        for j in np.flatnonzero(m):
            rel_rows.append((float(rm.t0[j]), float(rm.t1[j]), rm.delta[j], rm.cov[j], rm.source))
        times.append(rm.t0[m])
        times.append(rm.t1[m])
    # one scale-factor state per relative-motion source (sonar, camera), after the other options
    rs_sources = list(layout.relative_sources())
    rs_index = {src: layout.start(f"{src}_scale") for src in rs_sources}
    rs0 = min(rs_index.values()) if rs_index else NB
    rs1 = rs0 + len(rs_sources)
    zupt_t = np.zeros(0)
    if "zupt" in use:
        zupt_t = _stationary_times(imu.t, gyro_b, accel_b, float(g_n[2]), cfg)
        times.append(zupt_t)
    T = _merge_times(np.concatenate(times), 1e-6)
    T[0], T[-1] = t_start, t_end
    T = np.union1d(T, _segment_grid(T, cfg.max_segment_s))
    pre = preintegrate(imu, T, gyro_b=gyro_b, accel_b=accel_b)
    S = len(pre)

    # ---------------- one time-ordered event table ----------------
    def ep(t: F64) -> NDArray[np.int64]:
        return _epoch_index(T, np.asarray(t, dtype=np.float64))

    ev_e: list[NDArray[np.int64]] = []
    ev_ty: list[NDArray[np.int64]] = []
    ev_ix: list[NDArray[np.int64]] = []

    def add(epochs: NDArray[np.int64], typ: int, idx: NDArray[np.int64]) -> None:
        ev_e.append(np.asarray(epochs, np.int64))
        ev_ty.append(np.full(len(epochs), typ, np.int64))
        ev_ix.append(np.asarray(idx, np.int64))

    z3 = np.zeros((1, 3))
    dvl_z, dvl_valid = z3, np.ones((1, 3), bool)
    dvl_sig = (0.01, 0.0)
    r_bd_a, R_bd_a = np.zeros(3), _I3.copy()
    if dvl is not None:
        add(ep(dvl.t[dvl_i]), K.EV_DVL, dvl_i)
        dvl_z, dvl_valid = np.ascontiguousarray(dvl.vel_d), np.ascontiguousarray(dvl.valid)
        dvl_z = np.where(dvl_valid, dvl_z, 0.0)
        dvl_sig = (dspec.sigma_m_s * cfg.dvl_sigma_scale, dspec.sigma_per_speed * cfg.dvl_sigma_scale)
        r_bd_a, R_bd_a = np.asarray(r_bd, np.float64), np.ascontiguousarray(R_bd0)
        npart = int((~dvl_valid[dvl_i].all(axis=1)).sum())
        if npart:
            cnt.reason("dvl", "partial_lock", npart)
    dep_z, sd_, r_dep_a = np.zeros(1), 0.02, np.zeros(3)
    if dep is not None:
        add(ep(dep.t[dep_i]), K.EV_DEPTH, dep_i)
        dep_z, sd_, r_dep_a = np.ascontiguousarray(dep.depth), sd, np.asarray(r_dep, np.float64)
    hdg_z, sh_ = np.zeros(1), 1.0
    if hdg is not None:
        add(ep(hdg.t[hdg_i]), K.EV_HEADING, hdg_i)
        hdg_z, sh_ = np.ascontiguousarray(hdg.yaw), sh
    att_rp, att_yaw, srp_, say_ = np.zeros((1, 2)), np.zeros(1), 1.0, 1.0
    if att is not None:
        add(ep(att.t[att_i]), K.EV_ATT, att_i)
        att_rp, att_yaw = np.ascontiguousarray(att.rpy[:, :2]), np.ascontiguousarray(att.rpy[:, 2])
        srp_, say_ = s_rp, s_ay
        if att_yaw_on := (hdg is None):
            yi = att_i[np.isfinite(att.rpy[att_i, 2])]
            add(ep(att.t[yi]), K.EV_ATT_YAW, yi)
        del att_yaw_on
    if zupt_t.size:
        add(ep(zupt_t), K.EV_ZUPT, np.arange(zupt_t.size))
    pos_z, pos_cov, pos_m, r_pos = _position_inputs(pos, meta, cfg)
    if pos is not None:
        add(ep(pos.t[pos_i]), K.EV_POS, pos_i)
    # relative motions: one clone per distinct start epoch
    nr = len(rel_rows)
    rel_delta = np.zeros((max(nr, 1), 3))
    rel_cov = np.tile(np.eye(3), (max(nr, 1), 1, 1))
    rel_clone = np.zeros(max(nr, 1), np.int64)
    rel_src = [row[4] for row in rel_rows]
    clone_of_epoch: dict[int, int] = {}
    uses: list[int] = []
    rel_keep = []
    if nr:
        e0s = ep(np.array([row[0] for row in rel_rows]))
        e1s = ep(np.array([row[1] for row in rel_rows]))
        for r_i, row in enumerate(rel_rows):
            rel_delta[r_i] = row[2]
            rel_cov[r_i] = row[3]
            e0, e1 = int(e0s[r_i]), int(e1s[r_i])
            if e1 <= e0:
                cnt.reason(row[4], "too_short")
                continue
            if e0 not in clone_of_epoch:
                clone_of_epoch[e0] = len(uses)
                uses.append(0)
            cid = clone_of_epoch[e0]
            uses[cid] += 1
            rel_clone[r_i] = cid
            rel_keep.append(r_i)
        keep = np.array(rel_keep, np.int64)
        if keep.size:
            add(e1s[keep], K.EV_REL, keep)
            ce = np.array(sorted(clone_of_epoch), np.int64)
            add(ce, K.EV_CLONE, np.array([clone_of_epoch[int(e)] for e in ce], np.int64))
    clone_uses = np.array(uses if uses else [0], np.int64)
    rel_sidx = np.array([rs_index.get(row[4], -1) for row in rel_rows] or [-1], np.int64)
    src_names = sorted({row[4] for row in rel_rows})
    rel_src_id = np.array([src_names.index(row[4]) for row in rel_rows] or [0], np.int64)
    if ev_e:
        ev_epoch = np.concatenate(ev_e)
        ev_type = np.concatenate(ev_ty)
        ev_idx = np.concatenate(ev_ix)
        o = np.lexsort((ev_idx, ev_type, ev_epoch))
        ev_epoch, ev_type, ev_idx = ev_epoch[o], ev_type[o], ev_idx[o]
    else:
        ev_epoch = ev_type = ev_idx = np.zeros(0, np.int64)
    nE = ev_epoch.size

    thr = np.array([np.inf] + [float(chi2.ppf(cfg.gate_probability, m)) for m in range(1, 16)])

    # ---------------- initial state ----------------
    init = initial if initial is not None else initial_state(bundle, use_truth=cfg.init_from_truth)
    P = np.zeros((NB, NB))
    P[0:3, 0:3] = np.eye(3) * cfg.init_pos_sigma_m**2
    P[3:6, 3:6] = np.eye(3) * cfg.init_vel_sigma_m_s**2
    P[6, 6] = P[7, 7] = (cfg.init_tilt_sigma_deg * DEG) ** 2
    P[8, 8] = (cfg.init_yaw_sigma_deg * DEG) ** 2
    P[9:12, 9:12] = np.eye(3) * sba0**2
    P[12:15, 12:15] = np.eye(3) * sbg0**2
    if i_s >= 0:
        P[i_s, i_s] = dvl_scale_prior(meta, cfg) ** 2
    if i_mu >= 0:
        P[i_mu : i_mu + 3, i_mu : i_mu + 3] = np.eye(3) * (cfg.dvl_misalignment_sigma_deg * DEG) ** 2
    if i_c >= 0:
        P[i_c, i_c] = (cfg.heading_offset_sigma_deg * DEG) ** 2
    if i_db >= 0:
        P[i_db, i_db] = cfg.depth_bias_sigma_m**2
    if i_dev >= 0:
        P[i_dev : i_dev + 4, i_dev : i_dev + 4] = np.eye(4) * (dev_sigma * DEG) ** 2
    if i_gs >= 0:
        P[i_gs : i_gs + 3, i_gs : i_gs + 3] = np.eye(3) * (gs_sigma * 1e-6) ** 2
    for src, q in rs_index.items():
        P[q, q] = relative_scale_prior(src, cfg) ** 2

    Q1 = np.zeros((NB, NB))
    Q1[3:6, 3:6] = np.eye(3) * sa**2
    Q1[6:9, 6:9] = np.eye(3) * sg**2
    Q1[9:12, 9:12] = np.eye(3) * q_ba
    Q1[12:15, 12:15] = np.eye(3) * q_bg
    if i_c >= 0 and meta.heading is not None:
        # the compass offset wanders (magnetic disturbance): a random walk of mission.toml's PSD, rad^2/s
        Q1[i_c, i_c] = (meta.heading.offset_rw_deg_sqrt_h * DEG) ** 2 / 3600.0
    Q2 = np.zeros((NB, NB))
    Q2[0:3, 3:6] = Q2[3:6, 0:3] = np.eye(3) * sa**2 / 2.0
    Q3 = np.zeros((NB, NB))
    Q3[0:3, 0:3] = np.eye(3) * sa**2 / 3.0
    Qb = np.zeros((NB, NB))
    Qb[9:12, 9:12] = np.eye(3) * sba**2
    Qb[12:15, 12:15] = np.eye(3) * sbg**2
    qa, qw = cfg.gap_accel_sigma**2, cfg.gap_rate_sigma**2
    Qg1 = np.zeros((NB, NB))
    Qg1[3:6, 3:6] = np.eye(3) * qa
    Qg1[6:9, 6:9] = np.eye(3) * qw
    Qg2 = np.zeros((NB, NB))
    Qg2[0:3, 3:6] = Qg2[3:6, 0:3] = np.eye(3) * qa / 2.0
    Qg3 = np.zeros((NB, NB))
    Qg3[0:3, 0:3] = np.eye(3) * qa / 3.0

    # ---------------- outputs ----------------
    out_p = np.empty((S + 1, 3))
    out_v = np.empty((S + 1, 3))
    out_R = np.empty((S + 1, 3, 3))
    out_ba = np.empty((S + 1, 3))
    out_bg = np.empty((S + 1, 3))
    out_P = np.empty((S + 1, 9, 9))
    out_opt = np.zeros((S + 1, 13))
    # mean measured body rate of each segment (rad/s), for the gyro scale-factor states
    wbar = np.zeros((S, 3))
    if i_gs >= 0:
        wbar = Rotation.from_matrix(pre.dR).as_rotvec() / np.maximum(pre.dt, 1e-12)[:, None]
    out_rs = np.zeros((S + 1, max(rs1 - rs0, 1)))
    ev_nis = np.full(max(nE, 1), np.nan)
    ev_status = np.full(max(nE, 1), K.ST_SKIPPED, np.int64)
    hs = S + 1 if smooth else 1
    h_Pp = np.zeros((hs, NB, NB))
    h_Pm = np.zeros((hs, NB, NB))
    h_Phi = np.zeros((max(hs - 1, 1), NB, NB))
    h_xm = np.zeros((hs, 12))
    h_Rm = np.zeros((hs, 3, 3))
    h_xo = np.zeros((hs, max(NB - 15, 1)))
    lock_k = np.zeros(256, np.int64)
    lock_ty = np.zeros(256, np.int64)
    lock_act = np.zeros(256, np.int64)
    lock_cnt = np.zeros(1, np.int64)
    rc = _call_fixed(
        kernels().filter_loop,
        pre.dt,
        pre.dR,
        pre.dv,
        pre.dp,
        pre.J_Rg,
        pre.J_va,
        pre.J_vg,
        pre.J_pa,
        pre.J_pg,
        pre.gyro,
        pre.max_interval > cfg.imu_gap_s,
        np.asarray(g_n, np.float64),
        np.zeros(3) if om is None else np.asarray(om, np.float64),
        om is not None,
        float(tau_k),
        Q1,
        Q2,
        Q3,
        Qb,
        Qg1,
        Qg2,
        Qg3,
        np.asarray(init.pos_n, np.float64),
        np.asarray(init.vel_n, np.float64),
        np.ascontiguousarray(init.att.as_matrix()),
        P,
        i_s,
        i_mu,
        i_c,
        i_db,
        i_dev,
        i_gs,
        np.ascontiguousarray(wbar),
        ev_epoch,
        ev_type,
        ev_idx,
        dvl_z,
        dvl_valid,
        float(dvl_sig[0]),
        float(dvl_sig[1]),
        r_bd_a,
        R_bd_a,
        dep_z,
        float(sd_),
        r_dep_a,
        hdg_z,
        float(sh_),
        att_rp,
        att_yaw,
        float(srp_),
        float(say_),
        float(cfg.zupt_sigma_m_s),
        pos_z,
        pos_cov,
        pos_m,
        r_pos,
        rel_delta,
        rel_cov,
        rel_clone,
        clone_uses,
        rel_sidx,
        rel_src_id,
        rs0,
        rs1,
        thr,
        bool(cfg.gate),
        int(cfg.gate_max_consecutive),
        int(cfg.lockout_refusals),
        T,
        int(cfg.check_every),
        bool(smooth),
        out_p,
        out_v,
        out_R,
        out_ba,
        out_bg,
        out_P,
        out_opt,
        out_rs,
        ev_nis,
        ev_status,
        h_Pp,
        h_Pm,
        h_Phi,
        h_xm,
        h_Rm,
        h_xo,
        lock_k,
        lock_ty,
        lock_act,
        lock_cnt,
    )
    if rc < 0:
        raise EstimationError(f"run_filter: covariance lost positive definiteness at t = {T[-rc - 1]:.3f} s")
    # ---------------- counts ----------------
    names = {
        K.EV_DVL: "dvl",
        K.EV_DEPTH: "depth",
        K.EV_HEADING: "heading",
        K.EV_ATT: "attitude",
        K.EV_ATT_YAW: "heading",
        K.EV_ZUPT: "zupt",
        K.EV_POS: "position",
    }
    why = {
        K.ST_GATE: "gate",
        K.ST_SINGULAR: "singular",
        K.ST_NO_CLONE: "no_clone",
        K.ST_FORCED: "forced",
        K.ST_RECOVERED: "recovered",
    }
    rej_t: dict[str, list[float]] = {}
    if nE:
        dof = np.where(ev_type == K.EV_ATT, 2, np.where((ev_type == K.EV_REL) | (ev_type == K.EV_ZUPT), 3, 1))
        isd = ev_type == K.EV_DVL
        dof[isd] = dvl_valid[ev_idx[isd]].sum(axis=1)
        isp = ev_type == K.EV_POS
        dof[isp] = pos_m[ev_idx[isp]]
        rel_src_a = np.array(rel_src if rel_src else [""], dtype=object)
        for ty in np.unique(ev_type):
            if ty == K.EV_CLONE:
                continue
            sel = ev_type == ty
            if ty == K.EV_REL:
                srcs = rel_src_a[ev_idx[sel]]
                groups = [(str(sname), srcs == sname) for sname in np.unique(srcs)]
            else:
                groups = [(names[int(ty)], np.ones(int(sel.sum()), bool))]
            idx_ty = np.flatnonzero(sel)
            for sensor, gmask in groups:
                ii = idx_ty[gmask]
                fin = ii[np.isfinite(ev_nis[ii])]
                cnt.nis.setdefault(sensor, []).extend(ev_nis[fin].tolist())
                cnt.nis_t.setdefault(sensor, []).extend(T[ev_epoch[fin]].tolist())
                cnt.dof.setdefault(sensor, []).extend(dof[fin].tolist())
                stt = ev_status[ii]
                gated = ii[stt == K.ST_GATE]
                if gated.size:
                    rej_t.setdefault(sensor, []).extend(T[ev_epoch[gated]].tolist())
                nok = int(((stt == K.ST_OK) | (stt == K.ST_FORCED) | (stt == K.ST_RECOVERED)).sum())
                if nok:
                    cnt.accepted[sensor] = cnt.accepted.get(sensor, 0) + nok
                for code, label in why.items():
                    c = int((stt == code).sum())
                    if c:
                        cnt.reason(sensor, label, c)
        # keep the NIS records of each sensor in time order (heading may come from two streams)
        for sensor in cnt.nis_t:
            o = np.argsort(np.asarray(cnt.nis_t[sensor]), kind="stable")
            cnt.nis_t[sensor] = list(np.asarray(cnt.nis_t[sensor])[o])
            cnt.nis[sensor] = list(np.asarray(cnt.nis[sensor])[o])
            cnt.dof[sensor] = list(np.asarray(cnt.dof[sensor])[o])
    hist = None
    if smooth:
        hist = {"Pp": h_Pp, "Pm": h_Pm, "Phi": h_Phi, "xm": h_xm, "Rm": h_Rm, "xo": h_xo[:, : NB - 15]}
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
        from .smoother import clone_history, rts_smooth

        clones = clone_history(
            ev_epoch, ev_type, ev_idx, ev_status, rel_clone, clone_uses, rel_delta, rel_cov, rel_sidx, S + 1
        )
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
            clones=clones,
            name=name + "_smoothed",
        )
    sc = meta.heading.offset_sigma_deg * DEG if meta.heading is not None else 0.0
    if hdg is not None and pos is None and i_c < 0 and sc > 0:
        traj = _consider_heading_offset(traj, sc)
        smoothed = None if smoothed is None else _consider_heading_offset(smoothed, sc)
    options: dict[str, F64] = {}
    if i_s >= 0:
        options["dvl_scale"] = out_opt[:, 0].copy()
    if i_mu >= 0:
        options["dvl_misalignment"] = out_opt[:, 1:4].copy()
    if i_c >= 0:
        options["heading_offset"] = out_opt[:, 4].copy()
    if i_db >= 0:
        options["depth_bias"] = out_opt[:, 5].copy()
    if i_dev >= 0:
        options["compass_deviation"] = out_opt[:, 6:10].copy()
    if i_gs >= 0:
        options["gyro_scale"] = out_opt[:, 10:13].copy()
    for i, src in enumerate(rs_sources):
        options[f"{src}_scale"] = out_rs[:, i].copy()
    # first-seen order, not a set: run.json comes out the same on every run
    sensors_seen = tuple(dict.fromkeys([*cnt.accepted, *cnt.reasons, *cnt.nis]))
    rejected = {
        s: sum(
            c
            for why, c in cnt.reasons.get(s, {}).items()
            if why not in ("no_lock", "partial_lock", "forced", "recovered")
        )
        for s in sensors_seen
    }
    nlk = min(int(lock_cnt[0]), lock_k.size)
    lockouts = tuple(
        Lockout(float(T[lock_k[i]]), names[int(lock_ty[i])], _LOCK_ACTIONS[int(lock_act[i])]) for i in range(nlk)
    )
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
        rejected_t={k: np.sort(np.asarray(x)) for k, x in rej_t.items()},
        initial=init,
        epochs=S + 1,
        lockouts=lockouts,
    )


def _consider_heading_offset(traj: Trajectory, sigma: float) -> Trajectory:
    """Covariances with an unestimated constant compass offset of one-sigma ``sigma`` (rad): a consider parameter
    (Schmidt 1966). A yaw error ``c`` held since the start turns the displacement ``d = p - p_0`` into
    ``delta p = c (-d_y, d_x, 0)``, so the position covariance gains ``sigma^2 u u^T`` with ``u = (-d_y, d_x, 0)``,
    and the yaw variance ``sigma^2`` (a trajectory keeps no position-yaw cross term); the estimate is unchanged."""
    d = traj.pos_n - traj.pos_n[:1]
    u = np.column_stack([-d[:, 1], d[:, 0], np.zeros(len(d))])
    s2 = sigma * sigma
    pos_cov = None if traj.pos_cov_n is None else traj.pos_cov_n + s2 * np.einsum("ni,nj->nij", u, u)
    att_cov = None
    if traj.att_cov is not None:
        att_cov = np.array(traj.att_cov)
        att_cov[:, 2, 2] += s2
    return dataclasses.replace(traj, pos_cov_n=pos_cov, att_cov=att_cov)


def _fixed(a: Any) -> Any:
    """One numba type per argument whatever the sensors: C-contiguous, aligned, writable arrays (a bundle's arrays
    are read-only, the stand-ins of absent sensors are not: numba would compile one kernel per combination) and
    plain Python scalars."""
    if isinstance(a, np.ndarray):
        return np.require(a, requirements=("C", "A", "W"))
    if isinstance(a, (bool, np.bool_)):
        return bool(a)
    if isinstance(a, (int, np.integer)):
        return int(a)
    if isinstance(a, (float, np.floating)):
        return float(a)
    return a


def _call_fixed(fn: Any, *args: Any) -> Any:
    """``fn(*args)`` with every argument normalised by :func:`_fixed` (the compiled kernels' one signature)."""
    return fn(*(_fixed(a) for a in args))


def _position_inputs(pos: PositionFixes | None, meta: MissionMeta, cfg: FusionConfig) -> tuple[F64, F64, Any, F64]:
    """Kernel inputs of the position fixes: values (N, 3) (0 where absent), covariances scaled by
    ``position_sigma_scale``^2, the dimension of each fix (2 or 3) and the lever arm; one dummy row without fixes."""
    if pos is None:
        return np.zeros((1, 3)), np.tile(np.eye(3), (1, 1, 1)), np.full(1, 3, np.int64), np.zeros(3)
    z = np.where(np.isfinite(pos.pos_n), pos.pos_n, 0.0)
    cov = np.array(pos.cov_n) * cfg.position_sigma_scale**2
    m = np.where(pos.horizontal_only, 2, 3).astype(np.int64)
    r = meta.position.mount.r_b if meta.position is not None else np.zeros(3)
    return z, cov, m, np.array(r, dtype=np.float64)


def _relative_sources(relative: list[RelativeMotions] | tuple[RelativeMotions, ...], use: set[str]) -> list[str]:
    """Sources of the relative motions that feed the filter (non-empty and selected)."""
    return sorted({rm.source for rm in relative if len(rm) and (rm.source in use or "relative" in use)})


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
