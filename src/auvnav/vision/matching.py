"""Putative correspondences by normalised cross-correlation (paper Section II-C, eq. 4)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ._kernels import ncc_mutual_sparse
from .features import as_gray_float

__all__ = ["Matches", "extract_patches", "match_ncc", "ncc_matrix"]

_SPARSE_AREA = 0.25  # search discs smaller than this fraction of the image: correlate the pairs inside only


@dataclass(frozen=True, eq=False)
class Matches:
    """Putative matches between two corner sets.

    Attributes
    ----------
    idx1, idx2 : ndarray of int, shape (M,)
        Indices into the first and the second corner arrays.
    xy1, xy2 : ndarray, shape (M, 2)
        Matched pixel positions (x, y) in image 1 and image 2.
    score : ndarray, shape (M,)
        Normalised cross-correlation of each match, in [-1, 1].
    """

    idx1: NDArray[np.int64]
    idx2: NDArray[np.int64]
    xy1: NDArray[np.float64]
    xy2: NDArray[np.float64]
    score: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.idx1.shape[0])


def extract_patches(image: NDArray, xy: NDArray, *, half_window: int) -> NDArray[np.float32]:
    """Zero-mean, unit-norm ``(2w+1)^2`` patches around each (rounded) position.

    Subtracting the window mean and dividing by the window's standard deviation is the normalisation of eq. (4);
    the paper's extra step of dividing each pixel by the window mean first cancels out in eq. (4) (NCC is
    invariant to a gain and an offset of either window), so it is implied. Flat windows give an all-zero vector
    (correlation 0 with everything).

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Image to sample (reflected at the borders).
    xy : ndarray, shape (N, 2)
        Window centres (x, y), pixels.
    half_window : int
        w: the window is (2w+1) x (2w+1).

    Returns
    -------
    ndarray of float32, shape (N, (2w+1)^2)
    """
    im = as_gray_float(image)
    w = int(half_window)
    if w < 1:
        raise DataError(f"extract_patches: half_window must be >= 1, got {half_window}", field="half_window")
    return _patches(im, np.asarray(xy, dtype=np.float64).reshape(-1, 2), w)


def _as_image(image: NDArray) -> NDArray[np.float32]:
    """float32 (H, W) as it is (the detector's own output), anything else through :func:`as_gray_float`."""
    im = np.asarray(image)
    if im.dtype == np.float32 and im.ndim == 2 and min(im.shape) >= 8 and im.flags.c_contiguous:
        return im
    return as_gray_float(im)


def _patches(im: NDArray[np.float32], pts: NDArray[np.float64], w: int) -> NDArray[np.float32]:
    """:func:`extract_patches` on a checked float32 image and (N, 2) points."""
    if w < 1:
        raise DataError(f"extract_patches: half_window must be >= 1, got {w}", field="half_window")
    if pts.shape[0] == 0:
        return np.zeros((0, (2 * w + 1) ** 2), np.float32)
    h, wd = im.shape
    xs = np.clip(np.rint(pts[:, 0]).astype(np.intp), 0, wd - 1)
    ys = np.clip(np.rint(pts[:, 1]).astype(np.intp), 0, h - 1)
    if xs.min() >= w and ys.min() >= w and xs.max() < wd - w and ys.max() < h - w:
        win = np.lib.stride_tricks.sliding_window_view(im, (2 * w + 1, 2 * w + 1))  # no border reached
        p = win[ys - w, xs - w].reshape(pts.shape[0], -1)
    else:
        pad = cv2.copyMakeBorder(im, w, w, w, w, cv2.BORDER_REFLECT_101)
        win = np.lib.stride_tricks.sliding_window_view(pad, (2 * w + 1, 2 * w + 1))
        p = win[ys, xs].reshape(pts.shape[0], -1)
    p -= p.mean(axis=1, keepdims=True)
    norm = np.sqrt((p * p).sum(axis=1, keepdims=True))
    lo, hi, _, _ = cv2.minMaxLoc(im)  # max |im| without a full-size temporary
    tiny = np.float32(1e-6 * max(1.0, abs(lo), abs(hi)) * (2 * w + 1))
    flat = norm[:, 0] <= tiny
    p /= np.maximum(norm, tiny)
    p[flat] = 0.0
    return p


def ncc_matrix(p1: NDArray[np.float32], p2: NDArray[np.float32]) -> NDArray[np.float32]:
    """All-pairs normalised cross-correlation (N1, N2) of patches from :func:`extract_patches`.

    One product ``p1 p2^T`` by ``cv2.gemm``, which follows ``cv2.setNumThreads``: numpy's BLAS would start its own
    threads, and on a loaded machine (or in worker processes) those cost 20-40x the single-threaded time.
    """
    a = np.ascontiguousarray(p1, dtype=np.float32)
    b = np.ascontiguousarray(p2, dtype=np.float32)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]), np.float32)
    return cv2.gemm(a, b, 1.0, None, 0.0, flags=cv2.GEMM_2_T)


