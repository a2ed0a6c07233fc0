"""Camera pipeline of paper Section II (layer L4): LoG, Harris, NCC matching, RANSAC homography, ego-motion, mosaic.

Public API
----------
Per image and per pair (pixels are (x = column, y = row); ``H_21`` maps image-1 pixels into image 2):

* ``log_filter(image, *, sigma=2.0) -> (H, W) float32`` -- LoG band-pass, paper eq. (1).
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

Invariant path and the matcher rule (:mod:`auvnav.vision.invariant`, beyond the paper): ``register_pair(f1, f2,
config, *, predicted_H=None, predicted_rotation_rad=None) -> PairRegistration`` applies ``[vision] matcher``
(``"paper"``, ``"invariant"``, ``"auto"``; ``.path`` says which served, ``.polish`` how the matches were refined);
``register_invariant`` (ORB keypoints, ratio + mutual test, RANSAC/DLT/LM, then the paper chain on the pair
warped by that fit), ``polish_registration`` (Lucas-Kanade refinement and refit), ``detect_oriented``,
``match_descriptors``, ``lk_refine``, ``homography_rotation_scale``.

Ego-motion (for the fusion filter):

* ``camera_relative_motions(frames: CameraFrames, spec: CameraSpec, *, altimeter: AltimeterSamples,
  attitude: AttitudeSamples | None = None, altimeter_mount: Mount | None = None, config: VisionConfig | None = None,
  every=5, mask=None, attitude_sigma_rad=None, altitude_sigma_m=None, progress=None)
  -> (RelativeMotions(source="camera"), CameraMotionReport)``: rows are
  ``(dx, dy, dyaw)`` of the body between frames ``k`` and ``k + every`` in the level heading frame at ``t0``; the yaw
  change comes from the images (AHRS roll/pitch and the altimeter give the floor geometry), the covariance from
  the inlier residuals plus the AHRS roll/pitch and altimeter errors propagated to first order.
  ``pairs=slice(a, b)`` registers only pairs ``a:b`` (rows of ``camera_pair_frames(len(frames), every)``, (P, 2)
  frame indices) for worker processes; ``merge_camera_motions([(rel, rep), ...])`` joins the slices in order.
* ``metric_motion(xy1, xy2, spec, *, rp1, rp2, height1_m, height2_m) -> MetricMotion`` for one pair;
  ``image_motion(H_21, shape) -> ImageMotion`` (pixels: tx, ty, angle, scale); ``undistort_points``.

Loop closure (frames of a floor patch seen before, for the filter): ``camera_loop_pairs(t, trajectory, spec, *,
altimeter, config=None, every=1) -> (P, 2)`` frame pairs ``(j, i)``, registered by ``camera_relative_motions(...,
pair_frames=pairs, source="camera_loop", prior_rotation_rad=pm[:, 2], prior_motion=pm)`` with ``pm =
loops.loop_prior_motion(t, trajectory, pairs)`` (:mod:`auvnav.vision.loops`: candidates by floor-footprint overlap
at any heading, ``loops.camera_footprints``; the prior's heading change picks the matcher, its motion checks the
result).
Mosaic: ``build_mosaic(images | CameraFrames, homographies=None, *, config=None, every=1, max_size_px=2048,
blend=True, mask=None, reference=None, roi=None) -> Mosaic`` (``.image``, ``.coverage``, ``.canvas_from_frame``
(N, 3, 3), ``.centres(shape)``); with ``reference=floor_rectification(spec, height_m=h, roll=r, pitch=p)`` and
``roi=floor_roi(spec)`` it is a top-down floor mosaic (forward up) instead of the first frame's view.
``chain_homographies(H_pairs) -> (N+1, 3, 3)`` reference-from-frame; ``build_mosaic(..., placements=G)`` places
each frame by its own homography instead (``mosaic.pose_floor_homographies(spec, pos_n, att, height_m)``: floor
metres from the poses), frames sent to infinity left out (``Mosaic.dropped``).

Compiled kernels (numba, ``cache=True``): ``warm_up_kernels()`` loads them all (about 0.3-0.5 s once per process,
a full compile of 10-40 s once per machine); call it before timing, or at the start of a worker process.
:mod:`.warmup` compiles them once per install in one worker (``warm_vision_kernels``) and keeps the stamp that says
so (``vision_kernels_cached``).

Planted truth (tests, benchmarks): ``vision.synthetic`` renders a textured flat floor from known camera poses
(``make_texture``, ``camera_pose``, ``render_view``) and gives the exact floor-induced ``floor_homography``.
"""

from ._kernels import warm_up as warm_up_kernels
from .config import VisionConfig
from .egomotion import (
    CameraMotionReport,
    ImageMotion,
    MetricMotion,
    camera_pair_frames,
    camera_relative_motions,
    floor_rectification,
    floor_roi,
    image_motion,
    merge_camera_motions,
    metric_motion,
    undistort_points,
)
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
from .invariant import (
    OrientedFeatures,
    detect_oriented,
    homography_rotation_scale,
    lk_refine,
    match_descriptors,
    polish_registration,
    register_invariant,
    register_pair,
)
from .loops import camera_loop_pairs
from .matching import Matches, match_ncc
from .mosaic import Mosaic, build_mosaic, chain_homographies
from .register import Features, PairRegistration, detect_features, read_image, register_features, register_images

__all__ = [
    "OrientedFeatures",
    "detect_oriented",
    "homography_rotation_scale",
    "lk_refine",
    "match_descriptors",
    "polish_registration",
    "register_invariant",
    "register_pair",
    "Mosaic",
    "build_mosaic",
    "camera_loop_pairs",
    "chain_homographies",
    "CameraMotionReport",
    "ImageMotion",
    "MetricMotion",
    "camera_pair_frames",
    "camera_relative_motions",
    "floor_rectification",
    "floor_roi",
    "image_motion",
    "merge_camera_motions",
    "metric_motion",
    "undistort_points",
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
    "warm_up_kernels",
]
