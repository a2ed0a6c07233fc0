"""Compiled inner loops of the camera pipeline (numba, ``cache=True``): the RANSAC hypothesis loop.

:func:`ransac_batch` evaluates minimal samples *in order* exactly as :func:`auvnav.vision.homography.
estimate_homography` documents (degeneracy test, exact 4-point homography, symmetric transfer error of eq. 5,
inlier count, adaptive number of samples of H&Z Alg. 4.5), with scalars instead of (B, N) temporaries. The exact
homography of 4 points is the projective-basis construction (H&Z Sec. 2.3 / Example 2.12 style: the matrix that
maps the canonical basis and (1, 1, 1) to the 4 points, ``H = B A^-1``), the same matrix as the null vector of the
8 x 9 DLT system of H&Z Alg. 4.1 up to scale and rounding. Compiled once per machine and cached on disk.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Functions that only compiled code calls get neither a Python nor a C entry point (calling one from Python
# crashes), those called from Python (or from the tests) no C entry point: numba compiles and caches each wrapper
# as code of its own, which nobody here calls.
_inner = njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
_entry = njit(cache=True, error_model="numpy", no_cfunc_wrapper=True)


@_entry  # tests call it from Python
def _basis(p: np.ndarray, out: np.ndarray) -> bool:
    """3 x 3 matrix mapping e1, e2, e3 to p0, p1, p2 and (1, 1, 1) to p3 (homogeneous); False if degenerate."""
    x0, y0 = p[0, 0], p[0, 1]
    x1, y1 = p[1, 0], p[1, 1]
    x2, y2 = p[2, 0], p[2, 1]
    x3, y3 = p[3, 0], p[3, 1]
    # solve [p0 p1 p2] lam = p3 by Cramer's rule
    det = x0 * (y1 - y2) - x1 * (y0 - y2) + x2 * (y0 - y1)
    if det == 0.0 or not math.isfinite(det):
        return False
    l0 = (x3 * (y1 - y2) - x1 * (y3 - y2) + x2 * (y3 - y1)) / det
    l1 = (x0 * (y3 - y2) - x3 * (y0 - y2) + x2 * (y0 - y3)) / det
    l2 = (x0 * (y1 - y3) - x1 * (y0 - y3) + x3 * (y0 - y1)) / det
    out[0, 0], out[0, 1], out[0, 2] = l0 * x0, l1 * x1, l2 * x2
    out[1, 0], out[1, 1], out[1, 2] = l0 * y0, l1 * y1, l2 * y2
    out[2, 0], out[2, 1], out[2, 2] = l0, l1, l2
    return True


@_entry  # tests call it from Python
def _adjugate(M: np.ndarray, out: np.ndarray) -> float:
    """Adjugate of a 3 x 3 matrix into ``out`` (the inverse times det); returns det."""
    out[0, 0] = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    out[0, 1] = M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]
    out[0, 2] = M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]
    out[1, 0] = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    out[1, 1] = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    out[1, 2] = M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]
    out[2, 0] = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    out[2, 1] = M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]
    out[2, 2] = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    return M[0, 0] * out[0, 0] + M[0, 1] * out[1, 0] + M[0, 2] * out[2, 0]


@_entry  # tests call it from Python
def _mul3(X: np.ndarray, Y: np.ndarray, out: np.ndarray) -> None:
    """out = X @ Y for 3 x 3 matrices (no BLAS call)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = X[i, 0] * Y[0, j] + X[i, 1] * Y[1, j] + X[i, 2] * Y[2, j]


@_inner
def _degenerate4(p: np.ndarray, area: float) -> bool:
    """Some three of the 4 points (4, 2) span twice-area < ``area`` (nearly collinear)."""
    for i, j, k in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
        e1x, e1y = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
        e2x, e2y = p[k, 0] - p[i, 0], p[k, 1] - p[i, 1]
        if abs(e1x * e2y - e1y * e2x) < area:
            return True
    return False


