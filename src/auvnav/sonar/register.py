"""Registration of consecutive scans by FFT cross-correlation (paper Section III-B, equation 6).

Index convention
----------------
Equation 6 in its second form is ``y[s] = sum_x I_k[x] I_{k+1}[x + s]``; we use exactly that, with ``a = I_k``
and ``b = I_{k+1}``, computed as ``y = IFFT(conj(FFT(a)) * FFT(b))`` (the correlation theorem: Gonzalez & Woods,
*Digital Image Processing*, 4th ed., eq. 4-95). The peak ``s`` is therefore the displacement of the image
content from scan ``k`` to scan ``k+1``: what lies at index ``x`` in ``a`` lies at ``x + s`` in ``b``. Axes
that are not periodic are zero-padded to at least ``n + max_shift`` (a linear, not circular, correlation);
the bearing axis of a polar scan on the full-circle grid is periodic. The paper's sum is not normalised; we
divide by ``sqrt(sum a^2 sum b^2)`` so that the peak ``rho`` lies in [0, 1] (1: identical content), which is
what the quality tests and the covariance below use. ``correlation="phase"`` whitens the cross-power spectrum
instead (phase correlation, Kuglin & Hines 1975) for comparison.

Sub-bin peak and covariance
---------------------------
The peak is refined by one Newton step on ``log y`` over its 3x3 neighbourhood (a Gaussian peak fit, exact for
a Gaussian-shaped peak), falling back to a per-axis parabola. The covariance is the Laplace approximation
(Bishop, *Pattern Recognition and Machine Learning*, 2006, sec. 4.4) of the sum-of-squared-differences
likelihood: with both images normalised, ``SSD(s) = 2 (1 - rho(s))`` in units of the image energy, the noise
variance follows from the residual at the peak, and
``cov = (1 - rho0) / rho0 * (A_c / N) * inv(-hess log rho)``, where ``N`` counts the cells with returns and
``A_c = 2 pi / sqrt(det(-hess log rho))`` is the correlation area of the peak, so ``N / A_c`` is the number of
independent samples. A floor (``sigma_floor_m``, ``sigma_floor_deg``) and ``cov_scale`` apply on top.

Footprints
----------
A plain correlation of two scans sums over the content both contain; the part of the scene that leaves the
footprint between the scans lowers the sum for the true shift more than for zero shift, which pulls the peak
towards zero (the simulated pool's displacements came out 4-5 % short). ``register_scans`` therefore correlates,
with a trajectory, only the returns each scan has inside the other's footprint at the prior motion; the
``footprint="masked"`` option instead divides each shift by the energies inside the footprints' overlap
(masked normalised correlation, Padfield, IEEE TIP 21(5), 2012), which rewards small overlaps of bright content
on real scans and is not the default.

Ambiguity
---------
A peak is rejected, with a reason, when its peak-to-sidelobe ratio ``(peak - mean) / std`` of the search window
outside a guard zone around the peak (Bolme et al., CVPR 2010) is below ``min_psr``, when a second local
maximum outside the guard zone reaches ``max_second_peak`` of the peak, when the peak correlation is below
``min_overlap``, or when the peak lies on the border of the search window. A rotation whose score profile is flat
(the best less than ``min_rotation_contrast`` above the median of the rotations searched) is not measured: the
translation is registered with the rotation held at the prior's and the match says so
(``ScanMatch.rotation_observed``), provided that translation peak passes the tests above and the stricter
``unobserved_min_psr``; its covariance then carries the rotation as a stated prior (``max_rotation_deg^2 / 3``,
a rotation uniform over the search) and the translation's measured sensitivity to it.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sfft
from scipy.ndimage import maximum_filter

from ..errors import DataError
from ..geometry import se2_compose, se2_inverse, wrap_angle
from ..types import SonarSpec, Trajectory
from .config import SonarConfig
from .scans import Scan, in_mask, planar_poses, rasterize, scan_footprint, scan_points, sensor_pose_b

__all__ = [
    "GridMatch",
    "ScanMatch",
    "ShiftEstimate",
    "correlate",
    "find_peak",
    "head_to_body",
    "register_grids",
    "register_polar",
    "register_scans",
    "register_translation",
]


@dataclass(frozen=True, eq=False)
class ShiftEstimate:
    """A correlation peak: the content displacement from ``a`` to ``b`` (falsy when rejected).

    Attributes
    ----------
    ok : bool
        False when the peak was rejected; ``reason`` says why.
    reason : str
        Empty when accepted.
    shift : ndarray, shape (2,)
        Sub-bin displacement ``s`` (axis 0, axis 1) in cells: ``a[x] ~ b[x + s]``.
    cov : ndarray, shape (2, 2)
        Covariance of ``shift``, cells^2 (before floors and scaling).
    peak : float
        Normalised correlation at the peak (``rho0``).
    psr : float
        Peak-to-sidelobe ratio.
    second_peak : float
        Highest local maximum outside the guard zone, as a fraction of the peak.
    info_scale : float
        ``(1 - rho0) / rho0 * A_c / N``: multiplies the inverse log-curvature into a covariance.
    """

    ok: bool
    reason: str
    shift: NDArray[np.float64]
    cov: NDArray[np.float64]
    peak: float
    psr: float
    second_peak: float
    info_scale: float = 1.0

    def __bool__(self) -> bool:
        return self.ok


def _fft_len(n: int, pad: int, circular: bool) -> int:
    if circular:
        return n
    # a length that both pocketfft and OpenCV transform fast (2^a 3^b 5^c; scipy's next_fast_len also allows 7
    # and 11, which OpenCV's DFT handles slowly)
    import cv2

    return int(cv2.getOptimalDFTSize(n + pad))


def _crop_union(
    a: NDArray[np.float32], b: NDArray[np.float32], circular: tuple[bool, bool]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Both images cropped to the bounding box of ``a != 0 or b != 0`` along the axes that are not periodic."""
    nz = (a != 0) | (b != 0)
    sl = []
    for ax in range(2):
        if circular[ax]:
            sl.append(slice(None))
            continue
        idx = np.flatnonzero(nz.any(axis=1 - ax))
        sl.append(slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(None))
    return a[tuple(sl)], b[tuple(sl)]


def _zero_margin(a: NDArray[np.float32], b: NDArray[np.float32], axis: int, m: int) -> bool:
    """True when both images are zero within ``m`` cells of both ends of ``axis``: a circular correlation then
    equals the linear one for shifts up to ``m`` and no padding is needed."""
    n = a.shape[axis]
    if 2 * m >= n:
        return False
    for img in (a, b):
        lo = img[:m] if axis == 0 else img[:, :m]
        hi = img[n - m :] if axis == 0 else img[:, n - m :]
        if np.any(lo) or np.any(hi):
            return False
    return True


class _Workspace(threading.local):
    """Per-thread scratch arrays reused across calls: one per name, replaced when a call needs another shape.

    The registration's large temporaries (padded images, spectra, warped grids: 0.2-1 MB each) would otherwise be
    fresh allocations on every call; the C library serves blocks that large from new pages (``mmap``, or a heap
    it has just trimmed), and the page faults of filling them cost about as much as the FFTs themselves
    (measured: 6.2 ms against 4.3 ms per ``register_grids`` with the allocator told to keep its pages). A buffer
    handed out here is valid until the next request of the same name in the same thread; it never escapes a
    public function. Memory: one flat array per name (a dozen names), as large as the largest request so far, of
    which each request gets a contiguous view of its shape: a few MB per thread, whatever the shapes of the pairs.
    """

    def __init__(self) -> None:
        self.bufs: dict[tuple[str, str], NDArray] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype: type = np.float32) -> NDArray:
        shape = tuple(int(v) for v in shape)
        size = math.prod(shape)
        key = (name, np.dtype(dtype).str)
        buf = self.bufs.get(key)
        if buf is None or buf.size < size:
            buf = self.bufs[key] = np.empty(size, dtype=dtype)
        return buf[:size].reshape(shape)


_WS = _Workspace()


def _padded(name: str, img: NDArray[np.float32], shape: tuple[int, int]) -> NDArray[np.float32]:
    """``img`` in the top-left corner of a zeroed scratch array of ``shape``."""
    p = _WS.get(name, shape)
    h, w = img.shape
    p[:h, :w] = img
    p[h:, :] = 0.0
    p[:h, w:] = 0.0
    return p


def _correlate_cv2(a: NDArray[np.float32], b: NDArray[np.float32], shape: tuple[int, int]) -> NDArray[np.float32]:
    """``IFFT(conj(FFT a) FFT b)`` with OpenCV's real DFT (packed CCS spectra), zero-padded to ``shape``.

    The result lives in a scratch array of :data:`_WS` (overwritten by the next call in this thread).
    """
    import cv2

    pa = _padded("pa", a, shape)
    pb = _padded("pb", b, shape)
    fa = cv2.dft(pa, dst=_WS.get("fa", shape))
    fb = cv2.dft(pb, dst=_WS.get("fb", shape))
    cross = cv2.mulSpectrums(fb, fa, 0, c=_WS.get("cross", shape), conjB=True)
    return cv2.idft(cross, dst=_WS.get("y", shape), flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)


