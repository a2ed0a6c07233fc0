"""Robust homography estimation (paper Section II-D): normalised DLT inside RANSAC, then optional refinement.

The algorithm is the one the paper lists, after Hartley & Zisserman, *Multiple View Geometry*, 2nd ed. (H&Z):

1. Hartley normalisation of each point set (centroid at the origin, mean distance sqrt 2; H&Z Alg. 4.2).
2. Random minimal samples of 4 correspondences; a sample with three (nearly) collinear points in either image is
   degenerate and discarded without counting as a trial (H&Z Sec. 4.7.1).
3. The symmetric transfer error of eq. (5), ``d^2 = d(x, H^-1 x')^2 + d(x', H x)^2`` (H&Z eq. 4.7), in pixels.
4. Inliers are the correspondences with ``d < t = sqrt(5.99) sigma`` as the paper says. (Strictly, the symmetric
   transfer error has 4 degrees of freedom and H&Z Table 4.2 would give ``t^2 = 9.49 sigma^2``; the paper's value
   is kept, and ``sigma`` is configurable.) The sample with the most inliers wins (ties: smaller error sum).
5. Adaptive number of samples ``N = log(1 - p) / log(1 - w^4)`` from the best inlier ratio ``w`` so far
   (H&Z Alg. 4.5 and Table 4.3), capped at ``max_trials`` (the paper's 1000).
6. Least-squares DLT refit on the inliers (H&Z Alg. 4.2), repeated while the inlier set changes (at most 5 times).
7. Denormalisation ``H = T'^-1 H~ T``. (The paper prints ``H = T' H~ T``; H&Z Alg. 4.2 step (iii) has the
   inverse, which is what maps pixels to pixels.)
8. Beyond the paper, optionally: Levenberg-Marquardt minimisation of the symmetric transfer error over the inliers
   (H&Z Sec. 4.2.2 and Appendix 6), analytic Jacobian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DataError
from ._kernels import dlt_normal_matrix, inlier_mask, lm_cost, lm_system, ransac_batch, sym_transfer_d2

__all__ = [
    "FitReport",
    "HomographyFailure",
    "HomographyFit",
    "apply_homography",
    "dlt_homography",
    "estimate_homography",
    "hartley_normalization",
    "ransac_trials",
    "refine_homography",
    "symmetric_transfer_error",
]

F64 = NDArray[np.float64]
CHI2_2DOF_95 = 5.99
_DEGENERATE_AREA = 1e-3  # twice the triangle area in normalised coordinates (mean distance sqrt 2)


# --------------------------------------------------------------------------------------------- results


@dataclass(frozen=True)
class FitReport:
    """How a homography fit went.

    Attributes
    ----------
    n_points : int
        Putative correspondences given.
    n_inliers : int
        Correspondences with ``d_perp < threshold_px`` under the returned ``H_21``.
    trials : int
        Non-degenerate minimal samples evaluated (the adaptive N actually used).
    degenerate : int
        Samples discarded as degenerate (collinear or repeated points).
    threshold_px : float
        Inlier threshold ``t`` on the symmetric transfer distance, pixels.
    rms_px : float
        Root mean square of ``d_perp`` over the inliers, pixels.
    refined : bool
        Whether the nonlinear refinement ran (and was accepted).
    """

    n_points: int
    n_inliers: int
    trials: int
    degenerate: int
    threshold_px: float
    rms_px: float
    refined: bool

    @property
    def inlier_ratio(self) -> float:
        """Inliers over putative correspondences."""
        return self.n_inliers / self.n_points if self.n_points else 0.0


@dataclass(frozen=True, eq=False)
class HomographyFit:
    """A successful robust fit (truthy).

    Attributes
    ----------
    H_21 : ndarray, shape (3, 3)
        Homography mapping image-1 pixels to image-2 pixels, scaled so that ``H_21[2, 2] = 1`` when possible
        (unit Frobenius norm otherwise).
    inliers : ndarray of bool, shape (N,)
        Inlier mask over the putative correspondences.
    errors_px : ndarray, shape (N,)
        Symmetric transfer distance ``d_perp`` of every correspondence under ``H_21``, pixels.
    report : FitReport
    """

    H_21: F64
    inliers: NDArray[np.bool_]
    errors_px: F64
    report: FitReport

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True, eq=False)
class HomographyFailure:
    """A fit that could not be made (falsy), with the reason in one line.

    Attributes
    ----------
    reason : str
        Why, e.g. ``"need at least 4 correspondences, got 3"``.
    n_points : int
        Putative correspondences given.
    trials : int
        Samples evaluated before giving up.
    """

    reason: str
    n_points: int = 0
    trials: int = 0
    H_21: None = field(default=None, init=False)

    def __bool__(self) -> bool:
        return False

    @property
    def inliers(self) -> NDArray[np.bool_]:
        """All-false mask of length ``n_points``."""
        return np.zeros(self.n_points, dtype=bool)


# --------------------------------------------------------------------------------------------- helpers


def _as_points(name: str, a: ArrayLike) -> F64:
    try:
        p = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{name}: not numeric", field=name) from None
    if p.ndim != 2 or p.shape[1] != 2:
        raise DataError(f"{name}: shape {p.shape}, expected (N, 2) pixels (x, y)", field=name)
    if not np.isfinite(p).all():
        i = int(np.flatnonzero(~np.isfinite(p).all(axis=1))[0])
        raise DataError(f"{name}: NaN or infinite coordinate at row {i}", index=i, field=name)
    return p


def hartley_normalization(xy: ArrayLike) -> F64:
    """Similarity ``T`` (3, 3) moving the centroid to the origin with mean distance sqrt 2 (H&Z Alg. 4.2 (i)).

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Pixels (x, y).

    Returns
    -------
    ndarray, shape (3, 3)
        ``T`` such that ``T @ [x, y, 1]`` are the normalised points (identity scale if all points coincide).
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    c = p.mean(axis=0)
    d = float(np.sqrt(((p - c) ** 2).sum(axis=1)).mean())
    s = math.sqrt(2.0) / d if d > 1e-12 else 1.0
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def apply_homography(H: ArrayLike, xy: ArrayLike) -> F64:
    """Map pixels (N, 2) by a homography (3, 3); points mapped to infinity come out as inf/nan."""
    Hm = np.asarray(H, dtype=np.float64)
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    q = p @ Hm[:, :2].T + Hm[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]