@njit(cache=True, error_model="numpy", inline="always")
def _transfer_err2(H: np.ndarray, Hi: np.ndarray, x: float, y: float, u: float, v: float, t2: float) -> float:
    """Symmetric transfer error d^2 of one match (pixels^2); only its forward part when that alone reaches ``t2``
    (then d^2 >= t2 anyway; NaN / inf stay NaN / inf, so a comparison ``< t2`` is False)."""
    qz = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    fx = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / qz - u
    fy = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / qz - v
    fwd = fx * fx + fy * fy
    if not fwd < t2:
        return fwd
    rz = Hi[2, 0] * u + Hi[2, 1] * v + Hi[2, 2]
    bx = (Hi[0, 0] * u + Hi[0, 1] * v + Hi[0, 2]) / rz - x
    by = (Hi[1, 0] * u + Hi[1, 1] * v + Hi[1, 2]) / rz - y
    return fwd + bx * bx + by * by


@_inner
def _score(H: np.ndarray, Hi: np.ndarray, a: np.ndarray, b: np.ndarray, t2: float) -> tuple[int, float]:
    """Inlier count and error sum of the symmetric transfer error d^2 < t2 (pixels^2)."""
    cnt = 0
    sse = 0.0
    for m in range(a.shape[0]):
        d2 = _transfer_err2(H, Hi, a[m, 0], a[m, 1], b[m, 0], b[m, 1], t2)
        if d2 < t2:
            cnt += 1
            sse += d2
    return cnt, sse


@_inner
def _trials_needed(count: int, n: int, confidence: float, max_trials: int) -> float:
    """min(max_trials, N) with N = log(1 - p) / log(1 - w^4), w = count / n (H&Z eq. 4.18)."""
    ws = (count / n) ** 4
    if ws <= 0.0:
        return float(max_trials)
    if ws >= 1.0:
        return 1.0
    need = max(1.0, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - ws) - 1e-9))
    return min(float(max_trials), need)


@_entry
def ransac_batch(
    idx: np.ndarray,
    an: np.ndarray,
    bn: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    T1: np.ndarray,
    T2inv: np.ndarray,
    t2: float,
    area: float,
    confidence: float,
    max_trials: int,
    state: np.ndarray,
    best_H: np.ndarray,
) -> None:
    """Evaluate the samples ``idx`` (B, 4) in order, updating ``state`` and ``best_H`` (3, 3) in place.

    ``state`` (6,) float64: trials, degenerate, n_needed, best_count, best_sse, done (1.0 once trials >= n_needed).
    ``an, bn`` are the Hartley-normalised points (N, 2) (degeneracy test and the 4-point solve), ``a, b`` the
    pixels (N, 2) (errors); ``T1`` and ``T2inv`` (3, 3) take a normalised homography back to pixels.
    """
    n = a.shape[0]
    s1 = np.empty((4, 2))
    s2 = np.empty((4, 2))
    A = np.empty((3, 3))
    B = np.empty((3, 3))
    Ai = np.empty((3, 3))
    Hn = np.empty((3, 3))
    Tmp = np.empty((3, 3))
    H = np.empty((3, 3))
    Hi = np.empty((3, 3))
    for r in range(idx.shape[0]):
        if state[0] >= state[2]:
            state[5] = 1.0
            return
        for c in range(4):
            k = idx[r, c]
            s1[c, 0], s1[c, 1] = an[k, 0], an[k, 1]
            s2[c, 0], s2[c, 1] = bn[k, 0], bn[k, 1]
        if _degenerate4(s1, area) or _degenerate4(s2, area):
            state[1] += 1.0
            continue
        if not (_basis(s1, A) and _basis(s2, B)):
            state[1] += 1.0
            continue
        _adjugate(A, Ai)
        _mul3(B, Ai, Hn)
        # explicit loops rather than array expressions and slice assignment: the same operations in the same
        # order (numpy's sum adds in memory order from 0), without the code numba generates for broadcasting
        # and for its shape-mismatch error messages (a large part of the first-run compile)
        ss = 0.0
        for i in range(3):
            for j in range(3):
                ss += Hn[i, j] * Hn[i, j]
        nrm = math.sqrt(ss)
        if not (nrm > 0.0 and math.isfinite(nrm)):
            state[1] += 1.0
            continue
        for i in range(3):
            for j in range(3):
                Hn[i, j] /= nrm
        _mul3(T2inv, Hn, Tmp)
        _mul3(Tmp, T1, H)
        det = _adjugate(H, Hi)
        if not (math.isfinite(det) and abs(det) > 1e-300):
            state[1] += 1.0
            continue
        cnt, sse = _score(H, Hi, a, b, t2)
        state[0] += 1.0
        if cnt > state[3] or (cnt == state[3] and sse < state[4]):
            state[3] = cnt
            state[4] = sse
            for i in range(3):
                for j in range(3):
                    best_H[i, j] = H[i, j]
            state[2] = _trials_needed(cnt, n, confidence, max_trials)
    if state[0] >= state[2]:
        state[5] = 1.0


