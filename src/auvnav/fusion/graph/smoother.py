"""The inertial factor graph: keyframes, factors, batch Levenberg-Marquardt or iSAM2, marginals.

Variables at keyframes (every ``keyframe_s``, snapped to IMU samples): pose ``x_k`` (Pose3, ``R_nb`` and ``p_n``),
velocity ``v_k`` (``n``) and IMU bias ``b_k`` (accelerometer, gyro). Constants over the mission: compass deviation
``d`` (B, C, D, E), gyro scale ``g`` (when estimated), depth-sensor offset ``z``, DVL scale ``k`` and misalignment
``m`` (when estimated) and one scale per relative-motion source ``s_i``, as the filter has (prior
``layout.relative_scale_prior``, the filter's: ``FusionConfig.relative_scale_sigma``, the camera sources'
``FusionConfig.camera_scale_sigma`` when set; ``GraphConfig.camera_scale_sigma``, when set, overrides the camera's
for the graph alone: their scale is the altimeter's, not a free one); and one the filter does not have: the
accelerometer's x/y scale ``n`` where mission.toml declares ``imu.accel_scale_ppm > 0`` (the prior;
``GraphConfig.estimate_accel_scale`` / ``accel_scale_sigma_ppm`` override it; :func:`accel_scale_prior`).

Factors:

* GTSAM's ``CombinedImuFactor`` between consecutive keyframes (preintegration on the manifold with the bias random
  walk; Forster et al., "On-manifold preintegration for real-time visual-inertial odometry", T-RO 2017) with the
  mission's IMU noise densities and the filter's bias model;
* one *aiding factor* per keyframe that stacks every DVL, depth, compass and AHRS roll/pitch sample of the
  keyframe's interval, each predicted at its own time from the keyframe with the IMU increments from the keyframe
  to the sample (compiled residuals and analytic Jacobians in :mod:`._models`, per-sample robust kernel; the DVL's
  speed-dependent noise at the speed the linearisation point predicts, :func:`dvl_sample_sigma`);
* one factor per relative-motion row (sonar, camera odometry and loop closures), between the states at its two
  times predicted from their keyframes, with the row's covariance and a GTSAM robust noise model
  (``noiseModel.Robust`` with ``mEstimator.Huber`` / ``Cauchy``); a camera row that carries its roll/pitch terms
  (``RelativeMotions.rp_assumed``, ``rp_jacobian``, ``cov_given_rp``) is conditioned on the graph's roll/pitch at
  its two frames (``GraphConfig.condition_on_attitude``; :func:`._models.relative_eval`), so that the AHRS error of
  a frame shared by two rows is not counted once per row; and when the row also carries its heights' terms
  (``height_jacobian``, ``height_t``, ``height_w``; ``GraphConfig.correlate_heights``, off by default) its floor
  heights' error is written as ``A n``, linear in one unit noise variable ``a_i`` (prior N(0, 1)) per altimeter
  sample that the heights were fitted through, with the row's covariance given the heights
  (:func:`_height_terms`): rows whose heights share samples (consecutive frames' windows overlap) then err
  together, as they do, instead of averaging a common scale error down as independent rows;
* one factor per position fix (USBL, GPS; :func:`._models.position_eval`): the transponder/antenna position
  ``p_t + R_t r`` predicted to the fix's own time from the keyframe at or before it (as the aids), the per-fix
  covariance, a GTSAM robust noise model (``position_kernel``, Cauchy by default);
* priors: initial pose, velocity and bias from the initial state and the ``init_*`` sigmas, deviation, depth offset,
  DVL scale/misalignment and relative scales from the mission/filter settings.

The linearisation point is the ESKF (aids and position fixes, no relative motions), interpolated at the
keyframes; when the filter estimates a gyro scale factor (``estimate_gyro_scale``), its final value calibrates the
gyro samples before preintegration, and a per-axis scale variable ``g`` (a constant of the mission with the
filter's prior; ``GraphConfig.estimate_gyro_scale``) corrects every IMU factor from there: GTSAM's IMU factor has
no scale, so :func:`scaled_imu_factor` adds the derivative of its error on each axis's scale, from the same
interval preintegrated with that scale moved a step (first order in the change, exact in the samples). The DVL
scale ``k`` and misalignment ``m`` (``estimate_dvl_scale``, on by default where mission.toml declares
``dvl.scale_sigma``; ``estimate_dvl_misalignment``, off by default) are constants of the mission with the
filter's prior sigmas, started from the filter pass's estimate.
Not modelled in the graph: the compass offset state.
"""

from __future__ import annotations

import functools
import math
import sys
import time
from dataclasses import dataclass, field, fields

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from ...errors import ConfigError, EstimationError
from ...geometry import interp_rotations, interp_vectors
from ...ins import earth_rate_n, gravity_n, imu_in_body, preintegrate
from ...types import DvlSpec, ImuSpec, MissionBundle, RelativeMotions, Trajectory
from ...units import DEG, DEG_PER_HOUR, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, MG
from ..config import FusionConfig
from ..filter import ALL_SENSORS, FusionResult, InitialState, initial_state, run_filter
from ..layout import dvl_scale_prior, relative_scale_prior, wants_dvl_scale
from . import _models as M
from ._solve import levenberg_marquardt
from .config import GraphConfig

__all__ = ["FactorReport", "GraphReport", "GraphResult", "run_graph"]

F64 = NDArray[np.float64]
_KERNELS = {"none": M.KERNEL_NONE, "huber": M.KERNEL_HUBER, "cauchy": M.KERNEL_CAUCHY}
_AIDING = {M.BLOCK_DVL: "dvl", M.BLOCK_DEPTH: "depth", M.BLOCK_HEADING: "heading", M.BLOCK_ATT: "attitude"}
_NO_RP, _NO_G = np.zeros(4), np.zeros((3, 4))  # a row without roll/pitch terms: relative_eval's plain model


def X(k: int) -> int:
    return gtsam.symbol("x", k)


def V(k: int) -> int:
    return gtsam.symbol("v", k)


def B(k: int) -> int:
    return gtsam.symbol("b", k)


DEV = gtsam.symbol("d", 0)
DBIAS = gtsam.symbol("z", 0)
DSCALE = gtsam.symbol("k", 0)  # DVL scale-factor error s (the DVL reads (1 + s) v)
DMIS = gtsam.symbol("m", 0)  # DVL mounting misalignment mu (R_bd Exp(mu)), rad
GSCALE = gtsam.symbol("g", 0)  # gyro scale-factor error s per axis (the gyro reads (1 + s) times the rate)
ASCALE = gtsam.symbol("n", 0)  # accelerometer x, y scale-factor errors (each reads (1 + s) times the force)


def S(i: int) -> int:
    return gtsam.symbol("s", i)


def FL(k: int) -> int:
    """The floor (seabed) depth at keyframe ``k`` (``GraphConfig.floor_heights``; one, ``k = 0``, for a flat floor)."""
    return gtsam.symbol("f", k)


def A(i: int) -> int:
    """The unit noise of altimeter sample ``i`` (the floor heights of camera rows are linear in it)."""
    return gtsam.symbol("a", i)


@dataclass(frozen=True, eq=False)
class FactorReport:
    """Residuals of one measurement kind at the solution.

    Attributes
    ----------
    t : ndarray, shape (M,)
        Time of each measurement (a relative motion: its end time), s.
    norm : ndarray, shape (M,)
        Whitened residual norm ``sqrt(r^T C^-1 r)`` (before the kernel).
    dof : ndarray, shape (M,)
        Rows of each residual.
    weight : ndarray, shape (M,)
        Robust-kernel weight ``rho'(s) / s`` at the solution (1: not down-weighted).
    t0 : ndarray, shape (M,) or None
        Start times of relative motions.
    """

    t: F64
    norm: F64
    dof: NDArray[np.int64]
    weight: F64
    t0: F64 | None = None

    def downweighted(self, below: float) -> NDArray[np.bool_]:
        """Mask of the measurements the kernel down-weighted below ``below``."""
        return self.weight < below


@dataclass(frozen=True, eq=False)
class GraphReport:
    """What the smoother did: sizes, timings, residuals per sensor/source and what the kernels down-weighted.

    Attributes
    ----------
    factors : dict of str to FactorReport
        Per sensor (``dvl``, ``depth``, ``heading``, ``attitude``, ``position``) and relative-motion source.
    downweighted : dict of str to int
        Measurements whose kernel weight is below ``GraphConfig.downweight_below``, per sensor/source.
    keyframes, variables, n_factors : int
        Graph size.
    iterations : int
        Solver iterations (LM) or updates (iSAM2).
    error_initial, error_final : float
        Graph error (half the robust cost) at the linearisation point and at the solution.
    timings_s : dict of str to float
        Wall seconds of ``init`` (the ESKF pass that gives the linearisation point), ``build`` (streams, IMU
        increments and preintegration, factors; from the call on, less ``init``), ``solve`` (with the graph error
        at the start and the solution), ``marginals`` and ``report`` (the residuals at the solution), and the
        process CPU seconds of each as ``init_cpu``, ``build_cpu``, ...
    peak_memory_mb : float
        Peak resident memory of the process by the end of the solve (:func:`peak_rss_mb`: GTSAM's C++ heap
        included, and whatever the process held before the graph; NaN where the platform does not tell).
    solver : str
    constants_sigma : dict of str to ndarray
        Marginal one-sigma of the gyro scale (``gyro_scale`` (3,), fraction), the accelerometer scale
        (``accel_scale`` (2,): x and y, where :func:`accel_scale_prior` gives a figure), the compass deviation
        (``compass_deviation`` (4,), rad), the DVL scale (``dvl_scale`` (1,)) and each relative-motion source's
        scale (``{source}_scale`` (1,)) where the graph estimates them; empty without marginals.
    accel_scale_sigma_ppm : float or None
        The accelerometer scale variable's prior one-sigma, ppm (None: no variable; :func:`accel_scale_prior`).
    accel_scale_note : str
        One line saying whether the accelerometer scale was modelled and which figure the prior came from
        (``fusion.graph.accel_scale_sigma_ppm`` or mission.toml's ``imu.accel_scale_ppm``); empty for the pose
        graph (no IMU).
    """

    factors: dict[str, FactorReport]
    downweighted: dict[str, int]
    keyframes: int
    variables: int
    n_factors: int
    iterations: int
    error_initial: float
    error_final: float
    timings_s: dict[str, float]
    solver: str
    peak_memory_mb: float = float("nan")
    constants_sigma: dict[str, F64] = field(default_factory=dict)
    accel_scale_sigma_ppm: float | None = None
    accel_scale_note: str = ""


