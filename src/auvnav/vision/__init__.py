"""Camera pipeline of paper Section II (layer L4): LoG, Harris, NCC matching, RANSAC homography, ego-motion, mosaic.

Public API
----------
Per image and per pair (pixels are (x = column, y = row); ``H_21`` maps image-1 pixels into image 2):

* ``log_filter(image, *, sigma=1.5) -> (H, W) float32`` -- LoG band-pass, paper eq. (1).
* ``harris_response(image, *, k=0.04, window_sigma=1.5)`` -- ``det(G) - k trace(G)^2`` from eq. (2).
* ``harris_corners(image, *, max_corners=500, ..., mask=None) -> (xy (M, 2), strength (M,))``.
* ``match_ncc(image1, xy1, image2, xy2, *, half_window=5, max_disparity=120, min_score=0.5) -> Matches``.
* ``estimate_homography(xy1, xy2, *, sigma=1.0, max_trials=1000, confidence=0.99, refine=True, rng=0)
  -> HomographyFit | HomographyFailure`` (falsy, with ``.reason``). ``HomographyFit`` has ``H_21`` (3, 3),
  ``inliers`` (N,) bool, ``errors_px`` (N,) and ``report: FitReport``.
* ``dlt_homography``, ``refine_homography``, ``symmetric_transfer_error``, ``ransac_trials``,
  ``hartley_normalization``, ``apply_homography``.
* ``read_image(path)``, ``detect_features(image, config, *, mask) -> Features``,
  ``register_features(f1, f2, config) -> PairRegistration``, ``register_images(image1, image2, config)
  -> PairRegistration`` (truthy on success; ``.H_21``, ``.matches``, ``.fit``, ``.summary()``).
* ``VisionConfig``: the ``[vision]`` configuration section.
"""

from .config import VisionConfig
from .features import harris_corners, harris_response, log_filter, log_kernel
from .homography import (
    FitReport,
    HomographyFailure,
    HomographyFit,
    apply_homography,
    dlt_homography,
    estimate_homography,
    hartley_normalization,
    ransac_trials,
    refine_homography,
    symmetric_transfer_error,
)
from .matching import Matches, match_ncc
from .register import Features, PairRegistration, detect_features, read_image, register_features, register_images

__all__ = [
    "Features",
    "FitReport",
    "HomographyFailure",
    "HomographyFit",
    "Matches",
    "PairRegistration",
    "VisionConfig",
    "apply_homography",
    "detect_features",
    "dlt_homography",
    "estimate_homography",
    "harris_corners",
    "harris_response",
    "hartley_normalization",
    "log_filter",
    "log_kernel",
    "match_ncc",
    "ransac_trials",
    "read_image",
    "refine_homography",
    "register_features",
    "register_images",
    "symmetric_transfer_error",
]