def inlier_mask(H: np.ndarray, a: np.ndarray, b: np.ndarray, t2: float) -> np.ndarray:
    """Boolean mask (N,) of symmetric transfer error d^2 < t2 under ``H`` (3, 3), as :func:`ransac_batch` scores.

    :func:`sym_transfer_d2` ``< t2``: the same decision bit for bit (its sum begins with the forward part that
    :func:`_transfer_err2` stops at, and what is not finite is not below ``t2`` either way), one compiled function
    fewer to compile on a first run.
    """
    return sym_transfer_d2(H, a, b) < t2


def ncc_mutual_sparse(
    p1: np.ndarray, p2: np.ndarray, c1: np.ndarray, b: np.ndarray, max_d: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best correlation partner of every corner within the disparity bound, both ways (paper eq. 4).

    Only the pairs with ``|c1_i - b_j| <= max_d`` are correlated (image-2 corners sorted by x, a window of them
    searched per image-1 corner), instead of the full (N1, N2) matrix. The dot products may be summed in any
    order (vectorised), like a BLAS product.

    Parameters
    ----------
    p1, p2 : float32 (N1, K), (N2, K)
        Zero-mean unit-norm patches.
    c1 : float32 (N1, 2)
        Search centres in image 2 of the image-1 corners (x, y).
    b : float32 (N2, 2)
        Image-2 corners (x, y).
    max_d : float
        Disparity bound, pixels.

    Returns
    -------
    best12 : int64 (N1,)
        Index of the best image-2 corner of each image-1 corner (-1: none in range).
    score12 : float32 (N1,)
        Its correlation (-inf: none).
    best21 : int64 (N2,)
        Index of the best image-1 corner of each image-2 corner (-1: none).

    Notes
    -----
    The x order of the image-2 corners, the window of each image-1 corner in it (``np.searchsorted``, compared in
    float64 as numba compared them) and the output arrays are made here, by numpy, and the compiled loop
    (:func:`_ncc_mutual_window`) takes them: a sort, a binary search, fancy indexing and ``np.full`` compiled by
    numba were about half of this kernel's first-run compile. How equal x are ordered does not matter: the set of
    pairs within the bound is the same, each pair's correlation is computed from the same two rows, and ties go to
    the lower index by an explicit rule.
    """
    order = np.argsort(b[:, 0], kind="stable")
    bs = b[order]
    bx64 = bs[:, 0].astype(np.float64)
    cx64 = c1[:, 0].astype(np.float64)
    lo = np.searchsorted(bx64, cx64 - max_d, side="left")
    hi = np.searchsorted(bx64, cx64 + max_d, side="right")
    p2s = np.ascontiguousarray(p2[order])  # image-2 patches in x order: the inner loop reads consecutive rows
    n1, n2 = p1.shape[0], p2.shape[0]
    best12 = np.full(n1, -1, np.int64)
    score12 = np.full(n1, -np.inf, np.float32)
    best21 = np.full(n2, -1, np.int64)
    score21 = np.full(n2, -np.inf, np.float32)
    _ncc_mutual_window(
        np.ascontiguousarray(p1),
        p2s,
        np.ascontiguousarray(c1),
        np.ascontiguousarray(bs),
        order,
        lo,
        hi,
        np.float32(max_d * max_d),
        best12,
        score12,
        best21,
        score21,
    )
    return best12, score12, best21


@njit(cache=True, error_model="numpy", no_cfunc_wrapper=True, fastmath={"reassoc", "contract"})
def _ncc_mutual_window(
    p1: np.ndarray,
    p2s: np.ndarray,
    c1: np.ndarray,
    bs: np.ndarray,
    order: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    d2max: np.float32,
    best12: np.ndarray,
    score12: np.ndarray,
    best21: np.ndarray,
    score21: np.ndarray,
) -> None:
    """:func:`ncc_mutual_sparse`'s loop: image-2 corners ``bs`` and patches ``p2s`` in increasing x (``order``
    their original indices), the candidates of image-1 corner ``i`` at rows ``lo[i]:hi[i]``; fills the last four
    arrays (initialised -1 / -inf) in place."""
    k = p1.shape[1]
    for i in range(p1.shape[0]):
        cx, cy = c1[i, 0], c1[i, 1]
        for r in range(lo[i], hi[i]):
            dx = cx - bs[r, 0]
            dy = cy - bs[r, 1]
            if dx * dx + dy * dy > d2max:
                continue
            j = order[r]
            s = np.float32(0.0)
            for q in range(k):
                s += p1[i, q] * p2s[r, q]
            # ties go to the lower index, as numpy's argmax
            if s > score12[i] or (s == score12[i] and j < best12[i]):
                score12[i] = s
                best12[i] = j
            if s > score21[j] or (s == score21[j] and i < best21[j]):
                score21[j] = s
                best21[j] = i


@_entry
def dlt_normal_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^T A`` (9, 9) of the 2N x 9 DLT system of H&Z Alg. 4.1 for points (N, 2), accumulated row by row."""
    # np.empty and explicit zeroing (np.zeros compiled its own allocation and fill for each shape and flag set)
    M = np.empty((9, 9))
    r1 = np.empty(9)
    r2 = np.empty(9)
    for i in range(9):
        r1[i] = 0.0
        r2[i] = 0.0
        for j in range(9):
            M[i, j] = 0.0
    for m in range(a.shape[0]):
        x, y, u, v = a[m, 0], a[m, 1], b[m, 0], b[m, 1]
        r1[3], r1[4], r1[5] = -x, -y, -1.0
        r1[6], r1[7], r1[8] = v * x, v * y, v
        r2[0], r2[1], r2[2] = x, y, 1.0
        r2[6], r2[7], r2[8] = -u * x, -u * y, -u
        for i in range(9):
            for j in range(i, 9):
                M[i, j] += r1[i] * r1[j] + r2[i] * r2[j]
    for i in range(9):
        for j in range(i):
            M[i, j] = M[j, i]
    return M


