"""Plain-array FFT cross-correlation: shifts, peaks, grids (paper Section III-B, equation 6).

Nothing here knows about scans, pings or configuration: images in, shifts and their quality out. The scan
matcher (:mod:`auvnav.sonar.scanmatch`) forms the images from scans and calls these.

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
independent samples.

Masked correlation
------------------
With footprints ``M_a``, ``M_b`` each shift may be normalised by the energies inside the footprints' overlap
(masked normalised correlation, Padfield, IEEE TIP 21(5), 2012).

Ambiguity
---------
A peak is rejected, with a reason, when its peak-to-sidelobe ratio ``(peak - mean) / std`` of the search window
outside a guard zone around the peak (Bolme et al., CVPR 2010) is below ``min_psr``, when a second local
maximum outside the guard zone reaches ``max_second_peak`` of the peak, when the peak correlation is below
``min_peak``, or when the peak lies on the border of the search window.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sfft

from ..errors import DataError
from ._kernels import move_points, mul_spectrums_conj, point_dtype, point_ranges, polar_bin, shift_window

__all__ = [
    "GridMatch",
    "ShiftEstimate",
    "beside",
    "correlate",
    "correlate_peak",
    "find_peak",
    "peak_reason",
    "register_grids",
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


@functools.lru_cache(maxsize=256)
def _dft_len(m: int) -> int:
    """A padded length >= ``m`` that OpenCV's DFT (and pocketfft) transforms fast.

    The candidates are the 2^a 3^b 5^c lengths (``cv2.getOptimalDFTSize`` gives the smallest; scipy's
    ``next_fast_len`` also allows 7 and 11, which OpenCV's DFT handles slowly). Among them OpenCV is markedly
    faster per sample on lengths with four or more factors of 2 (measured, one core, float32 real DFT of
    ``(m, 240)`` and ``(240, m)``: 1.26 ns per sample at 480 against 1.53 at 450, 1.30 at 288 against 1.58 at 270,
    1.45 at 144 against 1.94 at 135), so the smallest such length is taken when it is at most 8 % longer than
    the smallest candidate: 448 -> 480, 261 -> 288, 132 -> 144 (a longer zero padding leaves the correlation
    over the window unchanged).

    Beside them :data:`_FAST_7`: 224 = 2^5 x 7, which OpenCV transforms faster than 240 (forward and windowed
    inverse of (224, 240) 236 against 289 us, loaded; since the thirteenth session: the translation's decimated
    correlation of the 200-bin bench pair needs 224 rows: 217-224 now go to 224, not 240). Not 112 or
    448, slower there than 128 and 480.
    """
    import cv2

    m1 = int(cv2.getOptimalDFTSize(m))
    m2 = m1
    while m2 % 16 or int(cv2.getOptimalDFTSize(m2)) != m2:
        m2 = int(cv2.getOptimalDFTSize(m2 + 1))
        if m2 > 1.08 * m1:
            m2 = m1
            break
    for n7 in _FAST_7:
        if m <= n7 < m2:
            return n7
    return m2


_FAST_7 = (224,)  # lengths with a factor 7 that OpenCV's DFT transforms faster than _dft_len's next candidate


def _fft_len(n: int, pad: int, circular: bool) -> int:
    if circular:
        return n
    return _dft_len(n + pad)


def _crop_union(
    a: NDArray[np.float32], b: NDArray[np.float32], circular: tuple[bool, bool]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Both images cropped to the bounding box of ``a != 0 or b != 0`` along the axes that are not periodic.

    That box is the union of the two images' own boxes (OpenCV's ``!= 0``, NaN counting as nonzero as in numpy,
    and its bounding rectangle: a third of the time of forming the union mask and reducing it); an axis on which
    neither image has a nonzero cell is left whole."""
    import cv2

    if circular[0] and circular[1]:
        return a, b
    boxes = []
    for img in (a, b):
        x, y, w, h = cv2.boundingRect(cv2.compare(img, 0.0, cv2.CMP_NE))
        if w > 0:  # (0, 0, 0, 0) when every cell is zero
            boxes.append((y, y + h, x, x + w))
    sl = []
    for ax in range(2):
        if circular[ax] or not boxes:
            sl.append(slice(None))
            continue
        sl.append(slice(min(bx[2 * ax] for bx in boxes), max(bx[2 * ax + 1] for bx in boxes)))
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
        # (x != 0).any() is np.any(x) (NaN counts, -0.0 does not), several times faster on float arrays, which
        # np.any and np.count_nonzero first cast to bool element by element
        if (lo != 0).any() or (hi != 0).any():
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
        self.bufs: dict[tuple[str, type], NDArray] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype: type = np.float32) -> NDArray:
        # keyed by the dtype as given (np.float32, the class, is hashable: no np.dtype() per call); a call that
        # spells one dtype two ways only keeps two buffers
        size = math.prod(shape)
        key = (name, dtype)
        buf = self.bufs.get(key)
        if buf is None or buf.size < size:
            buf = self.bufs[key] = np.empty(int(size), dtype=dtype)
        return buf[: int(size)].reshape(shape)