def match_ncc(
    image1: NDArray,
    xy1: NDArray,
    image2: NDArray,
    xy2: NDArray,
    *,
    half_window: int = 5,
    max_disparity: float = 120.0,
    min_score: float = 0.5,
    predicted_H: NDArray | None = None,
    subpixel: bool = False,
) -> Matches:
    """Mutual-best NCC matches of two corner sets within a disparity bound (paper Section II-C).

    Each corner of image 1 is compared with every corner of image 2 whose distance from it is at most
    ``max_disparity`` (the small-disparity assumption of the paper), using eq. (4) over ``(2w+1)^2`` windows.
    A pair is kept only when each corner is the other's best (correlation maximal "in both directions") and the
    correlation is at least ``min_score``.

    Parameters
    ----------
    image1, image2 : ndarray, shape (H, W)
        The images the windows are taken from (typically the LoG-filtered ones).
    xy1, xy2 : ndarray, shape (N1, 2), (N2, 2)
        Corner positions (x, y), pixels.
    half_window : int
        w of eq. (4).
    max_disparity : float
        Largest allowed displacement, pixels.
    min_score : float
        Smallest accepted correlation.
    predicted_H : ndarray, shape (3, 3), optional
        A prior ``H_21``; the disparity bound is then applied around ``H_21 x1`` instead of ``x1``.
    subpixel : bool
        Refine each match by correlation: the window of image 1 at the (rounded) corner is correlated with the
        windows of image 2 at the 3 x 3 integer offsets around the matched corner, and a parabola through the
        correlation along x and along y gives the sub-pixel position in image 2 (the image-1 point is then the
        rounded corner, the window's exact centre).

    Returns
    -------
    Matches
    """
    a = np.asarray(xy1, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(xy2, dtype=np.float64).reshape(-1, 2)
    none = Matches(np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 2)), np.empty((0, 2)), np.empty(0))
    if a.shape[0] == 0 or b.shape[0] == 0:
        return none
    im1, im2 = _as_image(image1), _as_image(image2)
    p1 = _patches(im1, a, int(half_window))
    p2 = _patches(im2, b, int(half_window))
    centre = a
    if predicted_H is not None:
        Hp = np.asarray(predicted_H, dtype=np.float64)
        q = a @ Hp[:, :2].T + Hp[:, 2]
        centre = q[:, :2] / q[:, 2:3]
    c32 = np.ascontiguousarray(centre, dtype=np.float32)
    b32 = np.ascontiguousarray(b, dtype=np.float32)
    i1 = np.arange(a.shape[0])
    h, wd = im2.shape
    if math.pi * max_disparity * max_disparity < _SPARSE_AREA * h * wd and np.isfinite(c32).all():
        # a small search disc: correlate only the pairs inside it (compiled loop)
        best12, sc, best21 = ncc_mutual_sparse(p1, p2, c32, b32, float(max_disparity))
        has = best12 >= 0
        ok = has & (best21[np.where(has, best12, 0)] == i1) & (sc >= min_score) & np.isfinite(sc)
    else:
        # a large one: the whole (N1, N2) matrix in one product, pairs outside the bound masked
        c = ncc_matrix(p1, p2)
        dx = c32[:, 0:1] - b32[None, :, 0]
        dy = c32[:, 1:2] - b32[None, :, 1]
        dx *= dx
        dy *= dy
        dx += dy
        np.putmask(c, ~(dx <= np.float32(max_disparity * max_disparity)), np.float32(-np.inf))
        best12 = np.argmax(c, axis=1)
        best21 = np.argmax(c, axis=0)
        sc = c[i1, best12]
        ok = (best21[best12] == i1) & (sc >= min_score) & np.isfinite(sc)
    i1 = i1[ok]
    i2 = best12[ok]
    x1, x2 = a[i1], b[i2]
    if subpixel and i1.size:
        x1, x2 = _refine_subpixel(im2, p1[i1], x1, x2, half_window)
    return Matches(i1.astype(np.int64), i2.astype(np.int64), x1, x2, sc[ok].astype(np.float64))


def _refine_subpixel(image2: NDArray, t1: NDArray, x1: NDArray, x2: NDArray, w: int) -> tuple[NDArray, NDArray]:
    """Parabolic sub-pixel peak of the correlation of templates ``t1`` (M, K) around integer ``x2``."""
    im2 = as_gray_float(image2)
    h, wd = im2.shape
    base = np.rint(x2)
    base[:, 0] = np.clip(base[:, 0], w + 1, wd - w - 2)
    base[:, 1] = np.clip(base[:, 1], w + 1, h - w - 2)
    m = x1.shape[0]
    s = np.empty((m, 3, 3), np.float32)
    for j, dy in enumerate((-1, 0, 1)):
        for i, dx in enumerate((-1, 0, 1)):
            q = extract_patches(im2, base + [dx, dy], half_window=w)
            s[:, j, i] = np.einsum("mk,mk->m", t1, q)

    def peak(lo: NDArray, c: NDArray, hi: NDArray) -> NDArray:
        den = lo - 2.0 * c + hi
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(den < 0, 0.5 * (lo - hi) / den, 0.0)
        return np.clip(np.nan_to_num(d), -0.5, 0.5)

    ddx = peak(s[:, 1, 0], s[:, 1, 1], s[:, 1, 2])
    ddy = peak(s[:, 0, 1], s[:, 1, 1], s[:, 2, 1])
    return np.rint(x1), base + np.column_stack([ddx, ddy])