@_entry
def lm_system(
    h: np.ndarray, a: np.ndarray, b: np.ndarray, s1: float, s2: float, JTJ: np.ndarray, g: np.ndarray
) -> float:
    """Gauss-Newton system of the symmetric transfer error at ``h`` (9,), normalised points (N, 2).

    Same residuals and Jacobian as :func:`auvnav.vision.homography._lm_residuals` (pixels: forward residuals
    divided by ``s2``, backward by ``s1``), accumulated point by point: fills ``JTJ`` (9, 9) and ``g = J^T r``
    (9,), returns the cost ``r . r`` (NaN/inf when ``H`` is singular or a point maps to infinity).
    """
    H = h.reshape(3, 3)
    Hi = np.empty((3, 3))
    det = _adjugate(H, Hi)
    for i in range(3):
        for j in range(3):
            Hi[i, j] /= det
    # explicit loops instead of slice assignment and np.zeros (the same values, less code for numba to compile)
    jr = np.empty((4, 9))
    res = np.empty(4)
    for i in range(9):
        g[i] = 0.0
        for j in range(9):
            JTJ[i, j] = 0.0
    cost = 0.0
    for m in range(a.shape[0]):
        x, y, u, v = a[m, 0], a[m, 1], b[m, 0], b[m, 1]
        u0 = H[0, 0] * x + H[0, 1] * y + H[0, 2]
        u1 = H[1, 0] * x + H[1, 1] * y + H[1, 2]
        u2 = H[2, 0] * x + H[2, 1] * y + H[2, 2]
        p0, p1 = u0 / u2, u1 / u2
        v0 = Hi[0, 0] * u + Hi[0, 1] * v + Hi[0, 2]
        v1 = Hi[1, 0] * u + Hi[1, 1] * v + Hi[1, 2]
        v2 = Hi[2, 0] * u + Hi[2, 1] * v + Hi[2, 2]
        q0, q1 = v0 / v2, v1 / v2
        res[0], res[1] = (p0 - u) / s2, (p1 - v) / s2
        res[2], res[3] = (q0 - x) / s1, (q1 - y) / s1
        # forward: d p / d H (rows 0, 1)
        f = 1.0 / (u2 * s2)
        for i in range(9):
            jr[0, i] = 0.0
            jr[1, i] = 0.0
        jr[0, 0], jr[0, 1], jr[0, 2] = x * f, y * f, f
        jr[1, 3], jr[1, 4], jr[1, 5] = x * f, y * f, f
        jr[0, 6], jr[0, 7], jr[0, 8] = -p0 * x * f, -p0 * y * f, -p0 * f
        jr[1, 6], jr[1, 7], jr[1, 8] = -p1 * x * f, -p1 * y * f, -p1 * f
        # backward: d q / d H[r, s] = -A[:, r] v[s] / v2 with A = Hi[:2] - q Hi[2]
        fb = -1.0 / (v2 * s1)
        vv = (v0, v1, v2)
        for r in range(3):
            A0 = (Hi[0, r] - q0 * Hi[2, r]) * fb
            A1 = (Hi[1, r] - q1 * Hi[2, r]) * fb
            for s in range(3):
                jr[2, 3 * r + s] = A0 * vv[s]
                jr[3, 3 * r + s] = A1 * vv[s]
        for k in range(4):
            cost += res[k] * res[k]
            for i in range(9):
                jki = jr[k, i]
                g[i] += jki * res[k]
                for j in range(i, 9):
                    JTJ[i, j] += jki * jr[k, j]
    for i in range(9):
        for j in range(i):
            JTJ[i, j] = JTJ[j, i]
    return cost