_WS = _Workspace()
_BORDER = "peak at the border of the search window"  # find_peak's reason (a matcher may search a wider window)


def beside(value: float, limit: float, digits: int = 2) -> tuple[str, str]:
    """A measured value and the limit it was compared with, as text that shows on which side it fell.

    ``f"{value:.2f}"`` rounds a ratio of 2.996 to ``3.00``, which then reads "3.00 below 3"; the digits grow
    (up to 6) until value and limit print differently, so a reason never looks like a wrong comparison.
    """
    for d in range(digits, 7):
        v, lim = f"{value:.{d}f}", f"{limit:.{d}f}"
        if v != lim:
            return v, f"{limit:g}" if float(f"{limit:g}") == limit else lim
    return f"{value:.6g}", f"{limit:.6g}"


def peak_reason(
    peak: float, psr: float, second: float, min_peak: float, min_psr: float, max_second_peak: float, why: str = ""
) -> str:
    """Why a correlation peak off the window's border is rejected (empty when it passes), in the order the tests
    apply: too little overlap (``peak < min_peak``), an ambiguous peak-to-sidelobe ratio (``psr < min_psr``;
    ``why`` is appended, e.g. where the threshold came from), a second peak (``second >= max_second_peak``)."""
    if peak < min_peak:
        return "peak correlation {} below {} (too little overlap)".format(*beside(peak, min_peak, 3))
    if psr < min_psr:
        return "ambiguous peak: peak-to-sidelobe ratio {} below {}".format(*beside(psr, min_psr)) + why
    if second >= max_second_peak:
        return "ambiguous peak: second peak at {} of the first (limit {})".format(*beside(second, max_second_peak))
    return ""


_K3 = np.ones((3, 3), np.uint8)  # the 3 x 3 neighbourhood of the local-maximum test and of the erosion
_NO_KEEP = np.zeros(0, np.bool_)  # polar_bin's "every point"


def _padded(name: str, img: NDArray[np.float32], shape: tuple[int, int]) -> NDArray[np.float32]:
    """``img`` in the top-left corner of a zeroed scratch array of ``shape``."""
    p = _WS.get(name, shape)
    h, w = img.shape
    p[:h, :w] = img
    p[h:, :] = 0.0
    p[:h, w:] = 0.0
    return p


