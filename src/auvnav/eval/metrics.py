"""Trajectory error metrics: ATE, RPE over distance segments, final drift, CEP, NEES/NIS.

Definitions (Sturm et al. 2012, *A benchmark for the evaluation of RGB-D SLAM systems*, IROS, eqs. 1-3 for
ATE/RPE; Zhang & Scaramuzza 2018 for distance-based RPE; Bar-Shalom, Li & Kirubarajan 2001, *Estimation with
Applications to Tracking and Navigation*, Sec. 5.4.2 for NEES/NIS and their chi-square acceptance intervals):

* ATE: RMSE (and mean, median, max) of ``|q_i - (s R p_i + t)|`` after the chosen alignment.
* RPE over a path length ``d``: for every start ``i`` take the first ``j`` whose reference path length from ``i``
  reaches ``d``; the error of the relative pose ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` (translation norm, m, and
  rotation angle, deg), or, without attitudes, ``|(p_j - p_i) - (q_j - q_i)|`` of the aligned positions.
* Final drift: the horizontal error at the last common time as a percentage of the reference's 3-D path length.
* CEP50/CEP95: the 50th/95th percentile of the horizontal radial error (empirical, no Gaussian assumption).
* NEES of position: ``e_i^T P_i^-1 e_i`` with the *unaligned* error (covariances describe the error in the
  common ``n`` frame; aligning first would hide the error they describe).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from ..errors import DataError
from ..geometry import interp_rotations, interp_vectors, wrap_angle
from ..types import Trajectory
from .align import AlignmentResult, align_points
from .associate import Associated, associate

__all__ = [
    "Consistency",
    "ErrorSeries",
    "Metrics",
    "PairError",
    "RpeSegment",
    "Stats",
    "consistency",
    "evaluate",
    "position_errors",
    "relative_errors",
    "rpe",
    "rpe_pairs",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class RpeSegment:
    """Relative pose error for one segment length.

    Attributes
    ----------
    length_m : float
        Nominal segment path length, m.
    n : int
        Number of segments.
    trans_rmse_m : float
        RMSE of the translation error, m.
    trans_rmse_pct : float
        ``trans_rmse_m / length_m * 100``.
    rot_rmse_deg : float or None
        RMSE of the rotation error, deg (None without attitudes).
    """

    length_m: float
    n: int
    trans_rmse_m: float
    trans_rmse_pct: float
    rot_rmse_deg: float | None


@dataclass(frozen=True)
class Stats:
    """Summary of an error sample as evo reports it (``rmse, mean, median, std, min, max, sse``).

    ``std`` is the population standard deviation (``numpy.std`` with ``ddof=0``) and ``sse`` the sum of squares.
    """

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float

    @classmethod
    def of(cls, values: ArrayLike) -> Stats:
        v = np.asarray(values, dtype=np.float64).ravel()
        if v.size == 0:
            nan = math.nan
            return cls(nan, nan, nan, nan, nan, nan, nan)
        return cls(
            float(np.sqrt(np.mean(v**2))),
            float(v.mean()),
            float(np.median(v)),
            float(v.std()),
            float(v.min()),
            float(v.max()),
            float(np.sum(v**2)),
        )

    def to_dict(self) -> dict[str, float | None]:
        return {k: (None if not math.isfinite(v) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class PairError:
    """Relative pose error over index pairs chosen the way ``evo_rpe`` chooses them (:func:`rpe_pairs`).

    Attributes
    ----------
    delta : float
        Pair spacing, in ``unit``.
    unit : str
        ``"frames"`` or ``"m"`` (reference path length).
    all_pairs : bool
        Every start index (True) or consecutive, non-overlapping pairs (False, evo's default).
    n : int
        Number of pairs.
    trans : Stats
        Translation part of the relative pose error, m.
    rot_deg : Stats or None
        Rotation angle of the relative pose error, deg (None without attitudes).
    """

    delta: float
    unit: str
    all_pairs: bool
    n: int
    trans: Stats
    rot_deg: Stats | None

    def to_dict(self) -> dict[str, object]:
        return {
            "delta": self.delta,
            "unit": self.unit,
            "all_pairs": self.all_pairs,
            "n": self.n,
            "trans_m": self.trans.to_dict(),
            "rot_deg": self.rot_deg.to_dict() if self.rot_deg is not None else None,
        }


def rpe_pairs(
    ref_pos_n: ArrayLike, delta: float, *, unit: str = "frames", all_pairs: bool = False, tol: float = 0.0
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index pairs ``(i, j)`` for a relative pose error, with ``evo_rpe``'s selection rules.

    * ``unit="frames"``: ``j = i + delta``; consecutive pairs start at ``0, delta, 2 delta, ...`` unless
      ``all_pairs``, where every ``i`` starts one.
    * ``unit="m"``: with ``all_pairs``, for every ``i`` the later index whose path length from ``i`` is nearest to
      ``delta`` (kept when within ``tol`` m of it); otherwise a chain of indices, each the first whose path
      length from the previous one reaches ``delta``.

    Parameters
    ----------
    ref_pos_n : array_like, shape (N, 3)
        Positions whose path length spaces the pairs, m.
    delta : float
        Spacing (frames: a positive integer).
    unit : {"frames", "m"}
    all_pairs : bool
    tol : float
        Path-length tolerance of ``all_pairs`` in metres, m.

    Returns
    -------
    i, j : ndarray of int
    """
    p = np.asarray(ref_pos_n, dtype=np.float64)
    n = p.shape[0]
    if unit == "frames":
        d = int(round(delta))
        if d < 1 or abs(d - delta) > 1e-9:
            raise DataError(f"rpe: a delta in frames must be a positive integer, got {delta}")
        i = np.arange(n - d) if all_pairs else np.arange(0, n, d)[:-1]
        i = i[i + d < n]
        return i.astype(np.int64), (i + d).astype(np.int64)
    if unit != "m":
        raise DataError(f"rpe: unit {unit!r}, expected 'frames' or 'm'")
    if not delta > 0:
        raise DataError(f"rpe: delta must be > 0 m, got {delta}")
    s = _path_length(p)
    if all_pairs:
        ii, jj = [], []
        for a in range(n - 1):
            rest = s[a + 1 :] - s[a]
            k = int(np.argmin(np.abs(rest - delta)))
            if abs(rest[k] - delta) <= tol:
                ii.append(a)
                jj.append(a + 1 + k)
        return np.asarray(ii, dtype=np.int64), np.asarray(jj, dtype=np.int64)
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    ids, acc = [0], 0.0
    for k, step in enumerate(steps, start=1):
        acc += float(step)
        if acc >= delta:
            ids.append(k)
            acc = 0.0
    a = np.asarray(ids, dtype=np.int64)
    return a[:-1], a[1:]


def relative_errors(
    est_pos_n: ArrayLike,
    ref_pos_n: ArrayLike,
    i: ArrayLike,
    j: ArrayLike,
    *,
    est_att: Rotation | None = None,
    ref_att: Rotation | None = None,
) -> tuple[F64, F64 | None]:
    """Translation (m) and rotation (deg) errors of the relative poses over the pairs ``(i, j)``.

    With attitudes, ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` (Sturm et al. 2012, eq. 2): the translation error is
    ``|t(E)|`` and the rotation error the angle of ``R(E)``; without, ``|(p_j - p_i) - (q_j - q_i)|``.
    """
    p = np.asarray(est_pos_n, dtype=np.float64)
    q = np.asarray(ref_pos_n, dtype=np.float64)
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    if est_att is None or ref_att is None or i.size == 0:
        return np.linalg.norm((p[j] - p[i]) - (q[j] - q[i]), axis=1), None
    rel_e = est_att[i].inv() * est_att[j]
    rel_r = ref_att[i].inv() * ref_att[j]
    te = est_att[i].inv().apply(p[j] - p[i])
    tr = ref_att[i].inv().apply(q[j] - q[i])
    # t(E) = R(rel_r)^T (te - tr)
    terr = np.linalg.norm(rel_r.inv().apply(te - tr), axis=1)
    rerr = np.degrees((rel_r.inv() * rel_e).magnitude())
    return terr, rerr


@dataclass(frozen=True)
class Consistency:
    """Chi-square consistency of normalised squared errors (NEES or NIS) of ``dof`` degrees of freedom.

    Attributes
    ----------
    n : int
        Number of samples.
    dof : int
        Degrees of freedom of each sample.
    mean : float
        Mean normalised squared error (``dof`` for a consistent estimator).
    mean_bounds : tuple of float
        Two-sided 95 % interval of the mean of ``n`` independent samples (Bar-Shalom et al. 2001, eq. 5.4.2-7).
    frac_inside_95 : float
        Fraction of samples inside the 95 % interval of one chi-square sample (0.95 when consistent).
    """

    n: int
    dof: int
    mean: float
    mean_bounds: tuple[float, float]
    frac_inside_95: float

    def to_dict(self) -> dict[str, object]:
        return {
            "n": self.n,
            "dof": self.dof,
            "mean": self.mean,
            "mean_bounds": list(self.mean_bounds),
            "frac_inside_95": self.frac_inside_95,
        }


def consistency(values: ArrayLike, dof: int) -> Consistency | None:
    """Summarise NEES or NIS samples against the chi-square distribution; None when there are none.

    Parameters
    ----------
    values : array_like, shape (N,)
        Normalised squared errors (non-finite entries are ignored).
    dof : int
        Degrees of freedom of each sample (state or measurement dimension).
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    if dof < 1:
        raise DataError(f"consistency: dof must be >= 1, got {dof}")
    n = int(v.size)
    lo1, hi1 = chi2.ppf([0.025, 0.975], dof)
    lo, hi = chi2.ppf([0.025, 0.975], n * dof) / n
    inside = float(((v >= lo1) & (v <= hi1)).mean())
    return Consistency(n, int(dof), float(v.mean()), (float(lo), float(hi)), inside)


@dataclass(frozen=True, eq=False)
class ErrorSeries:
    """Position error of an estimate against time, with its one-sigma bounds when the estimate has them.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Times, s.
    err_n : ndarray, shape (N, 3)
        Estimate minus reference (after ``alignment``), north/east/down, m.
    sigma_n : ndarray, shape (N, 3) or None
        One-sigma position uncertainty per axis, m.
    yaw_err : ndarray, shape (N,) or None
        Yaw error (estimate minus reference, wrapped), rad.
    alignment : AlignmentResult
    """

    t: F64
    err_n: F64
    sigma_n: F64 | None
    yaw_err: F64 | None
    alignment: AlignmentResult


@dataclass(frozen=True)
class Metrics:
    """Every number for one estimate against one reference (see the module docstring for definitions).

    Attributes
    ----------
    name : str
        The estimate's name.
    alignment : str
        Alignment used for ATE/RPE/drift.
    n : int
        Number of associated samples.
    duration_s : float
        Time span evaluated, s.
    distance_m : float
        Reference 3-D path length over that span, m.
    ate_m, ate_mean_m, ate_median_m, ate_max_m : float
        Absolute trajectory error (3-D position): RMSE, mean, median, maximum, m.
    ate_horizontal_m : float
        RMSE of the horizontal position error, m.
    final_error_m : float
        Horizontal error at the last common time, m.
    final_drift_pct : float
        ``final_error_m`` as a percentage of ``distance_m``.
    cep50_m, cep95_m : float
        Circular error probable (50 %, 95 %) of the horizontal error, m.
    yaw_rmse_deg : float or None
        RMSE of the yaw error after alignment, deg (None without attitudes).
    rpe : tuple of RpeSegment
    nees : Consistency or None
        Position NEES (3 DoF, unaligned errors) when the estimate has covariances.
    transform : AlignmentResult
    ate_std_m, ate_min_m : float
        Population standard deviation and minimum of the 3-D position error, m (evo's ``std``, ``min``).
    rpe_pairs : PairError or None
        The relative pose error over ``evo_rpe``-style pairs, when asked for (``evaluate(..., rpe_delta=)``).
    """

    name: str
    alignment: str
    n: int
    duration_s: float
    distance_m: float
    ate_m: float
    ate_mean_m: float
    ate_median_m: float
    ate_max_m: float
    ate_horizontal_m: float
    final_error_m: float
    final_drift_pct: float
    cep50_m: float
    cep95_m: float
    yaw_rmse_deg: float | None
    rpe: tuple[RpeSegment, ...] = ()
    nees: Consistency | None = None
    transform: AlignmentResult | None = field(default=None, repr=False)
    ate_std_m: float = math.nan
    ate_min_m: float = math.nan
    rpe_pairs: PairError | None = None

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly dictionary (NaN becomes None)."""

        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "name": self.name,
            "alignment": self.alignment,
            "n": self.n,
            "duration_s": num(self.duration_s),
            "distance_m": num(self.distance_m),
            "ate_m": num(self.ate_m),
            "ate_mean_m": num(self.ate_mean_m),
            "ate_median_m": num(self.ate_median_m),
            "ate_max_m": num(self.ate_max_m),
            "ate_std_m": num(self.ate_std_m),
            "ate_min_m": num(self.ate_min_m),
            "ate_horizontal_m": num(self.ate_horizontal_m),
            "final_error_m": num(self.final_error_m),
            "final_drift_pct": num(self.final_drift_pct),
            "cep50_m": num(self.cep50_m),
            "cep95_m": num(self.cep95_m),
            "yaw_rmse_deg": num(self.yaw_rmse_deg),
            "rpe": [
                {
                    "length_m": s.length_m,
                    "n": s.n,
                    "trans_rmse_m": num(s.trans_rmse_m),
                    "trans_rmse_pct": num(s.trans_rmse_pct),
                    "rot_rmse_deg": num(s.rot_rmse_deg),
                }
                for s in self.rpe
            ],
            "rpe_pairs": self.rpe_pairs.to_dict() if self.rpe_pairs is not None else None,
            "nees": self.nees.to_dict() if self.nees is not None else None,
            "transform": self.transform.to_dict() if self.transform is not None else None,
        }


def _path_length(pos: F64) -> F64:
    """Cumulative 3-D path length (N,), m, starting at 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])


def rpe(
    est_pos_n: ArrayLike,
    ref_pos_n: ArrayLike,
    lengths_m: Sequence[float],
    *,
    est_att=None,
    ref_att=None,
) -> tuple[RpeSegment, ...]:
    """Relative pose error over reference path-length segments (definition in the module docstring).

    Parameters
    ----------
    est_pos_n, ref_pos_n : array_like, shape (N, 3)
        Associated (and aligned) positions, m.
    lengths_m : sequence of float
        Segment lengths, m; lengths with no complete segment are left out.
    est_att, ref_att : Rotation, optional
        Associated attitudes ``R_nb`` (already rotated by the alignment); both or neither.

    Returns
    -------
    tuple of RpeSegment
    """
    p = np.asarray(est_pos_n, dtype=np.float64)
    q = np.asarray(ref_pos_n, dtype=np.float64)
    s = _path_length(q)
    out = []
    for d in lengths_m:
        if d <= 0:
            raise DataError(f"rpe: segment length must be > 0 m, got {d}")
        j = np.searchsorted(s, s + d, side="left")
        i = np.flatnonzero(j < len(s))
        if i.size == 0:
            continue
        j = j[i]
        if est_att is not None and ref_att is not None:
            ri_e, ri_r = est_att[i], ref_att[i]
            te = ri_e.inv().apply(p[j] - p[i])
            tr = ri_r.inv().apply(q[j] - q[i])
            terr = np.linalg.norm(te - tr, axis=1)
            rel_e = ri_e.inv() * est_att[j]
            rel_r = ri_r.inv() * ref_att[j]
            rerr = np.degrees((rel_r.inv() * rel_e).magnitude())
            rot = float(np.sqrt(np.mean(rerr**2)))
        else:
            terr = np.linalg.norm((p[j] - p[i]) - (q[j] - q[i]), axis=1)
            rot = None
        tr_rmse = float(np.sqrt(np.mean(terr**2)))
        out.append(RpeSegment(float(d), int(i.size), tr_rmse, 100.0 * tr_rmse / d, rot))
    return tuple(out)


def _nees(assoc: Associated) -> Consistency | None:
    if assoc.est_pos_cov_n is None:
        return None
    e = assoc.est_pos_n - assoc.ref_pos_n
    P = 0.5 * (assoc.est_pos_cov_n + np.swapaxes(assoc.est_pos_cov_n, 1, 2))
    w = np.linalg.eigvalsh(P)
    ok = w[:, 0] > 1e-12 * np.maximum(w[:, -1], 1e-300)
    if not ok.any():
        return None
    val = np.einsum("ni,ni->n", e[ok], np.linalg.solve(P[ok], e[ok][..., None])[..., 0])
    return consistency(val, 3)


def _aligned(assoc: Associated, mode: str) -> tuple[AlignmentResult, F64, object]:
    tr = align_points(assoc.est_pos_n, assoc.ref_pos_n, mode=mode)
    pos = tr.apply(assoc.est_pos_n)
    att = None
    if assoc.est_att is not None:
        from scipy.spatial.transform import Rotation

        att = Rotation.from_matrix(tr.R) * assoc.est_att
    return tr, pos, att


def position_errors(
    estimate: Trajectory,
    truth: Trajectory,
    *,
    align: str = "none",
    max_gap_s: float | None = None,
) -> ErrorSeries:
    """Position (and yaw) error of an estimate against time, at the estimate's times inside the overlap.

    Parameters
    ----------
    estimate, truth : Trajectory
    align : str
        Alignment applied first (``none`` keeps the error the covariance describes).
    max_gap_s : float, optional
        See :func:`~auvnav.eval.associate`.

    Returns
    -------
    ErrorSeries
    """
    assoc = associate(estimate, truth, at="estimate", max_gap_s=max_gap_s)
    tr, pos, att = _aligned(assoc, align)
    err = pos - assoc.ref_pos_n
    sigma = None
    if assoc.est_pos_cov_n is not None:
        cov = np.einsum("ij,njk,lk->nil", tr.R, assoc.est_pos_cov_n, tr.R) * tr.scale**2
        sigma = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))
    yaw_err = None
    if att is not None and assoc.ref_att is not None:
        yaw_err = _yaw_errors(att, assoc.ref_att)
    return ErrorSeries(assoc.t, err, sigma, yaw_err, tr)


def _yaw_errors(est_att, ref_att) -> F64:
    ye = est_att.as_euler("ZYX")[:, 0]
    yr = ref_att.as_euler("ZYX")[:, 0]
    return wrap_angle(ye - yr)


def evaluate(
    estimate: Trajectory,
    truth: Trajectory,
    *,
    align: str = "se2",
    rpe_lengths_m: Sequence[float] = (5.0, 10.0, 20.0, 50.0),
    max_gap_s: float | None = None,
    at: str = "auto",
    rpe_delta: float | None = None,
    rpe_unit: str = "frames",
    rpe_all_pairs: bool = False,
) -> Metrics:
    """Evaluate an estimate against the truth (or a reference such as GPS fixes).

    Parameters
    ----------
    estimate : Trajectory
        The estimate (its ``pos_cov_n``, when present, gives the NEES).
    truth : Trajectory
        Ground truth or reference; a reference without attitudes gives position-only metrics.
    align : {"none", "se2", "posyaw", "se3", "sim3"}
        Alignment before ATE, RPE, final drift and CEP (see :mod:`auvnav.eval.align`).
    rpe_lengths_m : sequence of float
        RPE segment lengths, m.
    max_gap_s : float, optional
        Largest interpolation gap, s (see :func:`~auvnav.eval.associate`).
    at : {"auto", "estimate", "reference"}
        Whose times the metrics are computed at.
    rpe_delta, rpe_unit, rpe_all_pairs
        When ``rpe_delta`` is given, also the relative pose error over the pairs of :func:`rpe_pairs` (spaced on
        the reference), as ``evo_rpe --delta D --delta_unit {f,m} [--all_pairs]`` computes it.

    Returns
    -------
    Metrics

    Raises
    ------
    DataError
        Unknown alignment, no time overlap, too few common samples.
    """
    assoc = associate(estimate, truth, at=at, max_gap_s=max_gap_s)
    tr, pos, att = _aligned(assoc, align)
    err = pos - assoc.ref_pos_n
    e3 = np.linalg.norm(err, axis=1)
    eh = np.linalg.norm(err[:, :2], axis=1)
    dist = float(_path_length(assoc.ref_pos_n)[-1])
    final = float(eh[-1])
    yaw_rmse = None
    if att is not None and assoc.ref_att is not None:
        yaw_rmse = float(np.degrees(np.sqrt(np.mean(_yaw_errors(att, assoc.ref_att) ** 2))))
    return Metrics(
        name=estimate.name,
        alignment=align,
        n=len(assoc),
        duration_s=float(assoc.t[-1] - assoc.t[0]),
        distance_m=dist,
        ate_m=float(np.sqrt(np.mean(e3**2))),
        ate_mean_m=float(e3.mean()),
        ate_median_m=float(np.median(e3)),
        ate_max_m=float(e3.max()),
        ate_horizontal_m=float(np.sqrt(np.mean(eh**2))),
        final_error_m=final,
        final_drift_pct=100.0 * final / dist if dist > 0 else math.nan,
        cep50_m=float(np.percentile(eh, 50)),
        cep95_m=float(np.percentile(eh, 95)),
        yaw_rmse_deg=yaw_rmse,
        rpe=rpe(pos, assoc.ref_pos_n, rpe_lengths_m, est_att=att, ref_att=assoc.ref_att),
        nees=_nees(assoc),
        transform=tr,
        ate_std_m=float(e3.std()),
        ate_min_m=float(e3.min()),
        rpe_pairs=None if rpe_delta is None else _pair_error(pos, assoc, att, rpe_delta, rpe_unit, rpe_all_pairs),
    )


def _pair_error(
    pos: F64, assoc: Associated, att: Rotation | None, delta: float, unit: str, all_pairs: bool
) -> PairError:
    i, j = rpe_pairs(assoc.ref_pos_n, delta, unit=unit, all_pairs=all_pairs, tol=0.01 * delta if unit == "m" else 0.0)
    terr, rerr = relative_errors(pos, assoc.ref_pos_n, i, j, est_att=att, ref_att=assoc.ref_att)
    return PairError(
        float(delta), unit, bool(all_pairs), int(i.size), Stats.of(terr), Stats.of(rerr) if rerr is not None else None
    )


def state_nees(estimate: Trajectory, truth: Trajectory) -> NDArray[np.float64]:
    """NEES of position, velocity, roll/pitch and yaw of ``estimate`` at its own times against ``truth``.

    Parameters
    ----------
    estimate : Trajectory
        Estimate with ``pos_cov_n``, ``vel_cov_n`` (m^2, m^2/s^2, NED) and ``att_cov`` (rad^2, attitude error as
        a rotation vector in the navigation frame) at the times to check (e.g. ``FusionResult.at(t)``).
    truth : Trajectory
        Reference, interpolated at ``estimate.t`` (linear in position and velocity, slerp in attitude).

    Returns
    -------
    ndarray, shape (N, 4)
        Columns: position (3 dof), velocity (3 dof), roll/pitch (2 dof) and yaw (1 dof). The attitude error is
        ``log(R_true R_est^-1)``, the convention of the filter's attitude covariance. Unaligned errors, as NEES
        requires (Bar-Shalom et al. 2001, Sec. 5.4.2).
    """
    if estimate.pos_cov_n is None or estimate.vel_cov_n is None or estimate.att_cov is None:
        raise DataError("state_nees: the estimate has no position, velocity and attitude covariances")
    tq = estimate.t
    ep = estimate.pos_n - interp_vectors(truth.t, truth.pos_n, tq)
    ev = estimate.vel_n - interp_vectors(truth.t, truth.vel_n, tq)
    ea = (interp_rotations(truth.t, truth.att, tq) * estimate.att.inv()).as_rotvec()
    return np.stack(
        [
            np.einsum("ni,nij,nj->n", ep, np.linalg.inv(estimate.pos_cov_n), ep),
            np.einsum("ni,nij,nj->n", ev, np.linalg.inv(estimate.vel_cov_n), ev),
            np.einsum("ni,nij,nj->n", ea[:, :2], np.linalg.inv(estimate.att_cov[:, :2, :2]), ea[:, :2]),
            ea[:, 2] ** 2 / estimate.att_cov[:, 2, 2],
        ],
        axis=1,
    )