def _segments(o: int, h: int, n: int) -> list[tuple[int, int, int, int]]:
    """``(dst0, dst1, src0, src1)`` slices that place ``h`` samples at offset ``o`` of a periodic axis of ``n``."""
    o %= n
    first = min(h, n - o)
    segs = [(o, o + first, 0, first)]
    if first < h:
        segs.append((0, h - first, first, h))
    return segs


def _spectrum(name: str, img: NDArray[np.float32], shape: tuple[int, int], offset: tuple[int, int] = (0, 0)):
    """OpenCV real DFT (CCS) of ``img`` placed at ``offset`` (periodically) in zeros of ``shape``; also returns
    ``sum img^2``. Both the placed image and the spectrum are scratch arrays of :data:`_WS` under ``name``."""
    import cv2

    p = _WS.get(name, shape)
    p.fill(0.0)
    h, w = img.shape
    for r0, r1, s0, s1 in _segments(offset[0], h, shape[0]):
        for q0, q1, t0, t1 in _segments(offset[1], w, shape[1]):
            p[r0:r1, q0:q1] = img[s0:s1, t0:t1]
    flat = p.ravel()
    return cv2.dft(p, dst=_WS.get(name + "_f", shape)), float(np.dot(flat, flat))


def _xcorr_window(
    fa: NDArray[np.float32],
    b: NDArray[np.float32],
    shape: tuple[int, int],
    max_shift: tuple[int, int],
    center: tuple[int, int],
) -> tuple[NDArray[np.float64], float]:
    """Unnormalised window of ``y[s] = sum_x a[x] b[x + s]`` from ``a``'s CCS spectrum ``fa`` (of ``shape``).

    ``b`` is placed at offset ``o = max_shift - center`` (periodically), which moves the shift window
    ``center +- max_shift`` to the first rows and columns of the circular correlation (``y_o[s'] = y[s' - o]``),
    so that the inverse DFT computes only those rows. The caller chooses ``shape`` so that the circular
    correlation equals the linear one over the window (``n + max_shift + |center|`` on axes that are not
    periodic). Returns the window, shape ``(2 m0 + 1, 2 m1 + 1)``, and ``sum b^2``.
    """
    import cv2

    m0, m1 = max_shift
    fb, bb = _spectrum("xb", b, shape, (m0 - center[0], m1 - center[1]))
    cross = cv2.mulSpectrums(fb, fa, 0, c=_WS.get("cross", shape), conjB=True)
    y = cv2.idft(cross, dst=_WS.get("y", shape), flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE, nonzeroRows=2 * m0 + 1)
    return y[: 2 * m0 + 1, : 2 * m1 + 1].astype(np.float64), bb


def correlate(
    a: NDArray[np.floating],
    b: NDArray[np.floating],
    *,
    max_shift: tuple[int, int],
    center: tuple[int, int] = (0, 0),
    circular: tuple[bool, bool] = (False, False),
    method: str = "plain",
    fa: NDArray[np.complex128] | None = None,
    engine: str = "opencv",
    normalize: bool = True,
    mask_a: NDArray[np.floating] | None = None,
    mask_b: NDArray[np.floating] | None = None,
    mask_factor: int = 1,
    min_overlap_energy: float = 0.2,
) -> NDArray[np.float64]:
    """Normalised cross-correlation ``y[s] = sum_x a[x] b[x + s]`` over a window of shifts (paper eq. 6).

    Parameters
    ----------
    a, b : ndarray, shape (H, W)
        Images of the same shape (scan ``k`` and scan ``k+1``).
    max_shift : (int, int)
        Half-size of the shift window per axis, cells.
    center : (int, int)
        Centre of the shift window, cells (a predicted displacement).
    circular : (bool, bool)
        Periodic axes (no padding).
    method : {"plain", "phase"}
        Plain correlation (normalised by the image energies) or phase correlation.
    fa : ndarray, optional
        Precomputed ``rfft2`` of ``a`` (float32 input, complex64) with the same padding (speeds up a rotation
        search).
    engine : {"opencv", "scipy"}
        FFT implementation for the plain form without ``fa`` (OpenCV's real DFT, slightly faster, or pocketfft;
        the same result to float32 rounding). The phase form and a given ``fa`` always use pocketfft.
    normalize : bool
        Divide the plain form by ``sqrt(sum a^2 sum b^2)`` (False: the raw sum of eq. 6).

    mask_a, mask_b : ndarray, shape (H, W), optional
        Footprints (1 where the scan observed, 0 outside) of ``a`` and ``b``. When both are given the plain form
        is normalised per shift by the energies inside the overlap of the footprints (masked correlation, module
        docstring): ``y[s] / sqrt(sum_x a[x]^2 M_b[x + s] * sum_x M_a[x] b[x + s]^2)``.
    mask_factor : int
        The two overlap energies are computed on grids coarsened by this factor (block sums) and interpolated
        bilinearly onto the shift window: they vary on the scale of the footprints, not of the content.
    min_overlap_energy : float
        Each overlap energy is held at no less than this fraction of the image's whole energy, so that shifts
        with almost no overlap cannot produce a high normalised score.

    Returns
    -------
    ndarray, shape (2 * max_shift[0] + 1, 2 * max_shift[1] + 1)
        ``y`` at shifts ``center + (i - max_shift[0], j - max_shift[1])``.
    """
    # single precision FFTs: twice as fast, and the peak fit needs far less than float32's 7 digits
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    if a.shape != b.shape or a.ndim != 2:
        raise DataError(f"correlate: image shapes {a.shape} and {b.shape} differ (expected two equal (H, W))")
    m0, m1 = (int(v) for v in max_shift)
    c0, c1 = (int(v) for v in center)
    if fa is None and mask_a is None:
        # the sum runs over the content only: crop both images to the bounding box of their union (exact; a
        # forward sector fills little more than half of its head-centred grid)
        a, b = _crop_union(a, b, circular)
    pads = (m0 + abs(c0), m1 + abs(c1))
    circ = [bool(circular[k]) or (fa is None and _zero_margin(a, b, k, pads[k])) for k in range(2)]
    shape = (_fft_len(a.shape[0], pads[0], circ[0]), _fft_len(a.shape[1], pads[1], circ[1]))
    if method == "plain" and fa is None and engine == "opencv":
        y = _correlate_cv2(a, b, shape)
    else:
        if fa is None:
            fa = sfft.rfft2(a, s=shape, workers=1)
        fb = sfft.rfft2(b, s=shape, workers=1)
        cross = np.conj(fa) * fb
        if method == "phase":
            mag = np.abs(cross)
            cross /= np.maximum(mag, np.float32(1e-12) * (mag.max() + np.float32(1e-30)))
        y = sfft.irfft2(cross, s=shape, workers=1)
    i = np.arange(c0 - m0, c0 + m0 + 1) % shape[0]
    j = np.arange(c1 - m1, c1 + m1 + 1) % shape[1]
    win = y[np.ix_(i, j)].astype(np.float64)
    if method != "phase" and mask_a is not None and mask_b is not None:
        ea, eb = _overlap_energies(a, b, mask_a, mask_b, (m0, m1), (c0, c1), int(mask_factor), circular)
        aa, bb = float(np.dot(a.ravel(), a.ravel())), float(np.dot(b.ravel(), b.ravel()))
        den = np.sqrt(np.maximum(ea, min_overlap_energy * aa) * np.maximum(eb, min_overlap_energy * bb))
        return win / np.maximum(den, 1e-300)
    if method != "phase" and normalize:
        fa_, fb_ = a.ravel(), b.ravel()
        norm = math.sqrt(float(np.dot(fa_, fa_)) * float(np.dot(fb_, fb_)))
        win /= norm if norm > 0 else 1.0
    return win


