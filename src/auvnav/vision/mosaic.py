"""Image mosaic from chained frame-to-frame homographies (paper Section II-D: "the two image frames can be warped
together to form a mosaic").

Frame ``k`` is mapped into the reference frame 0 by ``T_k = T_(k-1) H_(k-1,k)^-1`` (``H_(k-1,k)`` maps frame
``k-1`` pixels into frame ``k``), then onto a canvas by one similarity ``S`` that fits the whole sequence into
``max_size_px`` (bounded memory for long sequences). Frames are blended by feathering: each pixel weighs its
distance to its frame's border, so seams fade (Szeliski, *Image Alignment and Stitching: A Tutorial*, 2006,
Sec. 6.2 "feathering").

A mission's mosaic (:func:`odometry_mosaic`, what a run draws after the fusion) takes a window of the camera
odometry's frames and places each on the floor with its own navigated pose (:func:`pose_floor_homographies`, the
camera height from the altimeter range and the mountings: :func:`camera_heights`), else chains them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import AltimeterSamples, AttitudeSamples, CameraFrames, CameraSpec, Mount, Trajectory
from .config import VisionConfig
from .homography import apply_homography
from .invariant import register_pair
from .register import detect_features, read_image

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

__all__ = [
    "Mosaic",
    "PlacedMosaic",
    "build_mosaic",
    "camera_heights",
    "chain_homographies",
    "odometry_mosaic",
    "pose_floor_homographies",
]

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


# ------------------------------------------------------------------------------------ a mission's odometry mosaic
@dataclass(frozen=True, eq=False)
class PlacedMosaic:
    """A mission's camera mosaic (:func:`odometry_mosaic`) and how its frames were placed.

    Attributes
    ----------
    mosaic : Mosaic
    kind : str
        ``"pose"`` (each frame on the floor with its own pose, the altimeter height and the camera mounting) or
        ``"chain"`` (the odometry's pair homographies chained).
    ne_from_canvas : ndarray, shape (3, 3), or None
        For a ``"pose"`` mosaic, the homography from its canvas pixels to floor (north, east) metres (what
        georeferences it, :func:`auvnav.export.mosaic_grid`); None for a chain.
    """

    mosaic: Mosaic
    kind: str
    ne_from_canvas: F64 | None = None


def camera_heights(rng_m: F64, att: Rotation, spec: CameraSpec, mount: Mount | None) -> F64:
    """Camera heights above the floor (N,), m, from altimeter ranges (N,) along its beam and the attitude.

    ``att``: the N attitudes (``R_nb``). The floor lies ``range * beam_down + (R_lb r_ba)_z`` below the
    body origin (beam: the altimeter's z axis, ``R_lb`` the attitude without yaw) and the camera ``(R_lb r_bc)_z``
    below it; body origin and straight down when the altimeter has no mount (as
    :func:`auvnav.vision.camera_relative_motions` does).
    """
    from scipy.spatial.transform import Rotation

    m = mount or Mount()
    rpy = att.as_euler("ZYX")[:, ::-1]
    R_lb = Rotation.from_euler("ZYX", np.column_stack([np.zeros(len(rpy)), rpy[:, 1], rpy[:, 0]]))
    beam_down = (R_lb * m.R_bs).apply([0.0, 0.0, 1.0])[:, 2]
    r_ba = np.asarray(m.r_b, dtype=np.float64)
    r_bc = np.asarray(spec.mount.r_b, dtype=np.float64)
    return rng_m * beam_down + R_lb.apply(r_ba)[:, 2] - R_lb.apply(r_bc)[:, 2]


def odometry_mosaic(
    frames: CameraFrames,
    H_21: NDArray,
    *,
    every: int,
    max_frames: int,
    spec: CameraSpec | None,
    altimeter: AltimeterSamples | None,
    altimeter_mount: Mount | None = None,
    attitude: AttitudeSamples | None = None,
    pose_at: Callable[[F64], Trajectory] | None = None,
    config: VisionConfig | None = None,
) -> PlacedMosaic:
    """Camera mosaic of ``max_frames`` consecutive odometry frames (``0, every, 2 every, ...``) from the middle.

    ``H_21`` are the odometry's pair homographies (one per pair of used frames; a failed pair, not finite, takes the
    previous pair's, the identity at the start). With the camera's intrinsics and mounting (``spec``), an
    altimeter and poses with attitude (``pose_at(t)``: the navigation solution at the frame times, e.g. the
    smoothed trajectory interpolated), every frame is placed on the floor with its own pose
    (:func:`pose_floor_homographies`): a top-down metric map whose geometry comes from the navigation solution, so
    it does not drift like a chain of image homographies (each chained pair adds its perspective error; with an
    oblique camera the chained strip narrows and bends within a hundred frames). Otherwise the frames are chained
    by the pair homographies (paper Section II-D), top-down from the first frame's height and tilt when the
    altimeter gives them.

    Raises
    ------
    DataError
        The homographies do not match the used frames, or no mosaic can be drawn.
    """
    cam = frames
    H = np.array(H_21, dtype=np.float64).reshape(-1, 3, 3)
    idx = np.arange(0, len(cam), every)
    if H.shape[0] != idx.size - 1 or H.shape[0] == 0:
        raise DataError(f"{H.shape[0]} pair homographies for {idx.size} used frames")
    prev = np.eye(3)
    for k in range(H.shape[0]):
        if not np.all(np.isfinite(H[k])):
            H[k] = prev
        prev = H[k]
    n = min(max_frames, idx.size)
    s0 = (idx.size - n) // 2
    used = idx[s0 : s0 + n]
    images = [cam.images[i] if cam.images is not None else read_image(cam.path(int(i)), grey=False) for i in used]
    on_floor: CameraSpec | None = None  # the chain drawn top-down on the floor (undistorted) when set
    reference: F64 | None = None
    roi: tuple[int, int, int, int] | None = None
    alt = altimeter
    ok = alt.valid & np.isfinite(alt.altitude) if alt is not None else None
    if spec is not None and alt is not None and ok is not None and ok.any():
        # the odometry's homographies are between undistorted pixels: undistort the frames too, and draw the
        # floor top-down (forward up)
        from .egomotion import floor_rectification, floor_roi

        on_floor = spec
        t_used = cam.t[used]
        h = np.interp(t_used, alt.t[ok], alt.altitude[ok])
        if pose_at is not None:
            at = pose_at(t_used)
            r, p = float(at.rpy[0, 0]), float(at.rpy[0, 1])
            G = pose_floor_homographies(spec, at.pos_n, at.att, camera_heights(h, at.att, spec, altimeter_mount))
            # each frame placed on the floor by its own pose (no chain), drawn top-down, forward (of the first
            # frame) up at fx / h px/m; frames that look past the horizon are dropped, not fatal
            ppm = spec.fx / max(float(h[0]), 1e-3)
            y0 = float(at.rpy[0, 2])
            c0 = G[0] @ np.array([spec.cx, spec.cy, 1.0])
            c0 = c0[:2] / c0[2]
            R0 = np.array([[np.cos(y0), np.sin(y0)], [-np.sin(y0), np.cos(y0)]])  # n -> heading frame
            M = np.eye(3)
            M[:2, :2] = np.array([[0.0, ppm], [-ppm, 0.0]]) @ R0
            M[:2, 2] = -M[:2, :2] @ c0
            try:
                pose_roi = floor_roi(spec, roll=r, pitch=p)
                mos = build_mosaic(images, placements=G, config=config, camera=spec, reference=M, roi=pose_roi)
                # canvas -> (north, east) m: any drawn frame's floor map after its canvas map's inverse
                k0 = int(mos.frames[0])
                return PlacedMosaic(mos, "pose", G[k0] @ np.linalg.inv(mos.canvas_from_frame[0]))
            except DataError:
                pass
        r = p = 0.0
        if attitude is not None:
            r = float(np.interp(t_used[0], attitude.t, attitude.rpy[:, 0]))
            p = float(np.interp(t_used[0], attitude.t, attitude.rpy[:, 1]))
        reference = floor_rectification(spec, height_m=float(h[0]), roll=r, pitch=p)
        roi = floor_roi(spec, roll=r, pitch=p)
    chain = H[s0 : s0 + n - 1]
    try:
        return PlacedMosaic(
            build_mosaic(images, chain, config=config, camera=on_floor, reference=reference, roi=roi), "chain"
        )
    except DataError:
        if on_floor is None:
            raise
        return PlacedMosaic(build_mosaic(images, chain, config=config), "chain")
