"""Estimators for logs without an IMU: DVL dead reckoning with propagated covariance, and a relative-motion chain.

Both register themselves as backends of :mod:`auvnav.fusion.backends` (``"dead_reckoning"``,
``"relative_chain"``) and return the one result type :class:`~auvnav.fusion.FusionResult`.

``dead_reckoning``
    A Kalman filter on position, the DVL scale factor and the compass heading error (deviation coefficients B, C,
    D, E when mission.toml declares ``heading.deviation_sigma_deg``, else a constant offset of prior
    ``heading_offset_sigma_deg``), driven by the DVL velocity rotated into ``n`` by the compass heading (or the
    AHRS yaw) and the AHRS roll/pitch: between DVL samples ``p += R v_b dt``; the covariance grows through those
    systematic states and by ``dt^2 (R S_v R^T + J S_att J^T)`` with ``J = -[R v_b]_x`` (the attitude-error
    Jacobian of :mod:`auvnav.sensors`), ``S_v`` the DVL noise of mission.toml and ``S_att`` the
    compass/AHRS noise. Depth samples and position fixes correct it (chi-square gated like the ESKF, with its
    ``gate_max_consecutive`` lock-out recovery: after that many refusals in a row the next one is taken
    ungated and counted ``forced``; a forced position fix re-localises the position on it); during lost
    bottom lock the last body-frame velocity is held (turned with the compass) and ``gap_accel_sigma`` inflates
    its uncertainty. Without a gyro the
    DVL lever-arm term uses the compass yaw rate.
``relative_chain``
    The relative motions of one front end (sonar or camera odometry, rows whose ``t0`` is the previous ``t1``)
    composed in SE(2) from the start pose, the covariance compounded with the composition Jacobians; across a gap
    (pairs that did not register) the pose is held and its uncertainty grows (``init_vel_sigma_m_s`` times the
    gap, ``init_yaw_sigma_deg``); the down coordinate from the depth sensor when there is one (else 0). Loop
    closures are not used by the chain.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from ..errors import EstimationError
from ..geometry import interp_vectors, se2_compose
from ..sensors.position import position_model
from ..types import AttitudeSpec, DepthSpec, HeadingSpec, Trajectory
from ..units import DEG
from .backends import register_backend
from .baselines import _attitude_at, _dvl_in_n
from .config import FusionConfig
from .filter import FusionResult, InitialState, _Counter
from .layout import dvl_scale_prior
from .problem import EstimationProblem

__all__ = ["dead_reckoning_backend", "relative_chain_backend"]

F64 = NDArray[np.float64]


class _Tally(_Counter):
    """The filter's per-sensor counters, plus the gate's refusal times and its run of refusals per sensor."""

    def __init__(self) -> None:
        super().__init__()
        self.gated_t: dict[str, list[float]] = {}
        self.consec: dict[str, int] = {}

    def gate_on(self, s: str, cfg: FusionConfig) -> bool:
        """Gate this sensor's next measurement, unless ``gate_max_consecutive`` refusals in a row came before."""
        return cfg.gate and self.consec.get(s, 0) < cfg.gate_max_consecutive

    def seen(self, s: str, t: float, nis: float, dof: int, ok: bool, *, forced: bool = False) -> None:
        self.record(s, t, nis, dof)
        if ok:
            self.ok(s)
            self.consec[s] = 0
            if forced:
                self.reason(s, "forced")
        else:
            self.reason(s, "gate")
            self.gated_t.setdefault(s, []).append(t)
            self.consec[s] = self.consec.get(s, 0) + 1

    def used(self, s: str, n: int) -> None:
        self.accepted[s] = self.accepted.get(s, 0) + n

    def result(
        self, traj: Trajectory, initial: InitialState | None, smoothed: Trajectory | None = None
    ) -> FusionResult:
        names = set(self.accepted) | set(self.reasons) | set(self.nis)
        n = len(traj)
        return FusionResult(
            trajectory=traj,
            smoothed=smoothed,
            nis={s: np.asarray(v) for s, v in self.nis.items()},
            nis_t={s: np.asarray(v) for s, v in self.nis_t.items()},
            nis_dof={s: np.asarray(v, dtype=np.int64) for s, v in self.dof.items()},
            accepted={s: self.accepted.get(s, 0) for s in names},
            rejected={
                s: sum(c for why, c in self.reasons.get(s, {}).items() if why not in ("no_lock", "forced", "gap"))
                for s in names
            },
            reasons={s: dict(self.reasons.get(s, {})) for s in names},
            accel_bias_b=np.zeros((n, 3)),
            gyro_bias_b=np.zeros((n, 3)),
            rejected_t={s: np.asarray(v) for s, v in self.gated_t.items()},
            initial=initial,
            epochs=n,
        )