@dataclass(frozen=True, eq=False)
class GraphResult(FusionResult):
    """:class:`~auvnav.fusion.FusionResult` of the graph smoother plus its :class:`GraphReport`.

    ``trajectory`` and ``smoothed`` are both the smoothed solution at the keyframes with marginal covariances;
    ``nis`` holds the squared whitened residuals at the solution (smoother residuals, not innovations), ``rejected``
    the measurements the robust kernels down-weighted.
    """

    report: GraphReport | None = None


_STAGES = ("init", "build", "solve", "marginals", "report")


def _clock() -> F64:
    """(wall, process CPU) seconds now: the stage timings report both (CPU time is what a loaded machine keeps)."""
    return np.array([time.perf_counter(), time.process_time()])


def _since(t0: F64) -> F64:
    return _clock() - t0


def peak_rss_mb() -> float:
    """The process's peak resident memory so far, MB: ``VmHWM`` of ``/proc/self/status`` (Linux; the high-water
    mark of this process image, not of a parent it was started from), else ``getrusage`` ``ru_maxrss``, else NaN.

    Not tracemalloc: tracing every Python allocation made the whole 1 h survey backend about 20x slower (a 600 s
    survey 28 s of CPU against 1.4 s without it), and it never saw GTSAM's C++ heap anyway.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0  # kB
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource
    except ImportError:  # Windows
        return float("nan")
    peak = float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024.0  # bytes on macOS, KiB elsewhere


def _height_terms(cov: F64, G_h: F64, t: F64, w: F64) -> tuple[F64, tuple[F64, F64]]:
    """A camera row's covariance given its heights and the heights' error as a linear map of sample noises.

    ``t, w`` (2, K): each end's altimeter sample times and weights (:class:`~auvnav.types.RelativeMotions`
    ``height_t``, ``height_w``; weight 0 is padding). Returns ``cov - G_h S G_h^T`` (``S`` the two heights'
    covariance, ``sum w_0 w_1`` over the shared samples) and ``(times, A)``: the distinct sample times (U,) and
    ``A = G_h W`` (3, U), so that the row's height error is ``A n`` with ``n`` the samples' unit noises.
    """
    keep = w != 0.0
    times = np.unique(t[keep])
    Wm = np.zeros((2, times.size))
    for e in range(2):
        np.add.at(Wm[e], np.searchsorted(times, t[e, keep[e]]), w[e, keep[e]])
    S_h = Wm @ Wm.T
    c = cov - G_h @ S_h @ G_h.T
    return 0.5 * (c + c.T), (times, G_h @ Wm)


FLOOR_ANCHOR_SIGMA_M = 100.0  # the floor's weak prior about its first guess: an anchor for iSAM2's first updates
FLOOR_INIT_WINDOW_S = 5.0  # each keyframe's first floor guess: the median over the altimeter samples this near


def _floor_factors(gcfg: GraphConfig, meta, tk: F64, p_k: F64, lin: Trajectory, Ia, al_t: F64, al_z: F64,
                   values: gtsam.Values, prior_factors: list, g_c: F64):  # fmt: skip
    """The seabed of ``GraphConfig.floor_heights``: floor depth variables, their random walk, the altimeter factors.

    One floor depth ``f_k`` per keyframe (``FL(k)``, m, positive down as ``p_n``) linked by a random walk along the
    track, ``f_{k+1} - f_k ~ N(0, q d_k)`` (``q = floor_sigma_m_per_sqrt_m^2``, ``d_k`` the horizontal distance
    between the keyframes at the linearisation point ``p_k``); a flat floor (``q = 0``) has one variable. The floor
    at a time between two keyframes is the linear interpolation of theirs. Each valid altimeter sample inside the
    keyframe span is one whitened row of its keyframe's factor (:func:`._models.altimeter_eval`: the range from the
    transducer along the beam to the floor, predicted at the sample's time), with the ``altimeter_kernel``. The first
    guesses are the linearisation point's floor depths at the samples (depth of the transducer plus range times the
    beam's down component), their median within ``FLOOR_INIT_WINDOW_S / 2`` of each keyframe.

    Returns ``floor_w`` (time -> (indices, weights) of the floor variables), the floor keys, and the factors as
    ``(k, factor, evaluate)`` with ``evaluate(values) -> (times, whitened norms)`` of the samples.
    """
    K = tk.size
    q = gcfg.floor_sigma_m_per_sqrt_m**2
    flat = q == 0.0
    keys = [FL(i) for i in range(1 if flat else K)]
    mount = meta.altimeter.mount
    r_ba = np.asarray(mount.r_b, np.float64)
    e_b = np.ascontiguousarray(mount.R_bs.as_matrix()[:, 2])
    sig = float(meta.altimeter.sigma_m)
    Rl = interp_rotations(lin.t, lin.att, al_t, extrapolate=True).as_matrix()
    zf = interp_vectors(lin.t, lin.pos_n, al_t, extrapolate=True)[:, 2] + (Rl @ r_ba)[:, 2] + al_z * (Rl @ e_b)[:, 2]
    if flat:
        f0 = np.array([np.median(zf)])
    else:
        a = np.searchsorted(al_t, tk - 0.5 * FLOOR_INIT_WINDOW_S)
        b = np.searchsorted(al_t, tk + 0.5 * FLOOR_INIT_WINDOW_S, side="right")
        f0 = np.array([np.median(zf[i:j]) if j > i else np.nan for i, j in zip(a, b, strict=True)])
        ok = np.isfinite(f0)
        f0 = np.interp(tk, tk[ok], f0[ok])
    for key, f in zip(keys, f0, strict=True):
        values.insert(key, np.array([f]))
    prior_factors.append(
        gtsam.PriorFactorVector(keys[0], f0[:1].copy(), gtsam.noiseModel.Isotropic.Sigma(1, FLOOR_ANCHOR_SIGMA_M))
    )
    if not flat:
        d = np.linalg.norm(np.diff(p_k[:, :2], axis=0), axis=1)
        for k in range(K - 1):
            sd = max(math.sqrt(q * d[k]), 1e-4)  # a hovering vehicle: the floor under it stays (nearly) put
            prior_factors.append(
                gtsam.BetweenFactorVector(keys[k], keys[k + 1], np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, sd))
            )

    def floor_w(t: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
        if flat:
            return (0,), (1.0,)
        k = int(np.clip(np.searchsorted(tk, t, side="right") - 1, 0, K - 2))
        w = float(np.clip((t - tk[k]) / (tk[k + 1] - tk[k]), 0.0, 1.0))
        return (k, k + 1), (1.0 - w, w)

    kind = _KERNELS[gcfg.altimeter_kernel]
    kw = float(gcfg.altimeter_kernel_k)
    z = np.ascontiguousarray(al_z)
    wf = np.zeros(al_t.size)
    if not flat:
        kn = np.minimum(Ia.k + 1, K - 1)
        wf = np.where(kn > Ia.k, np.clip(Ia.tau / (tk[kn] - tk[Ia.k] + 1e-300), 0.0, 1.0), 0.0)
    s0 = np.searchsorted(Ia.k, np.arange(K))
    s1 = np.searchsorted(Ia.k, np.arange(K), side="right")
    out = []
    for k in range(K):
        a0, a1 = int(s0[k]), int(s1[k])
        if a1 == a0:
            continue
        k0, k1 = (0, 0) if flat else (k, min(k + 1, K - 1))
        fk = [keys[k0]] if k1 == k0 else [keys[k0], keys[k1]]

        def evaluate(values, k=k, a0=a0, a1=a1, k0=k0, k1=k1):
            pose = values.atPose3(X(k))
            return M.altimeter_eval(
                pose.rotation().matrix(), pose.translation(), values.atVector(V(k)),
                values.atConstantBias(B(k)).accelerometer(), g_c, kind, kw, Ia.tau, Ia.dR, Ia.dp, Ia.J_pa, wf, z,
                sig, r_ba, e_b, float(values.atVector(keys[k0])[0]), float(values.atVector(keys[k1])[0]), a0, a1,
            )  # fmt: skip

        def err(this, values, H, evaluate=evaluate, two=len(fk) == 2):
            r, J, _ = evaluate(values)
            if H is not None:
                H[0] = np.ascontiguousarray(J[:, :6])
                H[1] = np.ascontiguousarray(J[:, 6:9])
                H[2] = np.ascontiguousarray(np.column_stack([J[:, 9:12], np.zeros((r.size, 3))]))
                if two:
                    H[3], H[4] = J[:, 12:13].copy(), J[:, 13:14].copy()
                else:
                    H[3] = (J[:, 12:13] + J[:, 13:14]).copy()
            return r

        def report(values, evaluate=evaluate, a0=a0, a1=a1):
            return al_t[a0:a1], evaluate(values)[2]

        fac = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(a1 - a0), [X(k), V(k), B(k), *fk], err)
        out.append((k, fac, report))
    return floor_w, keys, out


@functools.lru_cache(maxsize=64)  # one value per (width, dimension): called once per row
def kernel_width(k: float, dof: int, per_dof: bool) -> float:
    """The robust kernel's width on the whitened residual norm of a ``dof``-dimensional row.

    Parameters
    ----------
    k : float
        The configured width (``GraphConfig.*_kernel_k``), in sigmas.
    dof : int
        The row's dimension ``m``.
    per_dof : bool
        ``GraphConfig.kernel_width_per_dof``. False: ``k`` itself, whatever ``m``. True: ``k`` is read as a one-dof
        sigma and mapped to the Mahalanobis-norm threshold of the same chi-square tail probability,
        ``sqrt(chi2.isf(chi2.sf(k^2, 1), m))`` (M-estimation on Mahalanobis distances: the kernel's bend sits at
        the same quantile of a correct row's norm for every dimension, the way the ESKF's NIS gate is
        ``chi2.ppf(gate_probability, m)`` for an ``m``-dof update; ``m = 1`` gives ``k``).

    Returns
    -------
    float
        The width passed to the Huber / Cauchy kernel.
    """
    if not per_dof or dof <= 1:
        return float(k)
    return math.sqrt(float(chi2.isf(chi2.sf(k * k, 1), dof)))


def _kernel(kind: str, k: float, cov: F64) -> gtsam.noiseModel.Base:
    base = gtsam.noiseModel.Gaussian.Covariance(np.ascontiguousarray(cov))
    if kind == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), base)
    if kind == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(k), base)
    return base


def keyframe_indices(t_imu: F64, keyframe_s: float) -> NDArray[np.int64]:
    """IMU sample indices of the keyframes: the first and last sample and the samples nearest a ``keyframe_s`` grid."""
    t0, t1 = float(t_imu[0]), float(t_imu[-1])
    n = max(1, int(math.ceil((t1 - t0) / keyframe_s - 1e-9)))
    grid = np.linspace(t0, t1, n + 1)
    j = np.clip(np.searchsorted(t_imu, grid), 1, t_imu.size - 1)
    j = np.where(np.abs(t_imu[j - 1] - grid) <= np.abs(t_imu[j] - grid), j - 1, j)
    j[0], j[-1] = 0, t_imu.size - 1
    return np.unique(j)


@dataclass(frozen=True, eq=False)
class Increments:
    """IMU increments from the keyframe at or before each query time (see :mod:`._models`)."""

    k: NDArray[np.int64]
    tau: F64
    dR: F64
    dv: F64
    dp: F64
    J_va: F64
    J_pa: F64
    gyro: F64


def increments(
    imu, gyro_b: F64, accel_b: F64, tk: F64, tq: F64, tol: float = 1e-6, merge: float | None = None
) -> Increments:
    """IMU increments from the keyframe at or before each query time ``tq`` (inside the keyframe span).

    A query within ``tol`` of a keyframe takes the keyframe's; queries closer than ``merge`` (default ``tol``) to
    each other share one epoch."""
    K = tk.size
    tq = np.asarray(tq, np.float64)
    if tq.size == 0:
        z = np.zeros((0, 3))
        return Increments(
            np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3, 3)), z, z, np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), z
        )
    near = np.clip(np.searchsorted(tk, tq), 1, K - 1)
    dist = np.minimum(np.abs(tk[near - 1] - tq), np.abs(tk[near] - tq))
    T = np.unique(np.concatenate([tk, tq[dist > tol]]))
    keep = np.concatenate([[True], np.diff(T) > (tol if merge is None else merge)]) | np.isin(T, tk)
    T = T[keep]
    pre = preintegrate(imu, T, gyro_b=gyro_b, accel_b=accel_b)
    grp = np.clip(np.searchsorted(tk, T + tol, side="right") - 1, 0, K - 1)
    first = np.searchsorted(T, tk - tol)
    pos = np.arange(T.size) - first[grp]
    n = T.size
    Ra = np.tile(np.eye(3), (n, 1, 1))
    va = np.zeros((n, 3))
    pa = np.zeros((n, 3))
    ta = np.zeros(n)
    Jv = np.zeros((n, 3, 3))
    Jp = np.zeros((n, 3, 3))
    for m in range(1, int(pos.max()) + 1):
        idx = np.flatnonzero(pos == m)
        s = idx - 1
        Rs = Ra[s]
        dt = pre.dt[s]
        pa[idx] = pa[s] + va[s] * dt[:, None] + np.einsum("nij,nj->ni", Rs, pre.dp[s])
        va[idx] = va[s] + np.einsum("nij,nj->ni", Rs, pre.dv[s])
        Jp[idx] = Jp[s] + Jv[s] * dt[:, None, None] + Rs @ pre.J_pa[s]
        Jv[idx] = Jv[s] + Rs @ pre.J_va[s]
        Ra[idx] = Rs @ pre.dR[s]
        ta[idx] = ta[s] + dt
    qi = np.clip(np.searchsorted(T, tq), 1, n - 1)
    qi = np.where(np.abs(T[qi - 1] - tq) <= np.abs(T[qi] - tq), qi - 1, qi)
    return Increments(grp[qi], ta[qi], Ra[qi], va[qi], pa[qi], Jv[qi], Jp[qi], pre.gyro[qi])


def increments_at(
    imu, gyro_b: F64, accel_b: F64, tk: F64, tqs, tol: float = 1e-6, snap_s: float = 1e-7
) -> list[Increments]:
    """:func:`increments` at several sets of query times from one preintegration pass, each set's in its order.

    Every query keeps its own epoch, as one :func:`increments` call per set gives it: times of different sets are
    not merged, except those within ``snap_s`` of one IMU sample, which :func:`~auvnav.ins.preintegrate` puts on
    that sample anyway. What differs from one call per set is where the IMU intervals are split (at the other
    sets' times too), which moves the interval model's higher-order terms only (1e-11 m of the 1 h survey's path).
    """
    tqs = [np.asarray(t, np.float64) for t in tqs]
    allq = np.concatenate(tqs) if tqs else np.zeros(0)
    ti = np.asarray(imu.t)
    if allq.size:
        j = np.clip(np.searchsorted(ti, allq), 1, ti.size - 1)
        near = np.where(allq - ti[j - 1] < ti[j] - allq, j - 1, j)
        allq = np.where(np.abs(ti[near] - allq) <= snap_s, ti[near], allq)
    whole = increments(imu, gyro_b, accel_b, tk, allq, tol, merge=0.0)
    out, a = [], 0
    for t in tqs:
        sl = slice(a, a + t.size)
        out.append(Increments(*(getattr(whole, f.name)[sl] for f in fields(Increments))))
        a += t.size
    return out


def gyro_scale_sigma(cfg: FusionConfig, ispec: ImuSpec) -> float:
    """Prior one-sigma of the gyro scale-factor error (fraction), as the filter's: ``fusion.gyro_scale_sigma_ppm``,
    else the mission's ``imu.gyro_scale_ppm``, else 200 ppm."""
    decl = ispec.gyro_scale_ppm
    return (cfg.gyro_scale_sigma_ppm or (decl if decl > 0 else 200.0)) * 1e-6


def accel_scale_prior(gcfg: GraphConfig, ispec: ImuSpec) -> tuple[float | None, str]:
    """The accelerometer scale variable's prior one-sigma (ppm; None: no variable) and one line saying which figure.

    ``GraphConfig.estimate_accel_scale`` false: none. Unset: on where ``GraphConfig.accel_scale_sigma_ppm`` is
    set or mission.toml declares ``imu.accel_scale_ppm > 0``. The figure: ``accel_scale_sigma_ppm``, else the
    mission's ``imu.accel_scale_ppm``.

    Raises
    ------
    ConfigError
        ``estimate_accel_scale`` true, and neither the setting nor the mission gives a figure above 0.
    """
    decl = ispec.accel_scale_ppm
    own = gcfg.accel_scale_sigma_ppm
    what = f"mission.toml imu.accel_scale_ppm {'not declared' if decl is None else f'declared {decl:g} ppm'}"
    if gcfg.estimate_accel_scale is False:
        return None, f"accelerometer scale: not modelled (fusion.graph.estimate_accel_scale = false; {what})"
    if own is not None:
        return (
            own,
            f"accelerometer scale: x/y variable, prior {own:g} ppm from fusion.graph.accel_scale_sigma_ppm ({what})",
        )
    if decl is not None and decl > 0:
        return decl, f"accelerometer scale: x/y variable, prior {decl:g} ppm from mission.toml imu.accel_scale_ppm"
    if gcfg.estimate_accel_scale:
        raise ConfigError(
            "fusion.graph.estimate_accel_scale: true needs a figure: set fusion.graph.accel_scale_sigma_ppm or "
            f"declare imu.accel_scale_ppm > 0 in mission.toml ({what})"
        )
    return None, f"accelerometer scale: not modelled ({what})"


GYRO_SCALE_STEP = 1e-4  # the scale step of scaled_imu_factor's derivative preintegrations (100 ppm)
ACCEL_SCALE_STEP = 1e-4  # the same for the accelerometer scale variable (imu_scale_factor)


def scaled_imu_factor(
    imus: list[gtsam.CombinedImuFactor], s0: F64, step: float, key: int, at: gtsam.Values | None = None
) -> gtsam.CustomFactor:
    """An IMU factor with the gyro scale variable ``key``: first order in the scale change, exact in the samples.

    ``imus[0]`` is GTSAM's ``CombinedImuFactor`` preintegrated from the gyro samples calibrated with the scale
    ``s0`` (the gyro reads ``(1 + s)`` times the rate: samples ``/ (1 + s0)``); ``imus[1 + a]`` the same interval
    preintegrated with axis ``a``'s scale at ``s0 + step``. With ``e_a`` their whitened errors at the current
    variables, each brought to ``imus[0]``'s whitening (``T_a = R_0 R_a^-1``, the square-root informations), the
    residual is ``e_0 + sum_a (T_a e_a - e_0) (s_a - s0_a) / step``: the derivative on the scale is a difference of
    preintegrations of the very samples, so the rate's variation inside the interval acts through the rotation
    increments as it does (a gyro-bias equivalent ``w_bar * (s - s0)`` missed it: 30 % on a rate that swings about
    a small mean). Its Jacobians on the six keyframe variables are the same combination of GTSAM's;
    ``tests/test_fusion_graph_gyro_scale.py`` checks them against central differences, and the residual at a moved
    scale against a re-preintegration at that scale.

    With ``at`` (the graph's initial values), the derivative on the scale ``D = [(T_a e_a - e_0) / step]`` is
    taken once, at ``at``, and kept: the residual is ``e_0 + D (s - s0)``, its Jacobians ``imus[0]``'s and ``D``
    (one GTSAM linearisation per call instead of four). What that leaves out is the change of ``D`` with the
    keyframe variables times the scale change, second order (1 h survey: ``docs/benchmarks.md``, 15m).

    Keys: ``imus[0]``'s six (pose i, velocity i, pose j, velocity j, bias i, bias j), then ``key``; unit noise model.
    """
    ks = list(imus[0].keys())
    R0 = imus[0].noiseModel().R()
    T = [R0 @ np.linalg.inv(f.noiseModel().R()) for f in imus[1:]]
    s0 = np.asarray(s0, np.float64).copy()
    base, moved = imus[0], imus[1:]
    cols = (slice(0, 6), slice(6, 9), slice(9, 15), slice(15, 18), slice(18, 24), slice(24, 30))
    if at is not None:
        e_at = base.whitenedError(at)
        D = np.column_stack([(Ta @ f.whitenedError(at) - e_at) / step for Ta, f in zip(T, moved, strict=True)])

        def err_once(this, values, H):
            ds = values.atVector(key) - s0
            if H is None:
                return base.whitenedError(values) + D @ ds
            A0, b0 = base.linearize(values).jacobian()  # whitened: b = -whitened error
            for i, c in enumerate(cols):
                H[i] = np.ascontiguousarray(A0[:, c])
            H[6] = D
            return D @ ds - b0

        return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(15), [*ks, key], err_once)

    def err(this, values, H):
        w = (values.atVector(key) - s0) / step
        if H is None:
            e0 = base.whitenedError(values)
            e = [Ta @ f.whitenedError(values) for Ta, f in zip(T, moved, strict=True)]
            return e0 + sum((ea - e0) * wa for ea, wa in zip(e, w, strict=True))
        A0, b0 = base.linearize(values).jacobian()  # whitened: b = -whitened error
        A = A0 * (1.0 - w.sum())
        r = -b0 * (1.0 - w.sum())
        Hs = np.empty((15, 3))
        for a, (Ta, f) in enumerate(zip(T, moved, strict=True)):
            Aa, ba = f.linearize(values).jacobian()
            A += (Ta @ Aa) * w[a]
            r -= (Ta @ ba) * w[a]
            Hs[:, a] = (b0 - Ta @ ba) / step
        for i, c in enumerate(cols):
            H[i] = np.ascontiguousarray(A[:, c])
        H[6] = Hs
        return r

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(15), [*ks, key], err)