@_entry
def lm_cost(h: np.ndarray, a: np.ndarray, b: np.ndarray, s1: float, s2: float) -> float:
    """The cost ``r . r`` of :func:`lm_system` alone."""
    H = h.reshape(3, 3)
    Hi = np.empty((3, 3))
    det = _adjugate(H, Hi)
    for i in range(3):
        for j in range(3):
            Hi[i, j] /= det
    cost = 0.0
    for m in range(a.shape[0]):
        x, y, u, v = a[m, 0], a[m, 1], b[m, 0], b[m, 1]
        u2 = H[2, 0] * x + H[2, 1] * y + H[2, 2]
        e0 = ((H[0, 0] * x + H[0, 1] * y + H[0, 2]) / u2 - u) / s2
        e1 = ((H[1, 0] * x + H[1, 1] * y + H[1, 2]) / u2 - v) / s2
        v2 = Hi[2, 0] * u + Hi[2, 1] * v + Hi[2, 2]
        e2 = ((Hi[0, 0] * u + Hi[0, 1] * v + Hi[0, 2]) / v2 - x) / s1
        e3 = ((Hi[1, 0] * u + Hi[1, 1] * v + Hi[1, 2]) / v2 - y) / s1
        cost += e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3
    return cost


@_entry
def sym_transfer_d2(H: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Symmetric transfer error d^2 (N,) of eq. (5) under ``H`` (3, 3), pixels^2; inf where not finite."""
    Hi = np.empty((3, 3))
    _adjugate(H, Hi)
    out = np.empty(a.shape[0])
    for m in range(a.shape[0]):
        x, y, u, v = a[m, 0], a[m, 1], b[m, 0], b[m, 1]
        qz = H[2, 0] * x + H[2, 1] * y + H[2, 2]
        fx = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / qz - u
        fy = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / qz - v
        rz = Hi[2, 0] * u + Hi[2, 1] * v + Hi[2, 2]
        bx = (Hi[0, 0] * u + Hi[0, 1] * v + Hi[0, 2]) / rz - x
        by = (Hi[1, 0] * u + Hi[1, 1] * v + Hi[1, 2]) / rz - y
        d2 = fx * fx + fy * fy + bx * bx + by * by
        out[m] = d2 if math.isfinite(d2) else np.inf
    return out


@_entry
def harris_products(ix: np.ndarray, iy: np.ndarray, sxy: np.ndarray) -> None:
    """In place, one pass: ``sxy = ix iy``, ``ix = ix^2``, ``iy = iy^2`` (float32, the same operations as numpy's)."""
    h, w = ix.shape
    for i in range(h):
        for j in range(w):
            gx = ix[i, j]
            gy = iy[i, j]
            sxy[i, j] = gx * gy
            ix[i, j] = gx * gx
            iy[i, j] = gy * gy


@_entry
def harris_strength(sxx: np.ndarray, syy: np.ndarray, sxy: np.ndarray, k: np.float32, out: np.ndarray) -> None:
    """``out = (sxx syy - sxy^2) - k (sxx + syy)^2`` in one pass, float32, rounded step by step in numpy's order."""
    h, w = sxx.shape
    for i in range(h):
        for j in range(w):
            a = sxx[i, j]
            b = syy[i, j]
            c = sxy[i, j]
            det = a * b - c * c
            tr = a + b
            out[i, j] = det - (tr * tr) * k


def warm_up() -> None:
    """Call every kernel once on tiny inputs, so that numba's compile (or cache load) happens here, not in a timing.

    The first call of each compiled function in a process compiles it or loads it from numba's on-disk cache
    (together about 0.3-0.5 s with a warm cache); the results here are discarded.
    """
    a = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.3]])
    b = a * 1.1 + 0.2
    eye = np.eye(3)
    state = np.array([0.0, 0.0, 10.0, -1.0, np.inf, 0.0])
    ransac_batch(np.array([[0, 1, 2, 3]]), a, b, a, b, eye, eye, 1.0, 1e-3, 0.99, 10, state, np.empty((3, 3)))
    inlier_mask(eye, a, b, 1.0)
    sym_transfer_d2(eye, a, b)
    dlt_normal_matrix(a, b)
    h = eye.ravel() / math.sqrt(3.0)
    lm_system(h, a, b, 1.0, 1.0, np.empty((9, 9)), np.empty(9))
    lm_cost(h, a, b, 1.0, 1.0)
    p = np.ones((5, 9), np.float32) / 3.0
    ncc_mutual_sparse(p, p, a.astype(np.float32), b.astype(np.float32), 2.0)
    g = np.ones((4, 4), np.float32)
    harris_products(g, g.copy(), np.empty_like(g))
    harris_strength(g, g, g, np.float32(0.04), np.empty_like(g))