def _scale_h(H: F64) -> F64:
    n = np.linalg.norm(H)
    H = H / n if n > 0 else H
    if abs(H[2, 2]) > 1e-8:
        H = H / H[2, 2]
    return H


def _dlt_normalised(a: F64, b: F64) -> F64:
    """DLT (H&Z Alg. 4.1) on already normalised points (N, 2): the 2N x 9 system, smallest singular vector.

    For N > 4 the right singular vector of ``A`` is taken as the eigenvector of ``A^T A`` (accumulated without
    forming ``A``) with the smallest eigenvalue, the same least-squares solution.
    """
    n = a.shape[0]
    if n == 4:
        x, y = a[:, 0], a[:, 1]
        u, v = b[:, 0], b[:, 1]
        z, o = np.zeros(n), np.ones(n)
        A = np.empty((2 * n, 9))
        A[0::2] = np.column_stack([z, z, z, -x, -y, -o, v * x, v * y, v])
        A[1::2] = np.column_stack([x, y, o, z, z, z, -u * x, -u * y, -u])
        _, _, vt = np.linalg.svd(A, full_matrices=True)
    else:
        _, _, vt = np.linalg.svd(dlt_normal_matrix(a, b))
    return vt[-1].reshape(3, 3)


def dlt_homography(xy1: ArrayLike, xy2: ArrayLike) -> F64:
    """Normalised DLT homography ``H_21`` from N >= 4 correspondences (H&Z Alg. 4.2), least squares for N > 4.

    Parameters
    ----------
    xy1, xy2 : ndarray, shape (N, 2)
        Corresponding pixels (x, y) in image 1 and image 2.

    Returns
    -------
    ndarray, shape (3, 3)
        ``H_21``, scaled to ``H[2, 2] = 1`` when possible.
    """
    a = _as_points("xy1", xy1)
    b = _as_points("xy2", xy2)
    if a.shape != b.shape:
        raise DataError(f"xy1/xy2: shapes {a.shape} and {b.shape} differ", field="xy2")
    if a.shape[0] < 4:
        raise DataError(f"dlt_homography: need at least 4 correspondences, got {a.shape[0]}", field="xy1")
    T1, T2 = hartley_normalization(a), hartley_normalization(b)
    an = a * T1[0, 0] + T1[:2, 2]
    bn = b * T2[0, 0] + T2[:2, 2]
    Hn = _dlt_normalised(an, bn)
    return _scale_h(np.linalg.solve(T2, Hn @ T1))