def _correlate_cv2(
    a: NDArray[np.float32],
    b: NDArray[np.float32],
    shape: tuple[int, int],
    max_shift: tuple[int, int],
    center: tuple[int, int],
) -> NDArray[np.float32]:
    """The window ``center +- max_shift`` of ``IFFT(conj(FFT a) FFT b)`` (OpenCV's real DFT, packed CCS spectra,
    zero-padded to ``shape``), shape ``(2 m0 + 1, 2 m1 + 1)``.

    ``b`` is placed at offset ``max_shift - center`` (periodically), which moves the window to the first rows and
    columns of the circular correlation, so that the inverse DFT computes only those rows (as
    :func:`_xcorr_window`; the forward DFTs are told no zero rows: OpenCV's ``nonzeroRows`` path measured 10-50 %
    slower on a 240 x 240 forward transform). The same window as taking it
    from the whole inverse DFT of the images placed at the origin, to float32 FFT rounding. The result lives in a
    scratch array of :data:`_WS` (overwritten by the next call in this thread).
    """
    import cv2

    m0, m1 = max_shift
    h = a.shape[0]
    pa = _padded("pa", a, shape)
    fa = cv2.dft(pa, dst=_WS.get("fa", shape))
    pb = _WS.get("pb", shape)
    pb.fill(0.0)
    o0, o1 = (m0 - center[0]) % shape[0], (m1 - center[1]) % shape[1]
    for r0, r1, s0, s1 in _segments(o0, h, shape[0]):
        for q0, q1, t0, t1 in _segments(o1, b.shape[1], shape[1]):
            pb[r0:r1, q0:q1] = b[s0:s1, t0:t1]
    fb = cv2.dft(pb, dst=_WS.get("fb", shape))
    # the cross-power spectrum over b's spectrum and the inverse into a's placed image (neither is needed again):
    # two arrays fewer to bring through the cache, the same values (element-wise products; a separate output);
    # the product compiled (OpenCV's mulSpectrums written out: the same values in 0.4 of its time)
    cross = mul_spectrums_conj(fb, fa, fb)
    y = cv2.idft(cross, dst=pa, flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE, nonzeroRows=2 * m0 + 1)
    return y[: 2 * m0 + 1, : 2 * m1 + 1]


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
    cross = mul_spectrums_conj(fb, fa, _WS.get("cross", shape))  # cv2.mulSpectrums(conjB=True)'s values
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
        win = np.ascontiguousarray(_correlate_cv2(a, b, shape, (m0, m1), (c0, c1)), dtype=np.float64)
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
        # rows, then columns: np.ix_'s window (C order, as the peak tests' sums need) in a third to a half of its
        # time
        win = np.ascontiguousarray(y.take(i, axis=0).take(j, axis=1), dtype=np.float64)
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
    return _find_peak(y, max_shift, center, min_psr, max_second_peak, min_peak, n_support)[0]


def _masked_max(y: NDArray[np.float64], mask: NDArray[np.bool_]) -> float | None:
    """``y[mask].max()`` (None when ``mask`` marks nothing), for a finite float64 ``y`` and a C-contiguous bool
    ``mask`` of its shape: OpenCV's masked maximum (the same float64 values; location -1 when the mask is empty),
    without gathering them into a new array."""
    import cv2

    _, top, _, at = cv2.minMaxLoc(y, mask.view(np.uint8))
    return float(top) if at[0] >= 0 else None