def imu_scale_factor(base: gtsam.CombinedImuFactor, groups: list, at: gtsam.Values) -> gtsam.CustomFactor:
    """An IMU factor with scale variables, first order in each scale change, the derivatives taken once at ``at``.

    ``groups`` holds ``(key, s0, step, moved)`` per scale variable: ``moved[a]`` is ``base``'s interval
    preintegrated with axis ``a``'s scale at ``s0 + step`` (the samples divided by ``1 + s0 + step e_a`` instead
    of ``1 + s0``). As :func:`scaled_imu_factor` with ``at`` (which it equals for one gyro group): the residual is
    ``e_0 + sum_g D_g (s_g - s0_g)``, ``D_g = [(T_a e_a - e_0) / step]`` at ``at``, ``T_a`` bringing each moved
    factor's whitening to ``base``'s. For the accelerometer's scale the preintegrated velocity and position are
    linear in the samples, so ``D`` is exact in them; what is left out is ``D``'s change with the keyframe
    variables times the scale change (second order). Keys: ``base``'s six, then each group's key; unit noise.
    """
    R0 = base.noiseModel().R()
    e_at = base.whitenedError(at)
    keys, Ds, s0s = list(base.keys()), [], []
    for key, s0, step, moved in groups:
        T = [R0 @ np.linalg.inv(f.noiseModel().R()) for f in moved]
        Ds.append(np.column_stack([(Ta @ f.whitenedError(at) - e_at) / step for Ta, f in zip(T, moved, strict=True)]))
        keys.append(key)
        s0s.append(np.asarray(s0, np.float64).copy())
    gkeys = keys[6:]
    cols = (slice(0, 6), slice(6, 9), slice(9, 15), slice(15, 18), slice(18, 24), slice(24, 30))

    def err(this, values, H):
        r = sum(D @ (values.atVector(k) - s) for D, k, s in zip(Ds, gkeys, s0s, strict=True))
        if H is None:
            return base.whitenedError(values) + r
        A0, b0 = base.linearize(values).jacobian()  # whitened: b = -whitened error
        for i, c in enumerate(cols):
            H[i] = np.ascontiguousarray(A0[:, c])
        for j, D in enumerate(Ds):
            H[6 + j] = D
        return r - b0

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(15), keys, err)