def symmetric_transfer_error(H_21: ArrayLike, xy1: ArrayLike, xy2: ArrayLike) -> F64:
    """Symmetric transfer error of paper eq. (5) / H&Z eq. (4.7), squared, per correspondence.

    Parameters
    ----------
    H_21 : ndarray, shape (3, 3)
        Homography from image 1 to image 2.
    xy1, xy2 : ndarray, shape (N, 2)
        Corresponding pixels.

    Returns
    -------
    ndarray, shape (N,)
        ``d(x, H^-1 x')^2 + d(x', H x)^2``, pixels^2 (inf where a point maps to infinity).
    """
    H = np.ascontiguousarray(H_21, dtype=np.float64)
    if H.shape != (3, 3):
        raise DataError(f"H_21: shape {H.shape}, expected (3, 3)", field="H_21")
    a = _as_points("xy1", xy1)
    b = _as_points("xy2", xy2)
    return sym_transfer_d2(H, a, b)


def ransac_trials(inlier_ratio: float, *, sample_size: int = 4, confidence: float = 0.99) -> float:
    """Samples needed so that one is outlier-free with probability ``confidence`` (H&Z eq. 4.18, Table 4.3).

    ``N = log(1 - p) / log(1 - w^s)``, rounded up; ``inf`` when ``w = 0``, 1 when ``w = 1``.

    Parameters
    ----------
    inlier_ratio : float
        ``w`` in [0, 1] (H&Z's ``1 - epsilon``).
    sample_size : int
        ``s`` (4 for a homography).
    confidence : float
        ``p`` in (0, 1).

    Returns
    -------
    float
        An integer value (as float so that ``inf`` can be returned).
    """
    if not 0.0 <= inlier_ratio <= 1.0:
        raise DataError(f"ransac_trials: inlier_ratio must be in [0, 1], got {inlier_ratio}", field="inlier_ratio")
    if not 0.0 < confidence < 1.0:
        raise DataError(f"ransac_trials: confidence must be in (0, 1), got {confidence}", field="confidence")
    ws = inlier_ratio**sample_size
    if ws <= 0.0:
        return math.inf
    if ws >= 1.0:
        return 1.0
    return float(max(1, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - ws) - 1e-9)))


def _collinear(p: F64) -> bool:
    """All points on one line (or one point): second singular value of the centred set negligible."""
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[0] <= 1e-12 or s[1] <= 1e-9 * s[0])


# --------------------------------------------------------------------------------------------- refinement


def _lm_residuals(h: F64, a: F64, b: F64, s1: float, s2: float, jac: bool) -> tuple[F64, F64 | None]:
    """Residuals (4N,) in pixels and their Jacobian (4N, 9) w.r.t. the 9 entries of the normalised H."""
    H = h.reshape(3, 3)
    Hi = np.linalg.inv(H)
    n = a.shape[0]
    ah = np.column_stack([a, np.ones(n)])
    bh = np.column_stack([b, np.ones(n)])
    u = ah @ H.T
    v = bh @ Hi.T
    p = u[:, :2] / u[:, 2:3]
    q = v[:, :2] / v[:, 2:3]
    r = np.concatenate([((p - b) / s2).ravel(), ((q - a) / s1).ravel()])
    if not jac:
        return r, None
    Jf = np.zeros((n, 2, 9))
    inv_u2 = (1.0 / u[:, 2])[:, None]
    Jf[:, 0, 0:3] = ah * inv_u2
    Jf[:, 1, 3:6] = ah * inv_u2
    Jf[:, 0, 6:9] = -p[:, 0:1] * ah * inv_u2
    Jf[:, 1, 6:9] = -p[:, 1:2] * ah * inv_u2
    A = Hi[None, :2, :] - q[:, :, None] * Hi[None, 2:3, :]  # (n, 2, 3)
    Jb = -(A[:, :, :, None] * v[:, None, None, :]).reshape(n, 2, 9) / v[:, 2][:, None, None]
    J = np.concatenate([Jf.reshape(2 * n, 9) / s2, Jb.reshape(2 * n, 9) / s1])
    return r, J


