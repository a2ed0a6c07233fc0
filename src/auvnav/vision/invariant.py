"""Rotation- and scale-invariant registration of an image pair (beyond the paper), and the matcher choice.

The paper's chain (Harris corners matched by NCC in axis-aligned windows, Section II-C) is fast and precise between
consecutive frames, but its windows neither turn nor scale: past about 25 deg of in-plane rotation or a scale
change of about 1.4 it finds no homography (``docs/vision.md``, Limits). Loop closures across the opposite lanes of
a survey (180 deg) and a vehicle that turns between two frames need an invariant matcher. This one works in two
stages:

1. **Coarse**: ORB keypoints (FAST corners on an image pyramid, each with an orientation from the intensity
   centroid and a rotated BRIEF descriptor; Rublee et al., ICCV 2011, OpenCV's implementation) in both images;
   Hamming nearest neighbours kept when they pass Lowe's ratio test (Lowe, IJCV 2004, Sec. 7.1) and are mutual
   best matches; the project's RANSAC/DLT/LM (:func:`~auvnav.vision.homography.estimate_homography`, symmetric
   transfer error) with a wider threshold (ORB's keypoints lie on pyramid levels, to about a pixel of the level).
2. **Fine**: image 2 is warped into image 1's frame by the coarse homography (low-passed first when the warp
   shrinks it), so that what is left between the two is a small residual motion without rotation or scale: the
   paper's own Harris + NCC + RANSAC chain registers that, and the correspondences, mapped back into image 2 by the
   coarse homography, are fitted once more in the original pixels (symmetric transfer error, LM). The fine stage
   gives the paper path's sub-pixel precision at any rotation and scale; when it declines, the coarse fit stands.

Either way the result is a :class:`~auvnav.vision.register.PairRegistration` whose matches are real pixel
correspondences in the two images (so the ego-motion and its covariance come out as for the paper path).

:func:`register_pair` applies the ``[vision] matcher`` rule: ``"paper"``, ``"invariant"``, or ``"auto"`` (the
default): the paper path first, the invariant path when the paper path declines, when its homography turns or
scales the image more than the paper path can match (a false registration), or directly when the prior (a
predicted homography or a predicted rotation) is beyond the paper path's reach. The path that served the pair is
``PairRegistration.path``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from ..types import CameraSpec
from .config import VisionConfig
from .homography import (
    CHI2_2DOF_95,
    FitReport,
    HomographyFailure,
    HomographyFit,
    apply_homography,
    dlt_homography,
    estimate_homography,
    refine_homography,
    symmetric_transfer_error,
)
from .matching import Matches
from .register import Features, PairRegistration, detect_features, register_features, undistort_points

__all__ = [
    "OrientedFeatures",
    "detect_oriented",
    "lk_refine",
    "match_descriptors",
    "polish_registration",
    "homography_rotation_scale",
    "register_invariant",
    "register_pair",
]

F64 = NDArray[np.float64]
FINE_CORNERS_FACTOR = 1  # the warp stage takes this many times vision.max_corners (module constant, measured)
_COARSE_ALONE = 20  # a coarse fit with fewer inliers stands only when the fine stage confirms it
_LK_MAX_POINTS = 250  # Lucas-Kanade polish of consecutive frames: at most this many inliers (time)


@dataclass(frozen=True, eq=False)
class OrientedFeatures:
    """Oriented keypoints of one image.

    Attributes
    ----------
    xy : ndarray, shape (M, 2)
        Keypoint positions (x, y), pixels of the full-resolution image.
    angle : ndarray, shape (M,)
        Orientation, degrees (OpenCV's convention).
    size : ndarray, shape (M,)
        Diameter of the keypoint's neighbourhood at its pyramid level, pixels of the full image.
    descriptors : ndarray of uint8, shape (M, 32)
        Rotated BRIEF descriptors (256 bits).
    ms : float
        Detection time, ms.
    """

    xy: F64
    angle: F64
    size: F64
    descriptors: NDArray[np.uint8]
    ms: float

    def __len__(self) -> int:
        return int(self.xy.shape[0])


def _contrast(raw: NDArray[np.uint8], cfg: VisionConfig) -> NDArray[np.uint8]:
    """The optional contrast correction before the invariant detection (``vision.contrast``)."""
    if cfg.contrast == "clahe":
        clahe = cv2.createCLAHE(clipLimit=cfg.clahe_clip, tileGridSize=(8, 8))
        return clahe.apply(raw)
    if cfg.contrast == "flatfield":
        # divide by a wide low-pass (the light cone's fall-off), then stretch back to 0-255
        f = raw.astype(np.float32)
        h, w = raw.shape
        small = cv2.resize(f, (max(w // 8, 1), max(h // 8, 1)), interpolation=cv2.INTER_AREA)
        bg = cv2.resize(cv2.GaussianBlur(small, (0, 0), max(h, w) / 64.0), (w, h), interpolation=cv2.INTER_LINEAR)
        g = f / (bg + 1.0)
        return cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return raw


def detect_oriented(
    image: NDArray[np.uint8], config: VisionConfig | None = None, *, mask: NDArray | None = None
) -> OrientedFeatures:
    """ORB keypoints with orientation, scale and descriptors of a grey uint8 image (stage 1, module docstring).

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W)
        The grey image.
    config : VisionConfig, optional
        ``invariant_features`` (keypoints kept), ``contrast`` (correction first).
    mask : ndarray of bool, shape (H, W), optional
        True where keypoints may be detected.

    Returns
    -------
    OrientedFeatures
    """
    cfg = config or VisionConfig()
    t0 = time.perf_counter()
    im = _contrast(np.ascontiguousarray(image, dtype=np.uint8), cfg)
    orb = cv2.ORB_create(
        nfeatures=cfg.invariant_features, scaleFactor=1.2, nlevels=8, edgeThreshold=19, patchSize=19, fastThreshold=7
    )
    m8 = None if mask is None else np.asarray(mask, dtype=np.uint8) * 255
    kps, desc = orb.detectAndCompute(im, m8)
    if desc is None or not kps:
        z = np.zeros((0, 2))
        return OrientedFeatures(z, np.zeros(0), np.zeros(0), np.zeros((0, 32), np.uint8), 0.0)
    xy = np.array([k.pt for k in kps], dtype=np.float64)
    ang = np.array([k.angle for k in kps], dtype=np.float64)
    size = np.array([k.size for k in kps], dtype=np.float64)
    return OrientedFeatures(xy, ang, size, desc, 1e3 * (time.perf_counter() - t0))


def match_descriptors(
    d1: NDArray[np.uint8], d2: NDArray[np.uint8], *, ratio: float = 0.85, mutual: bool = True
) -> tuple[NDArray[np.int64], NDArray[np.int64], F64]:
    """Hamming nearest neighbours passing Lowe's ratio test and (optionally) the mutual check.

    Parameters
    ----------
    d1, d2 : ndarray of uint8, shape (M1, 32), (M2, 32)
        Binary descriptors.
    ratio : float
        A match is kept when its distance is below ``ratio`` times the second-nearest's.
    mutual : bool
        Keep only pairs that are each other's nearest neighbour.

    Returns
    -------
    idx1, idx2 : ndarray of int64, shape (K,)
        Indices of the matched descriptors.
    dist : ndarray, shape (K,)
        Hamming distances.
    """
    e = np.zeros(0, np.int64)
    if len(d1) < 2 or len(d2) < 2:
        return e, e, np.zeros(0)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(d1, d2, k=2)
    i1, i2, dd = [], [], []
    for pair in knn:
        if len(pair) < 2:
            continue
        a, b = pair
        if a.distance < ratio * b.distance:
            i1.append(a.queryIdx)
            i2.append(a.trainIdx)
            dd.append(a.distance)
    idx1, idx2, dist = np.array(i1, np.int64), np.array(i2, np.int64), np.array(dd, np.float64)
    if mutual and idx1.size:
        back = bf.match(d2, d1)
        best_back = np.full(len(d2), -1, np.int64)
        for m in back:
            best_back[m.queryIdx] = m.trainIdx
        keep = best_back[idx2] == idx1
        idx1, idx2, dist = idx1[keep], idx2[keep], dist[keep]
    return idx1, idx2, dist


def homography_rotation_scale(H_21: NDArray, shape: tuple[int, int]) -> tuple[float, float]:
    """In-plane rotation (rad) and scale of the similarity closest to ``H_21`` over the image centre's neighbourhood.

    The Jacobian of ``H_21`` at the image centre, ``A``, is split into its closest similarity: rotation
    ``atan2(a21 - a12, a11 + a22)``, scale ``sqrt(|det A|)``. Used to decide whether the paper path can match the
    pair (its windows neither turn nor scale).
    """
    H = np.asarray(H_21, dtype=np.float64)
    h, w = shape
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0, 1.0])
    q = H @ c
    if abs(q[2]) < 1e-12:
        return math.pi, math.inf
    p = q[:2] / q[2]
    A = (H[:2, :2] - np.outer(p, H[2, :2])) / q[2]
    rot = math.atan2(A[1, 0] - A[0, 1], A[0, 0] + A[1, 1])
    return rot, math.sqrt(abs(float(np.linalg.det(A))))


def _oriented(f: Features, cfg: VisionConfig) -> OrientedFeatures:
    key = ("oriented", cfg.invariant_features, cfg.contrast, cfg.clahe_clip)
    if key not in f.cache:
        if f.raw is None:
            raise ValueError("Features without the raw image: detect them with detect_features")
        f.cache[key] = detect_oriented(f.raw, cfg, mask=f.mask)
    return f.cache[key]


def _failure(f1: Features, f2: Features, reason: str, n: int, t0: float) -> PairRegistration:
    e = np.zeros(0, np.int64)
    z = np.zeros((0, 2))
    fit = HomographyFailure(reason, n)
    return PairRegistration(
        f1,
        f2,
        Matches(e, e, z, z, np.zeros(0)),
        fit,
        1e3 * (time.perf_counter() - t0),
        "invariant",
        ("invariant",),
    )


def register_invariant(
    f1: Features,
    f2: Features,
    config: VisionConfig | None = None,
    *,
    rng: int | np.random.Generator | None = None,
    camera: CameraSpec | None = None,
) -> PairRegistration:
    """Register two detected frames with the invariant path (module docstring: coarse ORB stage, fine NCC stage).

    Parameters
    ----------
    f1, f2 : Features
        From :func:`~auvnav.vision.register.detect_features` (their ``raw`` images are used).
    config : VisionConfig, optional
    rng : int or Generator, optional
        RANSAC seed (``config.seed`` when omitted).
    camera : CameraSpec, optional
        With lens distortion, the final correspondences are undistorted before the last fit, so ``H_21`` is in
        ideal pixels (as for the paper path).

    Returns
    -------
    PairRegistration
        ``path = "invariant"``; ``matches`` are the fine stage's correspondences (image-1 and image-2 pixels), or the
        coarse ORB matches when the fine stage declined; falsy with ``fit.reason`` when no homography was found.
    """
    cfg = config or VisionConfig()
    t0 = time.perf_counter()
    seed = cfg.seed if rng is None else rng
    o1, o2 = _oriented(f1, cfg), _oriented(f2, cfg)
    i1, i2, dist = match_descriptors(o1.descriptors, o2.descriptors, ratio=cfg.invariant_ratio, mutual=True)
    if i1.size < 4:
        return _failure(f1, f2, f"only {i1.size} oriented keypoint matches pass the ratio and mutual tests", 0, t0)
    a, b = o1.xy[i1], o2.xy[i2]
    coarse = estimate_homography(
        a,
        b,
        sigma=cfg.invariant_sigma_px,
        max_trials=cfg.invariant_max_trials,
        confidence=cfg.confidence,
        refine=cfg.refine,
        min_inliers=cfg.min_inliers,
        rng=seed,
    )
    if coarse and coarse.report.inlier_ratio < cfg.min_inlier_ratio:
        coarse = HomographyFailure(
            f"only {coarse.report.n_inliers} of {coarse.report.n_points} oriented matches are inliers "
            f"(ratio {coarse.report.inlier_ratio:.2f} < vision.min_inlier_ratio {cfg.min_inlier_ratio:g})",
            coarse.report.n_points,
            coarse.report.trials,
        )
    if coarse and _mirrored(coarse.H_21, f1.shape):
        coarse = HomographyFailure(
            "the oriented matches fit a mirror image (a view of the floor cannot be), not a homography of this floor",
            coarse.report.n_points,
            coarse.report.trials,
        )
    coarse_m = Matches(i1, i2, a, b, -dist)

    def done(m: Matches, fit: HomographyFit | HomographyFailure, polish: str) -> PairRegistration:
        ms = 1e3 * (time.perf_counter() - t0)
        return PairRegistration(f1, f2, m, fit, ms, "invariant", ("invariant",), polish)

    if not coarse:
        return done(coarse_m, coarse, "none")
    inl = coarse.inliers
    fine = polish_registration(f1, f2, a[inl], b[inl], cfg, rng=seed, camera=camera, force_warp=True)
    if fine is not None:
        return done(*fine)
    if coarse.report.n_inliers < _COARSE_ALONE:
        fail = HomographyFailure(
            f"{coarse.report.n_inliers} oriented keypoint inliers (fewer than {_COARSE_ALONE}) and the fine NCC stage "
            "on the warped pair declined",
            coarse.report.n_points,
            coarse.report.trials,
        )
        return done(coarse_m, fail, "none")
    if camera is not None and np.any(camera.dist):
        ua, ub = undistort_points(a, camera), undistort_points(b, camera)
        coarse_m = Matches(i1, i2, ua, ub, -dist)
        refit = estimate_homography(
            ua, ub, sigma=cfg.invariant_sigma_px, max_trials=cfg.invariant_max_trials, confidence=cfg.confidence,
            refine=cfg.refine, min_inliers=cfg.min_inliers, rng=seed,
        )  # fmt: skip
        coarse = refit if refit else coarse
    return done(coarse_m, coarse, "none")


def _mirrored(H: F64, shape: tuple[int, int]) -> bool:
    """Whether ``H`` reverses orientation at the image centre (negative Jacobian determinant)."""
    h, w = shape
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0, 1.0])
    q = H @ c
    p = q[:2] / q[2]
    A = (H[:2, :2] - np.outer(p, H[2, :2])) / q[2]
    return bool(np.linalg.det(A) <= 0.0)


def _near_translation(H: F64, shape: tuple[int, int], tol: float = 0.05) -> bool:
    """Whether ``H`` is locally a translation everywhere in the image (Jacobian within ``tol`` of the identity)."""
    h, w = shape
    for x, y in ((0.0, 0.0), (w - 1.0, 0.0), (w - 1.0, h - 1.0), (0.0, h - 1.0), ((w - 1) / 2.0, (h - 1) / 2.0)):
        q = H @ np.array([x, y, 1.0])
        if abs(q[2]) < 1e-12:
            return False
        p = q[:2] / q[2]
        A = (H[:2, :2] - np.outer(p, H[2, :2])) / q[2]
        a, b, c, d = A[0, 0] - 1.0, A[0, 1], A[1, 0], A[1, 1] - 1.0
        # spectral norm of the 2 x 2 (A - I) in closed form: s^2 = (F + sqrt(F^2 - 4 det^2)) / 2, F = |A - I|_F^2
        f = a * a + b * b + c * c + d * d
        det = a * d - b * c
        if 0.5 * (f + math.sqrt(max(f * f - 4.0 * det * det, 0.0))) > tol * tol:
            return False
    return True


def _bandpass_u8(f: Features) -> NDArray[np.uint8]:
    key = ("bandpass_u8",)
    if key not in f.cache:
        f.cache[key] = _u8_bandpass(f.image)
    return f.cache[key]


def polish_registration(
    f1: Features,
    f2: Features,
    xy1: NDArray,
    xy2: NDArray,
    config: VisionConfig | None = None,
    *,
    rng: int | np.random.Generator | None = None,
    camera: CameraSpec | None = None,
    force_warp: bool = False,
    first_H: NDArray | None = None,
) -> tuple[Matches, HomographyFit, str] | None:
    """Sub-pixel correspondences and the final fit from a first fit's inliers (raw, distorted pixels).

    When the first fit is locally a translation everywhere (consecutive frames), each inlier's image-2 position is
    refined by Lucas-Kanade (:func:`lk_refine`) from where it is. Otherwise (rotation, scale, perspective: the
    windows would not overlap like for like) image 2 is warped into image 1's frame by the first fit (low-passed
    first when the warp shrinks it), the paper chain (Harris + NCC + RANSAC) matches image 1 with the warped image
    in a small disparity window, Lucas-Kanade refines those matches, and they are mapped back into image 2. The
    correspondences are then undistorted (with ``camera``) and fitted by the project's RANSAC/DLT/LM.

    ``first_H``, when given, is the first fit's homography between these very pixels (the DLT on ``xy1``/``xy2``
    that the paper path's refit loop ended with); else that DLT is computed here.

    Returns
    -------
    (Matches, HomographyFit, how) or None
        ``how`` is ``"lk"`` or ``"warp"``; None when the polish declined (the caller keeps the first fit).
    """
    cfg = config or VisionConfig()
    seed = cfg.seed if rng is None else rng
    a = np.asarray(xy1, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(xy2, dtype=np.float64).reshape(-1, 2)
    if a.shape[0] < 4:
        return None
    Hd = dlt_homography(a, b) if first_H is None else np.asarray(first_H, dtype=np.float64)
    if not np.all(np.isfinite(Hd)):
        return None
    if not force_warp and _near_translation(Hd, f1.shape):
        if a.shape[0] > _LK_MAX_POINTS:  # an even subset of the (strongest-first, grid-spread) inliers
            keep = np.linspace(0, a.shape[0] - 1, _LK_MAX_POINTS).round().astype(np.int64)
            a, b = a[keep], b[keep]
        b2, ok = lk_refine(_bandpass_u8(f1), _bandpass_u8(f2), a, b, half_window=cfg.ncc_half_window_px + 2)
        p1, p2 = a[ok], b2[ok]
        idx = np.flatnonzero(ok).astype(np.int64)
        if camera is not None and np.any(camera.dist):
            p1, p2 = undistort_points(p1, camera), undistort_points(p2, camera)
        # the first fit's inliers, moved by LK: no new outliers to sample away, so DLT + LM on them directly
        fit_lk = _fit_all(p1, p2, cfg)
        if fit_lk is None:
            return None
        return Matches(idx, idx, p1, p2, np.ones(idx.size)), fit_lk, "lk"
    else:
        out = _warp_stage(f1, f2, Hd, cfg, seed)
        if out is None:
            return None
        p1, p2, idx, score = out
        how = "warp"
    if camera is not None and np.any(camera.dist):
        p1, p2 = undistort_points(p1, camera), undistort_points(p2, camera)
    if p1.shape[0] < max(cfg.min_inliers, 4):
        return None
    fit = estimate_homography(
        p1,
        p2,
        sigma=cfg.sigma_px,
        max_trials=cfg.max_trials,
        confidence=cfg.confidence,
        refine=cfg.refine,
        min_inliers=cfg.min_inliers,
        rng=seed,
    )
    if not isinstance(fit, HomographyFit):
        return None
    return Matches(idx, idx, p1, p2, score), fit, how


def _fit_all(p1: F64, p2: F64, cfg: VisionConfig) -> HomographyFit | None:
    """DLT + LM (symmetric transfer error) on correspondences that are inliers already; the threshold drops the
    few that the refinement moved away, and the fit is redone once without them."""
    need = max(cfg.min_inliers, 4)
    if p1.shape[0] < need:
        return None
    t = math.sqrt(CHI2_2DOF_95) * cfg.sigma_px
    mask = np.ones(p1.shape[0], bool)
    H = None
    refined = False
    for _ in range(2):
        if mask.sum() < need:
            return None
        H = dlt_homography(p1[mask], p2[mask])
        refined = False
        if cfg.refine and mask.sum() >= 5:
            Hr, c0, c1 = refine_homography(H, p1[mask], p2[mask])
            if np.all(np.isfinite(Hr)) and c1 <= c0:
                H, refined = Hr, True
        d2 = symmetric_transfer_error(H, p1, p2)
        new = d2 < t * t
        if np.array_equal(new, mask):
            break
        mask = new
    assert H is not None
    k = int(mask.sum())
    if k < need:
        return None
    err = np.sqrt(d2)
    rep = FitReport(p1.shape[0], k, 0, 0, t, float(np.sqrt(np.mean(d2[mask]))), refined)
    mask.setflags(write=False)
    err.setflags(write=False)
    return HomographyFit(H_21=H, inliers=mask, errors_px=err, report=rep)


def _warp_stage(
    f1: Features, f2: Features, Hc: F64, cfg: VisionConfig, seed: int | np.random.Generator
) -> tuple[F64, F64, NDArray[np.int64], F64] | None:
    """The paper chain on the pair warped by ``Hc`` into one frame, then LK; None if it fails.

    The pair is matched in the frame of the image that sees the floor larger (image 2 warped into image 1's frame
    when ``Hc`` shrinks, image 1 into image 2's when it enlarges): the overlap then fills more of that frame, so
    more corners are matched, at the finer of the two resolutions (measured on planted scale changes of 1.3 and
    1.6: about 10 times smaller corner errors than warping the other way).
    """
    _, s = homography_rotation_scale(Hc, f1.shape)
    if s > 1.0:
        Hi = np.linalg.inv(Hc)
        out = _warp_into(f2, f1, Hi / Hi[2, 2], cfg, seed)
        if out is None:
            return None
        xy2, xy1, i2, score = out
        return xy1, xy2, i2, score
    return _warp_into(f1, f2, Hc, cfg, seed)


def _warp_into(
    f1: Features, f2: Features, Hc: F64, cfg: VisionConfig, seed: int | np.random.Generator
) -> tuple[F64, F64, NDArray[np.int64], F64] | None:
    """Image 2 warped into image 1's frame by ``Hc`` (image 1 -> image 2), matched with image 1; xy in both images."""
    assert f2.raw is not None
    h, w = f1.shape
    h2, w2 = f2.shape
    _, s = homography_rotation_scale(Hc, (h, w))
    src = f2.raw
    if s > 1.15:  # the warp shrinks image 2 by about s: low-pass it first (no aliasing)
        src = cv2.GaussianBlur(src, (0, 0), 0.5 * math.sqrt(s * s - 1.0))
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(src, Hc, (w, h), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    inside = np.full((h2, w2), 255, np.uint8) if f2.mask is None else f2.mask.astype(np.uint8) * 255
    valid = cv2.warpPerspective(inside, Hc, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
    valid = cv2.erode(valid, np.ones((5, 5), np.uint8)) > 0
    if f1.mask is not None:
        valid &= f1.mask
    if valid.sum() < 0.05 * h * w:
        return None
    fcfg = cfg.model_copy(
        update={
            "retry_disparity_factor": 1.0,
            "max_disparity_px": cfg.invariant_fine_disparity_px,
            "max_corners": FINE_CORNERS_FACTOR * cfg.max_corners,
        }
    )
    fw = detect_features(warped, fcfg, mask=valid)
    reg = register_features(f1, fw, fcfg, rng=seed)
    if not reg:
        return None
    inl = reg.fit.inliers
    i1 = reg.matches.idx1[inl]
    xy1 = f1.xy[i1]
    xy2w, ok = lk_refine(
        _bandpass_u8(f1), _bandpass_u8(fw), xy1, fw.xy[reg.matches.idx2[inl]], half_window=cfg.ncc_half_window_px + 2
    )
    xy2 = apply_homography(Hc, xy2w)
    ok &= np.isfinite(xy2).all(axis=1)
    return xy1[ok], xy2[ok], i1[ok], reg.matches.score[inl][ok]


_ENVELOPE_SIGMA_PX = 16.0
"""Gaussian sigma of the local contrast envelope of :func:`_u8_bandpass`, px: about twice the LK window (15 px), far
below the scale on which the lamps' illumination changes (hundreds of px)."""
_ENVELOPE_DOWNSAMPLE = 4


def _u8_bandpass(img: NDArray[np.float32]) -> NDArray[np.uint8]:
    """A band-passed float image as uint8 about 128, divided by its *local* contrast envelope (gain-invariant).

    The envelope is ``sqrt(G * img^2)`` (Gaussian ``_ENVELOPE_SIGMA_PX``) plus a twentieth of the global spread (so
    that a textureless patch's noise is not blown up). A camera's lamps light the floor with a pattern fixed in the
    image (cone and ``1/d^2`` fall-off, :mod:`auvnav.sim.camera`), so the band-passed texture is multiplied by a
    smooth gain ``g(x)`` that does not move with the floor. Lucas-Kanade (a window's sum of squared differences)
    is biased by a gain *ratio* that varies across its window: after the warp stage's coarse warp the two images'
    gains differ by ``g(H x) / g(x)``, whose gradient grows with the turn, and a global normalisation left the
    camera's yaw increments reading ``+2.4e-4`` of the turn too large on the simulated pool (docs/benchmarks.md,
    "The camera yaw-rate scale", 15q). Divided by the local envelope, a smooth gain cancels in both images.
    """
    _, sd = cv2.meanStdDev(img)
    s = float(sd[0, 0]) or 1.0
    h, w = img.shape[:2]
    f = _ENVELOPE_DOWNSAMPLE
    # the envelope is smooth: the blur on a 1/4-size image (sigma / 4), interpolated back, costs a tenth as much
    small = cv2.resize(img * img, (max(w // f, 1), max(h // f, 1)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), _ENVELOPE_SIGMA_PX / f)
    env = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    cv2.sqrt(env, dst=env)
    env += np.float32(0.05 * s)
    g = img / env
    return cv2.addWeighted(g, 24.0, g, 0.0, 128.0, dtype=cv2.CV_8U)  # saturating: 128 + 24 g, clipped to 0-255


def lk_refine(
    image1: NDArray[np.uint8], image2: NDArray[np.uint8], xy1: NDArray, xy2: NDArray, *, half_window: int = 7
) -> tuple[F64, NDArray[np.bool_]]:
    """Sub-pixel positions in image 2 of the image-1 points by Lucas-Kanade (translation of a window), from ``xy2``.

    Lucas & Kanade (1981): the window around ``xy1`` in image 1 is moved over image 2, starting at ``xy2``, by
    Gauss-Newton steps on the intensity differences (OpenCV's ``calcOpticalFlowPyrLK``, one pyramid level). Valid
    only when the two images are related by about a translation locally (after the coarse warp). Pass band-passed
    images (the LoG of :func:`~auvnav.vision.features.log_filter` as uint8 about 128, scaled by its own spread:
    ``_u8_bandpass``), so that a brightness gain does not bias it.

    Returns
    -------
    xy2 : ndarray, shape (N, 2)
        Refined positions (the starting ones where the tracking failed or moved more than 2 px).
    ok : ndarray of bool, shape (N,)
        Where the refinement succeeded.
    """
    p1 = np.ascontiguousarray(xy1, dtype=np.float32).reshape(-1, 1, 2)
    p2 = np.ascontiguousarray(xy2, dtype=np.float32).reshape(-1, 1, 2)
    if p1.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    win = 2 * int(half_window) + 1
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.003)
    out, st, _ = cv2.calcOpticalFlowPyrLK(
        image1, image2, p1, p2.copy(), winSize=(win, win), maxLevel=0, criteria=crit,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    q = out.reshape(-1, 2).astype(np.float64)
    x2 = np.asarray(xy2, dtype=np.float64).reshape(-1, 2)
    ok = (st.ravel() == 1) & np.isfinite(q).all(axis=1) & (np.hypot(*(q - x2).T) <= 2.0)
    return np.where(ok[:, None], q, x2), ok


def _beyond_reach(H: NDArray | None, shape: tuple[int, int], cfg: VisionConfig) -> bool:
    if H is None or not np.all(np.isfinite(H)):
        return False
    rot, s = homography_rotation_scale(H, shape)
    lim = cfg.paper_max_scale
    return abs(math.degrees(rot)) > cfg.paper_max_rotation_deg or not (1.0 / lim <= s <= lim)


@lru_cache(maxsize=16)
def _without_lm(cfg: VisionConfig) -> VisionConfig:
    return cfg.model_copy(update={"refine": False}) if cfg.refine else cfg


def _paper(
    f1: Features,
    f2: Features,
    cfg: VisionConfig,
    rng: int | np.random.Generator | None,
    predicted_H: NDArray | None,
    camera: CameraSpec | None,
) -> PairRegistration:
    """The paper path, then (``vision.polish``) its inliers refined by :func:`polish_registration`."""
    t0 = time.perf_counter()
    if not cfg.polish:
        return register_features(f1, f2, cfg, rng=rng, predicted_H=predicted_H, camera=camera)
    # the polish refits by LM itself: the first fit skips its own LM (the consecutive-frame path stays as fast)
    reg = register_features(f1, f2, _without_lm(cfg), rng=rng, predicted_H=predicted_H, camera=camera)
    if not reg:
        return reg
    inl = reg.fit.inliers
    a, b = f1.xy[reg.matches.idx1[inl]], f2.xy[reg.matches.idx2[inl]]
    # without distortion the first fit is the DLT on exactly these pixels (its refit loop ends with it)
    first = reg.H_21 if camera is None or not np.any(camera.dist) else None
    out = polish_registration(f1, f2, a, b, cfg, rng=cfg.seed if rng is None else rng, camera=camera, first_H=first)
    if out is None:
        if cfg.refine:  # the paper path's result as it would have been: its fit refined by LM
            reg = register_features(f1, f2, cfg, rng=rng, predicted_H=predicted_H, camera=camera)
        return reg
    m, fit, how = out
    ms = reg.ms + 1e3 * (time.perf_counter() - t0)
    return PairRegistration(f1, f2, m, fit, ms, "paper", ("paper",), how)


def register_pair(
    f1: Features,
    f2: Features,
    config: VisionConfig | None = None,
    *,
    rng: int | np.random.Generator | None = None,
    predicted_H: NDArray | None = None,
    predicted_rotation_rad: float | None = None,
    camera: CameraSpec | None = None,
) -> PairRegistration:
    """Register two detected frames by the ``[vision] matcher`` rule (module docstring).

    Parameters
    ----------
    f1, f2 : Features
        From :func:`~auvnav.vision.register.detect_features`.
    config : VisionConfig, optional
        ``matcher``: ``"paper"``, ``"invariant"`` or ``"auto"``.
    rng : int or Generator, optional
        RANSAC seed.
    predicted_H : ndarray, shape (3, 3), optional
        Prior ``H_21`` (centres the paper path's search; under ``auto``, one whose rotation or scale is beyond
        ``paper_max_rotation_deg`` / ``paper_max_scale`` sends the pair to the invariant path directly).
    predicted_rotation_rad : float, optional
        Prior heading change between the two frames (e.g. from the navigation prior for a loop closure); beyond
        ``paper_max_rotation_deg`` under ``auto``: the invariant path directly.
    camera : CameraSpec, optional
        Undistort the matches before the fit.

    Returns
    -------
    PairRegistration
        ``path`` says which matcher served it, ``tried`` which were tried.
    """
    cfg = config or VisionConfig()
    if cfg.matcher == "invariant":
        return register_invariant(f1, f2, cfg, rng=rng, camera=camera)
    if cfg.matcher == "paper":
        return _paper(f1, f2, cfg, rng, predicted_H, camera)
    t0 = time.perf_counter()
    far = _beyond_reach(predicted_H, f1.shape, cfg) or (
        predicted_rotation_rad is not None
        and abs(math.degrees(math.remainder(predicted_rotation_rad, 2 * math.pi))) > cfg.paper_max_rotation_deg
    )
    if far:
        return register_invariant(f1, f2, cfg, rng=rng, camera=camera)
    reg = _paper(f1, f2, cfg, rng, predicted_H, camera)
    if reg and not _beyond_reach(reg.H_21, f1.shape, cfg):
        return reg
    inv = register_invariant(f1, f2, cfg, rng=rng, camera=camera)
    ms = 1e3 * (time.perf_counter() - t0)
    if inv:
        return PairRegistration(
            inv.features1, inv.features2, inv.matches, inv.fit, ms, "invariant", ("paper", "invariant"), inv.polish
        )
    if not reg:
        why = HomographyFailure(
            f"{reg.fit.reason}; invariant path: {getattr(inv.fit, 'reason', 'failed')}",
            reg.fit.n_points,
            getattr(reg.fit, "trials", 0),
        )
        return PairRegistration(reg.features1, reg.features2, reg.matches, why, ms, "paper", ("paper", "invariant"))
    # the paper path's fit turns or scales beyond its reach (a false registration) and the invariant path declined
    rot, s = homography_rotation_scale(reg.H_21, f1.shape)
    fail = HomographyFailure(
        f"the paper path's homography turns {math.degrees(rot):.0f} deg / scales {s:.2f}, beyond its reach, and the "
        f"invariant path declined ({getattr(inv.fit, 'reason', '')})",
        len(reg.matches),
    )
    return PairRegistration(reg.features1, reg.features2, reg.matches, fail, ms, "invariant", ("paper", "invariant"))