def imu_noise(ispec: ImuSpec, cfg: FusionConfig) -> tuple[float, float, float, float]:
    """The IMU's continuous-time noise as the graph declares it to GTSAM, from the mission's ``ImuSpec``.

    Returns
    -------
    sg, sa : float
        White-noise densities of the gyro (rad/s/sqrt(Hz)) and accelerometer (m/s^2/sqrt(Hz)): the datasheet's ARW
        and VRW times ``cfg.noise_scale``. GTSAM takes ``sg**2``, ``sa**2`` as continuous covariances and divides by
        each step's ``dt``, so a sample's sigma is ``density * sqrt(rate)``, as ``sim.nav.simulate_imu`` draws it.
    q_bg, q_ba : float
        Bias random-walk intensities, ``2 sigma**2 / tau`` (the white noise driving the Gauss-Markov bias of
        steady-state sigma = the bias instability), rad^2/s^3 and m^2/s^5.

    ``tests/test_fusion_graph_imu_noise.py`` checks these against the simulator's draws through GTSAM's
    preintegration covariance.
    """
    sg = ispec.gyro_arw_deg_sqrt_h * DEG_PER_SQRT_H * cfg.noise_scale
    sa = ispec.accel_vrw_m_s_sqrt_h * M_PER_S_PER_SQRT_H * cfg.noise_scale
    sbg = max(ispec.gyro_bias_instability_deg_h * DEG_PER_HOUR, 1e-9)
    sba = max(ispec.accel_bias_instability_mg * MG, 1e-9)
    tau = ispec.bias_correlation_time_s
    return sg, sa, 2.0 * sbg**2 / tau, 2.0 * sba**2 / tau


def _imu_params(sg: float, sa: float, q_ba: float, q_bg: float, g_n: F64, om: F64 | None):
    p = gtsam.PreintegrationCombinedParams(np.asarray(g_n, np.float64))
    p.setGyroscopeCovariance(np.eye(3) * sg**2)
    p.setAccelerometerCovariance(np.eye(3) * sa**2)
    p.setIntegrationCovariance(np.eye(3) * 1e-10)
    p.setBiasAccCovariance(np.eye(3) * max(q_ba, 1e-16))
    p.setBiasOmegaCovariance(np.eye(3) * max(q_bg, 1e-18))
    if om is not None:
        p.setOmegaCoriolis(np.asarray(om, np.float64))
    return p


def _initial_guess(bundle, cfg, use, init, tk):
    """ESKF (aids only) interpolated at the keyframes, and the filter pass itself (the linearisation point that
    :func:`dvl_sample_sigma` reads at the DVL samples' times)."""
    sens = {s for s in use if s in {"dvl", "depth", "heading", "attitude", "position", "zupt"}}
    res = run_filter(bundle, cfg, sensors=sens, initial=init, name="graph-init")
    tr = res.trajectory
    p = interp_vectors(tr.t, tr.pos_n, tk, extrapolate=True)
    v = interp_vectors(tr.t, tr.vel_n, tk, extrapolate=True)
    R = interp_rotations(tr.t, tr.att, tk, extrapolate=True).as_matrix()
    ba = interp_vectors(tr.t, res.accel_bias_b, tk, extrapolate=True)
    bg = interp_vectors(tr.t, res.gyro_bias_b, tk, extrapolate=True)
    dev = res.options.get("compass_deviation")
    db = res.options.get("depth_bias")
    gs = res.options.get("gyro_scale")
    cal = np.zeros(4)  # the filter pass's DVL scale and misalignment, when it estimates them
    if "dvl_scale" in res.options:
        cal[0] = res.options["dvl_scale"][-1]
    if "dvl_misalignment" in res.options:
        cal[1:] = res.options["dvl_misalignment"][-1]
    return (
        p, v, R, ba, bg, (None if dev is None else dev[-1]), (None if db is None else float(db[-1])),
        (None if gs is None else gs[-1]), cal, res,
    )  # fmt: skip


def dvl_sample_sigma(
    t: F64, sig0: float, sigk: float, lin: Trajectory, lin_bg: F64, gyro_t: F64, gyro_b: F64, r_bd: F64, scale: float
) -> F64:
    """One-sigma noise of each DVL sample, ``sig0 + sigk |h|``, at the speed ``|h|`` the linearisation point predicts.

    The DVL's noise grows with its speed (``DvlSpec.sigma_per_speed``). Taken at the *measured* speed ``|z|``, a
    sample's weight ``1 / sigma(|z|)^2`` falls when its own along-track noise ``n`` is positive and rises when it is
    negative, so a weighted fit of the velocity is biased low by ``E[w n] / E[w] = -2 sigk sigma`` (first order in
    ``n``): at the simulated pool's 0.7 m/s (``sig0`` 5 mm/s, ``sigk`` 0.01) a DVL scale 3.4e-4 too small, which the
    graph's DVL scale variable took and the camera's scale then showed against the DVL. The ESKF takes the noise at
    its predicted measurement (``fusion._kernel._ev_dvl``); the graph takes it at the linearisation point's (the
    filter pass ``lin`` with its gyro bias ``lin_bg``): ``h = (1 + s) R_db (R_bn v_n + omega_b x r_bd)`` at the
    sample's time, ``omega_b`` the calibrated gyro less the pass's bias (``R_db`` does not change the norm). The
    pass's velocity holds only its Kalman gain's share of the sample's own noise, so the weights are (nearly)
    uncorrelated with the noise they weigh: variance weights from the fitted mean, not from the response (Carroll
    and Ruppert, *Transformation and Weighting in Regression*, 1988, ch. 2).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    sig0, sigk : float
        ``DvlSpec.sigma_m_s`` and ``sigma_per_speed`` (times ``FusionConfig.dvl_sigma_scale``).
    lin : Trajectory
        The linearisation point (its ``vel_n`` and ``att``).
    lin_bg : ndarray, shape (len(lin), 3)
        Its gyro bias, rad/s.
    gyro_t, gyro_b : ndarray
        IMU times (M,) and body-frame gyro samples (M, 3), rad/s, as the graph preintegrates them.
    r_bd : ndarray, shape (3,)
        DVL lever arm in ``b``, m.
    scale : float
        The pass's DVL scale-factor error (0 when not estimated).

    Returns
    -------
    ndarray, shape (N,)
        One-sigma per sample and axis, m/s.
    """
    t = np.asarray(t, np.float64)
    if t.size == 0:
        return np.zeros(0)
    vn = interp_vectors(lin.t, lin.vel_n, t, extrapolate=True)
    Rn = interp_rotations(lin.t, lin.att, t, extrapolate=True)
    w = interp_vectors(gyro_t, gyro_b, t, extrapolate=True) - interp_vectors(lin.t, lin_bg, t, extrapolate=True)
    vb = Rn.inv().apply(vn) + np.cross(w, np.asarray(r_bd, np.float64))
    return sig0 + sigk * (1.0 + scale) * np.linalg.norm(vb, axis=1)


def run_graph(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    relative: list[RelativeMotions] | tuple[RelativeMotions, ...] = (),
    sensors: set[str] | frozenset[str] | None = None,
    smooth: bool = True,
    initial: InitialState | None = None,
    name: str = "fusion",
    graph: GraphConfig | None = None,
) -> GraphResult:
    """Smooth a mission over a factor graph (GTSAM); same inputs as :func:`auvnav.fusion.run_filter`.

    Parameters
    ----------
    bundle : MissionBundle
        With an IMU: the inertial graph of this module; without one, the pose graph of
        :func:`auvnav.fusion.graph.pose_graph.run_pose_graph`.
    config : FusionConfig, optional
        Noise scales, initial sigmas, bias model and optional states as for the filter.
    relative : sequence of RelativeMotions
        Sonar/camera odometry and loop closures (used when their source, or ``"relative"``, is selected).
    sensors : set of str, optional
        As for :func:`run_filter` (None: every stream present).
    smooth : bool
        Ignored (the graph is a smoother); kept for the backend signature.
    initial : InitialState, optional
        Start state (default :func:`auvnav.fusion.initial_state`).
    name : str
        Name of the output trajectory.
    graph : GraphConfig, optional
        Graph settings (default ``config.graph``, the ``[fusion.graph]`` section).

    Returns
    -------
    GraphResult

    Raises
    ------
    EstimationError
        Too short a mission, or the solver/marginals failed (indefinite system).
    """
    del smooth
    cfg = config or FusionConfig()
    gcfg = graph or cfg.graph
    imu = bundle.imu
    use = set(ALL_SENSORS - {"zupt"}) if sensors is None else set(sensors)
    if imu is None or len(imu) < 2:
        from .pose_graph import run_pose_graph

        return run_pose_graph(bundle, cfg, relative=relative, sensors=sensors, initial=initial, name=name, graph=gcfg)
    return _run(bundle, cfg, gcfg, relative, use, initial, name, _clock())


