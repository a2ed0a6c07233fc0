"""Ego-motion from the floor homography (paper Section II-D, last paragraph), for the fusion filter.

Two products:

* :func:`image_motion` -- the 2-D motion between frames in pixels (translation, rotation, scale), the paper's
  "affine measure of translation, rotation and scaling", as the least-squares similarity closest to ``H_21``.
* :func:`metric_motion` / :func:`camera_relative_motions` -- the metric displacement of the vehicle.

Metric motion, method. With the intrinsics ``K``, the camera mounting ``R_bc, r_bc_b``, the AHRS roll and pitch
and the altimeter range, every inlier pixel is back-projected onto the flat floor, in the *level heading frame*
``l_i`` of its frame (``n`` rotated by that frame's yaw: x forward, y starboard, z down): ``g = h_c r_xy / r_z``
with ``r = R_lc K^-1 [x, y, 1]`` and ``h_c`` the camera height above the floor. A floor point seen in both frames
satisfies ``g_2 = Rz(dyaw)^T (g_1 - d_c)`` with ``d_c`` the horizontal displacement of the camera centre in
``l_1``: a 2-D rigid motion, fitted in closed form (Umeyama 1991 / Kabsch, no scale), which gives ``dyaw`` *from
the images* (the AHRS yaw is not used) and ``d_c``. The lever arm turns ``d_c`` into the body displacement.

Covariance: the rigid fit's parameter covariance ``s^2 (J^T J)^-1`` with ``s^2`` the residual variance of the
inliers (metres^2, ``2n - 3`` degrees of freedom), propagated to ``(dx, dy, dyaw)``, plus the input errors: the
roll and pitch of both frames (``attitude_sigma``, the AHRS's white noise, independent per frame) and both camera
heights, propagated to first order through the whole back-projection and fit by central differences (so an oblique
camera, where a pitch error moves distant floor points more, is handled without a special case). This is the
standard Gauss-Newton covariance with linearised input noise (Hartley & Zisserman Sec. 5.2.3; Bar-Shalom et al.,
*Estimation with Applications to Tracking and Navigation*, Sec. 3.4).
Each camera height is the body origin's height less the camera's lever arm turned by the assumed roll/pitch
(``(R_lb r_bc)_z``), so the roll/pitch Jacobian (``rp_jacobian``) is the total derivative: through the floor
rays and through the two heights (a pitch error of 0.1 deg moves a camera 0.7 m forward of the origin by 1.2 mm).

The heights are not one altimeter sample each: each is a least-squares parabola through the floor's samples of
a window (:func:`robust_floor_fit`; objects under the beam set aside), linear in them, so its variance is
``s^2 |w|^2`` (``s`` the sample noise, ``w`` the fit's weights) and two frames a fraction of the window apart
share most samples: their joint covariance (:func:`floor_height_cov`) has a large common part (the pair's scale)
and a small difference (its zoom). Taking each height as an independent sample of ``altitude_sigma`` overstated
the displacement's variance several-fold
(measured on the simulated pool against the truth: docs/benchmarks.md, "Factor-graph smoother"). Without an
attitude stream the vehicle is taken as level and the unmeasured tilt (``level_sigma``) enters as a roll and a pitch
error common to both frames (the trim; the change of tilt within a pair is not modelled).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..types import AltimeterSamples, AttitudeSamples, CameraFrames, CameraSpec, Mount, RelativeMotions
from .config import VisionConfig
from .homography import HomographyFit, apply_homography
from .invariant import register_pair
from .register import Features, detect_features, read_image, undistort_points

__all__ = [
    "CameraMotionReport",
    "ImageMotion",
    "MetricMotion",
    "camera_pair_frames",
    "camera_relative_motions",
    "FloorHeight",
    "body_heights",
    "camera_heights",
    "floor_height_cov",
    "floor_points",
    "floor_rectification",
    "floor_roi",
    "image_motion",
    "merge_camera_motions",
    "metric_motion",
    "robust_floor_fit",
    "robust_floor_height",
    "undistort_points",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ImageMotion:
    """2-D similarity between two frames in pixels: ``x2 = scale R(angle) x1 + (tx, ty)``.

    Attributes
    ----------
    tx, ty : float
        Translation, pixels.
    angle : float
        Rotation, rad (positive from image x towards image y).
    scale : float
        Scale factor (> 1: image 2 is closer to the floor).
    """

    tx: float
    ty: float
    angle: float
    scale: float


def _similarity_fit(a: F64, b: F64, *, with_scale: bool) -> tuple[float, float, F64, F64]:
    """Least-squares ``b ~ s R(angle) a + c`` (Umeyama 1991); returns (s, angle, c, residuals (N, 2))."""
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ma, b - mb
    sxx = float((A * B).sum())  # sum a.b
    sxy = float((A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]).sum())  # sum a x b
    angle = math.atan2(sxy, sxx)
    c, s_ = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s_], [s_, c]])
    scale = 1.0
    if with_scale:
        var = float((A * A).sum())
        scale = math.hypot(sxx, sxy) / var if var > 0 else 1.0
    t = mb - scale * (R @ ma)
    res = b - (scale * (a @ R.T) + t)
    return scale, angle, t, res


def image_motion(H_21: NDArray, shape: tuple[int, int], *, grid: int = 9) -> ImageMotion:
    """The similarity closest to ``H_21`` over the image, the paper's translation/rotation/scale in pixels.

    Parameters
    ----------
    H_21 : ndarray, shape (3, 3)
        Homography from image 1 to image 2.
    shape : (int, int)
        (H, W) of image 1.
    grid : int
        Points per side of the sampling grid.

    Returns
    -------
    ImageMotion
    """
    h, w = shape
    gx, gy = np.meshgrid(np.linspace(0, w - 1, grid), np.linspace(0, h - 1, grid))
    a = np.column_stack([gx.ravel(), gy.ravel()])
    b = apply_homography(H_21, a)
    s, ang, t, _ = _similarity_fit(a, b, with_scale=True)
    return ImageMotion(float(t[0]), float(t[1]), float(ang), float(s))


def _R_lb(roll: float, pitch: float) -> Rotation:
    return Rotation.from_euler("ZYX", [0.0, pitch, roll])


def _R_lb_matrix(roll: float, pitch: float) -> F64:
    """``_R_lb(roll, pitch).as_matrix()``, i.e. ``Ry(pitch) Rx(roll)`` (body into the level heading frame)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def _R_lb_batch(roll: F64, pitch: F64) -> F64:
    """:func:`_R_lb_matrix` for arrays of angles (B,): (B, 3, 3)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    R = np.empty((roll.shape[0], 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cp, sp * sr, sp * cr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 0.0, cr, -sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R


def _height_rp_jacobian(rp1: tuple[float, float], rp2: tuple[float, float], r_bc: F64) -> F64:
    """``d (h1, h2) / d (roll1, pitch1, roll2, pitch2)`` (2, 4) of camera heights ``h_i = H_i - (R_lb(rp_i) r_bc)_z``.

    ``(R_lb r)_z = -sin(pitch) r_x + cos(pitch) sin(roll) r_y + cos(pitch) cos(roll) r_z`` (:func:`_R_lb_matrix`'s
    last row), with ``H_i`` the body origin's height (which does not depend on ``rp_i``).
    """
    J = np.zeros((2, 4))
    for i, (roll, pitch) in enumerate((rp1, rp2)):
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        J[i, 2 * i] = -(cp * cr * r_bc[1] - cp * sr * r_bc[2])
        J[i, 2 * i + 1] = -(-cp * r_bc[0] - sp * sr * r_bc[1] - sp * cr * r_bc[2])
    return J


def _rigid_deltas_batch(X: F64, rays1: F64, rays2: F64, R_bc: F64, r_bc: F64) -> F64:
    """Body motions ``(dx, dy, dyaw)`` (B, 3) of the floor rigid fit for B input sets ``X`` (B, 6).

    ``X[b] = (roll1, pitch1, roll2, pitch2, h1, h2)``; ``rays1, rays2`` (N, 3) are ``K^-1 [x, y, 1]`` of the
    matched pixels. The same computation as the single solution of :func:`metric_motion` (back-projection onto
    the floor in each level heading frame, closed-form 2-D rigid fit, lever arms), vectorised over B; a point
    whose ray leaves the floor in one set is dropped from that set only.
    """
    R1 = _R_lb_batch(X[:, 0], X[:, 1])
    R2 = _R_lb_batch(X[:, 2], X[:, 3])
    q1 = np.einsum("nk,bjk->bnj", rays1, R1 @ R_bc)  # rays in each level frame (B, N, 3)
    q2 = np.einsum("nk,bjk->bnj", rays2, R2 @ R_bc)
    w = (q1[..., 2] > 1e-6) & (q2[..., 2] > 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        g1 = X[:, 4, None, None] * q1[..., :2] / q1[..., 2:3]
        g2 = X[:, 5, None, None] * q2[..., :2] / q2[..., 2:3]
    w &= np.isfinite(g1).all(axis=2) & np.isfinite(g2).all(axis=2)
    wf = w.astype(np.float64)
    g1 = np.where(w[..., None], g1, 0.0)
    g2 = np.where(w[..., None], g2, 0.0)
    cnt = wf.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        m1 = g1.sum(axis=1) / cnt[:, None]
        m2 = g2.sum(axis=1) / cnt[:, None]
    A = (g1 - m1[:, None, :]) * wf[..., None]
    B = (g2 - m2[:, None, :]) * wf[..., None]
    sxx = (A * B).sum(axis=(1, 2))
    sxy = (A[..., 0] * B[..., 1] - A[..., 1] * B[..., 0]).sum(axis=1)
    alpha = np.arctan2(sxy, sxx)
    ca, sa = np.cos(alpha), np.sin(alpha)
    c = m2 - np.column_stack([ca * m1[:, 0] - sa * m1[:, 1], sa * m1[:, 0] + ca * m1[:, 1]])  # t = m2 - R m1
    v = c + (R2 @ r_bc)[:, :2]
    # d_body = -R(dyaw) v + lever1 with dyaw = -alpha, R(-alpha) = [[ca, sa], [-sa, ca]]
    d = -np.column_stack([ca * v[:, 0] + sa * v[:, 1], -sa * v[:, 0] + ca * v[:, 1]]) + (R1 @ r_bc)[:, :2]
    out = np.column_stack([d, -alpha])
    out[cnt < 3] = np.nan
    return out


def _floor_from_rays(rays: F64, R_lc: F64, height_m: float) -> F64:
    """:func:`floor_points` from camera rays (N, 3) ``K^-1 [x, y, 1]`` and a rotation matrix (3, 3)."""
    r = rays @ R_lc.T
    with np.errstate(divide="ignore", invalid="ignore"):
        g = height_m * r[:, :2] / r[:, 2:3]
    g[r[:, 2] <= 1e-6] = np.nan
    return g


def floor_points(xy: NDArray, K: NDArray, R_lc: Rotation, height_m: float) -> F64:
    """Back-project ideal pixels (N, 2) onto the floor ``height_m`` below the camera: (N, 2) (x fwd, y stbd), m.

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Undistorted pixels.
    K : ndarray, shape (3, 3)
        Intrinsics.
    R_lc : Rotation
        Camera axes into the level heading frame of that frame.
    height_m : float
        Vertical distance from the camera centre down to the floor, m.

    Returns
    -------
    ndarray, shape (N, 2)
        NaN for rays that do not point down.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    rays = np.column_stack([p, np.ones(p.shape[0])]) @ np.linalg.inv(K).T
    r = R_lc.apply(rays) if p.shape[0] else np.zeros((0, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        g = height_m * r[:, :2] / r[:, 2:3]
    g[r[:, 2] <= 1e-6] = np.nan
    return g


def floor_rectification(
    spec: CameraSpec,
    *,
    height_m: float,
    roll: float = 0.0,
    pitch: float = 0.0,
    px_per_m: float | None = None,
) -> F64:
    """Homography (3, 3) from (ideal) image pixels to a top-down view of the floor, forward up, starboard right.

    ``M = diag(h, h, 1) R_lc K^-1`` maps a pixel to the floor point ``(x fwd, y stbd)`` in metres of the level
    heading frame (the back-projection of :func:`floor_points` as one projective map), then
    ``(x, y) -> (px_per_m y, -px_per_m x)`` puts it on a canvas. Used as ``build_mosaic(..., reference=...)``.

    Parameters
    ----------
    spec : CameraSpec
        Intrinsics and mounting.
    height_m : float
        Camera height above the floor for the reference frame, m.
    roll, pitch : float
        Body roll and pitch of the reference frame, rad.
    px_per_m : float, optional
        Canvas resolution; default ``fx / height_m`` (the nadir resolution of the camera).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    if not height_m > 0:
        raise DataError(f"floor_rectification: height_m must be > 0, got {height_m}", field="height_m")
    R_lc = (_R_lb(roll, pitch) * spec.mount.R_bs).as_matrix()
    M = np.diag([height_m, height_m, 1.0]) @ R_lc @ np.linalg.inv(spec.K)
    s = spec.fx / height_m if px_per_m is None else float(px_per_m)
    D = np.array([[0.0, s, 0.0], [-s, 0.0, 0.0], [0.0, 0.0, 1.0]])
    H = D @ M
    return H / np.linalg.norm(H)


def floor_roi(
    spec: CameraSpec, *, roll: float = 0.0, pitch: float = 0.0, max_range_factor: float = 4.0
) -> tuple[int, int, int, int]:
    """Image rows whose central ray meets the floor within ``max_range_factor`` camera heights: ``(0, y0, W, H)``.

    An oblique camera sees the floor out to the horizon; a top-down mosaic keeps only the near part.
    """
    ys = np.arange(spec.height, dtype=np.float64)
    pix = np.column_stack([np.full_like(ys, spec.cx), ys, np.ones_like(ys)])
    r = (_R_lb(roll, pitch) * spec.mount.R_bs).apply(pix @ np.linalg.inv(spec.K).T)
    with np.errstate(divide="ignore", invalid="ignore"):
        rng = np.hypot(r[:, 0], r[:, 1]) / r[:, 2]
    ok = (r[:, 2] > 1e-6) & (rng <= max_range_factor)
    if not ok.any():
        raise DataError("floor_roi: no image row sees the floor within the range (is the camera looking up?)")
    rows = np.flatnonzero(ok)
    return (0, int(rows[0]), spec.width, int(rows[-1]) + 1)


@dataclass(frozen=True)
class MetricMotion:
    """Metric motion of the body between two frames, in the level heading frame at the first.

    Attributes
    ----------
    delta : ndarray, shape (3,)
        ``(dx, dy, dyaw)``: m, m, rad (see :class:`~auvnav.types.RelativeMotions`).
    cov : ndarray, shape (3, 3)
        Covariance of ``delta``.
    rms_m : float
        RMS residual of the rigid floor fit, m.
    scale : float
        Scale of the similarity fit of the same points (1 when the altitudes are consistent).
    n : int
        Floor points used.
    rp_jacobian : ndarray, shape (3, 4)
        ``d delta / d (roll1, pitch1, roll2, pitch2)``: how an error of the assumed roll/pitch moves ``delta``
        (central differences of the whole solution, as the covariance's input terms; with
        ``height_rp_jacobian`` also through the heights made with that roll/pitch).
    cov_given_rp : ndarray, shape (3, 3)
        Covariance of ``delta`` given the true roll and pitch at both frames: ``cov`` without the AHRS and the
        level-vehicle terms (the fit and the heights only). An estimator that has the attitude at both frames uses
        this with ``rp_jacobian`` instead of ``cov`` (:class:`~auvnav.types.RelativeMotions`).
    height_jacobian : ndarray, shape (3, 2)
        ``d delta / d (height1, height2)`` (central differences; zeros when the heights have no error and do not
        depend on the roll/pitch): the height part of ``cov_given_rp`` is ``height_jacobian S_h height_jacobian^T``.
    """

    delta: F64
    cov: F64
    rms_m: float
    scale: float
    n: int
    rp_jacobian: F64 = field(default_factory=lambda: np.zeros((3, 4)))
    cov_given_rp: F64 = field(default_factory=lambda: np.zeros((3, 3)))
    height_jacobian: F64 = field(default_factory=lambda: np.zeros((3, 2)))


def metric_motion(
    xy1: NDArray,
    xy2: NDArray,
    spec: CameraSpec,
    *,
    rp1: tuple[float, float],
    rp2: tuple[float, float],
    height1_m: float,
    height2_m: float,
    altitude_sigma_m: float = 0.05,
    attitude_sigma_rad: float = 0.0,
    undistort: bool = True,
    height_cov: NDArray | None = None,
    level_sigma_rad: float = 0.0,
    height_rp_jacobian: NDArray | None = None,
) -> MetricMotion:
    """Body displacement between two frames from matched floor pixels (see the module docstring).

    Parameters
    ----------
    xy1, xy2 : ndarray, shape (N, 2)
        Inlier correspondences, raw pixels of image 1 and image 2.
    spec : CameraSpec
        Intrinsics, distortion and mounting (``mount.R_bs`` is ``R_bc``, ``mount.r_b`` is ``r_bc_b``).
    rp1, rp2 : (float, float)
        Roll and pitch of the body at each frame, rad.
    height1_m, height2_m : float
        Camera centre height above the floor at each frame, m.
    altitude_sigma_m : float
        One-sigma error of each camera height, m, independent per frame (ignored when ``height_cov`` is given).
    attitude_sigma_rad : float
        One-sigma roll/pitch error of the AHRS, rad, independent per frame and axis.
    undistort : bool
        Remove lens distortion first.
    height_cov : ndarray, shape (2, 2), optional
        Joint covariance of the two camera heights, m^2 (e.g. :func:`floor_height_cov` of two altimeter line
        fits that share samples): replaces ``altitude_sigma_m``.
    level_sigma_rad : float
        One-sigma roll and pitch of a vehicle *taken as level* (no attitude measured), rad: the unmeasured trim,
        taken as the same in both frames of the pair, so it enters as one common roll and one common pitch error.
        The change of tilt between the two frames (in a turn) is not in this term: without an AHRS the rows
        remain somewhat over-confident in turns (docs/benchmarks.md). 0: no such term.
    height_rp_jacobian : ndarray, shape (2, 4), optional
        ``d (height1, height2) / d (roll1, pitch1, roll2, pitch2)`` when the heights were themselves made with
        ``rp1, rp2`` (the camera's lever arm turned by them, as :func:`camera_relative_motions` makes them): an
        error of the assumed roll/pitch then also moves the heights, and ``rp_jacobian`` (and the AHRS term of
        ``cov``) carries that path too. None: the heights do not depend on the roll/pitch.

    Returns
    -------
    MetricMotion

    Raises
    ------
    DataError
        Fewer than 3 usable floor points or a non-positive height.
    """
    if not (height1_m > 0 and height2_m > 0):
        raise DataError(f"metric_motion: camera heights must be > 0 m, got {height1_m}, {height2_m}")
    a = np.asarray(xy1, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(xy2, dtype=np.float64).reshape(-1, 2)
    if undistort:
        a, b = undistort_points(a, spec), undistort_points(b, spec)
    R_bc = spec.mount.R_bs.as_matrix()
    r_bc = np.asarray(spec.mount.r_b, dtype=np.float64)
    Kinv = np.linalg.inv(spec.K)
    rays1 = a @ Kinv[:, :2].T + Kinv[:, 2]
    rays2 = b @ Kinv[:, :2].T + Kinv[:, 2]

    Rl1b1, Rl2b2 = _R_lb_matrix(*rp1), _R_lb_matrix(*rp2)
    g1 = _floor_from_rays(rays1, Rl1b1 @ R_bc, height1_m)
    g2 = _floor_from_rays(rays2, Rl2b2 @ R_bc, height2_m)
    keep = np.isfinite(g1).all(axis=1) & np.isfinite(g2).all(axis=1)
    g1, g2 = g1[keep], g2[keep]
    n = g1.shape[0]
    if n < 3:
        raise DataError(f"metric_motion: only {n} matched pixels see the floor (need 3)")
    _, alpha, c, res = _similarity_fit(g1, g2, with_scale=False)
    cd, sd = math.cos(-alpha), math.sin(-alpha)
    d_body = -(np.array([[cd, -sd], [sd, cd]]) @ (c + (Rl2b2 @ r_bc)[:2])) + (Rl1b1 @ r_bc)[:2]
    delta = np.array([d_body[0], d_body[1], -alpha])
    scale, _, _, _ = _similarity_fit(g1, g2, with_scale=True)
    dof = max(2 * n - 3, 1)
    s2 = float((res * res).sum()) / dof
    # (1) the fit itself: s^2 (J^T J)^-1 of the model R(alpha) g1 + c wrt theta = (alpha, cx, cy)
    ca, sa = math.cos(alpha), math.sin(alpha)
    J = np.zeros((2 * n, 3))
    J[0::2, 0] = -sa * g1[:, 0] - ca * g1[:, 1]
    J[1::2, 0] = ca * g1[:, 0] - sa * g1[:, 1]
    J[0::2, 1] = 1.0
    J[1::2, 2] = 1.0
    cov_theta = max(s2, 1e-12) * np.linalg.inv(J.T @ J + 1e-12 * np.eye(3))
    # delta(theta) = (-R(-alpha) c - R(-alpha) lever2 + lever1, -alpha): its Jacobian, analytic
    dyaw = -alpha
    cd, sd = math.cos(dyaw), math.sin(dyaw)
    v = c + (Rl2b2 @ r_bc)[:2]  # delta_xy = -R(dyaw) v
    dR = np.array([[-sd, -cd], [cd, -sd]])  # d R(dyaw) / d dyaw
    F = np.zeros((3, 3))
    F[:2, 0] = dR @ v  # d/d alpha = -d/d dyaw of -R v
    F[:2, 1:] = -np.array([[cd, -sd], [sd, cd]])
    F[2, 0] = -1.0
    cov = F @ cov_theta @ F.T
    # (2) the inputs: roll/pitch of both frames (AHRS) and both heights (altimeter), by central differences of the
    # whole solution -- first order for any camera tilt, lever arm and motion
    sig = np.array([attitude_sigma_rad] * 4 + [altitude_sigma_m] * 2)
    S_h = None
    if height_cov is not None:
        S_h = np.asarray(height_cov, dtype=np.float64).reshape(2, 2)
        sig[4:] = np.sqrt(np.maximum(np.diag(S_h), 0.0))  # which columns to difference; the term uses S_h
    lvl = float(level_sigma_rad)
    cov_rp = cov.copy()  # the fit and the heights: the covariance given the true roll/pitch
    G = np.zeros((3, 6))
    Jh = None if height_rp_jacobian is None else np.asarray(height_rp_jacobian, dtype=np.float64).reshape(2, 4)
    # the roll/pitch columns always (rp_jacobian), the heights when they have an error or move with the roll/pitch
    x0 = np.array([rp1[0], rp1[1], rp2[0], rp2[1], height1_m, height2_m])
    ks = np.flatnonzero((sig > 0) | (np.arange(6) < 4) | (Jh is not None))
    step = np.where(np.arange(6) < 4, 1e-5, 1e-4)[ks]
    E = np.zeros((ks.size, 6))
    E[np.arange(ks.size), ks] = step
    # all perturbed solutions at once (the same points as the solution)
    D = _rigid_deltas_batch(np.vstack([x0 + E, x0 - E]), rays1[keep], rays2[keep], R_bc, r_bc)
    dp, dm = D[: ks.size], D[ks.size :]
    good = np.isfinite(dp).all(axis=1) & np.isfinite(dm).all(axis=1)
    G[:, ks[good]] = ((dp - dm)[good] / (2 * step[good, None])).T
    if Jh is not None:
        # the total derivative of delta along an assumed roll/pitch: directly, and through the heights made with it
        G[:, :4] += G[:, 4:] @ Jh
    if S_h is None:
        cov += (G * sig**2) @ G.T
        cov_rp += (G[:, 4:] * sig[4:] ** 2) @ G[:, 4:].T
    else:
        cov += (G[:, :4] * sig[:4] ** 2) @ G[:, :4].T + G[:, 4:] @ S_h @ G[:, 4:].T
        cov_rp += G[:, 4:] @ S_h @ G[:, 4:].T
    if lvl > 0:
        Gc = np.column_stack([G[:, 0] + G[:, 2], G[:, 1] + G[:, 3]])  # a common roll, a common pitch
        cov += lvl**2 * (Gc @ Gc.T)
    jitter = np.diag([1e-8, 1e-8, 1e-10])
    cov = 0.5 * (cov + cov.T) + jitter
    cov_rp = 0.5 * (cov_rp + cov_rp.T) + jitter
    return MetricMotion(delta, cov, float(math.sqrt(s2)), float(scale), n, G[:, :4].copy(), cov_rp, G[:, 4:].copy())


@dataclass(frozen=True, eq=False)
class CameraMotionReport:
    """What :func:`camera_relative_motions` did, pair by pair.

    Attributes
    ----------
    t0, t1 : ndarray, shape (P,)
        Frame times of every attempted pair, s.
    ok : ndarray of bool, shape (P,)
        Whether the pair gave a measurement.
    putative, inliers : ndarray of int, shape (P,)
        Match counts.
    rms_px : ndarray, shape (P,)
        RMS symmetric transfer error of the inliers (NaN on failure), pixels.
    H_21 : ndarray, shape (P, 3, 3)
        Homography of each pair (NaN on failure).
    reasons : tuple of str
        Failure reason per pair ("" when ok).
    ms : float
        Total wall time, ms.
    scale : ndarray, shape (P,)
        Scale of each pair's metric fit (NaN on failure).
    path : tuple of str
        The matcher that served each pair (``"paper"`` or ``"invariant"``, :func:`auvnav.vision.register_pair`).
    """

    t0: F64
    t1: F64
    ok: NDArray[np.bool_]
    putative: NDArray[np.int64]
    inliers: NDArray[np.int64]
    rms_px: F64
    H_21: F64
    reasons: tuple[str, ...]
    ms: float
    scale: F64 = field(default_factory=lambda: np.empty(0))
    path: tuple[str, ...] = ()

    def path_counts(self) -> dict[str, int]:
        """Registered pairs by the matcher that served them, e.g. ``{"paper": 800, "invariant": 12}``."""
        out: dict[str, int] = {}
        for ok, p in zip(self.ok, self.path, strict=False):
            if ok:
                out[p] = out.get(p, 0) + 1
        return out

    @property
    def n_pairs(self) -> int:
        """Pairs attempted."""
        return int(self.t0.shape[0])

    @property
    def n_ok(self) -> int:
        """Pairs that gave a measurement."""
        return int(self.ok.sum())


@dataclass(frozen=True, eq=False)
class FloorHeight:
    """A floor distance from :func:`robust_floor_fit`, linear in the altimeter samples it used.

    Attributes
    ----------
    height : float
        Height at the query time, m (NaN when there was none).
    index : ndarray of int, shape (M,)
        Samples that made it (indices into the ``t, h`` passed in).
    weight : ndarray, shape (M,)
        ``height == weight @ h[index]``: the least-squares line through the kept samples, evaluated at the query.
    sigma_m : float
        One-sigma white noise of a sample about that line: the residual standard deviation of the kept samples
        (``n - 2`` degrees of freedom), never below the declared ``sigma_m`` (floor relief and a sensor noisier
        than declared raise it).
    """

    height: float
    index: NDArray[np.int64]
    weight: F64
    sigma_m: float

    @property
    def variance(self) -> float:
        """Variance of ``height`` from the samples' white noise, m^2: ``sigma_m^2 |weight|^2``."""
        return float(self.sigma_m**2 * (self.weight @ self.weight))


def floor_height_cov(a: FloorHeight, b: FloorHeight) -> F64:
    """Joint covariance (2, 2) of two floor heights made from (partly) the same altimeter samples, m^2.

    ``cov(h_a, h_b) = s_a s_b sum_k w_a,k w_b,k`` over the samples both used (white sample noise, ``s`` each fit's
    noise estimate; positive semi-definite by Cauchy-Schwarz). Two frames a fraction of the window apart share most
    samples, so their heights err together: the scale of the pair's motion is uncertain, its differential zoom much
    less so.
    """
    common, ia, ib = np.intersect1d(a.index, b.index, return_indices=True)
    c = float(a.sigma_m * b.sigma_m * (a.weight[ia] @ b.weight[ib])) if common.size else 0.0
    return np.array([[a.variance, c], [c, b.variance]])


_FLOOR_ITERATIONS = 20  # robust_floor_fit's re-centring passes converge in a few (a cap, not a tuning)
_FLOOR_JUMP = 4.5  # a jump between consecutive samples, in sigmas of their difference (noise: 7e-6 of the steps)


def _floor_start(tw: F64, hw: F64, sig: float) -> F64:
    """A line ``(level at tw = 0, slope)`` through the floor's samples under objects, for :func:`robust_floor_fit`.

    Objects under the altimeter only *shorten* its range (their tops are above the floor), and a vehicle passing
    over a box may see it for more than half of a window, so the median (or any estimate of 50 % breakdown) then
    takes the box's top for the floor, and a line through all samples tilts from the floor onto the box. The beam
    crosses an object's edge within a sample or two, while the floor distance changes smoothly (the vehicle's
    depth rate, the relief along track): a *jump* between consecutive samples differs from the window's typical
    rate (the median of the consecutive slopes) times their time step by more than ``4.5 sqrt(2) sig`` (objects lower
    than 0.13 m at 2 cm noise are left to the re-centring's 3-sigma rejection). Samples that jump from
    both neighbours (a missed echo, a multipath return, a beam half on an edge) are set aside first; the jumps then
    cut the rest into runs, and a run is on the floor unless it is the shallower side of a jump (a box's top is
    shallower than what the beam saw on either side; a second tier shallower than the first). None is: the
    deepest run. The line is the least-squares line through the floor runs.
    """
    V = np.column_stack([np.ones(tw.size), tw])
    dt, dh = np.diff(tw), np.diff(hw)
    good = dt > 0
    rate = float(np.median(dh[good] / dt[good])) if good.any() else 0.0
    band = _FLOOR_JUMP * math.sqrt(2.0) * sig
    jump = np.abs(dh - rate * dt) > band
    lone = np.r_[True, jump] & np.r_[jump, True]
    if (~lone).sum() < 2:
        return np.linalg.lstsq(V, hw, rcond=None)[0]
    k = np.flatnonzero(~lone)
    tk, hk = tw[k], hw[k]
    d = np.diff(hk) - rate * np.diff(tk)
    cut = np.abs(d) > band
    run = np.r_[0, np.cumsum(cut)]  # run label of each kept sample
    above = np.zeros(run[-1] + 1, dtype=bool)
    for c in np.flatnonzero(cut):  # the shallower side of each jump: the smaller floor distance
        above[run[c] if d[c] > 0 else run[c + 1]] = True
    if above.all():
        mean = np.array([np.mean(hk[run == r] - rate * tk[run == r]) for r in range(run[-1] + 1)])
        above = np.arange(run[-1] + 1) != int(np.argmax(mean))
    on = ~above[run]
    if on.sum() < 2 or np.ptp(tk[on]) <= 0:
        return np.array([float(np.mean(hk[on])), rate])
    return np.linalg.lstsq(V[k[on]], hk[on], rcond=None)[0]


def robust_floor_fit(
    t: NDArray, h: NDArray, tq: float, *, window_s: float, sigma_m: float, degree: int = 1
) -> FloorHeight:
    """Floor distance at ``tq`` from noisy samples ``h(t)`` with outliers: a robust local fit, evaluated at ``tq``.

    An altimeter also ranges on whatever is above the floor (boxes, rocks, fish: much *shorter* ranges), while the
    camera's homography follows the dominant plane, the floor. Over the samples within ``window_s / 2`` of ``tq``
    :func:`_floor_start` finds a line through the floor's samples (the deepest surface; an object may cover more
    than half of the window), samples more than ``3 s`` from the current line are rejected and a least-squares
    line through the rest is refitted until the kept set stops changing (``s`` = max(1.4826 MAD of the kept
    residuals, ``sigma_m``)), and a least-squares polynomial of ``degree`` through the kept samples is evaluated at
    ``tq``; it also averages the white noise of the samples. Degree 2 follows a floor distance that bends within the
    window (the vehicle changing depth, relief): a line is then biased by about ``h'' window^2 / 24``, more than
    its noise for 0.1 m of bend over 20 s. Fewer than 3 samples in the window: linear interpolation of the nearest
    ones. The window must be longer than the time the beam spends on one object plus a few floor samples (a 0.5 m
    box at 0.25 m/s: 2 s; default ``vision.altitude_window_s`` = 5 s).

    The result is linear in the samples it kept (``FloorHeight.weight``), which gives its variance and, with
    :func:`floor_height_cov`, the correlation of two heights that share samples.

    Parameters
    ----------
    t, h : ndarray, shape (N,)
        Sample times (s, increasing) and heights (m), valid samples only.
    tq : float
        Query time, s.
    window_s : float
        Full window length, s (0: plain interpolation).
    sigma_m : float
        One-sigma white noise of a sample, m (floor of the rejection scale and of the noise estimate).
    degree : int
        Degree of the final fit, 1 (line) or 2 (parabola; ``vision.altitude_fit_degree``).

    Returns
    -------
    FloorHeight
        ``height`` NaN (and no samples) when ``tq`` is more than 1 s outside the samples.
    """
    sig = max(float(sigma_m), 1e-6)
    if t.size == 0 or tq < t[0] - 1.0 or tq > t[-1] + 1.0:
        return FloorHeight(math.nan, np.zeros(0, np.int64), np.zeros(0), sig)
    if window_s > 0:
        lo = int(np.searchsorted(t, tq - 0.5 * window_s, side="left"))
        hi = int(np.searchsorted(t, tq + 0.5 * window_s, side="right"))
        tw, hw = t[lo:hi] - tq, h[lo:hi]
        if tw.size >= 3 and np.ptp(tw) > 0:
            # re-centre on a line (a parabola through one side's samples could bend onto an object's top), then fit
            # the floor's curve through the samples that line kept
            c = _floor_start(tw, hw, sig)
            V = tw[:, None] ** np.arange(2)
            keep = np.ones(tw.size, dtype=bool)
            scale = sig
            for _ in range(_FLOOR_ITERATIONS):  # the least-squares line through the samples near the last one
                new_keep = np.abs(hw - V @ c) <= 3.0 * scale
                if new_keep.sum() < 2 or np.ptp(tw[new_keep]) <= 0 or np.array_equal(new_keep, keep):
                    break
                keep = new_keep
                c = np.linalg.lstsq(V[keep], hw[keep], rcond=None)[0]
                r = hw[keep] - V[keep] @ c
                scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), sig)
            keep = np.abs(hw - V @ c) <= 3.0 * scale
            idx = lo + np.flatnonzero(keep)
            nk = int(keep.sum())
            if nk > degree and np.unique(tw[keep]).size > degree:
                A = tw[keep, None] ** np.arange(degree + 1)  # (nk, degree + 1): 1, t, t^2
                # the value at tq = first row of the pseudo-inverse applied to the samples
                w = np.linalg.pinv(A)[0]
                hq = float(w @ hw[keep])
                s = sig
                if nk > degree + 1:
                    r = hw[keep] - A @ np.linalg.lstsq(A, hw[keep], rcond=None)[0]
                    s = max(sig, math.sqrt(float(r @ r) / (nk - degree - 1)))
                return FloorHeight(hq, idx, w, s)
            if nk:
                return FloorHeight(float(np.mean(hw[keep])), idx, np.full(nk, 1.0 / nk), sig)
            return FloorHeight(float(c[0]), lo + np.arange(tw.size), np.full(tw.size, 1.0 / tw.size), sig)
    # linear interpolation of the two nearest samples (np.interp, clamped at the ends)
    k = int(np.searchsorted(t, tq, side="right"))
    if k <= 0 or k >= t.size:
        e = 0 if k <= 0 else t.size - 1
        return FloorHeight(float(h[e]), np.array([e]), np.ones(1), sig)
    a = (tq - t[k - 1]) / (t[k] - t[k - 1]) if t[k] > t[k - 1] else 0.0
    w = np.array([1.0 - a, a])
    return FloorHeight(float(w @ h[k - 1 : k + 1]), np.array([k - 1, k]), w, sig)


def robust_floor_height(t: NDArray, h: NDArray, tq: float, *, window_s: float, sigma_m: float) -> float:
    """Floor distance at ``tq``: the ``height`` of :func:`robust_floor_fit` (same parameters), m (NaN: none)."""
    return robust_floor_fit(t, h, tq, window_s=window_s, sigma_m=sigma_m).height


def body_heights(
    altimeter: AltimeterSamples,
    attitude: AttitudeSamples | None,
    altimeter_mount: Mount | None = None,
    *,
    mask: NDArray[np.bool_] | None = None,
) -> tuple[F64, F64]:
    """The body origin's height above the floor at each valid altimeter sample, as the camera front end takes it.

    ``H = r (R_lb R_ba e_z)_z + (R_lb r_ba)_z``: the range ``r`` times the down component of the beam plus the
    transducer's lever arm ``r_ba``, turned by the AHRS roll/pitch of the sample (``R_lb``; level without an
    attitude stream).

    Parameters
    ----------
    altimeter : AltimeterSamples
    attitude : AttitudeSamples or None
        Roll/pitch, interpolated at the samples' times.
    altimeter_mount : Mount, optional
        Beam along its z axis; body origin and straight down when omitted.
    mask : ndarray of bool, shape (N,), optional
        The samples to use (default: the valid, finite ones).

    Returns
    -------
    t, height : ndarray, shape (M,)
        The used samples' times (s) and body heights (m).
    """
    mount = altimeter_mount or Mount()
    am = np.asarray(altimeter.valid, dtype=bool) & np.isfinite(altimeter.altitude) if mask is None else mask
    alt_t = np.asarray(altimeter.t, dtype=np.float64)[am]
    alt_r = np.asarray(altimeter.altitude, dtype=np.float64)[am]
    if attitude is None or len(attitude) == 0:
        rr = np.zeros(alt_t.size)
        pp = np.zeros(alt_t.size)
    else:
        rr = np.interp(alt_t, attitude.t, attitude.rpy[:, 0])
        pp = np.interp(alt_t, attitude.t, attitude.rpy[:, 1])
    R_lb_s = _R_lb_batch(rr, pp)  # (M, 3, 3)
    r_ba_v = np.asarray(mount.r_b, dtype=np.float64)
    return alt_t, alt_r * (R_lb_s @ mount.R_bs.as_matrix()[:, 2])[:, 2] + (R_lb_s @ r_ba_v)[:, 2]


def camera_heights(
    t: NDArray,
    *,
    altimeter: AltimeterSamples,
    attitude: AttitudeSamples | None,
    altimeter_mount: Mount | None,
    r_bc: NDArray,
    config: VisionConfig | None = None,
    altitude_sigma_m: float | None = None,
) -> F64:
    """The camera heights above the floor that :func:`camera_relative_motions` assumes at times ``t``, m.

    Each is :func:`robust_floor_fit` through :func:`body_heights` at the frame time less the camera's lever arm
    ``(R_lb r_bc)_z`` at the AHRS roll/pitch there: the front end's own heights (``RelativeMotions.height``), for
    rows made before that field existed (the samples a fit uses lie within its window, so the same inputs give
    the same heights). NaN where the altimeter has no sample near ``t``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Frame times, s.
    altimeter, attitude, altimeter_mount, config, altitude_sigma_m
        As for :func:`camera_relative_motions`.
    r_bc : ndarray, shape (3,)
        Camera lever arm in ``b`` (``CameraSpec.mount.r_b``), m.

    Returns
    -------
    ndarray, shape (N,)
    """
    cfg = config or VisionConfig()
    sig = cfg.altitude_sigma_m if altitude_sigma_m is None else float(altitude_sigma_m)
    alt_t, hb = body_heights(altimeter, attitude, altimeter_mount)
    r_bc = np.asarray(r_bc, dtype=np.float64)
    tq_all = np.asarray(t, dtype=np.float64).reshape(-1)
    out = np.empty(tq_all.size)
    if attitude is None or len(attitude) == 0:
        rps = np.zeros((tq_all.size, 2))
    else:
        rps = np.column_stack([np.interp(tq_all, attitude.t, attitude.rpy[:, c]) for c in range(2)])
    for i, tq in enumerate(tq_all):
        rp = (float(rps[i, 0]), float(rps[i, 1]))
        out[i] = _camera_height(alt_t, hb, float(tq), rp, r_bc, float(cfg.altitude_window_s), sig, cfg)[0]
    return out


def _camera_height(
    alt_t: F64, hb: F64, tq: float, rp: tuple[float, float], r_bc: F64, window: float, sigma: float,
    cfg: VisionConfig,
) -> tuple[float, FloorHeight]:  # fmt: skip
    """The camera's height above the floor at ``tq`` (NaN where no sample is near) and the fit it came from:
    :func:`robust_floor_fit` through the body heights ``hb`` (:func:`body_heights`) less the camera's lever arm
    ``(R_lb r_bc)_z`` at the roll/pitch ``rp``; :func:`camera_relative_motions` and :func:`camera_heights` alike."""
    fit = robust_floor_fit(alt_t, hb, tq, window_s=window, sigma_m=sigma, degree=cfg.altitude_fit_degree)
    if not math.isfinite(fit.height):
        return math.nan, fit
    return float(fit.height - (_R_lb_matrix(*rp) @ r_bc)[2]), fit


def camera_pair_frames(n_frames: int, every: int = 5) -> NDArray[np.int64]:
    """Frame indices ``(j, i)`` of every pair :func:`camera_relative_motions` registers, in order: (P, 2).

    Frames ``0, every, 2 every, ...`` are used and pair ``p`` is ``(p every, (p + 1) every)``; ``P`` is the
    number of pairs, so ``pairs=slice(a, b)`` of :func:`camera_relative_motions` selects rows ``a:b`` of this.

    Parameters
    ----------
    n_frames : int
        Frames in the sequence (``len(frames)``).
    every : int
        Frame step between the two images of a pair.

    Returns
    -------
    ndarray of int64, shape (P, 2)
    """
    if every < 1:
        raise DataError(f"camera_relative_motions: every must be >= 1, got {every}", field="every")
    idx = np.arange(0, max(int(n_frames), 0), every, dtype=np.int64)
    return np.column_stack([idx[:-1], idx[1:]]) if idx.size > 1 else np.zeros((0, 2), np.int64)


def _rp_terms(rels: Sequence[RelativeMotions]) -> dict[str, F64 | None]:
    """The roll/pitch and height terms of the concatenated rows (None unless every part has them; the heights'
    samples padded to the longest part)."""
    keys = ("rp_assumed", "rp_jacobian", "cov_given_rp")
    hkeys = ("height_jacobian", "height_t", "height_w", "height")
    if not rels or any(r.rp_assumed is None for r in rels):
        return dict.fromkeys(keys + hkeys)
    out: dict[str, F64 | None] = {k: np.concatenate([getattr(r, k) for r in rels]) for k in keys}
    if any(r.height_t is None for r in rels):
        return out | dict.fromkeys(hkeys)
    kk = max(r.height_t.shape[2] for r in rels)
    out["height_jacobian"] = np.concatenate([r.height_jacobian for r in rels])
    out["height"] = None if any(r.height is None for r in rels) else np.concatenate([r.height for r in rels])
    for k in ("height_t", "height_w"):
        out[k] = np.concatenate([np.pad(getattr(r, k), ((0, 0), (0, 0), (0, kk - r.height_t.shape[2]))) for r in rels])
    return out


def merge_camera_motions(
    parts: Sequence[tuple[RelativeMotions, CameraMotionReport]],
) -> tuple[RelativeMotions, CameraMotionReport]:
    """Concatenate the results of :func:`camera_relative_motions` on consecutive ``pairs`` slices, in order.

    ``merge_camera_motions([f(pairs=slice(0, 50)), f(pairs=slice(50, None))])`` equals one call over all pairs
    except at the joins: the first pair of each slice is registered without the previous pair's homography as
    the disparity prior (see ``pairs``). The report's ``ms`` is the sum of the parts (CPU time, not wall time).

    Parameters
    ----------
    parts : sequence of (RelativeMotions, CameraMotionReport)
        In pair order.

    Returns
    -------
    RelativeMotions
        ``source="camera"``.
    CameraMotionReport
    """
    if not parts:
        raise DataError("merge_camera_motions: no parts to merge")
    rels = [p[0] for p in parts]
    reps = [p[1] for p in parts]
    rel = RelativeMotions(
        t0=np.concatenate([r.t0 for r in rels]),
        t1=np.concatenate([r.t1 for r in rels]),
        delta=np.concatenate([r.delta.reshape(-1, 3) for r in rels]),
        cov=np.concatenate([r.cov.reshape(-1, 3, 3) for r in rels]),
        source="camera",
        **_rp_terms(rels),
    )
    rep = CameraMotionReport(
        t0=np.concatenate([r.t0 for r in reps]),
        t1=np.concatenate([r.t1 for r in reps]),
        ok=np.concatenate([r.ok for r in reps]),
        putative=np.concatenate([r.putative for r in reps]),
        inliers=np.concatenate([r.inliers for r in reps]),
        rms_px=np.concatenate([r.rms_px for r in reps]),
        H_21=np.concatenate([r.H_21.reshape(-1, 3, 3) for r in reps]),
        reasons=tuple(x for r in reps for x in r.reasons),
        ms=float(sum(r.ms for r in reps)),
        scale=np.concatenate([r.scale for r in reps]),
        path=tuple(x for r in reps for x in r.path),
    )
    return rel, rep


def _prior_check(delta: F64, prior: F64, height_m: float, spec: CameraSpec, cfg: VisionConfig) -> str:
    """Why a loop registration disagrees with the prior beyond the gates ("" when it agrees)."""
    side = height_m * min(spec.width / spec.fx, spec.height / spec.fy)
    dt = float(np.hypot(delta[0] - prior[0], delta[1] - prior[1]))
    dy = abs(math.degrees(math.remainder(float(delta[2] - prior[2]), 2 * math.pi)))
    if dt > cfg.loop_prior_gate * side or dy > cfg.loop_prior_gate_deg:
        return (
            f"the registration disagrees with the prior by {dt:.2f} m / {dy:.1f} deg (gates "
            f"{cfg.loop_prior_gate * side:.2f} m = vision.loop_prior_gate x footprint, {cfg.loop_prior_gate_deg:g} deg)"
        )
    return ""


def _continuity_outliers(
    t0: Sequence[float], t1: Sequence[float], delta: Sequence[F64], cov: Sequence[F64], cfg: VisionConfig
) -> dict[int, str]:
    """Rows of a pair sequence whose velocity breaks with their neighbours': ``{row: reason}``.

    On a periodic floor (tiles with grout lines, a grid) a registration can lock one period off: every inlier
    agrees, the fit looks as good as any, and the motion is off by a tile (in the simulated pool 0.25 m in 0.5 s).
    The vehicle cannot change its speed by that much from one frame to the next. Each row's velocity (its
    translation over its duration, in its first frame's axes: surge and sway, unchanged by a turn) is compared with
    the robust trend of the other rows within ``sequence_gate_window_s`` of its middle (per axis a Theil-Sen line in
    time, so that a vehicle speeding up is no outlier), at its time; a row more than ``sequence_gate`` times their
    scatter about that trend (1.4826 times the median distance; at least the row's own one-sigma) away is rejected.
    Fewer than 4 neighbours: no check. On the simulated pool (seeds 0 and 5, against the truth) the tile aliases
    stand 15-34 times the scatter off, the good rows at most 5 (the first pair, speeding up from rest).
    """
    n = len(t0)
    if n < 5:
        return {}
    tm = 0.5 * (np.asarray(t0) + np.asarray(t1))
    dt = np.maximum(np.asarray(t1) - np.asarray(t0), 1e-9)
    v = np.array([d[:2] for d in delta]) / dt[:, None]
    sv = np.sqrt(np.array([c[0, 0] + c[1, 1] for c in cov])) / dt
    out: dict[int, str] = {}
    w = float(cfg.sequence_gate_window_s)
    for r in range(n):
        nb = np.flatnonzero(np.abs(tm - tm[r]) <= w)
        nb = nb[nb != r]
        if nb.size < 4:
            continue
        # the neighbours' robust trend (Theil-Sen per axis: the vehicle may be speeding up), at this row's time
        i, j = np.triu_indices(nb.size, 1)
        ok = tm[nb][j] > tm[nb][i]
        acc = np.median((v[nb][j] - v[nb][i])[ok] / (tm[nb][j] - tm[nb][i])[ok, None], axis=0) if ok.any() else 0.0
        lvl = np.median(v[nb] - acc * (tm[nb] - tm[r])[:, None], axis=0)
        res = v[nb] - (lvl + acc * (tm[nb] - tm[r])[:, None])
        spread = 1.4826 * float(np.median(np.linalg.norm(res, axis=1)))
        dev = float(np.linalg.norm(v[r] - lvl))
        scale = max(spread, float(sv[r]))
        if dev > cfg.sequence_gate * scale:
            out[r] = (
                f"velocity {dev:.3f} m/s off the trend of the {nb.size} pairs within {w:g} s "
                f"({dev / scale:.0f} x their scatter; an alias on a periodic floor?)"
            )
    return out


def camera_relative_motions(
    frames: CameraFrames,
    spec: CameraSpec,
    *,
    altimeter: AltimeterSamples,
    attitude: AttitudeSamples | None = None,
    altimeter_mount: Mount | None = None,
    config: VisionConfig | None = None,
    every: int = 5,
    mask: NDArray | None = None,
    attitude_sigma_rad: float | None = None,
    altitude_sigma_m: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    pairs: slice | None = None,
    pair_frames: NDArray[np.int64] | None = None,
    source: str = "camera",
    prior_rotation_rad: NDArray | None = None,
    prior_motion: NDArray | None = None,
) -> tuple[RelativeMotions, CameraMotionReport]:
    """Relative-motion measurements of the vehicle from a camera sequence (paper Section II) for fusion.

    Frames ``0, every, 2 every, ...`` are used; each consecutive pair of them is registered (LoG, Harris, NCC,
    RANSAC homography; the previous pair's homography centres the disparity search), and the inliers give the
    metric motion of :func:`metric_motion`. Pairs that fail are skipped (and listed in the report).

    Parameters
    ----------
    frames : CameraFrames
        The images (files or in memory) with their times.
    spec : CameraSpec
        Intrinsics, distortion and mounting of the camera.
    altimeter : AltimeterSamples
        Range to the floor, interpolated at the frame times (invalid samples ignored).
    attitude : AttitudeSamples, optional
        AHRS roll and pitch (interpolated); the vehicle is taken as level without it.
    altimeter_mount : Mount, optional
        Altimeter mounting (beam along its z axis); body origin and straight down when omitted.
    config : VisionConfig, optional
    every : int
        Frame step between the two images of a pair.
    mask : ndarray of bool, shape (H, W), optional
        Where corners may be detected (False over overlays).
    attitude_sigma_rad : float, optional
        Roll/pitch one-sigma of the AHRS, rad (e.g. ``bundle.meta.attitude.sigma_deg`` in radians); default
        ``config.attitude_sigma_deg``; 0 when no attitude is given: the vehicle is then taken as level, with
        ``config.level_sigma_deg`` for that assumption (a tilt common to both frames of a pair).
    altitude_sigma_m : float, optional
        One-sigma noise of an altimeter sample, m (e.g. ``bundle.meta.altimeter.sigma_m``); default
        ``config.altitude_sigma_m``. Each frame's height is a line fit through a window of samples; its error, and
        the correlation of the two heights of a pair, follow from the fit (:func:`floor_height_cov`).
    progress : callable, optional
        ``progress(done, total)`` after each pair (the CLI draws a bar with it), ``total`` the pairs of this call.
    pairs : slice, optional
        Register only these pairs (rows of :func:`camera_pair_frames`, step 1), e.g. ``slice(100, 200)``: for
        splitting a long sequence over worker processes; join the results with :func:`merge_camera_motions`. The
        first pair of a slice starts without a disparity prior (as after a failed pair), so the join can differ
        from one sequential call by that prior only. Everything passed in (frames, spec, streams, config) pickles;
        a ``progress`` callback need not.
    pair_frames : ndarray of int, shape (P, 2), optional
        Register exactly these frame pairs ``(j, i)`` (``j`` the earlier frame; rows sorted by ``i``) instead of
        the ``every`` sequence, e.g. loop closures from :func:`camera_loop_pairs`. A pair that continues the
        previous one (its ``j`` is the previous ``i``) gets the previous homography as its disparity prior, as in
        the sequence; any other pair starts without one. ``every`` and ``pairs`` are then ignored.
    source : str
        ``source`` of the returned rows (``"camera_loop"`` for loop closures).
    prior_rotation_rad : ndarray, shape (P,), optional
        With ``pair_frames``: the heading change of each pair on the navigation prior, rad. Under ``[vision]
        matcher = "auto"``, a pair turned beyond ``paper_max_rotation_deg`` goes to the invariant path directly
        (:func:`auvnav.vision.register_pair`).
    prior_motion : ndarray, shape (P, 3), optional
        With ``pair_frames``: each pair's body motion ``(dx, dy, dyaw)`` on the navigation prior
        (:func:`auvnav.vision.loops.loop_prior_motion`). A registration whose translation differs from it by more
        than ``loop_prior_gate`` times the narrower side of the floor footprint, or whose rotation by more than
        ``loop_prior_gate_deg``, is rejected (the geometric check of a loop closure: frames of another place that
        happen to register, e.g. on a repetitive floor).

    Returns
    -------
    RelativeMotions
        ``source`` as given, rows sorted by ``t1``.
    CameraMotionReport
    """
    import time

    cfg = config or VisionConfig()
    t_start = time.perf_counter()
    sequence = pair_frames is None  # consecutive pairs (their motions are checked against each other)
    if pair_frames is not None:
        pair_frames = np.asarray(pair_frames, dtype=np.int64).reshape(-1, 2)
        bad = np.flatnonzero(
            (pair_frames[:, 0] >= pair_frames[:, 1]) | (pair_frames[:, 0] < 0) | (pair_frames[:, 1] >= len(frames))
        )
        if bad.size:
            raise DataError(
                f"camera_relative_motions: pair_frames row {bad[0]} = {pair_frames[bad[0]].tolist()} is not (j, i) "
                f"with 0 <= j < i < {len(frames)}",
                field="pair_frames",
                index=int(bad[0]),
            )
        if np.any(np.diff(pair_frames[:, 1]) < 0):
            raise DataError("camera_relative_motions: pair_frames rows must be sorted by their second frame")
    else:
        pair_frames = camera_pair_frames(len(frames), every)
        if pairs is not None:
            if not isinstance(pairs, slice) or pairs.step not in (None, 1):
                raise DataError(
                    f"camera_relative_motions: pairs must be a slice with step 1, got {pairs!r}", field="pairs"
                )
            pair_frames = pair_frames[pairs]
    if prior_rotation_rad is not None:
        prior_rotation_rad = np.asarray(prior_rotation_rad, dtype=np.float64).reshape(-1)
        if prior_rotation_rad.shape[0] != len(pair_frames):
            raise DataError(
                f"camera_relative_motions: prior_rotation_rad has {prior_rotation_rad.shape[0]} values for "
                f"{len(pair_frames)} pairs",
                field="prior_rotation_rad",
            )
    if prior_motion is not None:
        prior_motion = np.asarray(prior_motion, dtype=np.float64).reshape(-1, 3)
        if prior_motion.shape[0] != len(pair_frames):
            raise DataError(
                f"camera_relative_motions: prior_motion has {prior_motion.shape[0]} rows for {len(pair_frames)} pairs",
                field="prior_motion",
            )
    idx = np.unique(pair_frames) if len(pair_frames) else np.zeros(0, np.int64)
    if attitude_sigma_rad is not None:
        att_sigma = float(attitude_sigma_rad)
    else:
        att_sigma = math.radians(cfg.attitude_sigma_deg) if attitude is not None else 0.0
    level = attitude is None or len(attitude) == 0
    lvl_sigma = math.radians(cfg.level_sigma_deg) if level else 0.0
    amount = altimeter_mount or Mount()
    r_bc = spec.mount.r_b

    def image(i: int) -> NDArray:
        if frames.images is not None:
            return frames.images[i]
        return read_image(frames.path(i))

    def rp_at(tq: float) -> tuple[float, float]:
        if attitude is None or len(attitude) == 0:
            return (0.0, 0.0)
        r = float(np.interp(tq, attitude.t, attitude.rpy[:, 0]))
        p = float(np.interp(tq, attitude.t, attitude.rpy[:, 1]))
        return (r, p)

    # height of the body origin above the floor at each valid altimeter sample: the range times the down-component
    # of the beam plus the transducer's lever arm, with the attitude of that sample (smooth as the vehicle moves)
    # (only the samples that the frames of this call can use)
    window = float(cfg.altitude_window_s)
    am = np.asarray(altimeter.valid, dtype=bool) & np.isfinite(altimeter.altitude)
    if idx.size:
        reach = 0.5 * window + 2.0
        ft = np.asarray(frames.t, dtype=np.float64)[idx]
        am &= (altimeter.t >= ft.min() - reach) & (altimeter.t <= ft.max() + reach)
    alt_t, hb = body_heights(altimeter, attitude, amount, mask=am)
    r_bc_v = np.asarray(r_bc, dtype=np.float64)
    alt_sigma = cfg.altitude_sigma_m if altitude_sigma_m is None else float(altitude_sigma_m)

    def height_at(tq: float, rp: tuple[float, float]) -> tuple[float, FloorHeight]:
        return _camera_height(alt_t, hb, tq, rp, r_bc_v, window, alt_sigma, cfg)

    rows_t0, rows_t1, rows_d, rows_c = [], [], [], []
    rows_rp, rows_G, rows_cr = [], [], []  # the roll/pitch terms (RelativeMotions.rp_assumed ...)
    rows_hj, rows_ht, rows_hw = [], [], []  # the heights' terms (RelativeMotions.height_jacobian ...)
    rows_h: list[tuple[float, float]] = []  # the camera heights assumed (RelativeMotions.height)
    rows_k: list[int] = []  # the pair of each row
    rep_t0, rep_t1, rep_ok, rep_put, rep_inl, rep_rms, rep_H, rep_reason, rep_scale = ([] for _ in range(9))
    rep_path: list[str] = []
    prev_H: NDArray | None = None
    prev_i = -1
    total = len(pair_frames)
    # features of the frames still needed by a later pair (a sequence keeps one; loop pairs a few)
    last_use = {int(f): r for r, row in enumerate(pair_frames) for f in row}
    feats: dict[int, Features] = {}

    def features(f: int) -> Features:
        if f not in feats:
            feats[f] = detect_features(image(f), cfg, mask=mask)
        return feats[f]

    for k, (j, i) in enumerate(pair_frames.tolist()):
        t0, t1 = float(frames.t[j]), float(frames.t[i])
        if j != prev_i:
            prev_H = None
        prev_feat, feat = features(j), features(i)
        for f in (j, i):
            if last_use[f] == k:
                feats.pop(f, None)
        prev_i = i
        prot = None if prior_rotation_rad is None else float(prior_rotation_rad[k])
        reg = register_pair(prev_feat, feat, cfg, predicted_H=prev_H, predicted_rotation_rad=prot, camera=spec)
        if not reg and prev_H is not None:
            reg = register_pair(prev_feat, feat, cfg, predicted_rotation_rad=prot, camera=spec)
        reason = "" if reg else str(getattr(reg.fit, "reason", "failed"))
        H = np.full((3, 3), np.nan)
        rms = math.nan
        scale = math.nan
        good = False
        if reg and isinstance(reg.fit, HomographyFit):
            H = reg.fit.H_21
            rms = reg.fit.report.rms_px
            rp1, rp2 = rp_at(t0), rp_at(t1)
            (h1, fit1), (h2, fit2) = height_at(t0, rp1), height_at(t1, rp2)
            if not (math.isfinite(h1) and math.isfinite(h2) and h1 > 0 and h2 > 0):
                reason = "no valid altimeter range at the frame times"
            else:
                inl = reg.fit.inliers
                try:
                    mm = metric_motion(
                        reg.matches.xy1[inl],
                        reg.matches.xy2[inl],
                        spec,
                        rp1=rp1,
                        rp2=rp2,
                        height1_m=h1,
                        height2_m=h2,
                        altitude_sigma_m=alt_sigma,
                        attitude_sigma_rad=att_sigma,
                        undistort=False,
                        height_cov=floor_height_cov(fit1, fit2),
                        level_sigma_rad=lvl_sigma,
                        height_rp_jacobian=_height_rp_jacobian(rp1, rp2, r_bc_v),
                    )
                except DataError as exc:
                    reason = str(exc)
                else:
                    reason = "" if prior_motion is None else _prior_check(mm.delta, prior_motion[k], h1, spec, cfg)
                    good = not reason
                if good:
                    scale = mm.scale
                    rows_k.append(k)
                    rows_t0.append(t0)
                    rows_t1.append(t1)
                    rows_d.append(mm.delta)
                    rows_c.append(mm.cov)
                    rows_rp.append(np.array([rp1[0], rp1[1], rp2[0], rp2[1]]))
                    rows_G.append(mm.rp_jacobian)
                    rows_cr.append(mm.cov_given_rp)
                    rows_hj.append(mm.height_jacobian)
                    rows_ht.append((alt_t[fit1.index], alt_t[fit2.index]))
                    rows_hw.append((fit1.sigma_m * fit1.weight, fit2.sigma_m * fit2.weight))
                    rows_h.append((h1, h2))
        prev_H = H if good else None
        rep_t0.append(t0)
        rep_t1.append(t1)
        rep_ok.append(good)
        rep_put.append(len(reg.matches))
        rep_inl.append(reg.n_inliers)
        rep_rms.append(rms)
        rep_H.append(H)
        rep_reason.append(reason)
        rep_scale.append(scale)
        rep_path.append(reg.path)
        if progress is not None:
            progress(k + 1, total)
    if sequence and cfg.sequence_gate > 0:
        for r, why in _continuity_outliers(rows_t0, rows_t1, rows_d, rows_c, cfg).items():
            rep_ok[rows_k[r]] = False
            rep_reason[rows_k[r]] = why
        keep = [r for r in range(len(rows_k)) if rep_ok[rows_k[r]]]
        rows = (rows_t0, rows_t1, rows_d, rows_c, rows_rp, rows_G, rows_cr, rows_hj, rows_ht, rows_hw, rows_h)
        rows_t0, rows_t1, rows_d, rows_c, rows_rp, rows_G, rows_cr, rows_hj, rows_ht, rows_hw, rows_h = (
            [x[r] for r in keep] for x in rows
        )
    rel = RelativeMotions.from_rows(
        rows_t0, rows_t1, rows_d, rows_c, source, (rows_rp, rows_G, rows_cr), (rows_hj, rows_ht, rows_hw), rows_h
    )
    report = CameraMotionReport(
        t0=np.array(rep_t0, dtype=np.float64),
        t1=np.array(rep_t1, dtype=np.float64),
        ok=np.array(rep_ok, dtype=bool),
        putative=np.array(rep_put, dtype=np.int64),
        inliers=np.array(rep_inl, dtype=np.int64),
        rms_px=np.array(rep_rms, dtype=np.float64),
        H_21=np.array(rep_H, dtype=np.float64).reshape(-1, 3, 3),
        reasons=tuple(rep_reason),
        ms=1e3 * (time.perf_counter() - t_start),
        scale=np.array(rep_scale, dtype=np.float64),
        path=tuple(rep_path),
    )
    return rel, report
