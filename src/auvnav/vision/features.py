"""Pre-filter and corner detection (paper Section II-A and II-B).

* :func:`log_filter` -- the Laplacian-of-Gaussian band-pass of eq. (1).
* :func:`harris_response` -- the Harris corner strength from the gradient matrix of eq. (2).
* :func:`harris_corners` -- non-maximal suppression by grey dilation, a threshold, the N strongest corners spread
  over a grid, optional sub-pixel refinement.

Pixels are (x = column, y = row); images are (H, W).
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ._kernels import harris_products, harris_strength

__all__ = ["as_gray_float", "harris_corners", "harris_response", "log_filter", "log_kernel"]

F32 = NDArray[np.float32]


def as_gray_float(image: NDArray, *, name: str = "image") -> F32:
    """Convert an image to a single-channel float32 array (values unchanged, colour averaged by luma).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Grey or BGR image (any numeric dtype).
    name : str
        Name used in error messages.

    Returns
    -------
    ndarray of float32, shape (H, W)
    """
    im = np.asarray(image)
    if im.ndim == 3 and im.shape[2] in (3, 4):
        im = cv2.cvtColor(np.ascontiguousarray(im[..., :3]), cv2.COLOR_BGR2GRAY)
    elif im.ndim == 3 and im.shape[2] == 1:
        im = im[..., 0]
    if im.ndim != 2:
        raise DataError(f"{name}: shape {im.shape}, expected (H, W) or (H, W, 3)", field=name)
    if im.shape[0] < 8 or im.shape[1] < 8:
        raise DataError(f"{name}: shape {im.shape} is smaller than 8 x 8 pixels", field=name)
    if not np.issubdtype(im.dtype, np.number):
        raise DataError(f"{name}: dtype {im.dtype} is not numeric", field=name)
    out = np.ascontiguousarray(im, dtype=np.float32)
    if not np.issubdtype(im.dtype, np.integer) and not np.isfinite(out).all():
        raise DataError(f"{name}: NaN or infinite pixel values", field=name)
    return out


@lru_cache(maxsize=32)
def _log_1d(sigma: float) -> tuple[F32, F32]:
    """Sampled 1-D Gaussian ``g`` (sum 1) and its second derivative ``g''`` (sum 0), radius ceil(4 sigma)."""
    r = max(1, math.ceil(4.0 * sigma))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-(x**2) / (2.0 * sigma**2))
    g /= g.sum()
    d2 = (x**2 - sigma**2) / sigma**4 * g
    d2 -= g * d2.sum()  # zero DC exactly: a band-pass must ignore a constant brightness
    return g.astype(np.float32), d2.astype(np.float32)


@lru_cache(maxsize=32)
def _log_1d_neg(sigma: float) -> tuple[F32, F32]:
    g, d2 = _log_1d(sigma)
    return g, -d2


def log_kernel(sigma: float) -> NDArray[np.float64]:
    """The 2-D kernel of eq. (1), sampled on a (2r+1, 2r+1) grid with r = ceil(4 sigma).

    Eq. (1) of the paper, ``(1 / (pi sigma^4)) (1 - r^2 / (2 sigma^2)) exp(-r^2 / (2 sigma^2))``, is exactly minus
    the Laplacian of the normalised Gaussian ``G = exp(-r^2 / 2 sigma^2) / (2 pi sigma^2)`` (the "Mexican hat").
    It is separable as ``-(g''(x) g(y) + g(x) g''(y))``, which is how :func:`log_filter` applies it.

    Parameters
    ----------
    sigma : float
        Gaussian scale, pixels.

    Returns
    -------
    ndarray, shape (2r+1, 2r+1)
    """
    g, d2 = _log_1d(float(sigma))
    return -(np.outer(g, d2) + np.outer(d2, g)).astype(np.float64)


def log_filter(image: NDArray, *, sigma: float = 2.0) -> F32:
    """Band-pass an image with the Laplacian-of-Gaussian of paper eq. (1).

    The Gaussian removes high spatial frequencies (marine snow, noise), the Laplacian the low ones (uneven
    lighting, backscatter). Applied as two separable passes (exact for the sampled kernel of :func:`log_kernel`).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Input image, any numeric dtype.
    sigma : float
        Gaussian scale, pixels (keyword-only).

    Returns
    -------
    ndarray of float32, shape (H, W)
        Filter response (zero for a constant image), reflected borders.
    """
    if not (sigma > 0.0 and math.isfinite(sigma)):
        raise DataError(f"log_filter: sigma must be a positive number of pixels, got {sigma!r}", field="sigma")
    im = np.asarray(image)
    if im.ndim != 2 or im.dtype not in (np.uint8, np.float32) or min(im.shape) < 8:
        im = as_gray_float(im)  # uint8 and float32 grey go to the filters as they are (no full-size copy)
    g, nd2 = _log_1d_neg(float(sigma))
    out = cv2.sepFilter2D(im, cv2.CV_32F, nd2, g, borderType=cv2.BORDER_REFLECT_101)
    out += cv2.sepFilter2D(im, cv2.CV_32F, g, nd2, borderType=cv2.BORDER_REFLECT_101)
    return out


def harris_response(image: NDArray, *, k: float = 0.04, window_sigma: float = 1.5) -> F32:
    """Harris corner strength of every pixel.

    The gradient ``(I_x, I_y)`` comes from 3x3 Sobel derivatives (scaled by 1/8 to intensity units per pixel); the
    matrix ``G`` of paper eq. (2) sums ``[[I_x^2, I_x I_y], [I_x I_y, I_y^2]]`` over a Gaussian window ``w`` of scale
    ``window_sigma``, and the strength is ``det(G) - k trace(G)^2``.

    The paper's eq. (3) prints ``det(G) + k trace(G)^2``; with ``k > 0`` that rewards edges as much as corners, so the
    standard form of Harris & Stephens (1988), "A combined corner and edge detector", eq. for R = Det - k Tr^2, is
    used here (positive at corners, negative along edges, small in flat areas).

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Image (typically the LoG-filtered one).
    k : float
        Harris sensitivity, usually 0.04-0.06.
    window_sigma : float
        Scale of the Gaussian integration window, pixels.

    Returns
    -------
    ndarray of float32, shape (H, W)
    """
    im = np.asarray(image)
    if im.ndim != 2 or im.dtype not in (np.uint8, np.float32) or min(im.shape) < 8:
        im = as_gray_float(im)
    b = cv2.BORDER_REFLECT_101
    ix = cv2.Sobel(im, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=b)
    iy = cv2.Sobel(im, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=b)
    r = max(1, math.ceil(2.5 * window_sigma))
    ksize = (2 * r + 1, 2 * r + 1)
    # few full-size temporaries, each element-wise step one compiled pass (the filter is memory-bound); the
    # float32 operations and their order are numpy's: the same strength to the bit
    sxy = np.empty_like(ix)
    harris_products(ix, iy, sxy)
    sxx = cv2.GaussianBlur(ix, ksize, window_sigma, dst=ix, borderType=b)
    syy = cv2.GaussianBlur(iy, ksize, window_sigma, dst=iy, borderType=b)
    sxy = cv2.GaussianBlur(sxy, ksize, window_sigma, dst=sxy, borderType=b)
    resp = np.empty_like(sxx)
    harris_strength(sxx, syy, sxy, np.float32(k), resp)
    return resp


def _spread(strength: NDArray, xy: NDArray, shape: tuple[int, int], n: int, grid: tuple[int, int]) -> NDArray:
    """Indices of ``n`` corners: the strongest of each grid cell first (equal quota), then the strongest left."""
    m = strength.shape[0]
    if m <= n:
        return np.argsort(-strength, kind="stable")
    gx, gy = max(1, grid[0]), max(1, grid[1])
    cx = np.minimum((xy[:, 0] * gx / shape[1]).astype(np.int64), gx - 1)
    cy = np.minimum((xy[:, 1] * gy / shape[0]).astype(np.int64), gy - 1)
    cell = cy * gx + cx
    by_s = np.argsort(-strength, kind="stable")  # strongest first (ties by index)
    cs = cell[by_s]
    order = np.argsort(cs, kind="stable")  # by cell, strongest first within a cell
    sc = cs[order]
    first = np.searchsorted(sc, sc, side="left")
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m) - first  # rank within its cell, in the strongest-first order
    quota = max(1, n // (gx * gy))
    primary = by_s[rank < quota][:n]
    if primary.size < n:
        rest = by_s[rank >= quota][: n - primary.size]
        primary = np.concatenate([primary, rest])
    return primary[np.argsort(-strength[primary], kind="stable")]


def harris_corners(
    image: NDArray,
    *,
    max_corners: int = 500,
    k: float = 0.04,
    window_sigma: float = 1.5,
    nms_radius: int = 3,
    threshold_rel: float = 1e-5,
    grid: tuple[int, int] = (8, 6),
    border: int = 8,
    subpixel: bool = True,
    mask: NDArray | None = None,
    response: F32 | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Detect Harris corners (paper Section II-B).

    Local maxima are found as the pixels equal to the grey-scale dilation of the strength image (a
    ``(2 nms_radius + 1)`` square) and above ``threshold_rel`` times the strongest response. Of those, the
    ``max_corners`` strongest are kept with a spatial spread: every cell of a ``grid`` first gets an equal quota, the
    rest go to the strongest remaining corners. Sub-pixel refinement fits a parabola through the strength along x
    and along y at each maximum (offset clipped to half a pixel).

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Image to detect on (typically :func:`log_filter` output).
    max_corners : int
        N, the number of corners kept at most.
    k, window_sigma : float
        See :func:`harris_response`.
    nms_radius : int
        Radius of the dilation, pixels.
    threshold_rel : float
        Strength threshold relative to the image maximum.
    grid : (int, int)
        Number of cells (columns, rows) of the spreading grid.
    border : int
        Corners closer than this to the border are dropped, pixels.
    subpixel : bool
        Refine the positions to sub-pixel accuracy.
    mask : ndarray of bool, shape (H, W), optional
        True where corners may be detected (e.g. False over a burnt-in time stamp).
    response : ndarray, shape (H, W), optional
        Precomputed :func:`harris_response` of ``image``.

    Returns
    -------
    xy : ndarray, shape (M, 2)
        Corner positions (x = column, y = row), pixels, strongest first, M <= max_corners.
    strength : ndarray, shape (M,)
        Harris strength at each corner.
    """
    if max_corners < 1:
        raise DataError(f"harris_corners: max_corners must be >= 1, got {max_corners}", field="max_corners")
    if nms_radius < 1:
        raise DataError(f"harris_corners: nms_radius must be >= 1, got {nms_radius}", field="nms_radius")
    R = harris_response(image, k=k, window_sigma=window_sigma) if response is None else response
    h, w = R.shape
    rmax = float(R.max())
    empty = np.empty((0, 2)), np.empty(0)
    if not (rmax > 0.0 and math.isfinite(rmax)):
        return empty
    kernel = np.ones((2 * nms_radius + 1, 2 * nms_radius + 1), np.uint8)
    dil = cv2.dilate(R, kernel)
    b = max(int(border), 1)
    if 2 * b >= h or 2 * b >= w:
        return empty
    # local maxima above the threshold, inside the border (uint8 masks: cv2.findNonZero is the fast gather)
    inner = (slice(b, h - b), slice(b, w - b))
    peak = cv2.compare(R[inner], dil[inner], cv2.CMP_GE)
    peak &= np.greater(R[inner], np.float32(rmax * threshold_rel)).view(np.uint8)  # 0/1 from here on
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != R.shape:
            raise DataError(f"harris_corners: mask shape {m.shape}, expected {R.shape}", field="mask")
        peak &= m[inner].view(np.uint8)
    nz = cv2.findNonZero(peak)
    if nz is None:
        return empty
    nz = nz.reshape(-1, 2)
    xs = nz[:, 0].astype(np.intp) + b
    ys = nz[:, 1].astype(np.intp) + b
    s = R[ys, xs].astype(np.float64)
    xy = np.column_stack([xs, ys]).astype(np.float64)
    keep = _spread(s, xy, (h, w), int(max_corners), grid)
    xs, ys, s = xs[keep], ys[keep], s[keep]
    xy = np.column_stack([xs, ys]).astype(np.float64)
    if subpixel:
        c = R[ys, xs].astype(np.float64)
        left, right = R[ys, xs - 1].astype(np.float64), R[ys, xs + 1].astype(np.float64)
        up, down = R[ys - 1, xs].astype(np.float64), R[ys + 1, xs].astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = 0.5 * (left - right) / (left - 2.0 * c + right)
            dy = 0.5 * (up - down) / (up - 2.0 * c + down)
        dx = np.clip(np.nan_to_num(dx, nan=0.0, posinf=0.0, neginf=0.0), -0.5, 0.5)
        dy = np.clip(np.nan_to_num(dy, nan=0.0, posinf=0.0, neginf=0.0), -0.5, 0.5)
        xy = xy + np.column_stack([dx, dy])
    return xy, s