def _run(bundle, cfg, gcfg, relative, use, initial, name, tic) -> GraphResult:
    imu = bundle.imu
    meta = bundle.meta
    ispec = meta.imu or ImuSpec()
    sg, sa, q_bg, q_ba = imu_noise(ispec, cfg)
    sbg = max(ispec.gyro_bias_instability_deg_h * DEG_PER_HOUR, 1e-9)
    sba = max(ispec.accel_bias_instability_mg * MG, 1e-9)
    gon = ispec.gyro_turn_on_bias_deg_h * DEG_PER_HOUR
    aon = ispec.accel_turn_on_bias_mg * MG
    sbg0, sba0 = math.hypot(gon, sbg), math.hypot(aon, sba)
    gyro_b, accel_b = imu_in_body(imu, ispec.mount.R_bs, ispec.mount.r_b)
    lat = None if meta.mission.origin_lat_deg is None else meta.mission.origin_lat_deg * DEG
    g_n = np.asarray(gravity_n(lat if cfg.latitude_gravity else None, meta.mission.origin_alt_m), np.float64)
    om = earth_rate_n(lat) if (cfg.earth_rotation and lat is not None) else None
    if cfg.earth_rotation and lat is None:
        raise EstimationError("run_graph: fusion.earth_rotation needs mission.origin_lat_deg in mission.toml")
    t_imu = np.asarray(imu.t)
    kidx = keyframe_indices(t_imu, gcfg.keyframe_s)
    tk = t_imu[kidx]
    K = tk.size
    if K < 2:
        raise EstimationError("run_graph: the IMU span holds fewer than two keyframes")
    t_start, t_end = float(tk[0]), float(tk[-1])

    init = initial if initial is not None else initial_state(bundle, use_truth=cfg.init_from_truth)
    t0 = _clock()
    p0, v0, R0, ba0, bg0, dev0, db0, gs, cal0, lin = _initial_guess(bundle, cfg, use, init, tk)
    t_init = _since(t0)
    use_gs = gs is not None and gcfg.estimate_gyro_scale
    if gs is not None:
        # the gyro scale factor (the gyro reads (1 + s) times the rate): the filter pass's estimate calibrates the
        # gyro samples; with estimate_gyro_scale the graph's scale variable corrects each IMU factor from there
        # (scaled_imu_factor), else the estimate stays fixed
        gs = np.asarray(gs, np.float64)
        gyro_b = gyro_b / (1.0 + gs)[None, :]

    # ---------------- streams ----------------
    def inside(t):
        return (t >= t_start) & (t <= t_end)

    dvl = bundle.dvl if "dvl" in use else None
    dep = bundle.depth if "depth" in use else None
    hdg = bundle.heading if "heading" in use else None
    att = bundle.attitude if ("attitude" in use and cfg.use_attitude) else None
    dev_decl = meta.heading.deviation_sigma_deg if meta.heading is not None else 0.0
    want_dev = cfg.estimate_compass_deviation if cfg.estimate_compass_deviation is not None else dev_decl > 0
    dev_sigma = (cfg.compass_deviation_sigma_deg or (dev_decl if dev_decl > 0 else 1.0)) * DEG
    empty3 = np.zeros((0, 3))

    def inc(t):
        return increments(imu, gyro_b, accel_b, tk, t)

    # DVL
    if dvl is not None:
        m = inside(dvl.t) & dvl.valid.any(axis=1)
        dvl_i = np.flatnonzero(m)
        dspec = meta.dvl or DvlSpec()
        v_z = np.where(dvl.valid[dvl_i], dvl.vel_d[dvl_i], 0.0)
        v_valid = np.ascontiguousarray(dvl.valid[dvl_i])
        r_bd = np.asarray(dspec.mount.r_b, np.float64)
        R_bd = np.ascontiguousarray(dspec.mount.R_bs.as_matrix())
        v_t = dvl.t[dvl_i]
        # each sample's noise at the speed the linearisation point predicts, not the measured one (which would
        # weight the samples by their own noise: dvl_sample_sigma)
        v_sig = dvl_sample_sigma(
            v_t, dspec.sigma_m_s * cfg.dvl_sigma_scale, dspec.sigma_per_speed * cfg.dvl_sigma_scale, lin.trajectory,
            lin.gyro_bias_b, t_imu, gyro_b, r_bd, float(cal0[0]),
        )  # fmt: skip
    else:
        v_z, v_valid, v_sig, v_t = empty3, np.zeros((0, 3), bool), np.zeros(0), np.zeros(0)
        r_bd, R_bd = np.zeros(3), np.eye(3)
    if dep is not None:
        dep_i = np.flatnonzero(inside(dep.t))
        d_z = np.asarray(dep.depth[dep_i], np.float64)
        d_sig = (meta.depth.sigma_m if meta.depth else 0.02) * cfg.depth_sigma_scale
        r_dep = np.asarray(meta.depth.mount.r_b if meta.depth else np.zeros(3), np.float64)
        d_t = dep.t[dep_i]
    else:
        d_z, d_sig, r_dep, d_t = np.zeros(0), 0.02, np.zeros(3), np.zeros(0)
    use_db = cfg.estimate_depth_bias and dep is not None and d_z.size > 0
    # heading: the compass, else the AHRS yaw
    if hdg is not None:
        hi = np.flatnonzero(inside(hdg.t))
        h_t, h_z = hdg.t[hi], np.asarray(hdg.yaw[hi], np.float64)
        h_sig = (meta.heading.sigma_deg if meta.heading else 1.0) * DEG * cfg.heading_sigma_scale
    elif att is not None:
        hi = np.flatnonzero(inside(att.t) & np.isfinite(att.rpy[:, 2]))
        h_t, h_z = att.t[hi], np.asarray(att.rpy[hi, 2], np.float64)
        h_sig = (meta.attitude.yaw_sigma_deg if meta.attitude else 1.0) * DEG * cfg.heading_sigma_scale
    else:
        h_t, h_z, h_sig = np.zeros(0), np.zeros(0), 1.0
    use_dev = bool(want_dev and hdg is not None and h_z.size > 0)
    if att is not None:
        qi = np.flatnonzero(inside(att.t))
        q_t, q_z = att.t[qi], np.ascontiguousarray(att.rpy[qi, :2])
        q_sig = (meta.attitude.sigma_deg if meta.attitude else 0.2) * DEG
    else:
        q_t, q_z, q_sig = np.zeros(0), np.zeros((0, 2)), 1.0
    # position fixes (USBL, GPS): each at its own time, predicted from the keyframe at or before it
    fix = bundle.position if "position" in use else None
    if fix is not None:
        fi = np.flatnonzero(inside(fix.t))
        f_t = fix.t[fi]
        f_z = np.where(np.isfinite(fix.pos_n[fi]), fix.pos_n[fi], 0.0)
        f_cov = np.asarray(fix.cov_n[fi], np.float64) * cfg.position_sigma_scale**2
        f_m = np.where(fix.horizontal_only[fi], 2, 3)
        r_fix = np.asarray(meta.position.mount.r_b if meta.position is not None else np.zeros(3), np.float64)
    else:
        f_t, f_z, f_cov, f_m, r_fix = np.zeros(0), empty3, np.zeros((0, 3, 3)), np.zeros(0, np.int64), np.zeros(3)
    # the seabed (floor_heights): the altimeter samples, where camera rows carry the heights they assumed
    alt = bundle.altimeter
    use_floor = bool(
        gcfg.floor_heights
        and alt is not None
        and meta.altimeter is not None
        and any(rm.height is not None and len(rm) and (rm.source in use or "relative" in use) for rm in relative)
    )
    if use_floor:
        ai = np.flatnonzero(inside(alt.t) & np.asarray(alt.valid, bool) & np.isfinite(alt.altitude))
        al_t, al_z = alt.t[ai], np.asarray(alt.altitude[ai], np.float64)
        use_floor = al_t.size > 0
    if not use_floor:
        al_t, al_z = np.zeros(0), np.zeros(0)
    # the IMU increments to every aiding sample and fix from one preintegration pass over the IMU (one pass per
    # stream cost 0.4 s each on the 1 h survey)
    Iv, Id, Ih, Iq, If, Ia = increments_at(imu, gyro_b, accel_b, tk, (v_t, d_t, h_t, q_t, f_t, al_t))

    # ---------------- graph ----------------
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    params = _imu_params(sg, sa, q_ba, q_bg, g_n, om)
    for k in range(K):
        values.insert(X(k), gtsam.Pose3(gtsam.Rot3(R0[k]), p0[k]))
        values.insert(V(k), np.asarray(v0[k], np.float64))
        values.insert(B(k), gtsam.imuBias.ConstantBias(ba0[k], bg0[k]))
    if use_dev:
        values.insert(DEV, np.zeros(4) if dev0 is None else np.asarray(dev0, np.float64))
    if use_db:
        values.insert(DBIAS, np.array([0.0 if db0 is None else db0]))
    # DVL scale and misalignment: constants of the mission, as the filter's optional states
    has_dvl = v_t.size > 0
    use_ds = bool(wants_dvl_scale(meta, cfg) and has_dvl)
    use_dm = bool(cfg.estimate_dvl_misalignment and has_dvl)
    if use_ds:
        values.insert(DSCALE, cal0[:1].copy())
    if use_dm:
        values.insert(DMIS, cal0[1:].copy())
    if use_gs:
        values.insert(GSCALE, gs.copy())
    as_ppm, as_note = accel_scale_prior(gcfg, ispec)
    use_as = as_ppm is not None
    if use_as:
        values.insert(ASCALE, np.zeros(2))
    # priors
    Ri = np.asarray(init.att.as_matrix())
    cov_phi = np.diag([(cfg.init_tilt_sigma_deg * DEG) ** 2] * 2 + [(cfg.init_yaw_sigma_deg * DEG) ** 2])
    cov6 = np.zeros((6, 6))
    cov6[:3, :3] = Ri.T @ cov_phi @ Ri
    cov6[3:, 3:] = np.eye(3) * cfg.init_pos_sigma_m**2
    prior_factors = []
    prior_factors.append(
        gtsam.PriorFactorPose3(
            X(0),
            gtsam.Pose3(gtsam.Rot3(Ri), np.asarray(init.pos_n, np.float64)),
            gtsam.noiseModel.Gaussian.Covariance(cov6),
        )
    )
    prior_factors.append(
        gtsam.PriorFactorVector(
            V(0), np.asarray(init.vel_n, np.float64), gtsam.noiseModel.Isotropic.Sigma(3, cfg.init_vel_sigma_m_s)
        )
    )
    prior_factors.append(
        gtsam.PriorFactorConstantBias(
            B(0), gtsam.imuBias.ConstantBias(), gtsam.noiseModel.Diagonal.Sigmas(np.array([sba0] * 3 + [sbg0] * 3))
        )
    )
    if use_dev:
        prior_factors.append(gtsam.PriorFactorVector(DEV, np.zeros(4), gtsam.noiseModel.Isotropic.Sigma(4, dev_sigma)))
    if use_db:
        prior_factors.append(
            gtsam.PriorFactorVector(DBIAS, np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, cfg.depth_bias_sigma_m))
        )
    if use_ds:
        prior_factors.append(
            gtsam.PriorFactorVector(
                DSCALE, np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, dvl_scale_prior(meta, cfg))
            )
        )
    if use_dm:
        sig_mu = cfg.dvl_misalignment_sigma_deg * DEG
        prior_factors.append(gtsam.PriorFactorVector(DMIS, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, sig_mu)))
    if use_gs:
        prior_factors.append(
            gtsam.PriorFactorVector(
                GSCALE, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, gyro_scale_sigma(cfg, ispec))
            )
        )

    if use_as:
        prior_factors.append(
            gtsam.PriorFactorVector(ASCALE, np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, as_ppm * 1e-6))
        )

    # IMU factors: midpoint samples between consecutive IMU times
    am = 0.5 * (accel_b[1:] + accel_b[:-1])
    wm = 0.5 * (gyro_b[1:] + gyro_b[:-1])
    dts = np.diff(t_imu)
    imu_factors = []
    zero_bias = gtsam.imuBias.ConstantBias()
    # with the gyro scale variable: each axis's scale also moved by GYRO_SCALE_STEP (scaled_imu_factor)
    wms = [wm] + [wm * ((1.0 + gs) / (1.0 + gs + GYRO_SCALE_STEP * e))[None, :] for e in np.eye(3)] if use_gs else [wm]
    for k in range(K - 1):
        i0, i1 = int(kidx[k]), int(kidx[k + 1])
        facs = []
        for w_s in wms:
            pim = gtsam.PreintegratedCombinedMeasurements(params, zero_bias)
            for i in range(i0, i1):
                pim.integrateMeasurement(am[i], w_s[i], float(dts[i]))
            facs.append(gtsam.CombinedImuFactor(X(k), V(k), X(k + 1), V(k + 1), B(k), B(k + 1), pim))
        if use_as:  # the x and y accelerometer scales moved by ACCEL_SCALE_STEP (the samples / (1 + step)); z's
            # times gravity is a z bias to first order in the tilt, so it is left to the z bias (a z variable
            # came out with 41 ppm sigmas, 2-10 of them off the simulator's draws on five pool seeds: what little
            # tells the two apart, second order in the tilt, is below the vertical channel's own model errors)
            afacs = []
            for e in np.eye(3)[:2]:
                a_s = am[i0:i1] / (1.0 + ACCEL_SCALE_STEP * e)[None, :]
                pim = gtsam.PreintegratedCombinedMeasurements(params, zero_bias)
                for i in range(i0, i1):
                    pim.integrateMeasurement(a_s[i - i0], wms[0][i], float(dts[i]))
                afacs.append(gtsam.CombinedImuFactor(X(k), V(k), X(k + 1), V(k + 1), B(k), B(k + 1), pim))
            groups = [(GSCALE, gs, GYRO_SCALE_STEP, facs[1:])] if use_gs else []
            groups.append((ASCALE, np.zeros(2), ACCEL_SCALE_STEP, afacs))
            imu_factors.append(imu_scale_factor(facs[0], groups, values))
        else:
            imu_factors.append(scaled_imu_factor(facs, gs, GYRO_SCALE_STEP, GSCALE, at=values) if use_gs else facs[0])

    # aiding factors
    kind = _KERNELS[gcfg.aiding_kernel]
    # per block: the DVL (a full sample's 3 dof), depth, heading, roll/pitch
    kk = np.array([kernel_width(gcfg.aiding_kernel_k, m, gcfg.kernel_width_per_dof) for m in (3, 1, 1, 2)])

    def sl(I: Increments):
        return np.searchsorted(I.k, np.arange(K)), np.searchsorted(I.k, np.arange(K), side="right")

    va0, va1 = sl(Iv)
    da0, da1 = sl(Id)
    ha0, ha1 = sl(Ih)
    qa0, qa1 = sl(Iq)
    nvalid = v_valid.sum(axis=1) if v_valid.size else np.zeros(0, np.int64)
    cum_v = np.concatenate([[0], np.cumsum(nvalid)])
    g_c = np.ascontiguousarray(g_n)
    w_at = np.ascontiguousarray(Iv.gyro)
    dev_z = np.zeros(4)
    db_z = np.zeros(1)
    cal_z = np.zeros(4)
    aid_keys = []

    def make_aiding(k: int):
        a0, a1, d0, d1 = int(va0[k]), int(va1[k]), int(da0[k]), int(da1[k])
        h0, h1, q0, q1 = int(ha0[k]), int(ha1[k]), int(qa0[k]), int(qa1[k])
        m = int(cum_v[a1] - cum_v[a0]) + (d1 - d0) + (h1 - h0) + 2 * (q1 - q0)
        if m == 0:
            return None
        has_dev = use_dev and h1 > h0
        has_db = use_db and d1 > d0
        has_ds = use_ds and a1 > a0
        has_dm = use_dm and a1 > a0
        # the factor's variables and their columns of aiding_eval's Jacobian; the optional ones when they are in
        # the graph and this keyframe has rows that see them
        used = [
            (X(k), slice(0, 6), True),
            (V(k), slice(6, 9), True),
            (B(k), slice(9, 15), True),
            (DEV, slice(15, 19), has_dev),
            (DBIAS, slice(19, 20), has_db),
            (DSCALE, slice(20, 21), has_ds),
            (DMIS, slice(21, 24), has_dm),
        ]
        keys = [key for key, _, on in used if on]
        cols = [c for _, c, on in used if on]

        def evaluate(values):
            pose = values.atPose3(X(k))
            Rk = pose.rotation().matrix()
            pk = pose.translation()
            vk = values.atVector(V(k))
            bias = values.atConstantBias(B(k))
            dev = values.atVector(DEV) if has_dev else dev_z
            db = values.atVector(DBIAS) if has_db else db_z
            cal = cal_z
            if has_ds or has_dm:
                cal = np.zeros(4)
                if has_ds:
                    cal[0] = values.atVector(DSCALE)[0]
                if has_dm:
                    cal[1:] = values.atVector(DMIS)
            return M.aiding_eval(
                Rk, pk, vk, bias.accelerometer(), bias.gyroscope(), dev, db, cal, g_c, kind, kk,
                Iv.tau, Iv.dR, Iv.dv, Iv.J_va, w_at, v_z, v_valid, v_sig, r_bd, R_bd, a0, a1,
                Id.tau, Id.dR, Id.dp, Id.J_pa, d_z, float(d_sig), r_dep, d0, d1,
                Ih.dR, h_z, float(h_sig), h0, h1,
                Iq.dR, q_z, float(q_sig), q0, q1,
                m,
            )  # fmt: skip

        def err(this, values, H):
            r, J, _, _ = evaluate(values)
            if H is not None:
                for i, c in enumerate(cols):
                    H[i] = np.ascontiguousarray(J[:, c])
            return r

        return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(m), keys, err), evaluate

    aiding = []
    for k in range(K):
        f = make_aiding(k)
        if f is not None:
            aiding.append((k, f[0], f[1]))
            aid_keys.append(k)

    # the seabed: floor depth variables, their random walk and the altimeter factors (_floor_factors)
    floor_w, floor_keys, alt_factors = None, [], []
    if use_floor:
        floor_w, floor_keys, alt_factors = _floor_factors(
            gcfg, meta, tk, p0, lin.trajectory, Ia, al_t, al_z, values, prior_factors, g_c
        )

    # relative motions
    rel_rows = []
    for rm in relative:
        if len(rm) and (rm.source in use or "relative" in use):
            msk = (rm.t0 >= t_start) & (rm.t1 <= t_end)
            cond = gcfg.condition_on_attitude and rm.rp_assumed is not None
            on_floor = use_floor and rm.height is not None
            hgt = cond and gcfg.correlate_heights and rm.height_t is not None and not on_floor
            for j in np.flatnonzero(msk):
                cov_j = rm.cov_given_rp[j] if cond else rm.cov[j]
                rp_j = (rm.rp_assumed[j], rm.rp_jacobian[j]) if cond else (_NO_RP, _NO_G)
                h_j = f_j = None
                if hgt:
                    cov_j, h_j = _height_terms(cov_j, rm.height_jacobian[j], rm.height_t[j], rm.height_w[j])
                if on_floor:  # the graph's own heights replace the front end's: their error leaves the row
                    cov_j, _ = _height_terms(cov_j, rm.height_jacobian[j], rm.height_t[j], rm.height_w[j])
                    f_j = (np.ascontiguousarray(rm.height_jacobian[j], np.float64), rm.height[j].copy())
                rel_rows.append(
                    (float(rm.t0[j]), float(rm.t1[j]), np.asarray(rm.delta[j]), np.asarray(cov_j), rm.source, rp_j,
                     h_j, f_j)
                )  # fmt: skip
    # the altimeter samples the camera rows' heights share: one unit noise variable each (prior N(0, 1))
    a_times = np.unique(np.concatenate([r[6][0] for r in rel_rows if r[6] is not None] or [np.zeros(0)]))
    for i in range(a_times.size):
        values.insert(A(i), np.zeros(1))
        prior_factors.append(gtsam.PriorFactorVector(A(i), np.zeros(1), gtsam.noiseModel.Unit.Create(1)))
    src_names = sorted({r[4] for r in rel_rows})
    use_scale = cfg.estimate_relative_scale
    # the graph's own camera figure, when set, stands in for the filter's (the one rule: relative_scale_prior)
    scale_cfg = (
        cfg
        if gcfg.camera_scale_sigma is None
        else cfg.model_copy(update={"camera_scale_sigma": gcfg.camera_scale_sigma})
    )
    for i, _s in enumerate(src_names if use_scale else []):
        values.insert(S(i), np.zeros(1))
        sig_s = relative_scale_prior(_s, scale_cfg)
        prior_factors.append(gtsam.PriorFactorVector(S(i), np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, sig_s)))
    rel_factors = []  # (kb, factor, source, t0, t1, whiten info)
    if rel_rows:
        I0 = inc(np.array([r[0] for r in rel_rows]))
        I1 = inc(np.array([r[1] for r in rel_rows]))
        r_bc = np.asarray(meta.camera.mount.r_b if meta.camera is not None else np.zeros(3), np.float64)
        for j, (rt0, rt1, delta, cov, src, rp_j, h_j, f_j) in enumerate(rel_rows):
            ka, kb = int(I0.k[j]), int(I1.k[j])
            loop = src.endswith("_loop")
            kname = gcfg.loop_kernel if loop else gcfg.odometry_kernel
            kwid = kernel_width(
                gcfg.loop_kernel_k if loop else gcfg.odometry_kernel_k, cov.shape[0], gcfg.kernel_width_per_dof
            )
            noise = _kernel(kname, kwid, cov)
            si = src_names.index(src)
            keys = [X(ka), V(ka), B(ka)] if ka == kb else [X(ka), V(ka), B(ka), X(kb), V(kb), B(kb)]
            if use_scale:
                keys.append(S(si))
            o_h = len(keys)  # the altimeter samples' noise variables, then
            a_keys = [] if h_j is None else [A(int(i)) for i in np.searchsorted(a_times, h_j[0])]
            Ah = None if h_j is None else np.ascontiguousarray(h_j[1])
            keys.extend(a_keys)
            o_f = len(keys)  # the floor variables of the row's two heights (floor_heights), then
            fl = None
            if f_j is not None:
                (i0, w0), (i1, w1) = floor_w(rt0), floor_w(rt1)
                fidx = sorted(set(i0) | set(i1))
                W = np.zeros((2, len(fidx)))
                for e, (ii, ww) in enumerate(((i0, w0), (i1, w1))):
                    for i, w in zip(ii, ww, strict=True):
                        W[e, fidx.index(i)] += w
                keys.extend(floor_keys[i] for i in fidx)
                fl = (f_j[0], f_j[1], W, [floor_keys[i] for i in fidx])
            consts = (
                float(I0.tau[j]),
                I0.dR[j].copy(),
                I0.dp[j].copy(),
                I0.J_pa[j].copy(),
                float(I1.tau[j]),
                I1.dR[j].copy(),
                I1.dp[j].copy(),
                I1.J_pa[j].copy(),
                np.asarray(delta, np.float64).copy(),
                np.ascontiguousarray(rp_j[0], np.float64),
                np.ascontiguousarray(rp_j[1], np.float64),
            )

            def rerr(
                this, values, H, ka=ka, kb=kb, consts=consts, si=si, o_h=o_h, a_keys=a_keys, Ah=Ah, o_f=o_f, fl=fl
            ):
                pa_ = values.atPose3(X(ka))
                pb_ = values.atPose3(X(kb))
                s = float(values.atVector(S(si))[0]) if use_scale else 0.0
                r, Jxa, Jva, Jba, Jxb, Jvb, Jbb, Js = M.relative_eval(
                    pa_.rotation().matrix(), pa_.translation(), values.atVector(V(ka)),
                    values.atConstantBias(B(ka)).accelerometer(),
                    pb_.rotation().matrix(), pb_.translation(), values.atVector(V(kb)),
                    values.atConstantBias(B(kb)).accelerometer(),
                    s, g_c, *consts,
                )  # fmt: skip
                if fl is not None:  # delta + G_h (h_graph - h_front): r gains G_h (h_front - h_graph)
                    Gh, hf, Wf, fkeys = fl
                    ends = []
                    for k_, p_, c0 in ((ka, pa_, 0), (kb, pb_, 4)):
                        ends.append(M.point_depth_eval(
                            p_.rotation().matrix(), p_.translation(), values.atVector(V(k_)),
                            values.atConstantBias(B(k_)).accelerometer(), g_c, consts[c0], consts[c0 + 1],
                            consts[c0 + 2], consts[c0 + 3], r_bc,
                        ))  # fmt: skip
                    fv = np.array([values.atVector(key)[0] for key in fkeys])
                    hg = Wf @ fv - np.array([ends[0][0], ends[1][0]])
                    r = r + Gh @ (hf - hg)
                    if H is not None:  # d r / d(camera depth) = +G_h[:, e]; d r / d floor = -G_h W
                        Ja_, Jb_ = np.outer(Gh[:, 0], ends[0][1]), np.outer(Gh[:, 1], ends[1][1])
                        Jxa, Jva, Jba = Jxa + Ja_[:, :6], Jva + Ja_[:, 6:9], Jba.copy()
                        Jba[:, :3] += Ja_[:, 9:12]
                        Jxb, Jvb, Jbb = Jxb + Jb_[:, :6], Jvb + Jb_[:, 6:9], Jbb.copy()
                        Jbb[:, :3] += Jb_[:, 9:12]
                if H is not None:
                    if ka == kb:
                        H[0] = Jxa + Jxb
                        H[1] = Jva + Jvb
                        H[2] = Jba + Jbb
                        o = 3
                    else:
                        H[0], H[1], H[2], H[3], H[4], H[5] = Jxa, Jva, Jba, Jxb, Jvb, Jbb
                        o = 6
                    if use_scale:
                        H[o] = Js
                if fl is not None and H is not None:
                    Jf = -(Gh @ Wf)
                    for i in range(Jf.shape[1]):
                        H[o_f + i] = Jf[:, i : i + 1].copy()
                if a_keys:
                    n = np.array([values.atVector(key)[0] for key in a_keys])
                    r = r + Ah @ n  # the heights' errors, linear in the samples' noise
                    if H is not None:
                        for i in range(len(a_keys)):
                            H[o_h + i] = Ah[:, i : i + 1].copy()
                return r

            rel_factors.append(
                (kb, gtsam.CustomFactor(noise, keys, rerr), src, rt0, rt1, np.linalg.inv(cov), kname, kwid)
            )
    pos_factors = []  # (k, factor, t, W, dof, kernel width)
    pkind = gcfg.position_kernel
    for j in range(f_t.size):
        kf, mf = int(If.k[j]), int(f_m[j])
        cf = np.ascontiguousarray(f_cov[j, :mf, :mf])
        consts = (float(If.tau[j]), If.dR[j].copy(), If.dp[j].copy(), If.J_pa[j].copy(), f_z[j].copy())

        def ferr(this, values, H, kf=kf, mf=mf, consts=consts):
            pose = values.atPose3(X(kf))
            r, Jx, Jv, Jb = M.position_eval(
                pose.rotation().matrix(), pose.translation(), values.atVector(V(kf)),
                values.atConstantBias(B(kf)).accelerometer(), g_c, consts[0], consts[1], consts[2], consts[3],
                consts[4], r_fix, mf,
            )  # fmt: skip
            if H is not None:
                H[0], H[1], H[2] = Jx, Jv, Jb
            return r

        pw = kernel_width(gcfg.position_kernel_k, mf, gcfg.kernel_width_per_dof)
        noise = _kernel(pkind, pw, cf)
        fac = gtsam.CustomFactor(noise, [X(kf), V(kf), B(kf)], ferr)
        pos_factors.append((kf, fac, float(f_t[j]), np.linalg.inv(cf), mf, pw))
    for f in prior_factors + imu_factors:
        graph.add(f)
    for _, f, _ in aiding:
        graph.add(f)
    for row in rel_factors + pos_factors + alt_factors:
        graph.add(row[1])
    t_build = _since(tic) - t_init

    # ---------------- solve ----------------
    t1 = _clock()
    if gcfg.solver == "lm":
        try:
            lm = levenberg_marquardt(
                graph, values, max_iterations=gcfg.max_iterations, relative_tolerance=gcfg.relative_tolerance
            )
        except RuntimeError as exc:
            raise EstimationError(f"run_graph: Levenberg-Marquardt failed ({exc})") from None
        result, iters = lm.values, lm.iterations
        err0, err1 = lm.error_initial, lm.error_final  # graph.error at the start and at lm.values
        isam = None
    else:
        err0 = graph.error(values)
        result, isam, iters = _isam2(
            K,
            values,
            prior_factors,
            imu_factors,
            aiding,
            rel_factors + pos_factors + alt_factors,
            use_dev,
            use_db,
            len(src_names) if use_scale else 0,
            [key for key, on in ((DSCALE, use_ds), (DMIS, use_dm), (GSCALE, use_gs), (ASCALE, use_as)) if on]
            + [A(i) for i in range(a_times.size)]
            + floor_keys,
        )
        err1 = graph.error(result)
    t_solve = _since(t1)
    peak = peak_rss_mb()

    # ---------------- marginals ----------------
    t2 = _clock()
    pos = np.empty((K, 3))
    vel = np.empty((K, 3))
    Rs = np.empty((K, 3, 3))
    ba = np.empty((K, 3))
    bgs = np.empty((K, 3))
    for k in range(K):
        pose = result.atPose3(X(k))
        Rs[k] = pose.rotation().matrix()
        pos[k] = pose.translation()
        vel[k] = result.atVector(V(k))
        b = result.atConstantBias(B(k))
        ba[k], bgs[k] = b.accelerometer(), b.gyroscope()
    pcov = vcov = acov = None
    const_sigma: dict[str, F64] = {}
    if gcfg.marginals:
        try:
            pcov = np.empty((K, 3, 3))
            vcov = np.empty((K, 3, 3))
            acov = np.empty((K, 3, 3))
            marg = None if isam is not None else gtsam.Marginals(graph, result)
            blocks = _isam2_blocks(isam) if marg is None else _joint_blocks(marg)
            consts = [
                (GSCALE, use_gs, "gyro_scale"),
                (ASCALE, use_as, "accel_scale"),
                (DEV, use_dev, "compass_deviation"),
                (DSCALE, use_ds, "dvl_scale"),
            ]
            consts += [(S(i), use_scale, f"{s}_scale") for i, s in enumerate(src_names)]
            for key, on, label in consts:
                if on:
                    cm = isam.marginalCovariance(key) if marg is None else marg.marginalCovariance(key)
                    const_sigma[label] = np.sqrt(np.diag(cm))
            for k in range(K):
                C, vcov[k] = blocks(k)
                Rk = Rs[k]
                acov[k] = Rk @ C[:3, :3] @ Rk.T
                pcov[k] = Rk @ C[3:, 3:] @ Rk.T
        except RuntimeError as exc:
            raise EstimationError(f"run_graph: marginal covariances failed ({exc})") from None
    t_marg = _since(t2)

    # ---------------- residual report ----------------
    t3 = _clock()
    reports: dict[str, FactorReport] = {}
    acc: dict[str, list] = {s: [[], [], [], []] for s in _AIDING.values()}
    times = {M.BLOCK_DVL: (v_t, va0), M.BLOCK_DEPTH: (d_t, da0), M.BLOCK_HEADING: (h_t, ha0), M.BLOCK_ATT: (q_t, qa0)}
    for k, _, evaluate in aiding:
        _, _, blk, bn = evaluate(result)
        cnt = {M.BLOCK_DVL: 0, M.BLOCK_DEPTH: 0, M.BLOCK_HEADING: 0, M.BLOCK_ATT: 0}
        for (ty, _, dof), s in zip(blk, bn, strict=True):
            tt, start = times[int(ty)]
            j = int(start[k]) + cnt[int(ty)]
            cnt[int(ty)] += 1
            a = acc[_AIDING[int(ty)]]
            a[0].append(tt[j])
            a[1].append(s)
            a[2].append(dof)
            a[3].append(M.kernel_weight(s, kind, kk[int(ty)]))
    for s, a in acc.items():
        if a[0]:
            o = np.argsort(a[0], kind="stable")
            reports[s] = FactorReport(
                np.asarray(a[0])[o], np.asarray(a[1])[o], np.asarray(a[2], np.int64)[o], np.asarray(a[3])[o]
            )
    racc: dict[str, list] = {}
    for _, f, src, rt0, rt1, W, kname, kwid in rel_factors:
        r = f.unwhitenedError(result)
        s = math.sqrt(max(float(r @ W @ r), 0.0))
        a = racc.setdefault(src, [[], [], [], [], []])
        a[0].append(rt1)
        a[1].append(s)
        a[2].append(3)
        a[3].append(M.kernel_weight(s, _KERNELS[kname], kwid))
        a[4].append(rt0)
    for s, a in racc.items():
        reports[s] = FactorReport(
            np.asarray(a[0]), np.asarray(a[1]), np.asarray(a[2], np.int64), np.asarray(a[3]), np.asarray(a[4])
        )
    if alt_factors:
        at_, an_ = [], []
        for _, _, evaluate in alt_factors:
            tt, nn = evaluate(result)
            at_.append(tt)
            an_.append(nn)
        an = np.concatenate(an_)
        akind = _KERNELS[gcfg.altimeter_kernel]
        reports["altimeter"] = FactorReport(
            np.concatenate(at_), an, np.ones(an.size, np.int64),
            np.array([M.kernel_weight(x, akind, gcfg.altimeter_kernel_k) for x in an]),
        )  # fmt: skip
    if pos_factors:
        fr = [f.unwhitenedError(result) for _, f, _, _, _, _ in pos_factors]
        fn = np.array(
            [math.sqrt(max(float(r @ W @ r), 0.0)) for r, (_, _, _, W, _, _) in zip(fr, pos_factors, strict=True)]
        )
        reports["position"] = FactorReport(
            np.array([row[2] for row in pos_factors]),
            fn,
            np.array([row[4] for row in pos_factors], np.int64),
            np.array([M.kernel_weight(s, _KERNELS[pkind], row[5]) for s, row in zip(fn, pos_factors, strict=True)]),
        )
    down = {s: int(rep.downweighted(gcfg.downweight_below).sum()) for s, rep in reports.items()}
    stages = (t_init, t_build, t_solve, t_marg, _since(t3))
    report = GraphReport(
        factors=reports,
        downweighted=down,
        keyframes=K,
        variables=int(result.size()),
        n_factors=int(graph.size()),
        iterations=iters,
        error_initial=float(err0),
        error_final=float(err1),
        timings_s={
            **{k: float(v[0]) for k, v in zip(_STAGES, stages, strict=True)},
            **{f"{k}_cpu": float(v[1]) for k, v in zip(_STAGES, stages, strict=True)},
        },
        solver=gcfg.solver,
        peak_memory_mb=peak,
        constants_sigma=const_sigma,
        accel_scale_sigma_ppm=as_ppm,
        accel_scale_note=as_note,
    )
    traj = Trajectory(tk.copy(), pos, Rotation.from_matrix(Rs), vel_n=vel, pos_cov_n=pcov, vel_cov_n=vcov,
                      att_cov=acov, name=name)  # fmt: skip
    options: dict[str, F64] = {}
    if use_dev:
        options["compass_deviation"] = np.tile(result.atVector(DEV), (K, 1))
    if use_db:
        options["depth_bias"] = np.full(K, float(result.atVector(DBIAS)[0]))
    if use_ds:
        options["dvl_scale"] = np.full(K, float(result.atVector(DSCALE)[0]))
    if use_dm:
        options["dvl_misalignment"] = np.tile(result.atVector(DMIS), (K, 1))
    if use_gs:
        options["gyro_scale"] = np.tile(result.atVector(GSCALE), (K, 1))
    if use_as:
        options["accel_scale"] = np.tile(result.atVector(ASCALE), (K, 1))
    if use_scale:
        for i, s in enumerate(src_names):
            options[f"{s}_scale"] = np.full(K, float(result.atVector(S(i))[0]))
    if use_floor:  # the seabed's depth at the keyframes, m
        fw = [floor_w(float(t)) for t in tk]
        fv = np.array([result.atVector(key)[0] for key in floor_keys])
        options["floor_depth"] = np.array([float(np.dot(fv[list(i)], w)) for i, w in fw])
    nis = {s: rep.norm**2 for s, rep in reports.items()}
    return GraphResult(
        trajectory=traj,
        smoothed=traj,
        nis=nis,
        nis_t={s: rep.t for s, rep in reports.items()},
        nis_dof={s: rep.dof for s, rep in reports.items()},
        accepted={s: int(rep.t.size - down[s]) for s, rep in reports.items()},
        rejected=dict(down),
        reasons={s: ({"downweighted": down[s]} if down[s] else {}) for s in reports},
        accel_bias_b=ba,
        gyro_bias_b=bgs,
        options=options,
        rejected_t={s: rep.t[rep.downweighted(gcfg.downweight_below)] for s, rep in reports.items()},
        initial=init,
        epochs=K,
        report=report,
    )


