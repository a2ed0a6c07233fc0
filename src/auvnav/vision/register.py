"""One image pair through the whole Section II chain: LoG -> Harris -> NCC -> RANSAC homography.

:func:`detect_features` runs the per-image part once (so a sequence reuses each frame's features for two pairs);
:func:`register_features` the per-pair part; :func:`register_images` both. :func:`read_image` loads a file with a
one-line error for missing or non-image files.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import CameraSpec
from .config import VisionConfig
from .features import as_gray_float, harris_corners, harris_response, log_filter
from .homography import HomographyFailure, HomographyFit, estimate_homography
from .matching import Matches, match_ncc

__all__ = [
    "Features",
    "PairRegistration",
    "detect_features",
    "read_image",
    "register_features",
    "register_images",
    "undistort_points",
]


def read_image(path: str | Path, *, grey: bool = True) -> NDArray[np.uint8]:
    """Read an image file with OpenCV.

    Parameters
    ----------
    path : str or Path
        Image file (any format OpenCV reads: PNG, JPEG, TIFF, ...).
    grey : bool
        Return a single-channel (H, W) image (else BGR (H, W, 3)).

    Returns
    -------
    ndarray of uint8, shape (H, W) or (H, W, 3)

    Raises
    ------
    DataError
        The file is missing, is a folder, or is not an image OpenCV can decode.
    """
    p = Path(path)
    if not p.exists():
        raise DataError(f"{p}: image file not found")
    if not p.is_file():
        raise DataError(f"{p}: not a file (expected an image)")
    data = np.fromfile(p, dtype=np.uint8)
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # libtiff tag-order warnings are noise
    try:
        im = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR) if data.size else None
    finally:
        cv2.utils.logging.setLogLevel(level)
    if im is None:
        raise DataError(f"{p}: not an image OpenCV can decode ({data.size} bytes)")
    if im.dtype != np.uint8:
        im = cv2.normalize(im, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return im


def undistort_points(xy: NDArray, spec: CameraSpec) -> NDArray[np.float64]:
    """Remove the lens distortion of pixels (N, 2) (OpenCV model, ``spec.dist``): ideal pixels (N, 2) of ``spec.K``.

    Iterative inversion (``cv2.undistortPoints`` with 20 iterations down to 1e-9) so that it stays exact to well under a
    hundredth of a pixel at the image corners of moderately distorted lenses.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not np.any(spec.dist) or p.shape[0] == 0:
        return p.copy()
    K = spec.K
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)
    dist = np.asarray(spec.dist, dtype=np.float64)
    out = cv2.undistortPoints(p.reshape(-1, 1, 2), K, dist, R=None, P=K, criteria=crit)
    return out.reshape(-1, 2).astype(np.float64)


@dataclass(frozen=True, eq=False)
class Features:
    """Per-image output of the detector.

    Attributes
    ----------
    xy : ndarray, shape (M, 2)
        Corner positions (x, y), pixels, strongest first.
    strength : ndarray, shape (M,)
        Harris strength of each corner.
    image : ndarray of float32, shape (H, W)
        The image the NCC windows are taken from (LoG band-passed when the pre-filter is on).
    ms : float
        Time spent, milliseconds.
    raw : ndarray of uint8, shape (H, W), optional
        The grey input image (the invariant path detects its oriented keypoints there and warps it).
    mask : ndarray of bool, shape (H, W), optional
        The detection mask given.
    cache : dict
        Per-frame results computed on demand (the invariant path's oriented keypoints), so that a sequence
        computes them once per frame.
    """

    xy: NDArray[np.float64]
    strength: NDArray[np.float64]
    image: NDArray[np.float32]
    ms: float
    raw: NDArray[np.uint8] | None = None
    mask: NDArray[np.bool_] | None = None
    cache: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the image."""
        return (int(self.image.shape[0]), int(self.image.shape[1]))


@dataclass(frozen=True, eq=False)
class PairRegistration:
    """The result of registering image 1 to image 2.

    Attributes
    ----------
    features1, features2 : Features
    matches : Matches
        Putative NCC correspondences.
    fit : HomographyFit or HomographyFailure
        Truthy with ``fit.H_21`` (image-1 pixels to image-2 pixels), or falsy with ``fit.reason``.
    ms : float
        Wall time of the whole pair (both detections included when run by :func:`register_images`), ms.
    path : str
        Which matcher served the pair: ``"paper"`` (Harris + NCC, Section II) or ``"invariant"`` (oriented
        keypoints, :mod:`auvnav.vision.invariant`).
    tried : tuple of str
        The paths tried, in order (``("paper", "invariant")`` when the paper path declined under ``auto``).
    polish : str
        How the final correspondences were refined: ``"none"``, ``"lk"`` (Lucas-Kanade from the first fit's
        matches) or ``"warp"`` (NCC and Lucas-Kanade on image 2 warped by the first fit);
        :func:`auvnav.vision.invariant.polish_registration`.
    """

    features1: Features
    features2: Features
    matches: Matches
    fit: HomographyFit | HomographyFailure
    ms: float
    path: str = "paper"
    tried: tuple[str, ...] = ("paper",)
    polish: str = "none"

    def __bool__(self) -> bool:
        return bool(self.fit)

    @property
    def H_21(self) -> NDArray[np.float64] | None:
        """The homography, or None when the fit failed."""
        return self.fit.H_21

    @property
    def n_inliers(self) -> int:
        """Inlier count (0 on failure)."""
        return int(self.fit.inliers.sum()) if self.fit else 0

    def summary(self) -> dict[str, object]:
        """JSON-ready summary: H (3x3 list or None), putative, inliers, ms, and the failure reason if any."""
        out: dict[str, object] = {
            "H": None if self.fit.H_21 is None else np.asarray(self.fit.H_21).tolist(),
            "putative": len(self.matches),
            "inliers": self.n_inliers,
            "ms": round(self.ms, 3),
            "corners": [len(self.features1), len(self.features2)],
            "path": self.path,
            "tried": list(self.tried),
            "polish": self.polish,
        }
        if isinstance(self.fit, HomographyFit):
            out["rms_px"] = round(self.fit.report.rms_px, 4)
            out["trials"] = self.fit.report.trials
        else:
            out["reason"] = self.fit.reason
        return out


def _border(cfg: VisionConfig) -> int:
    """Corners nearer the border than the filters' reach see reflected pixels: drop them."""
    reach = math.ceil(3.0 * cfg.harris_window_sigma_px) + 1
    if cfg.prefilter:
        reach += math.ceil(4.0 * cfg.log_sigma_px)
    return max(cfg.border_px, cfg.ncc_half_window_px + 1, reach)


