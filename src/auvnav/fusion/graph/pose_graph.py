"""The pose graph without an IMU: planar poses (GTSAM Pose2) linked by relative motions, DVL dead reckoning and
compass heading, so camera-only and sonar-only logs get a smoothed path.

Keyframes: the relative motions' end points (merged within 1 ms), and with a DVL also a ``keyframe_s`` grid, so a
relative motion ``(dx, dy, dyaw)`` in the level heading frame at ``t0`` is exactly GTSAM's ``BetweenFactorPose2``
(``Pose2.between`` expresses the displacement in the first pose's frame). Between consecutive keyframes the DVL
velocity (lever-arm term from the compass yaw rate) rotated by the compass/AHRS attitude is integrated into a
horizontal displacement in ``n`` (a custom factor on the two positions, independent of the poses' yaw), with the
DVL white noise integrated over the interval and the heading noise's lateral effect averaged over the samples. An
interval without DVL gets a weak zero-motion prior (``pose_graph_motion_sigma_m_s``; rows that overlap, e.g. frame
``i`` to ``i + 3``, would otherwise leave the chain in disconnected pieces). Each keyframe gets the compass (else
AHRS) yaw interpolated at its time as a prior on the yaw alone. Each position fix inside the span is a keyframe
of its own with a horizontal factor ``(x, y) + R(yaw) u = z[:2]`` (``u`` the lever arm levelled by the AHRS roll
and pitch; :func:`fix_residual`), its covariance and the ``position_kernel`` (with Cauchy, a first solve under
Huber brings the dead-reckoned start to the fixes). The down position is the depth sensor's, the roll
and pitch the AHRS's (their sigmas in the covariance); no velocity is estimated. Relative-motion scale states are
not estimated here.

Camera rows that carry their roll/pitch terms (``RelativeMotions.rp_assumed``, ``rp_jacobian``, ``cov_given_rp``)
are conditioned on the attitude when the mission has an AHRS and ``GraphConfig.pose_graph_condition_on_attitude``
is on (off by default: without compass-deviation states the conditioned rows did worse with a deviating compass):
each keyframe that is a frame of such a row gets a roll/pitch variable ``x_k`` (2,) with the AHRS values the rows
assumed as a prior at the AHRS's declared sigma, and the row becomes ``h(P_a, P_b) + G (rp - [x_a, x_b]) = delta`` with
``cov_given_rp`` (:func:`conditioned_residual`; ``G`` the whole (3, 4) ``rp_jacobian``, as all three of
``(dx, dy, dyaw)`` are the pose graph's). With no other roll/pitch information this is exactly the rows' joint
Gaussian, whose covariance is banded (consecutive rows share a frame's AHRS error), instead of the rows taken as
independent with ``cov`` (each frame's AHRS error then counted once per row). Rows without the terms, and all rows
of a mission without an AHRS (their level-vehicle term is a common trim, not a per-frame error), are unchanged.
The output roll and pitch stay the AHRS's.
"""

from __future__ import annotations

import math
import time

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ...errors import EstimationError
from ...geometry import interp_vectors, wrap_angle
from ...types import DvlSpec, MissionBundle, RelativeMotions, Trajectory
from ...units import DEG
from ..baselines import _attitude_at
from ..config import FusionConfig
from ..filter import ALL_SENSORS, InitialState
from . import _models as M
from ._solve import levenberg_marquardt
from .config import GraphConfig
from .smoother import _KERNELS, FactorReport, GraphReport, GraphResult, _kernel, kernel_width

__all__ = ["conditioned_residual", "run_pose_graph"]

F64 = NDArray[np.float64]


def P(k: int) -> int:
    return gtsam.symbol("p", k)


def Q(k: int) -> int:
    """Roll/pitch variable of keyframe ``k`` (conditioned camera rows only)."""
    return gtsam.symbol("q", k)