def _find_peak(
    y: NDArray[np.float64],
    max_shift: tuple[int, int],
    center: tuple[int, int],
    min_psr: float,
    max_second_peak: float,
    min_peak: float,
    n_support: int | None,
) -> tuple[ShiftEstimate, NDArray[np.float64] | None]:
    """:func:`find_peak`, and the window's 3 x 3 maximum filter when it formed one (its local-maximum test; None
    otherwise), which :func:`correlate_peak` takes for its own local maxima instead of filtering the window again."""
    import cv2

    dil = None
    m0, m1 = max_shift
    # the array methods, not np.all / np.argmax (whose dispatch wrappers cost more than the work on these windows)
    if y.size == 0 or not np.isfinite(y).all():
        nan2 = np.full(2, np.nan)
        return ShiftEstimate(False, "correlation is not finite", nan2, np.full((2, 2), np.nan), 0.0, 0.0, 1.0), None
    k = int(y.argmax())
    pi, pj = divmod(k, y.shape[1])
    p0 = float(y[pi, pj])
    if p0 <= 0:
        nan2 = np.full(2, np.nan)
        return (
            ShiftEstimate(False, "no positive correlation (empty scans?)", nan2, np.full((2, 2), np.nan), p0, 0, 1),
            None,
        )
    # Newton step on log y over the 3x3 neighbourhood (periodic padding would be wrong: clamp at the border).
    # Everything below is 2 x 2 algebra in closed form (numpy's linalg costs more in call overhead than in work).
    ny, nx = y.shape
    on_border = pi in (0, ny - 1) or pj in (0, nx - 1)
    ii = (max(pi - 1, 0), pi, min(pi + 1, ny - 1))
    jj = (max(pj - 1, 0), pj, min(pj + 1, nx - 1))
    # the 3 x 3 as Python floats: one slice's tolist off the border (the same values as indexing each cell)
    nb = (
        y[pi - 1 : pi + 2, pj - 1 : pj + 2].tolist()
        if not on_border
        else [[float(y[i0, j0]) for j0 in jj] for i0 in ii]
    )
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
        # clamps of Python floats (np.clip's value, NaN kept, without its array round trip)
        d0 = min(max(-g0 / h00, -0.5), 0.5) if h00 < -1e-12 else 0.0
        d1 = min(max(-g1 / h11, -0.5), 0.5) if h11 < -1e-12 else 0.0
        n00, n01, n11 = max(-h00, 1e-3), 0.0, max(-h11, 1e-3)
    shift = np.array([center[0] + pi - m0 + d0, center[1] + pj - m1 + d1], dtype=np.float64)
    # guard zone from the peak width: 2 sigma of the fitted Gaussian, at least 2 cells
    sig_max = 1.0 / math.sqrt(max(min_eig(n00, n01, n11), 1e-6))
    guard = min(max(math.ceil(2.0 * sig_max), 2), max(2, min(m0, m1)))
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
        # 3 x 3 maximum with the border replicated (scipy's maximum_filter(size=3, mode="nearest"), bit for bit;
        # OpenCV's dilation is several times faster on these small windows)
        dil = cv2.dilate(np.ascontiguousarray(y), _K3, borderType=cv2.BORDER_REPLICATE)
        locmax = y == dil
        locmax[r0:r1, q0:q1] = False
        top2 = _masked_max(y, locmax)
        second = float(top2 / p0) if top2 is not None else 0.0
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
    if on_border:
        reason = f"{_BORDER} (shift {shift.round(2).tolist()} cells)"
    else:
        reason = peak_reason(p0, psr, second, min_peak, min_psr, max_second_peak)
    return ShiftEstimate(not reason, reason, shift, cov, p0, psr, second, scale), dil