def detect_features(image: NDArray, config: VisionConfig | None = None, *, mask: NDArray | None = None) -> Features:
    """LoG pre-filter (optional) and Harris corners of one image (paper Sections II-A, II-B).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        The image.
    config : VisionConfig, optional
        Pipeline settings (defaults when omitted).
    mask : ndarray of bool, shape (H, W), optional
        True where corners may be detected.

    Returns
    -------
    Features
    """
    cfg = config or VisionConfig()
    t0 = time.perf_counter()
    im = np.asarray(image)
    if im.ndim != 2 or im.dtype not in (np.uint8, np.float32) or min(im.shape) < 8:
        im = as_gray_float(im)  # converts colour/other dtypes, or raises the one-line error
    elif im.dtype == np.float32 and not np.isfinite(im).all():
        raise DataError("image: NaN or infinite pixel values", field="image")
    if im.dtype != np.uint8:
        peak = float(np.abs(im).max())
        if peak > 1e4:  # the Harris products would overflow float32: rescale (every step is gain-invariant)
            im = im * np.float32(255.0 / peak)
    filt = log_filter(im, sigma=cfg.log_sigma_px) if cfg.prefilter else as_gray_float(im)
    R = harris_response(filt, k=cfg.harris_k, window_sigma=cfg.harris_window_sigma_px)
    xy, s = harris_corners(
        filt,
        max_corners=cfg.max_corners,
        nms_radius=cfg.nms_radius_px,
        threshold_rel=cfg.threshold_rel,
        grid=cfg.grid,
        border=_border(cfg),
        subpixel=cfg.subpixel,
        mask=mask,
        response=R,
    )
    m = None if mask is None else np.asarray(mask, dtype=bool)
    return Features(xy=xy, strength=s, image=filt, ms=1e3 * (time.perf_counter() - t0), raw=_grey_u8(im), mask=m)