def _joint_blocks(marg: gtsam.Marginals):
    """Keyframe ``k`` -> (pose (6, 6), velocity (3, 3)) marginal covariances from one joint marginal of
    ``(x_k, v_k)`` of the batch solution's Bayes tree.

    The joint route, not ``marginalCovariance`` of each variable: on the St Pere log GTSAM's single-variable
    route (the marginal of one frontal variable of a clique, through the clique shortcuts) stops with an
    indeterminate system at ``v_k`` / ``b_k`` for 1218 of 1501 keyframes from keyframe 258 on, while the joint
    marginal of the same Bayes tree succeeds at every keyframe and equals the blocks of ``H^-1`` from an
    independent sparse LU of the Gauss-Newton information (scipy, Jacobi-scaled) to 1.2e-6 relative
    (``benchmarks/bench_graph.py --marina-marginals``). Where both routes succeed they agree
    (``tests/data/graph_pin.npz``).
    """

    def blocks(k: int) -> tuple[F64, F64]:
        kv = gtsam.KeyVector()
        kv.append(X(k))
        kv.append(V(k))
        jm = marg.jointMarginalCovariance(kv)
        return jm.at(X(k), X(k)), jm.at(V(k), V(k))

    return blocks


def _isam2_blocks(isam: gtsam.ISAM2):
    def blocks(k: int) -> tuple[F64, F64]:
        return isam.marginalCovariance(X(k)), isam.marginalCovariance(V(k))

    return blocks