def conditioned_residual(
    pa: tuple[float, float, float],
    pb: tuple[float, float, float],
    xa: F64,
    xb: F64,
    z: F64,
    rp: F64,
    G: F64,
) -> tuple[F64, F64, F64, F64, F64]:
    """Relative-motion row conditioned on the roll/pitch at its two frames, and its Jacobians.

    ``r = h(P_a, P_b) + G (rp - [x_a, x_b]) - z`` (yaw wrapped) with ``h = (R(theta_a)^T (t_b - t_a),
    theta_b - theta_a)`` (:class:`~auvnav.types.RelativeMotions`, ``Pose2.between``), ``rp`` the roll/pitch the row
    assumed (4,), ``x_a, x_b`` the roll/pitch variables (2,) and ``G`` its ``rp_jacobian`` (3, 4). Pose2's chart
    moves the position by ``R(theta) dt``: ``dh/dt_a = -I``, ``dh_xy/dtheta_a = (h_y, -h_x)``, ``dh/dt_b =
    R(theta_b - theta_a)``, ``dh_yaw/dtheta = -1, +1``; ``dr/dx_a = -G[:, :2]``, ``dr/dx_b = -G[:, 2:]``.

    Returns
    -------
    r : ndarray, shape (3,)
    H_a, H_b : ndarray, shape (3, 3)
        On the two poses' charts.
    H_xa, H_xb : ndarray, shape (3, 2)
        On the two roll/pitch variables.
    """
    xa_, ya_, ta = pa
    xb_, yb_, tb = pb
    c, s = math.cos(ta), math.sin(ta)
    dx, dy = xb_ - xa_, yb_ - ya_
    h = np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(tb - ta))])
    e = np.asarray(rp, np.float64) - np.concatenate([xa, xb])
    r = h + np.asarray(G, np.float64) @ e - np.asarray(z, np.float64)
    r[2] = float(wrap_angle(r[2]))
    Ha = np.zeros((3, 3))
    Ha[0, 0] = Ha[1, 1] = -1.0
    Ha[0, 2], Ha[1, 2] = h[1], -h[0]
    Ha[2, 2] = -1.0
    cd, sd = math.cos(tb - ta), math.sin(tb - ta)
    Hb = np.array([[cd, -sd, 0.0], [sd, cd, 0.0], [0.0, 0.0, 1.0]])
    return r, Ha, Hb, -np.asarray(G[:, :2], np.float64), -np.asarray(G[:, 2:], np.float64)


def _conditioned_factor(ka: int, kb: int, z: F64, rp: F64, G: F64, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    z = np.array(z, np.float64)
    rp = np.array(rp, np.float64)
    G = np.array(G, np.float64)

    def err(this, values, H):
        pa, pb = values.atPose2(P(ka)), values.atPose2(P(kb))
        r, Ha, Hb, Hxa, Hxb = conditioned_residual(
            (pa.x(), pa.y(), pa.theta()), (pb.x(), pb.y(), pb.theta()), values.atVector(Q(ka)),
            values.atVector(Q(kb)), z, rp, G,
        )  # fmt: skip
        if H is not None:
            H[0], H[1], H[2], H[3] = Ha, Hb, np.ascontiguousarray(Hxa), np.ascontiguousarray(Hxb)
        return r

    return gtsam.CustomFactor(noise, [P(ka), P(kb), Q(ka), Q(kb)], err)


def _dr_factor(ka: int, kb: int, d_n: F64, cov: F64) -> gtsam.CustomFactor:
    """Dead-reckoned horizontal displacement ``p_b - p_a = d_n`` in ``n`` (independent of the poses' yaw).

    Pose2's chart moves the position by ``R(theta) dt``, so the Jacobians are ``[-R(theta_a), 0]`` and
    ``[R(theta_b), 0]``.
    """

    def err(this, values, H):
        pa, pb = values.atPose2(ka), values.atPose2(kb)
        if H is not None:
            ca, sa, cb, sb = math.cos(pa.theta()), math.sin(pa.theta()), math.cos(pb.theta()), math.sin(pb.theta())
            H[0] = np.array([[-ca, sa, 0.0], [-sa, -ca, 0.0]])
            H[1] = np.array([[cb, -sb, 0.0], [sb, cb, 0.0]])
        return np.array([pb.x() - pa.x() - d_n[0], pb.y() - pa.y() - d_n[1]])

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(cov), [ka, kb], err)