def _block_sum(img: NDArray[np.floating], f: int) -> NDArray[np.float32]:
    """Sum over ``f x f`` blocks (the image zero-padded to a multiple of ``f``)."""
    if f <= 1:
        return np.asarray(img, dtype=np.float32)
    h, w = img.shape
    H, W = -(-h // f) * f, -(-w // f) * f
    p = np.zeros((H, W), dtype=np.float32)
    p[:h, :w] = img
    return p.reshape(H // f, f, W // f, f).sum(axis=(1, 3))


def _overlap_energies(
    a: NDArray[np.float32],
    b: NDArray[np.float32],
    mask_a: NDArray[np.floating],
    mask_b: NDArray[np.floating],
    max_shift: tuple[int, int],
    center: tuple[int, int],
    f: int,
    circular: tuple[bool, bool],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``sum_x a[x]^2 M_b[x + s]`` and ``sum_x M_a[x] b[x + s]^2`` over the shift window (coarsened by ``f``)."""
    from scipy.ndimage import map_coordinates

    f = max(1, f)
    a2, b2 = _block_sum(a * a, f), _block_sum(b * b, f)

    def coarse_mask(m: NDArray[np.floating]) -> NDArray[np.float32]:
        # a mask given on the coarse grid already (side ceil(n / f)) is used as it is
        if f > 1 and m.shape == a.shape:
            return _block_sum(np.asarray(m, dtype=np.float32), f) / np.float32(f * f)
        if m.shape != a2.shape:
            raise DataError(f"correlate: mask shape {m.shape}, expected {a.shape} or the coarse {a2.shape}")
        return np.asarray(m, dtype=np.float32)

    ma, mb = coarse_mask(mask_a), coarse_mask(mask_b)
    m0, m1 = max_shift
    c0, c1 = center
    cc = (int(round(c0 / f)), int(round(c1 / f)))
    mc = (int(np.ceil(m0 / f)) + 2, int(np.ceil(m1 / f)) + 2)
    kw = {"max_shift": mc, "center": cc, "circular": circular, "engine": "scipy", "normalize": False}
    ea = correlate(a2, mb, **kw)
    eb = correlate(ma, b2, **kw)
    # fine shift s -> coarse index (s / f) - (cc - mc)
    s0 = (c0 + np.arange(-m0, m0 + 1)) / f - (cc[0] - mc[0])
    s1 = (c1 + np.arange(-m1, m1 + 1)) / f - (cc[1] - mc[1])
    g0, g1 = np.meshgrid(s0, s1, indexing="ij")
    coords = np.stack([g0.ravel(), g1.ravel()])
    ea_w = map_coordinates(ea, coords, order=1, mode="nearest").reshape(g0.shape)
    eb_w = map_coordinates(eb, coords, order=1, mode="nearest").reshape(g0.shape)
    return np.maximum(ea_w, 0.0), np.maximum(eb_w, 0.0)


def find_peak(
    y: NDArray[np.float64],
    *,
    max_shift: tuple[int, int],
    center: tuple[int, int] = (0, 0),
    min_psr: float = 0.0,
    max_second_peak: float = 1.0,
    min_peak: float = 0.0,
    n_support: int | None = None,
) -> ShiftEstimate:
    """Locate, refine and judge the peak of a correlation window from :func:`correlate`.

    Parameters
    ----------
    y : ndarray, shape (2 m0 + 1, 2 m1 + 1)
        Correlation window.
    max_shift, center : (int, int)
        As given to :func:`correlate`.
    min_psr, max_second_peak, min_peak : float
        Rejection thresholds (module docstring).
    n_support : int, optional
        Cells carrying returns (``N`` of the covariance); the window size when omitted.

    Returns
    -------
    ShiftEstimate
        Falsy with a reason when rejected; ``shift`` and ``cov`` are filled either way when a peak exists.
    """
    m0, m1 = max_shift
    nan2 = np.full(2, np.nan)
    if not np.all(np.isfinite(y)) or y.size == 0:
        return ShiftEstimate(False, "correlation is not finite", nan2, np.full((2, 2), np.nan), 0.0, 0.0, 1.0)
    k = int(np.argmax(y))
    pi, pj = divmod(k, y.shape[1])
    p0 = float(y[pi, pj])
    if p0 <= 0:
        return ShiftEstimate(False, "no positive correlation (empty scans?)", nan2, np.full((2, 2), np.nan), p0, 0, 1)
    # Newton step on log y over the 3x3 neighbourhood (periodic padding would be wrong: clamp at the border).
    # Everything below is 2 x 2 algebra in closed form (numpy's linalg costs more in call overhead than in work).
    ny, nx = y.shape
    on_border = pi in (0, ny - 1) or pj in (0, nx - 1)
    ii = (max(pi - 1, 0), pi, min(pi + 1, ny - 1))
    jj = (max(pj - 1, 0), pj, min(pj + 1, nx - 1))
    nb = [[float(y[i0, j0]) for j0 in jj] for i0 in ii]
    use_log = all(v > 0 for row in nb for v in row)
    f = [[math.log(v) for v in row] for row in nb] if use_log else [[v / p0 for v in row] for row in nb]
    g0, g1 = (f[2][1] - f[0][1]) / 2.0, (f[1][2] - f[1][0]) / 2.0
    h00 = f[2][1] + f[0][1] - 2 * f[1][1]
    h11 = f[1][2] + f[1][0] - 2 * f[1][1]
    h01 = (f[2][2] - f[2][0] - f[0][2] + f[0][0]) / 4.0

    def min_eig(a00: float, a01: float, a11: float) -> float:
        return 0.5 * (a00 + a11) - math.hypot(0.5 * (a00 - a11), a01)

    # n = -h, the negative Hessian of log y (positive definite at a proper maximum)
    n00, n01, n11 = -h00, -h01, -h11
    ok_h = min_eig(n00, n01, n11) > 1e-12
    if ok_h:
        det_h = h00 * h11 - h01 * h01
        d0 = (-g0 * h11 + g1 * h01) / det_h
        d1 = (-g1 * h00 + g0 * h01) / det_h
        if abs(d0) > 1.0 or abs(d1) > 1.0:
            ok_h = False
    if not ok_h:
        d0 = float(np.clip(-g0 / h00, -0.5, 0.5)) if h00 < -1e-12 else 0.0
        d1 = float(np.clip(-g1 / h11, -0.5, 0.5)) if h11 < -1e-12 else 0.0
        n00, n01, n11 = max(-h00, 1e-3), 0.0, max(-h11, 1e-3)
    shift = np.array([center[0] + pi - m0 + d0, center[1] + pj - m1 + d1], dtype=np.float64)
    # guard zone from the peak width: 2 sigma of the fitted Gaussian, at least 2 cells
    sig_max = 1.0 / math.sqrt(max(min_eig(n00, n01, n11), 1e-6))
    guard = int(np.clip(math.ceil(2.0 * sig_max), 2, max(2, min(m0, m1))))
    r0, r1 = max(0, pi - guard), min(ny, pi + guard + 1)
    q0, q1 = max(0, pj - guard), min(nx, pj + guard + 1)
    n_side = y.size - (r1 - r0) * (q1 - q0)
    if n_side >= 4:
        # mean and spread of the window outside the guard zone: whole-window sums less the guard block's
        blk = y[r0:r1, q0:q1]
        s1 = float(y.sum()) - float(blk.sum())
        s2 = float(np.vdot(y, y)) - float(np.vdot(blk, blk))
        mean = s1 / n_side
        std = math.sqrt(max(s2 / n_side - mean * mean, 0.0))
        psr = float((p0 - mean) / (std + 1e-12 * abs(p0) + 1e-300))
        locmax = y == maximum_filter(y, size=3, mode="nearest")
        locmax[r0:r1, q0:q1] = False
        second = float(y[locmax].max() / p0) if locmax.any() else 0.0
    else:
        psr, second = float("inf"), 0.0
    n_sup = float(n_support if n_support else y.size)
    det_n = n00 * n11 - n01 * n01
    area = 2.0 * math.pi / math.sqrt(max(det_n, 1e-12))
    rho = min(max(p0, 1e-6), 1.0)
    scale = max(1.0 - rho, 0.02) / rho * max(area, 1.0) / max(n_sup, 1.0)
    # inverse of n (or of rho n when the values were not logged)
    k_inv = scale / (det_n if use_log else det_n * rho)
    cov = k_inv * np.array([[n11, -n01], [-n01, n00]])
    reason = ""
    if on_border:
        reason = f"peak at the border of the search window (shift {shift.round(2).tolist()} cells)"
    elif p0 < min_peak:
        reason = f"peak correlation {p0:.3f} below {min_peak:g} (too little overlap)"
    elif psr < min_psr:
        reason = f"ambiguous peak: peak-to-sidelobe ratio {psr:.2f} below {min_psr:g}"
    elif second >= max_second_peak:
        reason = f"ambiguous peak: second peak at {second:.2f} of the first (limit {max_second_peak:g})"
    return ShiftEstimate(not reason, reason, shift, cov, p0, psr, second, scale)


def register_translation(
    a: NDArray[np.floating],
    b: NDArray[np.floating],
    *,
    max_shift: int | tuple[int, int] | None = None,
    center: tuple[int, int] = (0, 0),
    method: str = "plain",
    min_psr: float = 0.0,
    max_second_peak: float = 1.0,
) -> ShiftEstimate:
    """Translation between two images by FFT cross-correlation with sub-cell refinement.

    Parameters
    ----------
    a, b : ndarray, shape (H, W)
        Reference and moved image.
    max_shift : int or (int, int), optional
        Half-size of the search window, cells (default: a quarter of each side).
    center : (int, int)
        Centre of the search window, cells.
    method : {"plain", "phase"}
    min_psr, max_second_peak : float
        Rejection thresholds.

    Returns
    -------
    ShiftEstimate
        ``shift`` = displacement of the content from ``a`` to ``b`` (``a[x] ~ b[x + shift]``), cells.
        Note: ``skimage.registration.phase_cross_correlation(a, b)`` returns ``-shift`` (the shift that
        registers ``b`` onto ``a``) and ``cv2.phaseCorrelate(a, b)`` returns ``+shift`` as (x = axis 1, y = axis 0).
    """
    a = np.asarray(a, dtype=np.float32)
    if max_shift is None:
        max_shift = (max(1, a.shape[0] // 4), max(1, a.shape[1] // 4))
    elif isinstance(max_shift, int | np.integer):
        max_shift = (int(max_shift), int(max_shift))
    y = correlate(a, b, max_shift=max_shift, center=center, method=method)
    n_sup = int(np.count_nonzero(a)) or None
    return find_peak(
        y, max_shift=max_shift, center=center, min_psr=min_psr, max_second_peak=max_second_peak, n_support=n_sup
    )


@dataclass(frozen=True, eq=False)
class ScanMatch:
    """Registration of scan ``j`` against scan ``i`` (falsy when rejected; ``reason`` says why).

    Attributes
    ----------
    ok : bool
    reason : str
    i, j : int
        Scan indices (``j`` registered onto ``i``).
    t0, t1 : float
        Reference (mid-) times of the two scans, s.
    delta_s : ndarray, shape (3,)
        Motion of the head from ``t0`` to ``t1`` in the head frame at ``t0``: ``(dx, dy, dyaw)``, m and rad.
    cov_s : ndarray, shape (3, 3)
        Covariance of ``delta_s``, m^2 and rad^2.
    peak, psr, second_peak : float
        Quality of the final correlation peak.
    method : str
        ``"cartesian"`` or ``"polar"``.
    polar_shift : ndarray, shape (2,), optional
        For the polar method: the (bearing rad, range m) displacement of the content.
    rotation_observed : bool
        False when the scene did not fix the rotation (it scored alike at every rotation searched) and only the
        translation was measured: ``delta_s[2]`` is then the prior's rotation (the trajectory's, zero without
        one), ``cov_s[2, 2]`` the variance of ``unobserved_rotation_sigma_deg`` (not a measured one), and the
        translation's covariance includes its measured sensitivity to that rotation. A consumer that wants only
        the observed degrees of freedom uses ``delta_s[:2]`` and ``cov_s[:2, :2]``.
    """

    ok: bool
    reason: str
    i: int
    j: int
    t0: float
    t1: float
    delta_s: NDArray[np.float64]
    cov_s: NDArray[np.float64]
    peak: float
    psr: float
    second_peak: float
    method: str
    polar_shift: NDArray[np.float64] | None = field(default=None, repr=False)
    rotation_observed: bool = True

    def __bool__(self) -> bool:
        return self.ok


def _fail(a: Scan, b: Scan, reason: str, method: str) -> ScanMatch:
    return ScanMatch(
        False, reason, a.index, b.index, a.t_mid, b.t_mid, np.full(3, np.nan), np.full((3, 3), np.nan), 0, 0, 1, method
    )


def _floor_cov(cov: NDArray[np.float64], cfg: SonarConfig) -> NDArray[np.float64]:
    c = 0.5 * (cov + cov.T) * cfg.cov_scale
    c[0, 0] += cfg.sigma_floor_m**2
    c[1, 1] += cfg.sigma_floor_m**2
    c[2, 2] += math.radians(cfg.sigma_floor_deg) ** 2
    return c


def head_to_body(
    delta_s: NDArray[np.float64], cov_s: NDArray[np.float64], spec: SonarSpec | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Convert a head-frame motion ``T_s0s1`` and its covariance into the body motion ``T_b0b1``.

    ``T_b0b1 = T_bs T_s0s1 T_bs^-1`` with the planar mount ``T_bs`` of :func:`~auvnav.sonar.scans.sensor_pose_b`;
    the covariance is propagated with the (numerical, central-difference) Jacobian of that map.

    Parameters
    ----------
    delta_s : ndarray, shape (3,)
        Head motion ``(dx, dy, dyaw)`` in the head frame at the first time, m and rad.
    cov_s : ndarray, shape (3, 3)
        Its covariance, m^2 and rad^2.
    spec : SonarSpec or None
        Head mounting (identity when None).

    Returns
    -------
    delta_b : ndarray, shape (3,)
        Body motion in the body (level heading) frame at the first time.
    cov_b : ndarray, shape (3, 3)
        Its covariance.
    """
    T_bs = sensor_pose_b(spec)

    def f(d: NDArray[np.float64]) -> NDArray[np.float64]:
        return se2_compose(se2_compose(T_bs, d), se2_inverse(T_bs))

    d0 = np.asarray(delta_s, dtype=np.float64)
    out = f(d0)
    J = np.zeros((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        diff = f(d0 + e) - f(d0 - e)
        diff[2] = wrap_angle(diff[2])
        J[:, k] = diff / 2e-6
    return out, J @ cov_s @ J.T


def _grid(a: Scan, cfg: SonarConfig) -> tuple[int, float, float]:
    rmax = min(a.max_range, cfg.register_range_m) if cfg.register_range_m else a.max_range
    cell = cfg.cell_size_m or max(a.bin_size, 2.0 * rmax / cfg.max_grid)
    n = int(np.ceil(2.0 * rmax / cell)) + 1
    n += n % 2
    return n, cell, rmax


def _prior_s(a: Scan, b: Scan, spec: SonarSpec | None, trajectory: Trajectory) -> NDArray[np.float64]:
    poses = planar_poses(trajectory, np.array([a.t_mid, b.t_mid]))
    d_b = se2_compose(se2_inverse(poses[0]), poses[1])
    T_bs = sensor_pose_b(spec)
    return se2_compose(se2_compose(se2_inverse(T_bs), d_b), T_bs)


def register_scans(
    a: Scan,
    b: Scan,
    config: SonarConfig | None = None,
    *,
    spec: SonarSpec | None = None,
    trajectory: Trajectory | None = None,
    height: float | None = None,
    crop_search: bool = False,
    couple_rotation: bool = False,
) -> ScanMatch:
    """Register scan ``b`` onto scan ``a``: the head motion between their mid-times (paper eq. 6 and beyond).

    ``method="cartesian"`` (default): both scans are rasterised into Cartesian grids in their head frames at
    their mid-times (each ping with its own pose, from the per-scan pose polynomial :func:`fitted_poses`, when a
    trajectory is given and ``motion_compensation`` is on).

    * With a trajectory (``rotation_method="polar"``, ``use_prior``): each scan keeps only the returns that the
      other scan also observed at the trajectory's motion (``footprint="common"``; the part of the scene that
      leaves the footprint would otherwise pull the peak towards zero shift and shorten every displacement by a
      few per cent), the rotation comes from one polar correlation about ``a``'s head with ``b`` moved by the
      prior (:func:`_polar_rotation`), and the translation from one correlation at that rotation.
    * Without one (or ``rotation_method="search"``): a coarse-to-fine search over rotations of ``b`` about the
      head (each scored by the peak of a translation correlation), refined by a parabola through the three best
      scores, then the translation at that rotation; a rotation profile flatter than ``min_rotation_contrast``
      is rejected as ambiguous.

    ``method="polar"`` is the paper's range/bearing form: see :func:`register_polar`.

    Parameters
    ----------
    a, b : Scan
        Consecutive scans with the same geometry.
    config : SonarConfig, optional
    spec : SonarSpec, optional
        Head mounting, needed with a trajectory.
    trajectory : Trajectory, optional
        Vehicle poses: motion compensation and, with ``use_prior``, the centre of the search.
    height : float, optional
        Height of the head above the floor for the slant-range projection, m (default: ``slant_height_m``
        of the configuration; none when unset).
    crop_search : bool
        With ``rotation_method="search"`` and a trajectory, also crop both scans to their common footprint at
        the trajectory's motion (``footprint="common"``), as the polar path does (loop closure:
        :mod:`auvnav.sonar.loops`, which re-centres the trajectory on the estimate and registers again).
    couple_rotation : bool
        Give the covariance the coupling of the translation to the rotation's error: ``J = d t / d theta`` by
        central differences of the translation peak (two more correlations), ``cov_tt += J J^T var_theta``,
        ``cov_t,theta = J var_theta`` (first-order propagation of ``t(theta)``; as for a translation-only match).
        Off by default (the consecutive-pair covariances were calibrated without it); loop closure turns it on.

    Returns
    -------
    ScanMatch
        Falsy with a reason when the scans cannot be registered reliably.
    """
    cfg = config or SonarConfig()
    if cfg.method == "polar":
        return register_polar(a, b, cfg, spec=spec, trajectory=trajectory)
    if not a.same_geometry(b):
        return _fail(a, b, "scans have different geometry (settings changed)", "cartesian")
    traj = trajectory if (trajectory is not None and cfg.motion_compensation) else None
    prior = _prior_s(a, b, spec, trajectory) if (trajectory is not None and cfg.use_prior) else np.zeros(3)
    n, cell, rmax = _grid(a, cfg)
    m = max(2, int(np.ceil(cfg.max_shift_m / cell)))
    rot_step = math.radians(cfg.rotation_step_deg) if cfg.rotation_step_deg else 0.5 * a.bearing_step
    max_rot = math.radians(cfg.max_rotation_deg)
    h = height if height is not None else cfg.slant_height_m
    kw = {
        "spec": spec,
        "trajectory": traj,
        "max_range": rmax,
        "height": h,
        "taper": cfg.taper,
        "pose_fit_degree": cfg.pose_fit_degree,
    }
    # place the returns once (motion compensation included); each rotation only rotates and rasterises them
    pts_a = scan_points(a, cell=cell, **kw)
    pts_b = scan_points(b, cell=cell, **kw)
    blur, blur2 = cfg.blur_cells, max(cfg.blur_cells * 0.5, 0.0)
    img_a = rasterize(*pts_a, n=n, cell=cell, blur_cells=blur)
    if not np.any(img_a):
        return _fail(a, b, f"scan {a.index} has no returns after filtering", "cartesian")

    masked = cfg.footprint == "masked" and cfg.correlation == "plain"
    fp_cache: dict[float, tuple] = {}

    kf = {k: v for k, v in kw.items() if k != "taper"}

    def footprints(nn, cc, theta, f):
        """Footprints of a and of b (rotated by theta) on the grid coarsened by f."""
        if cc not in fp_cache:
            fp_cache[cc] = scan_footprint(a, n=nn // f, cell=cc * f, **kf).astype(np.float32)
        mb = scan_footprint(b, n=nn // f, cell=cc * f, rotation=theta, **kf).astype(np.float32)
        return fp_cache[cc], mb

    def masks(nn, cc, theta):
        """Keyword arguments of :func:`correlate` for the masked correlation (none unless configured)."""
        if not masked:
            return {}
        f = 4 if nn % 4 == 0 else (2 if nn % 2 == 0 else 1)
        ma, mb = footprints(nn, cc, theta, f)
        return {"mask_a": ma, "mask_b": mb, "mask_factor": f}

    def score_at(img_ref, fa, theta, nn, cc, mm, center):
        img_b = rasterize(*pts_b, n=nn, cell=cc, rotation=theta, blur_cells=blur)
        y = correlate(
            img_ref, img_b, max_shift=(mm, mm), center=center, method=cfg.correlation, fa=fa, **masks(nn, cc, theta)
        )
        return float(y.max()), img_b, y

    def center_for(cc):
        # content shift expected for the prior translation: J(x) = I_a(x + t), so s = -t
        return (int(round(-prior[0] / cc)), int(round(-prior[1] / cc)))

    use_polar = cfg.rotation_method == "polar" and trajectory is not None and cfg.use_prior
    unobserved = ""  # the reason why the rotation is held at the prior's (empty: it is measured)
    crop = cfg.footprint == "common" and trajectory is not None and cfg.use_prior and (use_polar or crop_search)
    if crop:
        # keep of each scan only the returns the other scan also observed at the prior motion: the part of
        # the scene that leaves the footprint then cannot pull the peak towards zero shift
        # each keeps what lies in BOTH footprints (so the two crops cover the same part of the scene); the
        # filled wedges are eroded by one pixel, since the polygon fill also sets every pixel its outline
        # touches (a dilation that lets back a strip of what left the other footprint)
        nf, cf = n, cell
        ma = _erode(scan_footprint(a, n=nf, cell=cf, **kf))
        mb = _erode(scan_footprint(b, n=nf, cell=cf, **kf))
        cp, sp = math.cos(prior[2]), math.sin(prior[2])
        xa, ya, wa = pts_a
        xb, yb, wb = pts_b
        xa_b = cp * (xa - prior[0]) + sp * (ya - prior[1])  # a's returns in b's frame at the prior motion
        ya_b = -sp * (xa - prior[0]) + cp * (ya - prior[1])
        xb_a = cp * xb - sp * yb + prior[0]  # b's returns in a's frame
        yb_a = sp * xb + cp * yb + prior[1]
        keep_a = in_mask(ma, xa, ya, cf) & in_mask(mb, xa_b, ya_b, cf)
        keep_b = in_mask(mb, xb, yb, cf) & in_mask(ma, xb_a, yb_a, cf)
        if not keep_a.any() or not keep_b.any():
            return _fail(a, b, "the two scans' footprints do not overlap at the prior motion", "cartesian")
        pts_a = (xa[keep_a], ya[keep_a], wa[keep_a])
        pts_b = (xb[keep_b], yb[keep_b], wb[keep_b])
        img_a = rasterize(*pts_a, n=n, cell=cell, blur_cells=blur)
    if use_polar:
        # the prior translation decouples the bearing shift from the translation: one polar correlation
        rot = _polar_rotation(pts_a, pts_b, a, cfg, prior, rmax, cell)
        if isinstance(rot, _Unobserved) and cfg.ambiguous_rotation == "translation":
            unobserved = rot.reason
            rot = (float(prior[2]), _unobserved_var(cfg))
        if isinstance(rot, str | _Unobserved):
            return _fail(a, b, str(rot), "cartesian")
        theta, var_theta0 = rot
        curv_theta = None
        c1 = center_for(cell)
        fa1 = None
    else:
        # coarse stage: half resolution, bearing-step spacing over the whole rotation range
        n2, cell2 = n // 2 + (n // 2) % 2, cell * 2.0
        m2 = max(2, int(np.ceil(cfg.max_shift_m / cell2)))
        img_a2 = rasterize(*pts_a, n=n2, cell=cell2, blur_cells=blur2)
        c2 = center_for(cell2)
        shape2 = (_fft_len(n2, m2 + abs(c2[0]), False), _fft_len(n2, m2 + abs(c2[1]), False))
        fa2 = sfft.rfft2(img_a2.astype(np.float32), s=shape2, workers=1)
        coarse_step = max(a.bearing_step, rot_step)
        thetas = prior[2] + np.arange(-max_rot, max_rot + 1e-12, coarse_step) if max_rot > 0 else np.array([prior[2]])
        scores = []
        for th in thetas:
            img_b2 = rasterize(*pts_b, n=n2, cell=cell2, rotation=th, blur_cells=blur2)
            y = correlate(
                img_a2, img_b2, max_shift=(m2, m2), center=c2, method=cfg.correlation, fa=fa2, **masks(n2, cell2, th)
            )
            scores.append(float(y.max()))
        th0 = float(thetas[int(np.argmax(scores))])
        contrast = _rotation_contrast(np.asarray(scores))
        if contrast < cfg.min_rotation_contrast:
            if cfg.ambiguous_rotation != "translation":
                return _fail(a, b, _ambiguous_rotation(contrast, cfg), "cartesian")
            unobserved = _ambiguous_rotation(contrast, cfg)
        # fine stage: full resolution around the coarse best
        c1 = center_for(cell)
        shape1 = (_fft_len(n, m + abs(c1[0]), False), _fft_len(n, m + abs(c1[1]), False))
        fa1 = sfft.rfft2(img_a.astype(np.float32), s=shape1, workers=1)
        half = int(np.ceil(coarse_step / rot_step)) if (max_rot > 0 and not unobserved) else 0
        if unobserved:  # the rotation is held at the prior's; only the translation is measured below
            th0 = float(prior[2])
        fine = th0 + rot_step * np.arange(-half, half + 1)
        fine_scores = np.array([score_at(img_a, fa1, th, n, cell, m, c1)[0] for th in fine])
        kbest = int(np.argmax(fine_scores))
        theta = float(fine[kbest])
        curv_theta = None
        if 0 < kbest < fine.size - 1 and np.all(fine_scores[kbest - 1 : kbest + 2] > 0):
            lf = np.log(fine_scores[kbest - 1 : kbest + 2])
            den = lf[0] - 2 * lf[1] + lf[2]
            if den < -1e-12:
                theta += rot_step * float(np.clip(0.5 * (lf[0] - lf[2]) / den, -0.5, 0.5))
                curv_theta = -den / rot_step**2
        elif (
            max_rot > 0
            and not unobserved
            and (kbest == 0 or kbest == fine.size - 1)
            and abs(theta - prior[2]) >= max_rot - 1e-9
        ):
            return _fail(a, b, f"rotation at the search limit ({math.degrees(theta - prior[2]):.2f} deg)", "cartesian")
    _, img_b, y = score_at(img_a, fa1, theta, n, cell, m, c1)
    n_sup = int(np.count_nonzero(img_a > 1e-6 * img_a.max()))
    est = find_peak(
        y,
        max_shift=(m, m),
        center=c1,
        min_psr=cfg.min_psr,
        max_second_peak=cfg.max_second_peak,
        min_peak=cfg.min_overlap if cfg.correlation == "plain" else 0.0,
        n_support=n_sup,
    )
    if not np.all(np.isfinite(est.shift)):
        return _fail(a, b, est.reason or "no correlation peak", "cartesian")
    t = -est.shift * cell

    def rotation_sensitivity() -> NDArray[np.float64] | None:
        """``d t / d theta`` at ``theta`` by central differences of the translation peak (m/rad)."""
        sens = []
        for dth in (rot_step, -rot_step):
            e2 = find_peak(score_at(img_a, fa1, theta + dth, n, cell, m, c1)[2], max_shift=(m, m), center=c1)
            sens.append(-e2.shift * cell)
        if not np.all(np.isfinite(sens)):
            return None
        return (sens[0] - sens[1]) / (2.0 * rot_step)

    if unobserved:
        var_theta = _unobserved_var(cfg)
    elif use_polar:
        var_theta = var_theta0
    else:
        var_theta = est.info_scale / curv_theta if curv_theta else (rot_step**2)
    cov = np.zeros((3, 3))
    cov[:2, :2] = est.cov * cell**2
    cov[2, 2] = var_theta
    cov = _floor_cov(cov, cfg)
    ok, reason = est.ok, est.reason
    if unobserved:
        cov[2, 2] = var_theta  # a stated prior variance: no floor on top
        if not ok:
            return _fail(a, b, f"{unobserved}; and the translation: {reason}", "cartesian")
        if est.psr < cfg.unobserved_min_psr:
            # without a rotation peak to corroborate it, the translation peak alone must stand out more
            return _fail(
                a,
                b,
                f"{unobserved}; and the translation's peak-to-sidelobe ratio {est.psr:.2f} is below "
                f"{cfg.unobserved_min_psr:g} (needed when the rotation is not observed)",
                "cartesian",
            )
        # the translation measured at the prior's rotation moves with the (unknown) rotation error:
        # t(theta_true) ~ t(theta_prior) + J (theta_true - theta_prior), J by central differences
        J = rotation_sensitivity()
        if J is None:
            return _fail(a, b, f"{unobserved}; and the translation's sensitivity to it is not measurable", "cartesian")
        cov[:2, :2] += np.outer(J, J) * var_theta
        cov[:2, 2] = cov[2, :2] = J * var_theta
    elif couple_rotation and ok:
        # the translation is the best one at the estimated rotation and moves with that rotation's error (a
        # sector constrains least the rotation about the content far ahead, traded for a lateral translation):
        # the joint covariance of t(theta) = t_hat + J (theta - theta_hat) with the rotation's variance
        J = rotation_sensitivity()
        if J is None:
            return _fail(a, b, "the translation's sensitivity to the rotation is not measurable", "cartesian")
        cov[:2, :2] += np.outer(J, J) * cov[2, 2]
        cov[:2, 2] = cov[2, :2] = J * cov[2, 2]
    if ok and trajectory is not None and cfg.use_prior:
        dev_t = float(np.hypot(t[0] - prior[0], t[1] - prior[1]))
        dev_r = abs(float(wrap_angle(theta - prior[2])))
        if cfg.prior_gate_m is not None and dev_t > cfg.prior_gate_m:
            ok, reason = False, f"disagrees with the trajectory by {dev_t:.2f} m (gate {cfg.prior_gate_m:g} m)"
        elif cfg.prior_gate_deg is not None and math.degrees(dev_r) > cfg.prior_gate_deg:
            ok, reason = (
                False,
                f"disagrees with the trajectory by {math.degrees(dev_r):.2f} deg (gate {cfg.prior_gate_deg:g} deg)",
            )
    return ScanMatch(
        ok,
        reason,
        a.index,
        b.index,
        a.t_mid,
        b.t_mid,
        np.array([t[0], t[1], wrap_angle(theta)]),
        cov,
        est.peak,
        est.psr,
        est.second_peak,
        "cartesian",
        rotation_observed=not unobserved,
    )


@dataclass(frozen=True)
class _Unobserved:
    """The rotation step found no rotation that stands out (``reason`` says by how little)."""

    reason: str

    def __str__(self) -> str:
        return self.reason


def _unobserved_var(cfg: SonarConfig) -> float:
    """Variance of a rotation the scene did not fix: ``unobserved_rotation_sigma_deg`` squared, by default that
    of a rotation uniform over the search window (``max_rotation_deg^2 / 3``)."""
    sd = cfg.unobserved_rotation_sigma_deg
    if sd is None:
        return math.radians(max(cfg.max_rotation_deg, cfg.sigma_floor_deg)) ** 2 / 3.0
    return math.radians(sd) ** 2


def _rotation_contrast(scores: NDArray[np.float64]) -> float:
    """``1 - median / max`` of the correlation scores over the rotations searched (0: every rotation alike)."""
    sc = np.asarray(scores, dtype=np.float64)
    top = float(sc.max()) if sc.size else 0.0
    return 1.0 - float(np.median(sc)) / top if top > 0 else 0.0


def _ambiguous_rotation(contrast: float, cfg: SonarConfig) -> str:
    return (
        f"ambiguous rotation: the best rotation scores {100 * contrast:.1f} % above the median of the "
        f"+-{cfg.max_rotation_deg:g} deg searched (limit {100 * cfg.min_rotation_contrast:g} %)"
    )


def _erode(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Binary erosion by one pixel (3 x 3)."""
    import cv2

    return cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def _content_box(img: NDArray[np.float32]) -> tuple[int, int, int, int]:
    """``(row0, row1, col0, col1)``: the half-open bounding box of the nonzero cells (a single-cell box at the
    origin when there are none)."""
    import cv2

    x, y, w, h = cv2.boundingRect(cv2.compare(img, 0.0, cv2.CMP_NE))
    return (y, y + max(h, 1), x, x + max(w, 1))


def _blur_polar(img: NDArray[np.float32], sigma: float, name: str | None = None) -> NDArray[np.float32]:
    """Gaussian blur (truncated at 4 sigma) periodic along axis 0 (bearing), zero beyond the ends of axis 1.

    With ``name`` the padded copy and the result live in scratch arrays of :data:`_WS` under that name.
    """
    import cv2

    r = int(4.0 * sigma + 0.5)
    k = 2 * r + 1
    if not r:
        return cv2.GaussianBlur(img, (k, k), sigma, borderType=cv2.BORDER_CONSTANT)
    h = img.shape[0]
    shape = (h + 2 * r, img.shape[1])
    padded = _WS.get(name + "_pad", shape) if name else np.empty(shape, dtype=np.float32)
    padded[:r] = img[h - r :]
    padded[r : r + h] = img
    padded[r + h :] = img[:r]
    out = _WS.get(name + "_blur", shape) if name else None
    out = cv2.GaussianBlur(padded, (k, k), sigma, dst=out, borderType=cv2.BORDER_CONSTANT)
    return out[r : r + h]


def _polar_band(nonzero_rows: NDArray[np.bool_], margin: int) -> NDArray[np.int64] | None:
    """Row indices (periodic) of the shortest arc holding every nonzero row, widened by ``margin`` each side;
    None when that covers the whole circle. A periodic correlation over shifts up to ``margin`` equals the linear
    correlation of that band: rows beyond it hold nothing of the reference."""
    n = nonzero_rows.size
    nz = np.flatnonzero(nonzero_rows)
    if nz.size == 0:
        return None
    gaps = np.diff(np.r_[nz, nz[0] + n])  # gap after each nonzero row, circularly
    k = int(np.argmax(gaps))
    start = int(nz[(k + 1) % nz.size])  # the band starts after the largest gap
    length = int((nz[k] - start) % n) + 1
    if length + 2 * margin >= n:
        return None
    return np.arange(start - margin, start + length + margin) % n


def _polar_image(
    x: NDArray[np.float64], y: NDArray[np.float64], w: NDArray[np.float64], *, dphi: float, dr: float, n_r: int
) -> NDArray[np.float32]:
    """Weighted points binned on a (bearing, range) grid about the origin: ``(round(2 pi / dphi), n_r)``."""
    n_phi = int(round(2.0 * math.pi / dphi))
    i = np.mod(np.round(np.arctan2(y, x) / dphi).astype(np.int64), n_phi)
    k = np.round(np.hypot(x, y) / dr).astype(np.int64)
    ok = k < n_r
    img = np.bincount(i[ok] * n_r + k[ok], weights=w[ok], minlength=n_phi * n_r).reshape(n_phi, n_r)
    return img.astype(np.float32)


def _polar_rotation(
    pts_a: tuple,
    pts_b: tuple,
    a: Scan,
    cfg: SonarConfig,
    prior: NDArray[np.float64],
    rmax: float,
    cell: float,
) -> tuple[float, float] | _Unobserved | str:
    """Rotation of scan ``b`` against scan ``a`` from one polar correlation about ``a``'s head.

    ``b``'s returns are first moved into ``a``'s frame with ``prior = (dx, dy, dyaw)`` (the trajectory's motion),
    then both are binned on a (bearing, range) grid about ``a``'s head (``dphi`` = half the bearing step,
    ``dr`` = the Cartesian cell) and correlated, periodic in bearing. A residual rotation ``eps`` of ``b`` moves
    content by ``-eps`` in bearing, so ``dyaw = prior_yaw - s_bearing``. A residual translation moves content
    in range (the other axis of the search) and, by ``|t| / r``, in bearing; that is why the prior translation
    is applied first. This is the rotation step of the polar decoupling of rotation and translation
    (Reddy & Chatterji, IEEE TIP 5(8), 1996), with the polar grid about the head instead of the magnitude
    spectrum: a sonar scan is already centred on its head, and the spectrum of a sector image is dominated by
    its fixed edges.

    Returns
    -------
    (float, float) or _Unobserved or str
        ``(dyaw, var_dyaw)`` in rad and rad^2; ``_Unobserved`` with the reason when no rotation stands out of the
        score profile (the caller may then hold the rotation at the prior's); or the reason of a failure.
    """
    dphi = 0.5 * a.bearing_step
    dr = cell
    n_r = int(np.ceil(rmax / dr)) + 2
    c, s_ = math.cos(prior[2]), math.sin(prior[2])
    xb, yb, wb = pts_b
    pa = _polar_image(*pts_a, dphi=dphi, dr=dr, n_r=n_r)
    pb = _polar_image(c * xb - s_ * yb + prior[0], s_ * xb + c * yb + prior[1], wb, dphi=dphi, dr=dr, n_r=n_r)
    sig = 0.5 * max(cfg.blur_cells, 0.0)
    if sig > 0:
        pa, pb = _blur_polar(pa, sig), _blur_polar(pb, sig)
    if not np.any(pa) or not np.any(pb):
        return "a scan has no returns after filtering"
    mphi = max(2, int(np.ceil(math.radians(cfg.max_rotation_deg) / dphi)))
    mr = max(2, int(np.ceil(cfg.max_shift_m / dr)))
    rows = _polar_band(pa.any(axis=1), mphi + 1)
    if rows is None:
        y = correlate(pa, pb, max_shift=(mphi, mr), circular=(True, False))
    else:  # only rows within reach of a's content matter: correlate that band, linearly
        y = correlate(pa[rows], pb[rows], max_shift=(mphi, mr))
    est = find_peak(y, max_shift=(mphi, mr), n_support=int(np.count_nonzero(pa)))
    if not np.all(np.isfinite(est.shift)):
        return est.reason or "no polar correlation peak"
    contrast = _rotation_contrast(y.max(axis=1))
    if contrast < cfg.min_rotation_contrast:
        return _Unobserved(_ambiguous_rotation(contrast, cfg))
    if abs(est.shift[0]) >= mphi - 0.5:
        return f"rotation at the search limit ({math.degrees(-est.shift[0] * dphi):.2f} deg from the prior)"
    dyaw = float(prior[2] - est.shift[0] * dphi)
    var = float(est.cov[0, 0]) * dphi**2 if np.isfinite(est.cov[0, 0]) else dphi**2
    return dyaw, var


def register_polar(
    a: Scan,
    b: Scan,
    config: SonarConfig | None = None,
    *,
    spec: SonarSpec | None = None,
    trajectory: Trajectory | None = None,
) -> ScanMatch:
    """The paper's polar form: range and bearing displacement of the content between two scans.

    The polar images (bearing x range, on the common bearing grid, periodic in bearing) are correlated; the
    peak ``(s_bearing, s_range)`` says that content moved by ``s_bearing`` rad and ``s_range`` m. A head rotation
    by ``dyaw`` moves content by ``-dyaw`` in bearing, and a translation ``t`` moves content at bearing ``phi``
    by about ``-(t . u(phi))`` in range, so the motion is read as ``dyaw = -s_bearing`` and ``(dx, dy) = -s_range
    u(phi_c)`` along the scan's mean bearing ``phi_c``; the cross-bearing component is unobserved and gets the
    variance of the full search window. This is exact for a pure rotation or a pure motion along ``phi_c``
    (narrow sector), and an approximation otherwise; the Cartesian method is the general one.
    """
    cfg = config or SonarConfig()
    if not a.same_geometry(b):
        return _fail(a, b, "scans have different geometry (settings changed)", "polar")
    pa = np.asarray(a.polar, dtype=np.float64)
    pb = np.asarray(b.polar, dtype=np.float64)
    if cfg.register_range_m:
        k = int(np.clip(np.ceil((cfg.register_range_m - a.range0) / a.bin_size) + 1, 1, pa.shape[1]))
        pa, pb = pa[:, :k], pb[:, :k]
    if not np.any(pa) or not np.any(pb):
        return _fail(a, b, "a scan has no returns after filtering", "polar")
    mb = max(1, int(np.ceil(math.radians(cfg.max_rotation_deg) / a.bearing_step)))
    mr = max(2, int(np.ceil(cfg.max_shift_m / a.bin_size)))
    center = (0, 0)
    if trajectory is not None and cfg.use_prior:
        pr = _prior_s(a, b, spec, trajectory)
        center = (int(round(-pr[2] / a.bearing_step)), 0)
    y = correlate(pa, pb, max_shift=(mb, mr), center=center, circular=(True, False), method=cfg.correlation)
    n_sup = int(np.count_nonzero(pa))
    est = find_peak(
        y,
        max_shift=(mb, mr),
        center=center,
        min_psr=cfg.min_psr,
        max_second_peak=cfg.max_second_peak,
        min_peak=cfg.min_overlap if cfg.correlation == "plain" else 0.0,
        n_support=n_sup,
    )
    if not np.all(np.isfinite(est.shift)):
        return _fail(a, b, est.reason or "no correlation peak", "polar")
    s_bear = est.shift[0] * a.bearing_step
    s_rng = est.shift[1] * a.bin_size
    rows = np.flatnonzero(a.beam_mask)
    phi = np.angle(np.sum(np.exp(1j * rows * a.bearing_step)))
    u = np.array([math.cos(phi), math.sin(phi)])
    v = np.array([-u[1], u[0]])
    var_r = est.cov[1, 1] * a.bin_size**2
    var_cross = (mr * a.bin_size) ** 2 / 3.0
    cov = np.zeros((3, 3))
    cov[:2, :2] = var_r * np.outer(u, u) + var_cross * np.outer(v, v)
    cov[2, 2] = est.cov[0, 0] * a.bearing_step**2
    cov = _floor_cov(cov, cfg)
    d = np.array([-s_rng * u[0], -s_rng * u[1], wrap_angle(-s_bear)])
    return ScanMatch(
        est.ok,
        est.reason,
        a.index,
        b.index,
        a.t_mid,
        b.t_mid,
        d,
        cov,
        est.peak,
        est.psr,
        est.second_peak,
        "polar",
        polar_shift=np.array([s_bear, s_rng]),
    )


@dataclass(frozen=True, eq=False)
class GridMatch:
    """Rigid registration of two head-centred Cartesian grids (falsy when rejected; ``reason`` says why).

    Attributes
    ----------
    ok : bool
    reason : str
    delta : ndarray, shape (3,)
        Motion of the head from grid ``a`` to grid ``b`` in ``a``'s axes: ``(dx, dy)`` in cells along axes 0 and
        1, ``dyaw`` in rad about +z (``x_a = R(dyaw) x_b + (dx, dy)``).
    cov : ndarray, shape (3, 3)
        Covariance of ``delta``, cells^2 and rad^2 (no floors).
    peak, psr, second_peak : float
        Quality of the translation peak.
    """

    ok: bool
    reason: str
    delta: NDArray[np.float64]
    cov: NDArray[np.float64]
    peak: float
    psr: float
    second_peak: float

    def __bool__(self) -> bool:
        return self.ok


def register_grids(
    a: NDArray[np.floating],
    b: NDArray[np.floating],
    *,
    prior: tuple[float, float, float] = (0.0, 0.0, 0.0),
    max_rotation_deg: float = 10.0,
    max_shift: int = 32,
    dphi_deg: float = 0.9,
    blur_cells: float = 1.0,
    min_psr: float = 0.0,
    max_second_peak: float = 1.0,
) -> GridMatch:
    """Rotation and translation between two head-centred Cartesian grids: one polar and one Cartesian correlation.

    The grids follow the Cartesian scan layout (head at the centre ``c = (n - 1) / 2``, axis 0 forward, axis 1
    to starboard). Rotation: both grids are resampled on a (bearing, range) grid (``cv2.warpPolar``), ``a``
    about its head and ``b`` about the point where ``prior`` puts ``a``'s head, so that the prior translation
    does not leak into the bearing shift; a rotation ``dyaw`` then moves content by ``-dyaw`` in bearing and
    one correlation, periodic in bearing, gives it (the polar step of Reddy & Chatterji, IEEE TIP 5(8), 1996,
    on the image itself rather than its magnitude spectrum, since a sonar grid is centred on its head). Then
    ``b`` is rotated by ``dyaw`` about its head (``cv2.warpAffine``) and ONE translation correlation gives
    ``(dx, dy)``. Two correlations in all, whatever the rotation range.

    Parameters
    ----------
    a, b : ndarray, shape (n, n)
        Grids of scan ``k`` and scan ``k+1`` (intensities, any float type).
    prior : (float, float, float)
        Expected ``(dx, dy, dyaw)``, cells and rad (e.g. from the INS); the searches are centred on it.
    max_rotation_deg : float
        Half-width of the rotation search about ``prior[2]``, deg.
    max_shift : int
        Half-width of the translation search about ``prior[:2]``, cells.
    dphi_deg : float
        Bearing sampling of the polar grids, deg.
    blur_cells : float
        Gaussian blur of the polar grids, samples.
    min_psr, max_second_peak : float
        Rejection thresholds of the translation peak (:func:`find_peak`).

    Returns
    -------
    GridMatch
    """
    import cv2

    a32 = np.ascontiguousarray(a, dtype=np.float32)
    b32 = np.ascontiguousarray(b, dtype=np.float32)
    if a32.shape != b32.shape or a32.ndim != 2 or a32.shape[0] != a32.shape[1]:
        raise DataError(f"register_grids: grid shapes {a32.shape} and {b32.shape} (expected two equal (n, n))")
    n = a32.shape[0]
    c = (n - 1) / 2.0
    dx0, dy0, th0 = (float(v) for v in prior)
    n_phi = int(round(360.0 / dphi_deg))
    dphi = 2.0 * math.pi / n_phi
    n_r = max(8, int(n // 4))  # radial samples, 2 cells apart out to the grid's inscribed radius
    flags = cv2.INTER_LINEAR + cv2.WARP_FILL_OUTLIERS + cv2.WARP_POLAR_LINEAR
    pa = cv2.warpPolar(a32, (n_r, n_phi), (c, c), n // 2, flags, dst=_WS.get("grid_pa", (n_phi, n_r)))
    if blur_cells > 0:
        pa = _blur_polar(pa, blur_cells, "grid_pa")
    nan3 = np.full(3, np.nan)
    if not np.any(pa) or not np.any(b32):
        return GridMatch(False, "a grid is empty", nan3, np.full((3, 3), np.nan), 0.0, 0.0, 1.0)
    mphi = max(2, int(np.ceil(math.radians(max_rotation_deg) / dphi)))
    n_sup = cv2.countNonZero(pa)
    # a's polar spectrum serves both polar steps: one band of rows (periodic) wide enough for both windows
    # (the second is centred within mphi of the first's centre, with a half-width of 4)
    cphi0 = int(round(th0 / dphi))
    rows = _polar_band(pa.any(axis=1), mphi + abs(cphi0) + 5)
    pad_r = 3  # range search +-3 samples, about 0: a linear correlation along range
    if rows is None:  # a's content (and the margin) spans the whole circle: correlate periodically in bearing
        pa_use, shape_p = pa, (n_phi, _fft_len(n_r, pad_r, False))
    else:  # only rows within reach of a's content matter: correlate that band, linearly
        pa_use = pa[rows]
        shape_p = (_fft_len(rows.size, mphi + abs(cphi0) + 5, False), _fft_len(n_r, pad_r, False))
    fpa, aa = _spectrum("grid_pa_f", pa_use, shape_p)

    def polar_step(t: tuple[float, float], th: float, window: int) -> tuple[float, float] | str:
        """Rotation from one polar correlation, b resampled about a's head as ``(t, th)`` places it."""
        # a's head in b's axes: q = R(-th) (-t); OpenCV's centre is (column, row) = (axis 1, axis 0)
        ct, st = math.cos(th), math.sin(th)
        qx, qy = -(ct * t[0] + st * t[1]), -(-st * t[0] + ct * t[1])
        pb = cv2.warpPolar(b32, (n_r, n_phi), (c + qy, c + qx), n // 2, flags, dst=_WS.get("grid_pb", (n_phi, n_r)))
        if blur_cells > 0:
            pb = _blur_polar(pb, blur_cells, "grid_pb")
        # OpenCV's polar angle is atan2(row, column) = atan2(x, y) = pi/2 - bearing: rows run against the
        # bearing, so content that moves by -dyaw in bearing moves by +dyaw in rows
        cphi = int(round(th / dphi))
        yp, bb = _xcorr_window(fpa, pb if rows is None else pb[rows], shape_p, (window, pad_r), (cphi, 0))
        norm = math.sqrt(aa * bb)
        yp /= norm if norm > 0 else 1.0
        ep = find_peak(yp, max_shift=(window, pad_r), center=(cphi, 0), n_support=n_sup)
        if not np.all(np.isfinite(ep.shift)):
            return ep.reason or "no polar peak"
        if abs(ep.shift[0] - cphi) >= window - 0.5:
            return f"rotation at the search limit ({math.degrees(ep.shift[0] * dphi):.2f} deg)"
        return float(ep.shift[0] * dphi), float(ep.cov[0, 0]) * dphi**2

    # the bearing shift is coupled to the translation by |t| / r: resample b about a's head placed with the prior,
    # once more with the rotation just found (a wrong prior rotation misplaces that centre by |t| * error)
    r1 = polar_step((dx0, dy0), th0, mphi)
    if isinstance(r1, str):
        return GridMatch(False, r1, nan3, np.full((3, 3), np.nan), 0.0, 0.0, 1.0)
    r1 = polar_step((dx0, dy0), r1[0], 4)
    if isinstance(r1, str):
        return GridMatch(False, r1, nan3, np.full((3, 3), np.nan), 0.0, 0.0, 1.0)
    theta, var_theta = r1
    # b rotated by theta about its head: content at x_b moves to R(theta) x_b; in OpenCV's (column, row) axes
    # the rotation by theta about +z (x to y, i.e. row to column) is an angle of -theta
    M = cv2.getRotationMatrix2D((c, c), math.degrees(theta), 1.0)
    # only the bounding box of a's content and of b's rotated content takes part in the correlation (the sum
    # runs over the content; :func:`correlate` would crop to it anyway): warp b straight into that box
    r0, r1, q0, q1 = _content_box(a32)
    br = _content_box(b32)
    rows_b, cols_b = np.array([br[0] - 1, br[1]]), np.array([br[2] - 1, br[3]])
    corners = np.array([[x, y, 1.0] for y in rows_b for x in cols_b]) @ M.T  # (column, row) after rotation
    r0, r1 = min(r0, max(0, int(math.floor(corners[:, 1].min())) - 1)), max(r1, int(corners[:, 1].max()) + 2)
    q0, q1 = min(q0, max(0, int(math.floor(corners[:, 0].min())) - 1)), max(q1, int(corners[:, 0].max()) + 2)
    r1, q1 = min(r1, n), min(q1, n)
    Mo = M.copy()
    Mo[:, 2] -= (q0, r0)
    b_rot = cv2.warpAffine(
        b32,
        Mo,
        (q1 - q0, r1 - r0),
        dst=_WS.get("grid_brot", (r1 - r0, q1 - q0)),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
    )
    ctr = (int(round(-dx0)), int(round(-dy0)))
    box_a = a32[r0:r1, q0:q1]
    shape_t = (_fft_len(r1 - r0, max_shift + abs(ctr[0]), False), _fft_len(q1 - q0, max_shift + abs(ctr[1]), False))
    fta, aa = _spectrum("grid_ta", box_a, shape_t)
    y, bb = _xcorr_window(fta, b_rot, shape_t, (max_shift, max_shift), ctr)
    norm = math.sqrt(aa * bb)
    y /= norm if norm > 0 else 1.0
    est = find_peak(
        y,
        max_shift=(max_shift, max_shift),
        center=ctr,
        min_psr=min_psr,
        max_second_peak=max_second_peak,
        n_support=cv2.countNonZero(a32),
    )
    t1 = -est.shift
    cov = np.zeros((3, 3))
    cov[:2, :2] = est.cov
    cov[2, 2] = var_theta
    delta = np.array([t1[0], t1[1], theta])
    return GridMatch(est.ok, est.reason, delta, cov, est.peak, est.psr, est.second_peak)