def _kf(P: F64, x: F64, H: F64, r: F64, Rm: F64, thr: float, gate: bool) -> tuple[bool, float, F64, F64]:
    S = H @ P @ H.T + Rm
    nis = float(r @ np.linalg.solve(S, r))
    if gate and nis > thr:
        return False, nis, x, P
    K = np.linalg.solve(S, H @ P).T
    A = np.eye(P.shape[0]) - K @ H
    P = A @ P @ A.T + K @ Rm @ K.T
    return True, nis, x + K @ r, 0.5 * (P + P.T)


def _start(problem: EstimationProblem, t0: float) -> F64:
    b, cfg = problem.bundle, problem.config
    if problem.initial is not None:
        return np.asarray(problem.initial.pos_n, dtype=np.float64).copy()
    tr = b.truth
    if cfg.init_from_truth and tr is not None:
        return interp_vectors(tr.t, tr.pos_n, [t0], extrapolate=True)[0]
    p = np.zeros(3)
    if b.depth is not None:
        p[2] = float(b.depth.depth[0])
    return p


def dead_reckoning_backend(problem: EstimationProblem) -> FusionResult:
    """DVL + heading/attitude (+ depth, position fixes) dead reckoning with propagated covariance (module doc)."""
    b, cfg = problem.bundle, problem.config
    if b.dvl is None:
        raise EstimationError("dead reckoning: the problem has no DVL stream")
    t_d, v_n, ok = _dvl_in_n(b)  # raises without a heading (or AHRS yaw)
    dspec = b.meta.dvl
    sig0 = (dspec.sigma_m_s if dspec else 0.01) * cfg.dvl_sigma_scale
    sigk = (dspec.sigma_per_speed if dspec else 0.002) * cfg.dvl_sigma_scale
    s_yaw = ((b.meta.heading or HeadingSpec()).sigma_deg if b.heading is not None else None) or (
        (b.meta.attitude or AttitudeSpec()).yaw_sigma_deg
    )
    s_yaw *= DEG * cfg.heading_sigma_scale
    s_rp = (b.meta.attitude or AttitudeSpec()).sigma_deg * DEG if b.attitude is not None else 2.0 * DEG
    S_att = np.diag([s_rp**2, s_rp**2, s_yaw**2])
    # epochs: DVL, depth and fix times within the DVL span
    ts = [t_d]
    dep, pos = b.depth, b.position
    if dep is not None:
        ts.append(dep.t[(dep.t >= t_d[0]) & (dep.t <= t_d[-1])])
    if pos is not None:
        ts.append(pos.t[(pos.t >= t_d[0]) & (pos.t <= t_d[-1])])
    T = np.unique(np.concatenate(ts))
    tally = _Tally()
    tally.used("dvl", int(ok.sum()))
    if (~ok).any():
        tally.reasons.setdefault("dvl", {})["no_lock"] = int((~ok).sum())
    # state: position (3), the DVL scale factor s (the DVL reads (1 + s) v) and the compass heading error: the
    # deviation coefficients B, C, D, E when mission.toml declares them (heading error B sin + C cos + D sin 2 +
    # E cos 2 of the yaw, as the ESKF's), else a constant offset; systematic errors make the position error grow
    # linearly in time, and a heading-dependent one does not cancel on the way back
    dev = b.meta.heading.deviation_sigma_deg if (b.meta.heading is not None and b.heading is not None) else 0.0
    n_h = 4 if dev > 0 else 1
    n = 4 + n_h
    x = np.zeros(n)
    x[:3] = _start(problem, float(T[0]))
    h_sig = [dev * DEG] * 4 if dev > 0 else [cfg.heading_offset_sigma_deg * DEG]
    P = np.diag([cfg.init_pos_sigma_m**2] * 3 + [dvl_scale_prior(b.meta, cfg) ** 2] + [q**2 for q in h_sig])
    att_d = _attitude_at(b, t_d)
    yaw_d = att_d.as_euler("ZYX")[:, 0]
    R_d = att_d.as_matrix()
    sd = (b.meta.depth or DepthSpec()).sigma_m * cfg.depth_sigma_scale
    r_dep = b.meta.depth.mount.r_b if b.meta.depth is not None else np.zeros(3)
    r_pos = b.meta.position.mount.r_b if b.meta.position is not None else np.zeros(3)
    thr = [math.inf] + [float(chi2.ppf(cfg.gate_probability, m)) for m in (1, 2, 3)]
    jd = np.clip(np.searchsorted(t_d, T, side="right") - 1, 0, t_d.size - 1)
    jz = np.searchsorted(dep.t, T) if dep is not None else None
    jp = np.searchsorted(pos.t, T) if pos is not None else None
    att_T = _attitude_at(b, T).as_matrix()
    out = np.empty((T.size, 3))
    Pout = np.empty((T.size, 3, 3))
    j_hold = int(np.flatnonzero(ok)[0]) if ok.any() else 0
    hold_var = 0.0
    F = np.eye(n)
    for k in range(T.size):
        if k:
            dt = T[k] - T[k - 1]
            j = jd[k - 1]
            if ok[j]:
                j_hold, hold_var = j, 0.0
                vj = v_n[j]
                sg = sig0 + sigk * float(np.linalg.norm(vj))
                Jv = np.array([[0.0, vj[2], -vj[1]], [-vj[2], 0.0, vj[0]], [vj[1], -vj[0], 0.0]])
                Qp = (np.eye(3) * sg * sg + Jv @ S_att @ Jv.T) * dt * dt
            else:
                hold_var += (cfg.gap_accel_sigma**2) * dt
                Qp = np.eye(3) * (hold_var + sig0**2) * dt * dt
            if j_hold == j:
                vm, psi = v_n[j], yaw_d[j]
            else:
                # lost bottom lock: the vehicle keeps its last body-frame velocity, turned with the compass
                Rk = att_T[k - 1]
                vm = Rk @ (R_d[j_hold].T @ v_n[j_hold])
                psi = math.atan2(Rk[1, 0], Rk[0, 0])
            if n_h == 4:
                hrow = np.array([math.sin(psi), math.cos(psi), math.sin(2 * psi), math.cos(2 * psi)])
            else:
                hrow = np.ones(1)
            e_h = float(hrow @ x[4:])
            # true velocity: the measured one divided by (1 + s), turned back by the heading error e_h
            gb = np.array([vm[1], -vm[0], 0.0])
            x[:3] = x[:3] + ((vm + e_h * gb) / (1.0 + x[3])) * dt
            F[:3, 3] = -vm * dt
            F[:3, 4:] = np.outer(gb, hrow) * dt
            P = F @ P @ F.T
            P[:3, :3] += Qp
        if jz is not None and jz[k] < dep.t.size and abs(dep.t[jz[k]] - T[k]) < 1e-9:
            a = att_T[k] @ r_dep
            H = np.zeros((1, n))
            H[0, 2] = 1.0
            g_on = tally.gate_on("depth", cfg)
            good, nis, x, P = _kf(
                P, x, H, np.array([dep.depth[jz[k]] - x[2] - a[2]]), np.array([[sd * sd]]), thr[1], g_on
            )
            tally.seen("depth", float(T[k]), nis, 1, good, forced=cfg.gate and not g_on)
        if jp is not None and jp[k] < pos.t.size and abs(pos.t[jp[k]] - T[k]) < 1e-9:
            i = jp[k]
            h, _, _ = position_model(x[:3].copy(), att_T[k], np.asarray(r_pos, dtype=np.float64))
            m = 2 if pos.horizontal_only[i] else 3
            Rm = pos.cov_n[i, :m, :m] * cfg.position_sigma_scale**2
            H = np.eye(n)[:m]
            g_on = tally.gate_on("position", cfg)
            r_fix = pos.pos_n[i, :m] - h[:m]
            if cfg.gate and not g_on:
                # lock-out recovery: re-localise on the fix (a linear update of a far-off fix would throw the
                # scale and compass states off), keeping the other states, decorrelated from the new position
                nis = float(r_fix @ np.linalg.solve(H @ P @ H.T + Rm, r_fix))
                x[:m] += r_fix
                P[:m, :] = 0.0
                P[:, :m] = 0.0
                P[:m, :m] = Rm
                good = True
            else:
                good, nis, x, P = _kf(P, x, H, r_fix, Rm, thr[m], g_on)
            tally.seen("position", float(T[k]), nis, m, good, forced=cfg.gate and not g_on)
        out[k] = x[:3]
        Pout[k] = P[:3, :3]
    att_cov = np.broadcast_to(S_att, (T.size, 3, 3)).copy()
    traj = Trajectory(
        T,
        out,
        Rotation.from_matrix(att_T),
        vel_n=interp_vectors(t_d, v_n, T, extrapolate=True),
        pos_cov_n=Pout,
        att_cov=att_cov,
        name=problem.name,
    )
    return tally.result(traj, problem.initial)