def fix_residual(x: float, y: float, theta: float, u: F64, z: F64) -> tuple[F64, F64]:
    """Horizontal position fix on a Pose2: ``r = (x, y) + R(theta) u - z`` and its Jacobian (2, 3) on Pose2's chart.

    ``u`` is the horizontal part of the lever arm levelled by the roll and pitch (``(R_y(pitch) R_x(roll)
    r_lever)[:2]``), so ``R(theta) u`` is the lever arm in ``n``. The chart moves the position by ``R(theta) dt``
    and the yaw by ``dtheta``: ``dr/dt = R(theta)``, ``dr/dtheta = R(theta) [[0, -1], [1, 0]] u``.
    """
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    a = R @ u
    r = np.array([x + a[0] - z[0], y + a[1] - z[1]])
    H = np.zeros((2, 3))
    H[:, :2] = R
    H[:, 2] = (-a[1], a[0])
    return r, H


def _fix_factor(k: int, u: F64, z: F64, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    def err(this, values, H):
        pk = values.atPose2(k)
        r, J = fix_residual(pk.x(), pk.y(), pk.theta(), u, z)
        if H is not None:
            H[0] = J
        return r

    return gtsam.CustomFactor(noise, [k], err)


def _dvl_n(bundle: MissionBundle) -> tuple[F64, F64, NDArray[np.bool_]]:
    """DVL velocity of the body origin in ``n``: the lever-arm term ``omega x r`` with the yaw rate of the compass
    (no gyro), rotated by the compass/AHRS attitude."""
    dvl = bundle.dvl
    spec = bundle.meta.dvl or DvlSpec()
    ok = dvl.valid.all(axis=1)
    v_b = np.where(ok[:, None], dvl.vel_d, 0.0) @ spec.mount.R_bs.as_matrix().T
    att = _attitude_at(bundle, np.asarray(dvl.t))
    yaw = np.unwrap(att.as_euler("ZYX")[:, 0])
    if dvl.t.size > 2:
        w = np.zeros((dvl.t.size, 3))
        w[:, 2] = np.gradient(yaw, dvl.t)
        v_b = v_b - np.cross(w, spec.mount.r_b)
    return np.asarray(dvl.t), att.apply(v_b), ok


def _yaw_stream(bundle: MissionBundle, use: set[str]) -> tuple[F64, F64, float] | None:
    meta = bundle.meta
    if bundle.heading is not None and "heading" in use:
        s = (meta.heading.sigma_deg if meta.heading else 1.0) * DEG
        return np.asarray(bundle.heading.t), np.unwrap(bundle.heading.yaw), s
    a = bundle.attitude
    if a is not None and ("attitude" in use or "heading" in use) and np.isfinite(a.rpy[:, 2]).all():
        s = (meta.attitude.yaw_sigma_deg if meta.attitude else 1.0) * DEG
        return np.asarray(a.t), np.unwrap(a.rpy[:, 2]), s
    return None


def run_pose_graph(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    relative: list[RelativeMotions] | tuple[RelativeMotions, ...] = (),
    sensors: set[str] | frozenset[str] | None = None,
    initial: InitialState | None = None,
    name: str = "fusion",
    graph: GraphConfig | None = None,
) -> GraphResult:
    """Smooth a mission without an IMU over a planar pose graph (see the module docstring).

    Parameters are those of :func:`auvnav.fusion.graph.run_graph`; ``initial`` sets the first pose (default: the
    truth's first sample when present and ``init_from_truth``, else the origin with the first heading).

    Raises
    ------
    EstimationError
        Neither relative motions nor DVL dead reckoning to chain the poses, or the solver failed.
    """
    tic = time.perf_counter()
    cfg = config or FusionConfig()
    gcfg = graph or cfg.graph
    use = set(ALL_SENSORS - {"zupt"}) if sensors is None else set(sensors)
    meta = bundle.meta
    rows = []
    # conditioning on the attitude needs the AHRS the rows' roll/pitch came from (a level vehicle's trim is common)
    ahrs = bundle.attitude is not None and len(bundle.attitude) > 0
    for rm in relative:
        if len(rm) and (rm.source in use or "relative" in use):
            cond = gcfg.pose_graph_condition_on_attitude and ahrs and rm.rp_assumed is not None
            for j in range(len(rm)):
                rpj = (rm.rp_assumed[j], rm.rp_jacobian[j], rm.cov_given_rp[j]) if cond else None
                rows.append((float(rm.t0[j]), float(rm.t1[j]), rm.delta[j], rm.cov[j], rm.source, rpj))
    dvl = None
    if bundle.dvl is not None and "dvl" in use and len(bundle.dvl) >= 2 and bundle.dvl.valid.all(axis=1).any():
        try:
            dvl = _dvl_n(bundle)
        except EstimationError:
            dvl = None
    yaw = _yaw_stream(bundle, use)
    if not rows and dvl is None:
        raise EstimationError("run_pose_graph: no relative motions and no DVL dead reckoning to chain the poses")
    spans = [np.array([r[0] for r in rows] + [r[1] for r in rows])] if rows else []
    if dvl is not None:
        spans.append(dvl[0][dvl[2]])
    tt = np.concatenate(spans)
    ta, tb = float(tt.min()), float(tt.max())
    n = max(1, int(math.ceil((tb - ta) / gcfg.keyframe_s - 1e-9)))
    # the keyframe grid only where dead reckoning links it; without a DVL, the relative motions' end points
    grid = np.linspace(ta, tb, n + 1) if dvl is not None else np.zeros(0)
    # position fixes inside the span, each a keyframe of its own (so the fix is at its time, not the nearest grid)
    fix = bundle.position if ("position" in use and bundle.position is not None) else None
    fi = np.flatnonzero((fix.t >= ta) & (fix.t <= tb)) if fix is not None else np.zeros(0, np.int64)
    f_t = np.asarray(fix.t[fi]) if fix is not None else np.zeros(0)
    T = np.unique(np.concatenate([grid, tt[: 2 * len(rows)] if rows else np.zeros(0), f_t]))
    T = T[np.concatenate([[True], np.diff(T) > 1e-3])]
    K = T.size

    def key_of(t: float) -> int:
        j = int(np.clip(np.searchsorted(T, t), 1, K - 1))
        return j - 1 if abs(T[j - 1] - t) <= abs(T[j] - t) else j

    # measured yaw at the keyframes and the start pose
    yk = interp_vectors(yaw[0], yaw[1], T, extrapolate=True) if yaw is not None else None
    tr = bundle.truth
    if initial is not None:
        p0 = np.asarray(initial.pos_n, np.float64)
        y0 = float(initial.att.as_euler("ZYX")[0])
    elif cfg.init_from_truth and tr is not None and tr.att is not None:
        p0 = interp_vectors(tr.t, tr.pos_n, [T[0]], extrapolate=True)[0]
        from ...geometry import interp_rotations

        y0 = float(interp_rotations(tr.t, tr.att, [T[0]], extrapolate=True)[0].as_euler("ZYX")[0])
    else:
        p0 = np.zeros(3)
        y0 = float(yk[0]) if yk is not None else 0.0

    g = gtsam.NonlinearFactorGraph()
    g.add(
        gtsam.PriorFactorPose2(
            P(0),
            gtsam.Pose2(float(p0[0]), float(p0[1]), y0),
            gtsam.noiseModel.Diagonal.Sigmas(np.array([cfg.init_pos_sigma_m] * 2 + [cfg.init_yaw_sigma_deg * DEG])),
        )
    )
    hs = None
    if yk is not None:
        hs = (gcfg.pose_graph_heading_sigma_deg * DEG) if gcfg.pose_graph_heading_sigma_deg else yaw[2]
        hn = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e4, 1e4, hs]))
        for k in range(K):
            g.add(gtsam.PriorFactorPose2(P(k), gtsam.Pose2(0.0, 0.0, float(yk[k])), hn))
    covered = np.zeros(K - 1, bool)
    step: dict[int, gtsam.Pose2] = {}  # initial values: the first factor that links k to k + 1
    rel_f = []
    rp_mean: dict[int, list[F64]] = {}  # the roll/pitch the conditioned rows assumed at each keyframe
    for rt0, rt1, delta, cov, src, rpj in rows:
        a, b = key_of(rt0), key_of(rt1)
        if b <= a:
            continue
        loop = src.endswith("_loop")
        kname = gcfg.loop_kernel if loop else gcfg.odometry_kernel
        kwid = kernel_width(
            gcfg.loop_kernel_k if loop else gcfg.odometry_kernel_k, np.shape(cov)[0], gcfg.kernel_width_per_dof
        )
        if rpj is None:
            f = gtsam.BetweenFactorPose2(P(a), P(b), gtsam.Pose2(*map(float, delta)), _kernel(kname, kwid, cov))
        else:
            rp_a, G_a, cov = rpj
            f = _conditioned_factor(a, b, delta, rp_a, G_a, _kernel(kname, kwid, cov))
            rp_mean.setdefault(a, []).append(np.asarray(rp_a[:2]))
            rp_mean.setdefault(b, []).append(np.asarray(rp_a[2:]))
        g.add(f)
        if b == a + 1 and not loop:
            step.setdefault(a, gtsam.Pose2(*map(float, delta)))
        rel_f.append((f, src, rt0, rt1, np.linalg.inv(cov), kname, kwid))
    if rp_mean:
        # the AHRS as the prior of each roll/pitch variable, at its declared sigma (the one the camera rows used)
        s_rp = (meta.attitude.sigma_deg if meta.attitude else 0.2) * DEG
        n_rp = gtsam.noiseModel.Isotropic.Sigma(2, s_rp)
        for k, v in rp_mean.items():
            g.add(gtsam.PriorFactorVector(Q(k), np.mean(v, axis=0), n_rp))
    n_dr = 0
    if dvl is not None:
        t_d, v_n, ok = dvl
        spec = meta.dvl or DvlSpec()
        td, vd = t_d[ok], v_n[ok]
        dt_s = float(np.median(np.diff(td))) if td.size > 1 else 0.2
        # displacement integral at the keyframes (trapezoid on the valid samples)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (vd[1:, 0] + vd[:-1, 0]) * np.diff(td))])
        cue = np.concatenate([[0.0], np.cumsum(0.5 * (vd[1:, 1] + vd[:-1, 1]) * np.diff(td))])
        gap = np.concatenate([[0.0], np.diff(td)])
        for k in range(K - 1):
            i0, i1 = np.searchsorted(td, [T[k], T[k + 1]])
            # an interval shorter than a DVL period may hold no sample (a fix's keyframe next to a grid one): the
            # displacement integral is interpolated across it
            if (
                (i1 - i0 < 1 and T[k + 1] - T[k] > dt_s)
                or T[k] < td[0]
                or T[k + 1] > td[-1]
                or gap[i0 : i1 + 1].max(initial=0) > 5 * dt_s
            ):
                continue
            dn = np.interp(T[k + 1], td, cum) - np.interp(T[k], td, cum)
            de = np.interp(T[k + 1], td, cue) - np.interp(T[k], td, cue)
            dT = float(T[k + 1] - T[k])
            ns = max(int(i1 - i0), 1)
            sv = spec.sigma_m_s + spec.sigma_per_speed * math.hypot(dn, de) / max(dT, 1e-9)
            var = sv**2 * dT * dt_s + 1e-8
            # each sample rotated by its own compass reading: the heading noise averages over the samples
            lat = math.hypot(dn, de) ** 2 * (hs or 0.02) ** 2 / ns
            c, s = (dn / math.hypot(dn, de), de / math.hypot(dn, de)) if math.hypot(dn, de) > 1e-9 else (1.0, 0.0)
            C = np.array([[c, -s], [s, c]]) @ np.diag([var, var + lat]) @ np.array([[c, s], [-s, c]])
            g.add(_dr_factor(P(k), P(k + 1), np.array([dn, de]), C))
            step[k] = (dn, de)
            covered[k] = True
            n_dr += 1
    fix_rows = []  # (key, levelled lever arm (2,), z (2,), covariance (2, 2), t)
    if f_t.size:
        r_lev = np.asarray(meta.position.mount.r_b if meta.position is not None else np.zeros(3), np.float64)
        if bundle.attitude is not None:
            rp_f = interp_vectors(bundle.attitude.t, bundle.attitude.rpy[:, :2], f_t, extrapolate=True)
        else:
            rp_f = np.zeros((f_t.size, 2))
        lev = Rotation.from_euler("YX", np.column_stack([rp_f[:, 1], rp_f[:, 0]])).apply(r_lev)
        f_cov = np.asarray(fix.cov_n[fi, :2, :2], np.float64) * cfg.position_sigma_scale**2
        f_z = np.asarray(fix.pos_n[fi, :2], np.float64)
        for j in range(f_t.size):
            fix_rows.append((P(key_of(float(f_t[j]))), lev[j, :2].copy(), f_z[j].copy(),
                             np.ascontiguousarray(f_cov[j]), float(f_t[j])))  # fmt: skip

    pos_w = kernel_width(gcfg.position_kernel_k, 2, gcfg.kernel_width_per_dof)  # the fixes' 2 horizontal dof

    def fix_factors(kname: str) -> list[gtsam.CustomFactor]:
        return [_fix_factor(k, u, z, _kernel(kname, pos_w, c)) for k, u, z, c, _ in fix_rows]

    weak = 0
    for k in np.flatnonzero(~covered):
        dT = float(T[k + 1] - T[k])
        sm = gcfg.pose_graph_motion_sigma_m_s * dT
        g.add(
            gtsam.BetweenFactorPose2(
                P(int(k)), P(int(k) + 1), gtsam.Pose2(), gtsam.noiseModel.Diagonal.Sigmas(np.array([sm, sm, 1.0]))
            )
        )
        weak += 1

    # initial values: chain the factors in time order from the start pose (DR, else relative motions, else still)
    vals = gtsam.Values()
    cur = gtsam.Pose2(float(p0[0]), float(p0[1]), y0)
    vals.insert(P(0), cur)
    for k, v in rp_mean.items():
        vals.insert(Q(k), np.mean(v, axis=0))
    for k in range(1, K):
        d = step.get(k - 1, gtsam.Pose2())
        if isinstance(d, tuple):  # a dead-reckoning step, in n
            cur = gtsam.Pose2(cur.x() + d[0], cur.y() + d[1], cur.theta())
        else:
            cur = cur.compose(d)
        if yk is not None:
            cur = gtsam.Pose2(cur.x(), cur.y(), float(yk[k]))
        vals.insert(P(k), cur)
    t1 = time.perf_counter()
    if fix_rows and gcfg.position_kernel == "cauchy":
        # the start is dead reckoning, possibly many fix sigmas off: a first solve with the fixes under Huber
        # (convex) brings the path to them, so that the Cauchy kernel then refuses only the outliers
        g1 = gtsam.NonlinearFactorGraph(g)
        for f in fix_factors("huber"):
            g1.add(f)
        try:
            vals = levenberg_marquardt(g1, vals, max_iterations=gcfg.max_iterations,
                                       relative_tolerance=gcfg.relative_tolerance).values  # fmt: skip
        except RuntimeError as exc:
            raise EstimationError(f"run_pose_graph: Levenberg-Marquardt failed ({exc})") from None
    fix_f = fix_factors(gcfg.position_kernel)
    for f in fix_f:
        g.add(f)
    err0 = g.error(vals)
    try:
        lm = levenberg_marquardt(
            g, vals, max_iterations=gcfg.max_iterations, relative_tolerance=gcfg.relative_tolerance
        )
    except RuntimeError as exc:
        raise EstimationError(f"run_pose_graph: Levenberg-Marquardt failed ({exc})") from None
    res = lm.values
    t_solve = time.perf_counter() - t1
    t2 = time.perf_counter()
    marg = gtsam.Marginals(g, res) if gcfg.marginals else None
    xy = np.empty((K, 2))
    th = np.empty(K)
    pcov = np.zeros((K, 3, 3)) if marg is not None else None
    acov = np.zeros((K, 3, 3)) if marg is not None else None
    dep = bundle.depth
    ds = (meta.depth.sigma_m if meta.depth else 0.02) if dep is not None else 1.0
    rps = (meta.attitude.sigma_deg if meta.attitude else 0.2) * DEG if bundle.attitude is not None else 10 * DEG
    for k in range(K):
        pk = res.atPose2(P(k))
        xy[k] = pk.x(), pk.y()
        th[k] = pk.theta()
        if marg is not None:
            C = marg.marginalCovariance(P(k))
            c, s = math.cos(th[k]), math.sin(th[k])
            R2 = np.array([[c, -s], [s, c]])
            pcov[k, :2, :2] = R2 @ C[:2, :2] @ R2.T
            pcov[k, 2, 2] = ds**2
            acov[k] = np.diag([rps**2, rps**2, C[2, 2]])
    t_marg = time.perf_counter() - t2
    z = interp_vectors(dep.t, dep.depth, T, extrapolate=True) if dep is not None else np.full(K, float(p0[2]))
    if bundle.attitude is not None:
        rp = interp_vectors(bundle.attitude.t, bundle.attitude.rpy[:, :2], T, extrapolate=True)
    else:
        rp = np.zeros((K, 2))
    att = Rotation.from_euler("ZYX", np.stack([th, rp[:, 1], rp[:, 0]], axis=1))
    traj = Trajectory(T.copy(), np.column_stack([xy, z]), att, pos_cov_n=pcov, att_cov=acov, name=name)
    racc: dict[str, list] = {}
    for f, src, rt0, rt1, W, kname, kwid in rel_f:
        r = f.unwhitenedError(res)
        s_ = math.sqrt(max(float(r @ W @ r), 0.0))
        a = racc.setdefault(src, [[], [], [], [], []])
        a[0].append(rt1)
        a[1].append(s_)
        a[2].append(3)
        a[3].append(M.kernel_weight(s_, _KERNELS[kname], kwid))
        a[4].append(rt0)
    if fix_f:
        fn = []
        for f, (_, _, _, c, _) in zip(fix_f, fix_rows, strict=True):
            r = f.unwhitenedError(res)
            fn.append(math.sqrt(max(float(r @ np.linalg.solve(c, r)), 0.0)))
        kid = _KERNELS[gcfg.position_kernel]
        racc["position"] = [
            [row[4] for row in fix_rows], fn, [2] * len(fn),
            [M.kernel_weight(x, kid, pos_w) for x in fn], None,
        ]  # fmt: skip
    reports = {
        s: FactorReport(
            np.asarray(a[0]),
            np.asarray(a[1]),
            np.asarray(a[2], np.int64),
            np.asarray(a[3]),
            None if a[4] is None else np.asarray(a[4]),
        )  # fmt: skip
        for s, a in racc.items()
    }
    down = {s: int(r.downweighted(gcfg.downweight_below).sum()) for s, r in reports.items()}
    report = GraphReport(
        factors=reports,
        downweighted=down,
        keyframes=K,
        variables=int(res.size()),
        n_factors=int(g.size()),
        iterations=lm.iterations,
        error_initial=float(err0),
        error_final=float(g.error(res)),
        timings_s={
            "build": t1 - tic,
            "solve": t_solve,
            "marginals": t_marg,
            "dr_factors": float(n_dr),
            "weak_priors": float(weak),
            "roll_pitch_variables": float(len(rp_mean)),
        },
        solver="lm (pose graph)",
    )
    zeros = np.zeros((K, 3))
    return GraphResult(
        trajectory=traj,
        smoothed=traj,
        nis={s: r.norm**2 for s, r in reports.items()},
        nis_t={s: r.t for s, r in reports.items()},
        nis_dof={s: r.dof for s, r in reports.items()},
        accepted={s: int(r.t.size - down[s]) for s, r in reports.items()},
        rejected=dict(down),
        reasons={s: ({"downweighted": down[s]} if down[s] else {}) for s in reports},
        rejected_t={s: r.t[r.downweighted(gcfg.downweight_below)] for s, r in reports.items()},
        accel_bias_b=zeros,
        gyro_bias_b=zeros.copy(),
        initial=initial,
        epochs=K,
        report=report,
    )