def _decimate(img: NDArray[np.float32], f: int, name: str | None = None) -> NDArray[np.float32]:
    """Mean over ``f x f`` blocks, the image zero-padded to a multiple of ``f`` (OpenCV's area resampling); with
    ``name`` into a scratch array of :data:`_WS` (valid until the next call with that name in this thread)."""
    import cv2

    h, w = img.shape
    hh, ww = -(-h // f) * f, -(-w // f) * f
    if (hh, ww) != (h, w):
        p = np.zeros((hh, ww), dtype=np.float32)
        p[:h, :w] = img
        img = p
    dst = _WS.get(name, (hh // f, ww // f)) if name and img.dtype == np.float32 else None
    return cv2.resize(img, (ww // f, hh // f), dst=dst, interpolation=cv2.INTER_AREA)


_CLIMB = 12  # full-resolution steps uphill from the coarse peak before correlate_peak falls back to one correlation
_CLOSE_PSR = 1.5  # a decimated peak-to-sidelobe ratio below this times min_psr is a close call: the full window judges
_CLOSE_SECOND = 0.15  # likewise a decimated second peak within this of max_second_peak
_TIE, _TIES = 0.02, 4  # decimated local maxima within this fraction of the best (at most this many) are climbed too


def _climb(
    a: NDArray[np.float32],
    b: NDArray[np.float32],
    s: list[int],
    lo: tuple[int, int],
    hi: tuple[int, int],
    norm: float,
    circ0: bool,
) -> tuple[list[int], NDArray[np.float64]] | None:
    """:func:`correlate_peak`'s climb on the full-resolution correlation from the shift ``s``: the 3 x 3 window of
    direct sums of eq. 6 about it (``_kernels.shift_window``, over ``norm``), moved one cell to its best until the
    best is the centre; ``(s, window)`` then, None when the climb leaves ``[lo, hi]`` or does not settle within
    :data:`_CLIMB` steps.

    Until the twelfth session the windows were 5 x 5, moved to their best until it lay within one cell of the
    centre. Each cell is the same sum either way (the same rows in the same order), so the two climbs end on the
    same shift with the same 3 x 3, bit for bit, whenever no 5 x 5 window's best lay on its outer ring; the 3 x 3
    takes 9 sums where the 5 x 5 took 25. Where one did (a higher cell two cells off the centre), the 5 x 5 jumped
    to it, while the 3 x 3 climbs from its centre's best neighbour (to the same peak on a slope, to another local
    maximum when the centre is one: a second peak two cells away). Counted on the bench's real scans (four logs,
    12 scans each, every row): 45 of 239 windows had their best on the ring, 5 of them at a centre that is a 3 x 3
    maximum; the simulated pool, seeds 0-4: 24 of 2342, none at such a centre; every row of both tables is the
    same with either climb (``docs/benchmarks.md``, issue 17, twelfth session).
    """
    for _ in range(_CLIMB):
        y3 = shift_window(a, b, s[0], s[1], 1, circ0) / norm
        di, dj = divmod(int(y3.argmax()), 3)
        if di == 1 and dj == 1:
            return s, y3
        s = [s[0] + di - 1, s[1] + dj - 1]
        if not (lo[0] <= s[0] <= hi[0] and lo[1] <= s[1] <= hi[1]):
            return None  # the climb left the window
    return None


def correlate_peak(
    a: NDArray[np.floating],
    b: NDArray[np.floating],
    *,
    max_shift: tuple[int, int],
    center: tuple[int, int] = (0, 0),
    circular: tuple[bool, bool] = (False, False),
    decimation: int = 2,
    min_psr: float = 0.0,
    max_second_peak: float = 1.0,
    min_peak: float = 0.0,
    n_support: int | None = None,
    psr_gates: tuple[float, ...] = (),
    coarse: NDArray[np.float64] | None = None,
) -> tuple[ShiftEstimate, NDArray[np.float64]]:
    """The correlation peak of two images, coarse to fine: :func:`find_peak` of :func:`correlate` at a fraction
    of the cost.

    The whole shift window is correlated on images decimated by ``decimation`` (block means, the window and its
    centre scaled alike). Its peak, scaled back, starts a climb on the full-resolution correlation: 3 x 3 windows
    of direct sums of eq. 6 (``_kernels.shift_window``, normalised by the full-resolution energies as
    :func:`correlate` normalises), moved to their best until that is the centre (:func:`_climb`; 5 x 5 windows
    until the twelfth session). Every decimated local maximum within 2 % of the best starts a climb too (two
    full-resolution peaks a few cells apart merge into one decimated peak between them, or near-equal peaks the
    decimated window may rank otherwise: a real Micron pair had two 3 cells apart, 0.73853 against 0.73845), and
    the highest full-resolution peak wins. The 3 x 3 about it gives the sub-cell peak, its correlation ``rho0``
    and the covariance exactly as :func:`find_peak` does on the full window: the same local maximum gives the
    same estimate, to float32 FFT rounding.

    The peak-to-sidelobe ratio and the second peak are judged on the decimated window (the same shifts at a
    quarter of the samples; on smooth scenes near the full window's, on speckled real scans often far higher:
    a Ping360 pair 15.8 against 4.93). A close call there (a ratio below 1.5 times ``min_psr`` or a gate of
    ``psr_gates``, a second peak within 0.15 of ``max_second_peak``) is judged on the full window instead, as is
    a decimated peak on the window's border, a climb that leaves the window or does not settle within twelve
    steps, ``decimation <= 1``, or a periodic axis that does not divide by it: then the full correlation serves
    (the estimate of before).

    ``psr_gates``: further peak-to-sidelobe thresholds the caller applies to the result; the other parameters as
    :func:`find_peak`'s.

    ``coarse``: the coarse window formed elsewhere, shape ``(2 ceil(m0 / f) + 1, 2 ceil(m1 / f) + 1)`` about
    ``round(center / f)``: the correlation of the same content binned on a grid ``decimation`` times coarser (the
    wide rotation profile of a scan pair serves the polar rotation step so). It replaces the decimated
    correlation (its starts and its judgement); the climb and everything after it are the same. A window of another
    shape is ignored.

    Returns
    -------
    (ShiftEstimate, ndarray)
        The estimate, and the window it was judged on (the decimated one, or the full one when that served).
    """
    import cv2

    a = np.ascontiguousarray(a, dtype=np.float32)
    b = np.ascontiguousarray(b, dtype=np.float32)
    m0, m1 = (int(v) for v in max_shift)
    c0, c1 = (int(v) for v in center)
    f = int(decimation)
    judge = {"min_psr": min_psr, "max_second_peak": max_second_peak, "min_peak": min_peak, "n_support": n_support}

    def full() -> tuple[ShiftEstimate, NDArray[np.float64]]:
        y = correlate(a, b, max_shift=(m0, m1), center=(c0, c1), circular=circular)
        return find_peak(y, max_shift=(m0, m1), center=(c0, c1), **judge), y

    if f <= 1 or min(m0, m1) < 2 * f or any(circular[k] and a.shape[k] % f for k in range(2)):
        return full()
    mc = (-(-m0 // f), -(-m1 // f))
    cc = (int(round(c0 / f)), int(round(c1 / f)))
    if coarse is not None and coarse.shape == (2 * mc[0] + 1, 2 * mc[1] + 1):
        yc = np.ascontiguousarray(coarse, dtype=np.float64)
    else:
        # the decimated images in scratch arrays (used by this correlation only)
        yc = correlate(_decimate(a, f, "dec_a"), _decimate(b, f, "dec_b"), max_shift=mc, center=cc, circular=circular)
    ec, dil = _find_peak(yc, mc, cc, min_psr, max_second_peak, 0.0, None)
    if not np.isfinite(ec.shift).all():
        return ec, yc
    close = any(g > 0 and ec.psr < _CLOSE_PSR * g for g in (min_psr, *psr_gates)) or (
        max_second_peak < 1 and ec.second_peak >= max_second_peak - _CLOSE_SECOND
    )
    if close or ec.reason.startswith(_BORDER):
        return full()
    aa = float(np.vdot(a, a))
    bb = float(np.vdot(b, b))
    norm = math.sqrt(aa * bb) if aa * bb > 0 else 1.0
    lo = (c0 - m0, c1 - m1)
    hi = (c0 + m0, c1 + m1)
    circ0 = bool(circular[0])

    # every decimated local maximum within _TIE of the best starts a climb (near-equal full-resolution peaks a few
    # cells apart: the decimated window may rank them otherwise); the highest full-resolution peak wins
    top = int(yc.argmax())
    if dil is None:  # (find_peak's local-maximum filter of yc when it formed one: the same array)
        dil = cv2.dilate(np.ascontiguousarray(yc), _K3, borderType=cv2.BORDER_REPLICATE)
    ks = np.flatnonzero((yc == dil) & (yc >= (1 - _TIE) * ec.peak))
    ks = ks[ks != top]  # the best itself is the first start
    starts = [ec.shift] + [
        np.array([cc[0] + i - mc[0], cc[1] + j - mc[1]], dtype=np.float64)
        for i, j in (divmod(int(k), yc.shape[1]) for k in ks[np.argsort(-yc.ravel()[ks])][: _TIES - 1])
    ]
    best = None
    for st in starts:
        r = _climb(a, b, [int(min(max(round(f * st[k]), lo[k]), hi[k])) for k in range(2)], lo, hi, norm, circ0)
        if r is None:
            return full()
        if best is None or r[1][1, 1] > best[1][1, 1]:
            best = r
    s, y3 = best
    ef = find_peak(y3, max_shift=(1, 1), center=(s[0], s[1]), n_support=n_support if n_support else y3.size)
    if not np.isfinite(ef.shift).all():
        return full()
    p0 = ef.peak
    if s[0] in (lo[0], hi[0]) or s[1] in (lo[1], hi[1]):
        reason = f"{_BORDER} (shift {ef.shift.round(2).tolist()} cells)"
    else:
        reason = peak_reason(p0, ec.psr, ec.second_peak, min_peak, min_psr, max_second_peak)
    est = ShiftEstimate(not reason, reason, ef.shift, ef.cov, p0, ec.psr, ec.second_peak, ef.info_scale)
    return est, yc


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
    n_sup = int(np.count_nonzero(a != 0)) or None
    return find_peak(
        y, max_shift=max_shift, center=center, min_psr=min_psr, max_second_peak=max_second_peak, n_support=n_sup
    )


def _rotation_contrast(scores: NDArray[np.float64]) -> float:
    """``1 - median / max`` of the correlation scores over the rotations searched (0: every rotation alike).

    The median as ``np.median`` forms it (the middle value, or the mean of the two middle values of a partition),
    without its general-axis machinery; a NaN score gives 0, as before (the maximum is then NaN)."""
    sc = np.asarray(scores, dtype=np.float64).ravel()
    n = sc.size
    top = float(sc.max()) if n else 0.0
    if not top > 0:
        return 0.0
    k = n // 2
    if n % 2:
        med = float(np.partition(sc, k)[k])
    else:
        part = np.partition(sc, (k - 1, k))
        med = (float(part[k - 1]) + float(part[k])) / 2.0
    return 1.0 - med / top


def _erode(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Binary erosion by one pixel (3 x 3)."""
    import cv2

    return cv2.erode(np.ascontiguousarray(mask, dtype=np.bool_).view(np.uint8), _K3).view(bool)


def _content_box(img: NDArray[np.float32]) -> tuple[int, int, int, int]:
    """``(row0, row1, col0, col1)``: the half-open bounding box of the nonzero cells (a single-cell box at the
    origin when there are none)."""
    import cv2

    x, y, w, h = cv2.boundingRect(cv2.compare(img, 0.0, cv2.CMP_NE))
    return (y, y + max(h, 1), x, x + max(w, 1))


def _blur_radius(sigma: float) -> int:
    """Rows of periodic padding each side of :func:`_blur_polar`'s blur (its kernel's half width)."""
    return int(4.0 * sigma + 0.5)


def _blur_polar(
    img: NDArray[np.float32], sigma: float, name: str | None = None, pad: NDArray[np.float32] | None = None
) -> NDArray[np.float32]:
    """Gaussian blur (truncated at 4 sigma) periodic along axis 0 (bearing), zero beyond the ends of axis 1.

    With ``name`` the padded copy and the result live in scratch arrays of :data:`_WS` under that name. With
    ``pad``, ``img`` is its middle rows already (``pad[r : r + h]``, ``r`` of :func:`_blur_radius`; binned there):
    the wrapped rows are filled and ``pad`` blurred in place, the result its middle rows (the same values as the
    copy's: no copy, no second array).
    """
    import cv2

    r = _blur_radius(sigma)
    k = 2 * r + 1
    if not r:
        return cv2.GaussianBlur(img, (k, k), sigma, borderType=cv2.BORDER_CONSTANT)
    h = img.shape[0]
    shape = (h + 2 * r, img.shape[1])
    if (
        pad is not None
        and pad.shape == shape
        and r <= h
        and img.strides == pad.strides
        and img.ctypes.data == pad.ctypes.data + r * pad.strides[0]
    ):
        pad[:r] = pad[h : h + r]  # img[h - r :]
        pad[r + h :] = pad[r : 2 * r]  # img[:r]
        cv2.GaussianBlur(pad, (k, k), sigma, dst=pad, borderType=cv2.BORDER_CONSTANT)
        return pad[r : r + h]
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
    gaps = np.diff(np.concatenate((nz, nz[:1] + n)))  # gap after each nonzero row, circularly
    k = int(np.argmax(gaps))
    start = int(nz[(k + 1) % nz.size])  # the band starts after the largest gap
    length = int((nz[k] - start) % n) + 1
    if length + 2 * margin >= n:
        return None
    return np.arange(start - margin, start + length + margin) % n


def _polar_image(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    dphi: float,
    dr: float,
    n_r: int,
    motion: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> NDArray[np.float32]:
    """Weighted points binned on a (bearing, range) grid about the origin: ``(round(2 pi / dphi), n_r)``; with
    ``motion = (dx, dy, dyaw)`` the points are first moved by it (``p -> R p + t``). (numpy: its vectorised
    ``arctan2`` beats a compiled scalar loop, 1.2 against 1.6 ms for 31,000 points.)"""
    return _polar_bins(*polar_coords(x, y, motion), w, dphi=dphi, dr=dr, n_r=n_r)


def polar_coords(
    x: NDArray[np.floating], y: NDArray[np.floating], motion: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """Bearing ``atan2(y, x)`` and range ``sqrt(x^2 + y^2)`` of points, first moved by ``motion`` (``p -> R p + t``).

    Float64 or float32 points (1-D, both of one type) are moved and their ranges taken by compiled passes
    (:func:`~auvnav.sonar._kernels.move_points`, the numpy form's values; :func:`~auvnav.sonar._kernels.point_ranges`,
    within an ulp or two of ``np.hypot`` at a seventh of its cost), the bearings by numpy's vectorised ``arctan2``;
    the results in the points' type (float32: half the memory, and ``arctan2`` in single precision at about half
    the cost, its error some 1e-7 rad); other points by numpy, ranges by ``np.hypot``."""
    fast = (
        isinstance(x, np.ndarray)
        and isinstance(y, np.ndarray)
        and x.dtype == y.dtype
        and x.dtype in (np.float64, np.float32)
        and x.ndim == 1
    )
    cont = np.ascontiguousarray
    if motion != (0.0, 0.0, 0.0):
        c, s = math.cos(motion[2]), math.sin(motion[2])
        if fast:  # the moved points are temporaries: in scratch arrays (no fresh pages per call)
            dt = point_dtype(x, y)
            ox, oy = _WS.get("moved_x", x.shape, dt), _WS.get("moved_y", x.shape, dt)
            x, y = move_points(cont(x), cont(y), c, s, float(motion[0]), float(motion[1]), ox, oy)
        else:
            x, y = c * x - s * y + motion[0], s * x + c * y + motion[1]
    if fast:
        return np.arctan2(y, x), point_ranges(cont(x), cont(y))
    return np.arctan2(y, x), np.hypot(x, y)


def _polar_bins(
    phi: NDArray[np.float64],
    rng: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    dphi: float,
    dr: float,
    n_r: int,
    keep: NDArray[np.bool_] | None = None,
) -> NDArray[np.float32]:
    """:func:`_polar_image` from the points' bearings and ranges (:func:`polar_coords`); with ``keep``, of the
    points it marks only (the same as binning ``phi[keep], rng[keep], w[keep]``, without forming them)."""
    n_phi = int(round(2.0 * math.pi / dphi))
    cont = np.ascontiguousarray
    sel = _NO_KEEP if keep is None else cont(keep, np.bool_)
    dt = point_dtype(phi, rng, w)  # float32 points stay float32 (no float64 copies)
    # compiled: one pass, no temporaries (float32 sums in the points' order; np.bincount's to float32 rounding)
    return polar_bin(cont(phi, dt), cont(rng, dt), cont(w, dt), sel, float(dphi), float(dr), n_phi, int(n_r))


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
    if not (pa != 0).any() or not (b32 != 0).any():
        return GridMatch(False, "a grid is empty", nan3, np.full((3, 3), np.nan), 0.0, 0.0, 1.0)
    mphi = max(2, int(np.ceil(math.radians(max_rotation_deg) / dphi)))
    n_sup = cv2.countNonZero(pa)
    # a's polar spectrum serves both polar steps: one band of rows (periodic) wide enough for both windows
    # (the second is centred within mphi of the first's centre, with a half-width of 4)
    cphi0 = int(round(th0 / dphi))
    rows = _polar_band((pa != 0).any(axis=1), mphi + abs(cphi0) + 5)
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