def _grey_u8(im: NDArray) -> NDArray[np.uint8]:
    """The detector's grey input as uint8 (kept as is when it is one; else 0-255 values rounded, or stretched)."""
    if im.dtype == np.uint8:
        return im
    lo, hi = float(im.min()), float(im.max())
    if lo >= 0.0 and hi <= 255.0:
        return np.rint(im).astype(np.uint8)
    return cv2.normalize(im, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _match_and_fit(
    f1: Features,
    f2: Features,
    cfg: VisionConfig,
    bound: float,
    predicted_H: NDArray | None,
    camera: CameraSpec | None,
    rng: int | np.random.Generator | None,
) -> tuple[Matches, HomographyFit | HomographyFailure]:
    m = match_ncc(
        f1.image,
        f1.xy,
        f2.image,
        f2.xy,
        half_window=cfg.ncc_half_window_px,
        max_disparity=bound,
        min_score=cfg.min_ncc,
        predicted_H=predicted_H,
        subpixel=cfg.ncc_subpixel,
    )
    if camera is not None and np.any(camera.dist) and len(m):
        m = Matches(m.idx1, m.idx2, undistort_points(m.xy1, camera), undistort_points(m.xy2, camera), m.score)
    if len(m) == 0:
        return m, HomographyFailure(
            f"no putative matches (no corners, or none correlated within the {bound:g} px disparity bound)", 0
        )
    fit = estimate_homography(
        m.xy1,
        m.xy2,
        sigma=cfg.sigma_px,
        max_trials=cfg.max_trials,
        confidence=cfg.confidence,
        refine=cfg.refine,
        min_inliers=cfg.min_inliers,
        rng=rng,
    )
    if fit and fit.report.inlier_ratio < cfg.min_inlier_ratio:
        fit = HomographyFailure(
            f"only {fit.report.n_inliers} of {fit.report.n_points} putative matches are inliers "
            f"(ratio {fit.report.inlier_ratio:.2f} < vision.min_inlier_ratio {cfg.min_inlier_ratio:g})",
            fit.report.n_points,
            fit.report.trials,
        )
    return m, fit


def register_features(
    f1: Features,
    f2: Features,
    config: VisionConfig | None = None,
    *,
    rng: int | np.random.Generator | None = None,
    predicted_H: NDArray | None = None,
    camera: CameraSpec | None = None,
) -> PairRegistration:
    """NCC matching and the robust homography between two detected frames (paper Sections II-C, II-D).

    Parameters
    ----------
    f1, f2 : Features
        From :func:`detect_features`.
    config : VisionConfig, optional
    rng : int or Generator, optional
        RANSAC sampler seed or generator (``config.seed`` when omitted).
    predicted_H : ndarray, shape (3, 3), optional
        Prior ``H_21`` centring the disparity search.
    camera : CameraSpec, optional
        When given (with a non-zero ``dist``), the matched pixels are undistorted before the homography is fitted:
        ``matches.xy1/xy2`` and ``H_21`` are then in *undistorted* pixels of ``camera.K`` (a homography holds
        only there).

    Returns
    -------
    PairRegistration
        ``ms`` counts the matching and estimation only. A fit whose inlier ratio is below
        ``config.min_inlier_ratio`` counts as failed; a failed pair is retried once with the disparity bound
        multiplied by ``config.retry_disparity_factor`` (large motions between frames).
    """
    cfg = config or VisionConfig()
    t0 = time.perf_counter()
    seed = cfg.seed if rng is None else rng
    m, fit = _match_and_fit(f1, f2, cfg, cfg.max_disparity_px, predicted_H, camera, seed)
    if not fit and cfg.retry_disparity_factor > 1.0:
        m2, fit2 = _match_and_fit(
            f1, f2, cfg, cfg.max_disparity_px * cfg.retry_disparity_factor, predicted_H, camera, seed
        )
        if fit2:
            m, fit = m2, fit2
    return PairRegistration(f1, f2, m, fit, 1e3 * (time.perf_counter() - t0))


def register_images(
    image1: NDArray,
    image2: NDArray,
    config: VisionConfig | None = None,
    *,
    mask1: NDArray | None = None,
    mask2: NDArray | None = None,
    rng: int | np.random.Generator | None = None,
    camera: CameraSpec | None = None,
    predicted_rotation_rad: float | None = None,
) -> PairRegistration:
    """Register image 1 to image 2: the homography ``H_21`` from two images, by the ``[vision] matcher`` rule.

    ``matcher = "paper"`` is the chain of paper Section II (LoG, Harris, NCC, RANSAC); ``"invariant"`` and
    ``"auto"`` (the default: the paper chain first) are :func:`auvnav.vision.invariant.register_pair`'s.

    Parameters
    ----------
    image1, image2 : ndarray, shape (H, W) or (H, W, 3)
        The two frames.
    config : VisionConfig, optional
    mask1, mask2 : ndarray of bool, shape (H, W), optional
        Where corners may be detected in each image.
    rng : int or Generator, optional
        RANSAC seed (``config.seed`` when omitted).
    camera : CameraSpec, optional
        Undistort the matches first (see :func:`register_features`).
    predicted_rotation_rad : float, optional
        Prior heading change between the frames (``auto``: beyond the paper path's reach, the invariant path).

    Returns
    -------
    PairRegistration
        Falsy (``fit.reason`` set) when no homography could be found; ``ms`` is the whole pipeline.
    """
    from .invariant import register_pair  # (it builds on this module)

    t0 = time.perf_counter()
    f1 = detect_features(image1, config, mask=mask1)
    f2 = detect_features(image2, config, mask=mask2)
    r = register_pair(f1, f2, config, rng=rng, camera=camera, predicted_rotation_rad=predicted_rotation_rad)
    return PairRegistration(f1, f2, r.matches, r.fit, 1e3 * (time.perf_counter() - t0), r.path, r.tried, r.polish)