# the dimension of each variable type of the graph, by its key's symbol character (iSAM2's per-type thresholds)
_KEY_DIMS = {"x": 6, "v": 3, "b": 6, "d": 4, "z": 1, "k": 1, "m": 3, "g": 3, "s": 1, "a": 1, "f": 1}


def _isam2_threshold(threshold: float | dict[str, float]):
    """iSAM2's relinearisation threshold: one number, or one per variable type (symbol character: ``x`` pose,
    ``v`` velocity, ``b`` bias, ...; the types not named keep 0.01)."""
    if not isinstance(threshold, dict):
        return float(threshold)
    m = gtsam.ISAM2ThresholdMap()
    for c, n in _KEY_DIMS.items():
        m.insert((c, np.full(n, float(threshold.get(c, 0.01)))))
    return m


def _isam2(
    K, values, prior_factors, imu_factors, aiding, rel_factors, use_dev, use_db, n_scale, extra=(), *,
    threshold: float | dict[str, float] = 0.01, skip: int = 5, batch: int = 10,
):  # fmt: skip
    """Incremental solution: iSAM2 updates with each keyframe's new variables and the factors it completes.

    ``batch`` keyframes per update, relinearisation checked every ``skip`` updates against ``threshold``
    (:func:`_isam2_threshold`); the last three updates relinearise whatever moved past the threshold. One update
    per keyframe with relinearisation checked at each (``batch=1, skip=1``) relinearised old keyframes and
    re-eliminated through the mission constants at every keyframe: 600 s survey, solve 17.9 -> 1.3 s CPU with the
    defaults (loaded), as close to the batch solution (7.9 against 8.2 mm, ``docs/benchmarks.md``, 15m)."""
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(_isam2_threshold(threshold))
    p.relinearizeSkip = skip
    isam = gtsam.ISAM2(p)
    # iSAM2 hands its own linearisation point to the custom factors' Python callbacks; pybind11 passes a C++
    # ``const Values&`` that no Python object wraps *by copy* (the whole state, at every callback: quadratic in the
    # mission length). Holding a Python reference to that very object makes pybind11 find it and pass it as is.
    theta = isam.getLinearizationPoint()
    aid = {k: f for k, f, _ in aiding}
    rel_by_k: dict[int, list] = {}
    for row in rel_factors:
        rel_by_k.setdefault(row[0], []).append(row[1])
    nf = gtsam.NonlinearFactorGraph()
    nv = gtsam.Values()
    for k in range(K):
        if k == 0:
            for f in prior_factors:
                nf.add(f)
            if use_dev:
                nv.insert(DEV, values.atVector(DEV))
            if use_db:
                nv.insert(DBIAS, values.atVector(DBIAS))
            for i in range(n_scale):
                nv.insert(S(i), values.atVector(S(i)))
            for key in extra:  # the DVL calibration variables
                nv.insert(key, values.atVector(key))
        else:
            nf.add(imu_factors[k - 1])
        nv.insert(X(k), values.atPose3(X(k)))
        nv.insert(V(k), values.atVector(V(k)))
        nv.insert(B(k), values.atConstantBias(B(k)))
        if k in aid:
            nf.add(aid[k])
        for f in rel_by_k.get(k, []):
            nf.add(f)
        if (k + 1) % batch == 0 or k == K - 1:
            isam.update(nf, nv)
            nf = gtsam.NonlinearFactorGraph()
            nv = gtsam.Values()
    for _ in range(3):
        isam.update(force_relinearize=True)
    del theta
    return isam.calculateEstimate(), isam, -(-K // batch) + 3