def relative_chain_backend(problem: EstimationProblem) -> FusionResult:
    """Compose one front end's relative motions in SE(2) with compounded covariance (module doc)."""
    b, cfg = problem.bundle, problem.config
    rows = [r for r in problem.relative if len(r) and not r.source.endswith("_loop")]
    if not rows:
        raise EstimationError("relative chain: no relative motions (sonar or camera odometry) to chain")
    rm = max(rows, key=len)
    tally = _Tally()
    t0 = float(rm.t0[0])
    p0 = _start(problem, t0)
    yaw0 = 0.0
    if problem.initial is not None:
        yaw0 = float(problem.initial.att.as_euler("ZYX")[0])
    elif cfg.init_from_truth and b.truth is not None and b.truth.att is not None:
        yaw0 = float(b.truth.att[int(np.argmin(np.abs(b.truth.t - t0)))].as_euler("ZYX")[0])
    elif b.heading is not None:
        yaw0 = float(interp_vectors(b.heading.t, np.unwrap(b.heading.yaw), [t0], extrapolate=True)[0])
    pose = np.array([p0[0], p0[1], yaw0])
    P = np.diag([cfg.init_pos_sigma_m**2] * 2 + [(cfg.init_yaw_sigma_deg * DEG) ** 2])
    ts, poses, covs = [t0], [pose.copy()], [P.copy()]
    t_prev = t0
    for i in range(len(rm)):
        if rm.t0[i] < t_prev - 1e-6:  # overlaps the chain (another frame step): not a link of it
            tally.reasons.setdefault(rm.source, {})
            tally.reasons[rm.source]["not_chained"] = tally.reasons[rm.source].get("not_chained", 0) + 1
            continue
        if rm.t0[i] > t_prev + 1e-6:
            # a gap (pairs that did not register): the pose is held across it and its uncertainty grows by the
            # distance the vehicle may have covered at init_vel_sigma_m_s
            gap = float(rm.t0[i] - t_prev)
            P = P + np.diag([(cfg.init_vel_sigma_m_s * gap) ** 2] * 2 + [(cfg.init_yaw_sigma_deg * DEG) ** 2])
            tally.reasons.setdefault(rm.source, {})
            tally.reasons[rm.source]["gap"] = tally.reasons[rm.source].get("gap", 0) + 1
            ts.append(float(rm.t0[i]))
            poses.append(pose.copy())
            covs.append(0.5 * (P + P.T))
        d = rm.delta[i]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        J0 = np.array([[1.0, 0.0, -s * d[0] - c * d[1]], [0.0, 1.0, c * d[0] - s * d[1]], [0.0, 0.0, 1.0]])
        Jd = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        P = J0 @ P @ J0.T + Jd @ rm.cov[i] @ Jd.T
        pose = se2_compose(pose, d)
        t_prev = float(rm.t1[i])
        ts.append(t_prev)
        poses.append(pose.copy())
        covs.append(0.5 * (P + P.T))
    tally.used(rm.source, len(ts) - 1 - tally.reasons.get(rm.source, {}).get("gap", 0))
    t = np.asarray(ts)
    xy = np.asarray(poses)
    cv = np.asarray(covs)
    down = np.full(t.size, p0[2])
    if b.depth is not None:
        down = interp_vectors(b.depth.t, b.depth.depth, t, extrapolate=True)
    pos_cov = np.zeros((t.size, 3, 3))
    pos_cov[:, :2, :2] = cv[:, :2, :2]
    sd = (b.meta.depth or DepthSpec()).sigma_m if b.depth is not None else 1.0
    pos_cov[:, 2, 2] = sd**2
    att_cov = np.zeros((t.size, 3, 3))
    att_cov[:, 2, 2] = cv[:, 2, 2]
    att_cov[:, 0, 0] = att_cov[:, 1, 1] = (5.0 * DEG) ** 2
    traj = Trajectory(
        t,
        np.column_stack([xy[:, 0], xy[:, 1], down]),
        Rotation.from_euler("ZYX", np.column_stack([np.unwrap(xy[:, 2]), np.zeros((t.size, 2))])),
        pos_cov_n=pos_cov,
        att_cov=att_cov,
        name=problem.name,
    )
    return tally.result(traj, problem.initial)


register_backend("dead_reckoning", dead_reckoning_backend)
register_backend("relative_chain", relative_chain_backend)