def refine_homography(
    H_21: ArrayLike, xy1: ArrayLike, xy2: ArrayLike, *, max_iter: int = 20
) -> tuple[F64, float, float]:
    """Minimise the symmetric transfer error (eq. 5) over correspondences by Levenberg-Marquardt.

    H&Z Sec. 4.2.2 (cost function) and Appendix A6.2 (LM). The 9 entries of the Hartley-normalised homography
    are the parameters (the scale gauge is handled by the damping and by renormalising after each step);
    residuals are in pixels, so the result is the maximum-likelihood-style fit of the symmetric transfer cost.

    Parameters
    ----------
    H_21 : ndarray, shape (3, 3)
        Starting homography (image 1 to image 2).
    xy1, xy2 : ndarray, shape (N, 2)
        Correspondences (the inliers), pixels, N >= 4.
    max_iter : int
        Iteration cap.

    Returns
    -------
    H_21 : ndarray, shape (3, 3)
        Refined homography.
    cost0, cost1 : float
        Sum of squared symmetric transfer errors before and after, pixels^2.
    """
    a = _as_points("xy1", xy1)
    b = _as_points("xy2", xy2)
    T1, T2 = hartley_normalization(a), hartley_normalization(b)
    s1, s2 = float(T1[0, 0]), float(T2[0, 0])
    an = a * s1 + T1[:2, 2]
    bn = b * s2 + T2[:2, 2]
    Hn = T2 @ np.asarray(H_21, dtype=np.float64) @ np.linalg.inv(T1)
    h = (Hn / np.linalg.norm(Hn)).ravel()
    # the normal equations J^T J, J^T r of _lm_residuals, accumulated by the compiled lm_system
    JTJ, g = np.empty((9, 9)), np.empty(9)
    cost0 = cost = lm_system(h, an, bn, s1, s2, JTJ, g)
    if not math.isfinite(cost):
        return np.asarray(H_21, dtype=np.float64), cost0, cost0
    lam = 1e-3
    for _ in range(max_iter):
        improved = False
        for _ in range(8):
            Aug = JTJ + lam * np.diag(np.diag(JTJ)) + 1e-12 * np.eye(9)
            try:
                step = np.linalg.solve(Aug, -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            hn = h + step
            hn /= np.linalg.norm(hn)
            cn = lm_cost(hn, an, bn, s1, s2)
            if np.isfinite(cn) and cn < cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
        done = cost - cn <= 1e-8 * max(cost, 1e-300)
        h, cost = hn, cn
        lam = max(lam / 10.0, 1e-12)
        if done:
            break
        lm_system(h, an, bn, s1, s2, JTJ, g)
    H = np.linalg.solve(T2, h.reshape(3, 3) @ T1)
    return _scale_h(H), cost0, cost


# --------------------------------------------------------------------------------------------- RANSAC


def estimate_homography(
    xy1: ArrayLike,
    xy2: ArrayLike,
    *,
    sigma: float = 1.0,
    max_trials: int = 1000,
    confidence: float = 0.99,
    refine: bool = True,
    min_inliers: int = 4,
    rng: int | np.random.Generator | None = 0,
    batch: int = 64,
) -> HomographyFit | HomographyFailure:
    """Robust homography ``H_21`` between corresponding pixels, RANSAC as listed in paper Section II-D.

    See the module docstring for the steps and the references (H&Z Alg. 4.2, 4.5, Table 4.3, eq. 4.7).
    Samples are drawn in batches of ``batch`` and evaluated in order, so the adaptive stopping rule is exactly the
    sequential one of H&Z Alg. 4.5 (the unused rest of the last batch is ignored).

    Parameters
    ----------
    xy1, xy2 : ndarray, shape (N, 2)
        Putative correspondences, pixels (x, y) in image 1 and image 2.
    sigma : float
        Pixel noise standard deviation; inlier threshold ``t = sqrt(5.99) sigma`` on ``d_perp``.
    max_trials : int
        Cap on the number of non-degenerate samples (the paper's N = 1000).
    confidence : float
        Probability ``p`` that at least one sample is outlier-free.
    refine : bool
        Minimise the symmetric transfer error over the inliers after the DLT refit.
    min_inliers : int
        Fewer inliers than this gives a failure (at least 4).
    rng : int or numpy.random.Generator or None
        Seed or generator of the sampler.
    batch : int
        Samples generated and scored per vectorised batch.

    Returns
    -------
    HomographyFit or HomographyFailure
        The fit (truthy) or the falsy failure with its reason: fewer than 4 correspondences, all points collinear,
        every sample degenerate, too few inliers, or a singular refit.

    Raises
    ------
    DataError
        Arrays of the wrong shape, different lengths, NaN coordinates, or a non-positive ``sigma``.
    """
    a = _as_points("xy1", xy1)
    b = _as_points("xy2", xy2)
    if a.shape != b.shape:
        raise DataError(f"xy1/xy2: shapes {a.shape} and {b.shape} differ", field="xy2")
    if not (sigma > 0 and math.isfinite(sigma)):
        raise DataError(f"estimate_homography: sigma must be > 0 pixels, got {sigma!r}", field="sigma")
    if max_trials < 1:
        raise DataError(f"estimate_homography: max_trials must be >= 1, got {max_trials}", field="max_trials")
    n = a.shape[0]
    if n < 4:
        return HomographyFailure(f"need at least 4 correspondences, got {n}", n_points=n)
    for name, p in (("image 1", a), ("image 2", b)):
        if _collinear(p):
            return HomographyFailure(f"all {n} points are collinear in {name}", n_points=n)
    gen = np.random.default_rng(rng)
    t = math.sqrt(CHI2_2DOF_95) * sigma
    t2 = t * t
    T1, T2 = hartley_normalization(a), hartley_normalization(b)
    an = a * T1[0, 0] + T1[:2, 2]
    bn = b * T2[0, 0] + T2[:2, 2]
    T2inv = np.linalg.inv(T2)

    # the hypothesis loop (compiled): samples drawn here in batches, evaluated in order by ransac_batch
    state = np.array([0.0, 0.0, float(max_trials), -1.0, math.inf, 0.0])  # trials, degenerate, N, count, sse, done
    best_H = np.full((3, 3), np.nan)
    max_draws = 20 * max_trials + 100
    draws = 0
    while state[5] == 0.0 and draws < max_draws:
        nb = min(batch, 16 << min(draws // 16, 4)) if draws < batch else batch
        idx = gen.integers(0, n, size=(nb, 4))
        draws += nb
        ransac_batch(idx, an, bn, a, b, T1, T2inv, t2, _DEGENERATE_AREA, confidence, max_trials, state, best_H)
    trials, degenerate, best_count = int(state[0]), int(state[1]), int(state[3])
    if best_count < 0:
        return HomographyFailure(f"all {draws} random samples were degenerate (collinear points)", n, trials)
    best_mask = inlier_mask(best_H, a, b, t2)
    need = max(4, int(min_inliers))
    if best_count < need:
        return HomographyFailure(f"only {best_count} inliers of {n} (need {need})", n, trials)

    mask = best_mask
    H = None
    for _ in range(5):
        H = dlt_homography(a[mask], b[mask])
        if not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12 * np.linalg.norm(H) ** 3:
            return HomographyFailure("the least-squares refit on the inliers is singular", n, trials)
        new = symmetric_transfer_error(H, a, b) < t2
        if new.sum() < need:
            break
        if np.array_equal(new, mask):
            break
        mask = new
    assert H is not None
    refined = False
    if refine and mask.sum() >= 5:
        Hr, c0, c1 = refine_homography(H, a[mask], b[mask])
        if np.all(np.isfinite(Hr)) and c1 <= c0:
            H, refined = Hr, True
    d2 = symmetric_transfer_error(H, a, b)
    mask = d2 < t2
    k = int(mask.sum())
    if k < need:
        return HomographyFailure(f"only {k} inliers of {n} after the refit (need {need})", n, trials)
    err = np.sqrt(d2)
    rep = FitReport(
        n_points=n,
        n_inliers=k,
        trials=trials,
        degenerate=degenerate,
        threshold_px=t,
        rms_px=float(np.sqrt(np.mean(d2[mask]))),
        refined=refined,
    )
    mask.setflags(write=False)
    err.setflags(write=False)
    return HomographyFit(H_21=H, inliers=mask, errors_px=err, report=rep)
