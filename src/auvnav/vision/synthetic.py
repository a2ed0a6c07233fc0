"""Planted truth for the camera pipeline: a textured flat floor seen by a pinhole camera at known poses.

A floor texture image (rows, cols) lies on the horizontal plane ``down = floor_down_m`` of ``n``: texture pixel
(u = column, v = row) is the point ``north = north0 + v res``, ``east = east0 + u res``. A camera at ``p_c`` (n, m)
with attitude ``R_nc`` sees texture pixel ``u`` at image pixel ``x ~ K R_cn (A u - p_c)`` (a homography ``G``),
so views are rendered exactly with :func:`cv2.warpPerspective`, and the floor-induced homography between two
views is ``G_2 G_1^-1`` (H&Z Sec. 13.1, homography induced by a plane).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "FloorTexture",
    "PlantedPair",
    "camera_pose",
    "floor_homography",
    "floor_to_image",
    "make_texture",
    "planted_pair",
    "render_view",
]


@dataclass(frozen=True, eq=False)
class FloorTexture:
    """A floor texture placed in ``n``.

    Attributes
    ----------
    image : ndarray of uint8, shape (Ht, Wt)
        Texture (grey).
    res_m : float
        Metres per texture pixel.
    north0_m, east0_m : float
        Position of texture pixel (0, 0) in ``n``, m.
    floor_down_m : float
        Depth of the floor plane, m (positive down).
    """

    image: NDArray[np.uint8]
    res_m: float
    north0_m: float
    east0_m: float
    floor_down_m: float

    @property
    def A(self) -> NDArray[np.float64]:
        """(3, 3) map from homogeneous texture pixels (u, v, 1) to floor points (north, east, down) in ``n``."""
        r = self.res_m
        return np.array([[0.0, r, self.north0_m], [r, 0.0, self.east0_m], [0.0, 0.0, self.floor_down_m]])


def make_texture(
    shape: tuple[int, int] = (2000, 2000),
    *,
    res_m: float = 0.005,
    floor_down_m: float = 10.0,
    rng: int | np.random.Generator | None = 0,
) -> FloorTexture:
    """A seabed-like texture: multi-scale smoothed noise plus a few pebbles, centred on the origin of ``n``.

    Parameters
    ----------
    shape : (int, int)
        Texture size (rows, cols), pixels.
    res_m : float
        Metres per texture pixel.
    floor_down_m : float
        Floor depth, m.
    rng : int or Generator, optional
        Seed.

    Returns
    -------
    FloorTexture
    """
    gen = np.random.default_rng(rng)
    h, w = shape
    acc = np.zeros(shape, np.float32)
    for sigma, weight in ((1.5, 1.0), (4.0, 1.2), (12.0, 1.0), (40.0, 0.8)):
        layer = cv2.GaussianBlur(gen.standard_normal(shape).astype(np.float32), (0, 0), sigma)
        acc += weight * layer / (layer.std() + 1e-9)
    for _ in range(int(h * w / 4000)):
        cx, cy = gen.uniform(0, w), gen.uniform(0, h)
        r = gen.uniform(2, 9)
        cv2.circle(acc, (int(cx), int(cy)), int(r), float(gen.uniform(-3, 3)), -1, cv2.LINE_AA)
    acc = cv2.GaussianBlur(acc, (0, 0), 0.8)
    lo, hi = np.percentile(acc, [0.5, 99.5])
    img = np.clip((acc - lo) / (hi - lo) * 215 + 20, 0, 255).astype(np.uint8)
    return FloorTexture(img, float(res_m), -0.5 * h * res_m, -0.5 * w * res_m, float(floor_down_m))


def camera_pose(
    pos_n: NDArray, att_nb: Rotation, R_bc: Rotation, r_bc_b: NDArray
) -> tuple[NDArray[np.float64], Rotation]:
    """Camera centre ``p_c`` (3,) in ``n`` and attitude ``R_nc`` from the body pose and the camera mounting."""
    p = np.asarray(pos_n, dtype=np.float64) + att_nb.apply(np.asarray(r_bc_b, dtype=np.float64))
    return p, att_nb * R_bc


def floor_to_image(texture: FloorTexture, K: NDArray, p_c: NDArray, R_nc: Rotation) -> NDArray[np.float64]:
    """Homography ``G`` (3, 3) from texture pixels to image pixels of a camera at ``p_c`` (n, m), ``R_nc``."""
    R_cn = R_nc.inv().as_matrix()
    M = texture.A - np.outer(np.asarray(p_c, dtype=np.float64), [0.0, 0.0, 1.0])
    G = np.asarray(K, dtype=np.float64) @ R_cn @ M
    return G / G[2, 2] if abs(G[2, 2]) > 1e-12 else G


def render_view(
    texture: FloorTexture,
    K: NDArray,
    p_c: NDArray,
    R_nc: Rotation,
    size: tuple[int, int] = (640, 480),
    *,
    noise_sigma: float = 0.0,
    gain: float = 1.0,
    offset: float = 0.0,
    rng: int | np.random.Generator | None = None,
) -> NDArray[np.uint8]:
    """Render the floor as seen by a pinhole camera (no distortion), bicubic, optional noise and lighting change.

    Parameters
    ----------
    texture : FloorTexture
    K : ndarray, shape (3, 3)
        Intrinsics, pixels.
    p_c : ndarray, shape (3,)
        Camera centre in ``n``, m.
    R_nc : Rotation
        Camera attitude (camera axes into ``n``; OpenCV camera frame).
    size : (int, int)
        (width, height), pixels.
    noise_sigma : float
        Additive Gaussian noise, grey levels.
    gain, offset : float
        Brightness change ``gain * I + offset``.
    rng : int or Generator, optional
        Seed of the noise.

    Returns
    -------
    ndarray of uint8, shape (height, width)
    """
    G = floor_to_image(texture, K, p_c, R_nc)
    im = cv2.warpPerspective(texture.image, G, size, flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    if noise_sigma > 0 or gain != 1.0 or offset != 0.0:
        gen = np.random.default_rng(rng)
        f = im.astype(np.float32) * gain + offset
        if noise_sigma > 0:
            f += gen.normal(0.0, noise_sigma, im.shape).astype(np.float32)
        im = np.clip(f, 0, 255).astype(np.uint8)
    return im


def floor_homography(
    texture: FloorTexture, K: NDArray, pose1: tuple[NDArray, Rotation], pose2: tuple[NDArray, Rotation]
) -> NDArray[np.float64]:
    """The exact floor-induced ``H_21`` (3, 3) between two camera poses ``(p_c, R_nc)``: image 1 to image 2."""
    G1 = floor_to_image(texture, K, *pose1)
    G2 = floor_to_image(texture, K, *pose2)
    H = G2 @ np.linalg.inv(G1)
    return H / H[2, 2]


@dataclass(frozen=True, eq=False)
class PlantedPair:
    """Two views of a textured floor with the exact homography between them (:func:`planted_pair`).

    Attributes
    ----------
    image1, image2 : ndarray of uint8, shape (H, W)
    mask1, mask2 : ndarray of bool, shape (H, W)
        True where the view sees the texture (False where it looks past the texture's edge).
    H_21 : ndarray, shape (3, 3)
        Image-1 pixels to image-2 pixels, exact (the floor-induced homography of the two camera poses).
    """

    image1: NDArray[np.uint8]
    image2: NDArray[np.uint8]
    mask1: NDArray[np.bool_]
    mask2: NDArray[np.bool_]
    H_21: NDArray[np.float64]


def _coverage(texture: FloorTexture, K: NDArray, pose: tuple[NDArray, Rotation], size: tuple[int, int]) -> NDArray:
    G = floor_to_image(texture, K, *pose)
    ones = np.full(texture.image.shape[:2], 255, np.uint8)
    m = cv2.warpPerspective(ones, G, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    return cv2.erode(m, np.ones((7, 7), np.uint8)) > 0


def planted_pair(
    texture: FloorTexture,
    *,
    rotation_deg: float = 0.0,
    scale: float = 1.0,
    tilt_deg: float = 0.0,
    focal_px: float = 520.0,
    size: tuple[int, int] = (640, 480),
    noise_sigma: float = 2.0,
    gain: float = 1.0,
    rng: int | np.random.Generator | None = None,
) -> PlantedPair:
    """A viewpoint change over the floor with exact ground truth: in-plane rotation, scale and perspective tilt.

    View 1 looks straight down at the texture's centre from the height at which one image pixel covers one texture
    pixel (``focal_px * res_m``). View 2 looks at the same floor point, turned by ``rotation_deg`` about the
    vertical, from ``1 / scale`` of that distance (the floor appears ``scale`` times larger at the image centre),
    and pitched by ``tilt_deg`` along an arc about that point (the floor is seen obliquely: a perspective change
    as from a camera mounted at that tilt). Both are rendered by :func:`render_view` with independent noise; the
    homography is :func:`floor_homography` of the two poses, so it is exact.

    Parameters
    ----------
    texture : FloorTexture
        The floor (a real image placed on the floor plane works too: its pixels are the floor's).
    rotation_deg, scale, tilt_deg : float
        The viewpoint change of view 2 relative to view 1.
    focal_px : float
        Focal length of the pinhole camera, pixels (520 px: 63 deg across 640 px).
    size : (int, int)
        (width, height) of both views.
    noise_sigma, gain : float
        Grey-level noise of both views; brightness gain of view 2.
    rng : int or Generator, optional

    Returns
    -------
    PlantedPair
    """
    gen = np.random.default_rng(rng)
    w, h = size
    K = np.array([[focal_px, 0.0, (w - 1) / 2.0], [0.0, focal_px, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    th, tw = texture.image.shape[:2]
    target = texture.A @ np.array([(tw - 1) / 2.0, (th - 1) / 2.0, 1.0])
    height = focal_px * texture.res_m
    # camera axes in n: x east, y south, z down (nadir, heading north), then the yaw and the tilt about camera x
    R0 = Rotation.from_matrix(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    R1 = R0
    R2 = Rotation.from_euler("z", np.radians(rotation_deg)) * R0 * Rotation.from_euler("x", np.radians(tilt_deg))
    p1 = target - height * R1.apply([0.0, 0.0, 1.0])
    p2 = target - (height / float(scale)) * R2.apply([0.0, 0.0, 1.0])
    pose1, pose2 = (p1, R1), (p2, R2)
    im1 = render_view(texture, K, *pose1, size, noise_sigma=noise_sigma, rng=gen)
    im2 = render_view(texture, K, *pose2, size, noise_sigma=noise_sigma, gain=gain, rng=gen)
    return PlantedPair(
        im1, im2, _coverage(texture, K, pose1, size), _coverage(texture, K, pose2, size),
        floor_homography(texture, K, pose1, pose2),
    )  # fmt: skip
