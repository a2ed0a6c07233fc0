"""Image mosaic from chained frame-to-frame homographies (paper Section II-D: "the two image frames can be warped
together to form a mosaic").

Frame ``k`` is mapped into the reference frame 0 by ``T_k = T_(k-1) H_(k-1,k)^-1`` (``H_(k-1,k)`` maps frame
``k-1`` pixels into frame ``k``), then onto a canvas by one similarity ``S`` that fits the whole sequence into
``max_size_px`` (bounded memory for long sequences). Frames are blended by feathering: each pixel weighs its
distance to its frame's border, so seams fade (Szeliski, *Image Alignment and Stitching: A Tutorial*, 2006,
Sec. 6.2 "feathering").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import CameraFrames, CameraSpec
from .config import VisionConfig
from .homography import apply_homography
from .invariant import register_pair
from .register import detect_features, read_image

__all__ = ["Mosaic", "build_mosaic", "chain_homographies", "pose_floor_homographies"]

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Mosaic:
    """A blended mosaic.

    Attributes
    ----------
    image : ndarray of uint8, shape (Hc, Wc) or (Hc, Wc, 3)
        The canvas (0 where no frame falls).
    coverage : ndarray of bool, shape (Hc, Wc)
        True where at least one frame contributed.
    canvas_from_frame : ndarray, shape (N, 3, 3)
        Homography from each used frame's pixels to canvas pixels.
    frames : ndarray of int, shape (N,)
        Indices of the frames drawn.
    scale : float
        Canvas pixels per reference-frame pixel (<= 1; < 1 when the canvas was bounded).
    failed_pairs : int
        Pairs whose registration failed (bridged by the previous pair's motion).
    dropped : int
        Frames left out because their placement maps part of the drawn region to infinity (or behind the camera)
        or blows it up beyond ``MAX_BLOWUP`` times the median frame's canvas area.
    """

    image: NDArray[np.uint8]
    coverage: NDArray[np.bool_]
    canvas_from_frame: F64
    frames: NDArray[np.int64]
    scale: float
    failed_pairs: int
    dropped: int = 0

    def centres(self, shape: tuple[int, int]) -> F64:
        """Canvas positions (N, 2) of the centres of frames of shape (H, W): the camera track in pixels."""
        h, w = shape
        c = np.array([[(w - 1) / 2.0, (h - 1) / 2.0]])
        return np.vstack([apply_homography(T, c) for T in self.canvas_from_frame]).reshape(-1, 2)


def chain_homographies(H_pairs: NDArray) -> F64:
    """Reference-from-frame homographies (N+1, 3, 3) from N consecutive pair homographies ``H_(k-1,k)``.

    Parameters
    ----------
    H_pairs : ndarray, shape (N, 3, 3)
        ``H_pairs[k-1]`` maps frame ``k-1`` pixels into frame ``k``.

    Returns
    -------
    ndarray, shape (N+1, 3, 3)
        ``T_k`` maps frame ``k`` pixels into frame 0 (``T_0 = I``), normalised to ``T[2, 2] = 1``.
    """
    Hs = np.asarray(H_pairs, dtype=np.float64).reshape(-1, 3, 3)
    out = [np.eye(3)]
    for H in Hs:
        T = out[-1] @ np.linalg.inv(H)
        out.append(T / T[2, 2])
    return np.stack(out)


MAX_BLOWUP = 25.0  # a frame drawn larger than this many times the median frame area is a degenerate placement


def pose_floor_homographies(spec: CameraSpec, pos_n: NDArray, att, height_m: NDArray) -> F64:
    """Homographies (N, 3, 3) from each frame's ideal pixels to the floor's (north, east) in metres, from poses.

    For frame ``k`` with vehicle position ``p_k`` (N, 3; NED, m), attitude ``R_nb,k`` (scipy Rotation, N) and
    camera height ``h_k`` above a flat floor (N,; m): the pixel's ray ``K^-1 [u, v, 1]`` turned into the level
    heading frame (``R_lb(roll, pitch) R_bc``) meets the floor at ``h_k (r_x, r_y) / r_z`` (the back-projection
    of :func:`auvnav.vision.floor_points`), which the yaw turns into north/east about the camera centre
    ``p_k + R_nb,k r_bc``. As one projective map: ``G_k = [[R(yaw), c], [0, 1]] diag(h, h, 1) R_lc K^-1``
    (Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., eq. 8.1: a plane's image is a homography of it).
    ``G_(k+1)^-1 G_k`` is the pair homography of frames ``k`` and ``k + 1`` implied by the poses; ``G_k`` itself
    places frame ``k`` on the floor for :func:`build_mosaic` (``placements=``), with no chain.
    """
    from scipy.spatial.transform import Rotation

    rpy = att.as_euler("ZYX")[:, ::-1]  # roll, pitch, yaw
    Kinv = np.linalg.inv(spec.K)
    R_bc = spec.mount.R_bs
    pos = np.asarray(pos_n, dtype=np.float64)
    c_n = pos[:, :2] + att.apply(np.asarray(spec.mount.r_b, dtype=np.float64))[:, :2]
    h = np.asarray(height_m, dtype=np.float64)
    out = np.empty((pos.shape[0], 3, 3))
    for k in range(pos.shape[0]):
        r, p, y = (float(v) for v in rpy[k])
        R_lc = (Rotation.from_euler("ZYX", [0.0, p, r]) * R_bc).as_matrix()
        cy, sy = np.cos(y), np.sin(y)
        T = np.array([[cy, -sy, c_n[k, 0]], [sy, cy, c_n[k, 1]], [0.0, 0.0, 1.0]])
        out[k] = T @ np.diag([h[k], h[k], 1.0]) @ R_lc @ Kinv
    return out


def _feather(h: int, w: int) -> NDArray[np.float32]:
    x = np.minimum(np.arange(1, w + 1), np.arange(w, 0, -1)).astype(np.float32)
    y = np.minimum(np.arange(1, h + 1), np.arange(h, 0, -1)).astype(np.float32)
    return np.minimum(y[:, None], x[None, :])


def build_mosaic(
    images: CameraFrames | Sequence[NDArray],
    homographies: NDArray | None = None,
    *,
    config: VisionConfig | None = None,
    every: int = 1,
    max_size_px: int = 2048,
    blend: bool = True,
    mask: NDArray | None = None,
    reference: NDArray | None = None,
    roi: tuple[int, int, int, int] | None = None,
    camera: CameraSpec | None = None,
    progress: Callable[[int, int], None] | None = None,
    placements: NDArray | None = None,
) -> Mosaic:
    """Warp a sequence of frames into one mosaic (paper Section II-D).

    Parameters
    ----------
    images : CameraFrames or sequence of ndarray (H, W[, 3])
        The frames, in order.
    homographies : ndarray, shape (M - 1, 3, 3), optional
        Pair homographies ``H_(k-1,k)`` between consecutive *used* frames (``every``-th); estimated with the
        rule of :func:`~auvnav.vision.invariant.register_pair` when omitted (a failed pair reuses the
        previous pair's homography, or the identity).
    config : VisionConfig, optional
        Pipeline settings when homographies are estimated.
    every : int
        Use every ``every``-th frame.
    max_size_px : int
        Longest canvas side, pixels; the canvas is scaled down to fit.
    blend : bool
        Feather-blend overlaps (else later frames overwrite earlier ones).
    mask : ndarray of bool, shape (H, W), optional
        Corner mask for the estimation.
    reference : ndarray, shape (3, 3), optional
        Homography from the first frame's pixels to the mosaic plane, e.g. a top-down floor view from
        :func:`~auvnav.vision.egomotion.floor_rectification` (else the mosaic is drawn in the first frame's view).
    roi : (x0, y0, x1, y1), optional
        Part of every frame that is drawn, pixels (x1, y1 exclusive); e.g. the rows of an oblique camera that see
        the floor nearby (:func:`~auvnav.vision.egomotion.floor_roi`).
    camera : CameraSpec, optional
        With lens distortion: frames are undistorted (``cv2.remap``) before they are warped and the estimated
        homographies are fitted to undistorted matches, so that everything is in ideal pixels of ``camera.K``
        (given ``homographies`` must then be in ideal pixels too, as ``CameraMotionReport.H_21`` are).
    progress : callable, optional
        ``progress(done, total)``.
    placements : ndarray, shape (M, 3, 3), optional
        Each used frame's own homography onto the mosaic plane (e.g. :func:`pose_floor_homographies`, floor metres,
        with ``reference`` turning metres into canvas pixels): no pair homographies are chained (``homographies``
        must then be omitted).

    Returns
    -------
    Mosaic
        Frames whose placement maps part of the drawn region to infinity, behind the camera, or to more than
        ``MAX_BLOWUP`` times the median frame's area are left out (``dropped``), so a bad pair or a frame looking
        at the horizon cannot make the whole mosaic fail.

    Raises
    ------
    DataError
        No frames, a homography array of the wrong shape, or no frame left to draw.
    """
    if every < 1:
        raise DataError(f"build_mosaic: every must be >= 1, got {every}", field="every")
    if max_size_px < 16:
        raise DataError(f"build_mosaic: max_size_px must be >= 16, got {max_size_px}", field="max_size_px")
    n_all = len(images)
    if n_all == 0:
        raise DataError("build_mosaic: no frames")
    used = np.arange(0, n_all, every, dtype=np.int64)

    def get(i: int) -> NDArray:
        if isinstance(images, CameraFrames):
            if images.images is not None:
                return np.asarray(images.images[i])
            return read_image(images.path(i), grey=False)
        return np.asarray(images[i])

    raw_first = get(int(used[0]))
    h, w = raw_first.shape[:2]
    maps = None
    if camera is not None and np.any(camera.dist):
        dist = np.asarray(camera.dist, dtype=np.float64)
        maps = cv2.initUndistortRectifyMap(camera.K, dist, None, camera.K, (w, h), cv2.CV_32FC1)

    def ideal(im: NDArray) -> NDArray:
        return im if maps is None else cv2.remap(im, maps[0], maps[1], cv2.INTER_LINEAR)

    first = ideal(raw_first)
    failed = 0
    if placements is not None:
        P = np.asarray(placements, dtype=np.float64)
        if homographies is not None or P.shape != (len(used), 3, 3):
            raise DataError(
                f"build_mosaic: placements shape {P.shape}, expected ({len(used)}, 3, 3), and no homographies",
                field="placements",
            )
        H_pairs = None
    elif homographies is None:
        cfg = config or VisionConfig()
        pairs = []
        prev_f = detect_features(raw_first, cfg, mask=mask)
        last = np.eye(3)
        for k in range(1, len(used)):
            f = detect_features(get(int(used[k])), cfg, mask=mask)
            reg = register_pair(prev_f, f, cfg, predicted_H=last, camera=camera)
            if not reg:
                reg = register_pair(prev_f, f, cfg, camera=camera)
            if reg and reg.H_21 is not None:
                last = reg.H_21
            else:
                failed += 1
            pairs.append(last)
            prev_f = f
            if progress is not None:
                progress(k, 2 * (len(used) - 1))
        H_pairs = np.array(pairs).reshape(-1, 3, 3)
    else:
        H_pairs = np.asarray(homographies, dtype=np.float64)
        if H_pairs.shape != (len(used) - 1, 3, 3):
            raise DataError(
                f"build_mosaic: homographies shape {H_pairs.shape}, expected ({len(used) - 1}, 3, 3)",
                field="homographies",
            )
    T = chain_homographies(H_pairs) if H_pairs is not None else P
    if reference is not None:
        Rf = np.asarray(reference, dtype=np.float64)
        if Rf.shape != (3, 3) or not np.all(np.isfinite(Rf)):
            raise DataError(f"build_mosaic: reference must be a finite (3, 3) homography, got shape {Rf.shape}")
        T = Rf[None] @ T
    rx0, ry0, rx1, ry1 = (0, 0, w, h) if roi is None else (int(v) for v in roi)
    if not (0 <= rx0 < rx1 <= w and 0 <= ry0 < ry1 <= h):
        raise DataError(f"build_mosaic: roi {roi} must satisfy 0 <= x0 < x1 <= {w} and 0 <= y0 < y1 <= {h}")
    box = np.array([[rx0, ry0], [rx1 - 1, ry0], [rx1 - 1, ry1 - 1], [rx0, ry1 - 1]], dtype=np.float64)
    pts, keep = [], []
    for k in range(T.shape[0]):
        q = box @ T[k][:, :2].T + T[k][:, 2]
        w_ok = np.all(np.isfinite(q)) and np.all(q[:, 2] > 1e-9 * np.abs(q[:, :2]).max(initial=1.0))
        pts.append(q[:, :2] / q[:, 2:3] if w_ok else np.full((4, 2), np.nan))
        keep.append(bool(w_ok and np.all(np.isfinite(pts[-1]))))
    keep_a = np.array(keep)
    area = np.array(
        [abs(float(cv2.contourArea(p.astype(np.float32)))) if ok else np.nan for p, ok in zip(pts, keep, strict=True)]
    )
    if keep_a.any():
        med = float(np.nanmedian(area[keep_a]))
        keep_a &= area <= MAX_BLOWUP * max(med, 1e-12)
    if not keep_a.any():
        raise DataError(
            "build_mosaic: every frame's placement maps part of it to infinity (part of the frame above the "
            "horizon: restrict roi)"
        )
    dropped = int((~keep_a).sum())
    allp = np.concatenate([p for p, ok in zip(pts, keep_a, strict=True) if ok])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1])) + 1.0
    s = min(1.0, (max_size_px - 1) / span)
    S = np.array([[s, 0.0, -s * lo[0]], [0.0, s, -s * lo[1]], [0.0, 0.0, 1.0]])
    wc = int(np.ceil(s * (hi[0] - lo[0]))) + 1
    hc = int(np.ceil(s * (hi[1] - lo[1]))) + 1
    colour = first.ndim == 3
    ch = 3 if colour else 1
    acc = np.zeros((hc, wc, ch), np.float32)
    wsum = np.zeros((hc, wc), np.float32)
    feather = _feather(ry1 - ry0, rx1 - rx0) if blend else np.ones((ry1 - ry0, rx1 - rx0), np.float32)
    shift = np.array([[1.0, 0.0, rx0], [0.0, 1.0, ry0], [0.0, 0.0, 1.0]])
    C = S[None] @ T
    for k in range(C.shape[0]):
        if not keep_a[k]:
            continue
        im = first if k == 0 else ideal(get(int(used[k])))
        if im.shape[:2] != (h, w):
            raise DataError(f"build_mosaic: frame {int(used[k])} has shape {im.shape[:2]}, expected {(h, w)}")
        q = pts[k] * s + S[:2, 2]
        x0, y0 = np.floor(q.min(axis=0)).astype(int)
        x1, y1 = np.ceil(q.max(axis=0)).astype(int)
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, wc - 1), min(y1, hc - 1)
        if x1 < x0 or y1 < y0:
            continue
        off = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ C[k] @ shift
        size = (x1 - x0 + 1, y1 - y0 + 1)
        f = np.ascontiguousarray(im.astype(np.float32).reshape(h, w, ch)[ry0:ry1, rx0:rx1])
        wk = cv2.warpPerspective(feather, off, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        fk = cv2.warpPerspective(f, off, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        fk = fk.reshape(size[1], size[0], ch)
        roi = (slice(y0, y1 + 1), slice(x0, x1 + 1))
        if blend:
            acc[roi] += fk * wk[:, :, None]
            wsum[roi] += wk
        else:
            m = wk > 0.5
            acc[roi][m] = fk[m]
            wsum[roi][m] = 1.0
        if progress is not None:
            progress(len(used) - 1 + k, 2 * (len(used) - 1))
    cov = wsum > 1e-6
    out = np.zeros_like(acc)
    out[cov] = acc[cov] / wsum[cov][:, None]
    img = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    img = img if colour else img[:, :, 0]
    return Mosaic(img, cov, C[keep_a], used[keep_a], float(s), failed, dropped)
