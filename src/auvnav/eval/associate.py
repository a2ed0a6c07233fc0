"""Associate an estimate with a reference trajectory by time interpolation (never by float equality)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..geometry import interp_rotations, interp_vectors
from ..types import Trajectory

__all__ = ["Associated", "associate"]

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Associated:
    """Estimate and reference sampled at the same times.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Common times, s.
    est_pos_n, ref_pos_n : ndarray, shape (N, 3)
        Positions of the estimate and the reference in ``n``, m.
    est_att, ref_att : Rotation or None
        Attitudes ``R_nb`` (N stacked), when both trajectories have them.
    est_pos_cov_n : ndarray, shape (N, 3, 3) or None
        Position covariance of the estimate, m^2.
    """

    t: F64
    est_pos_n: F64
    ref_pos_n: F64
    est_att: Rotation | None
    ref_att: Rotation | None
    est_pos_cov_n: F64 | None

    def __len__(self) -> int:
        return int(self.t.shape[0])


def _gap_ok(t_src: F64, tq: F64, max_gap: float) -> NDArray[np.bool_]:
    """True where the two source samples bracketing each query time are at most ``max_gap`` apart."""
    i = np.clip(np.searchsorted(t_src, tq, side="right") - 1, 0, t_src.size - 2)
    return (t_src[i + 1] - t_src[i]) <= max_gap + 1e-12


def _sample(traj: Trajectory, tq: F64) -> tuple[F64, Rotation | None, F64 | None]:
    pos = interp_vectors(traj.t, traj.pos_n, tq)
    att = interp_rotations(traj.t, traj.att, tq) if traj.att is not None else None
    cov = None
    if traj.pos_cov_n is not None:
        cov = interp_vectors(traj.t, traj.pos_cov_n.reshape(-1, 9), tq).reshape(-1, 3, 3)
    return pos, att, cov


def associate(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    at: str = "auto",
    max_gap_s: float | None = None,
) -> Associated:
    """Sample two trajectories at common times inside their overlap.

    The trajectory whose samples give the evaluation times is kept as it is; the other is interpolated
    (positions and covariances linearly, attitudes by slerp). Times whose bracketing samples of the
    interpolated trajectory are further apart than ``max_gap_s`` are dropped, so a reference with dropouts
    (GPS) is never bridged.

    Parameters
    ----------
    estimate, reference : Trajectory
        The estimate and the truth/reference.
    at : {"auto", "estimate", "reference"}
        Whose times to evaluate at; ``auto`` takes the sparser of the two inside the overlap (fewer samples to
        interpolate into, and no interpolated reference between sparse fixes).
    max_gap_s : float, optional
        Largest interpolation gap, s; default five times the median sample interval of the interpolated one.

    Returns
    -------
    Associated

    Raises
    ------
    DataError
        When the trajectories do not overlap in time or fewer than two common samples remain.
    """
    if at not in ("auto", "estimate", "reference"):
        raise DataError(f"associate: at={at!r}, expected 'auto', 'estimate' or 'reference'")
    for tr in (estimate, reference):
        if len(tr) < 2:
            raise DataError(f"{tr.name}: needs at least 2 samples to be evaluated, got {len(tr)}")
    lo = max(estimate.t[0], reference.t[0])
    hi = min(estimate.t[-1], reference.t[-1])
    if hi <= lo:
        raise DataError(
            f"{estimate.name} [{estimate.t[0]:.3f}, {estimate.t[-1]:.3f}] s and {reference.name} "
            f"[{reference.t[0]:.3f}, {reference.t[-1]:.3f}] s do not overlap in time"
        )
    in_e = (estimate.t >= lo) & (estimate.t <= hi)
    in_r = (reference.t >= lo) & (reference.t <= hi)
    if at == "auto":
        at = "reference" if in_r.sum() < in_e.sum() else "estimate"
    keep_traj, other = (estimate, reference) if at == "estimate" else (reference, estimate)
    mask = in_e if at == "estimate" else in_r
    tq = keep_traj.t[mask]
    gap = max_gap_s if max_gap_s is not None else 5.0 * float(np.median(np.diff(other.t)))
    ok = _gap_ok(other.t, tq, gap)
    tq = tq[ok]
    if tq.size < 2:
        raise DataError(
            f"{estimate.name} vs {reference.name}: fewer than 2 common samples after association "
            f"(max interpolation gap {gap:.3g} s)"
        )
    idx = np.flatnonzero(mask)[ok]
    k_pos = keep_traj.pos_n[idx]
    k_att = keep_traj.att[idx] if keep_traj.att is not None else None
    k_cov = keep_traj.pos_cov_n[idx] if keep_traj.pos_cov_n is not None else None
    o_pos, o_att, o_cov = _sample(other, tq)
    if at == "estimate":
        e_pos, e_att, e_cov, r_pos, r_att = k_pos, k_att, k_cov, o_pos, o_att
    else:
        e_pos, e_att, e_cov, r_pos, r_att = o_pos, o_att, o_cov, k_pos, k_att
    if e_att is None or r_att is None:
        e_att = r_att = None
    return Associated(tq, e_pos, r_pos, e_att, r_att, e_cov)
