"""Monocular camera: the textured floor rendered by exact projection, through murky water, with its truth homography.

Geometry. A pinhole camera (intrinsics ``K``, OpenCV radial-tangential distortion ``dist``) at lever arm ``r_bc_b``
looks ahead and down, its optical axis ``tilt_deg`` below the body x axis (90 = straight down; image top towards
the bow). Each pixel's ray is intersected with the floor: exactly for the flat pool floor (a plane homography from
undistorted normalised coordinates to the floor, Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., 2004,
eq. 13.2), and for a relief by a fixed-point iteration of the ray parameter on a coarse grid (interpolated between
grid nodes). Objects on the floor are painted on the floor texture (seen from above), so the floor plane is the
only surface and :func:`floor_homography` is exact for the pool.

Radiometry (a simplified Jaffe-McGlamery model; Jaffe, IEEE JOE 15(2), 1990, eqs. 1-8): lights at the camera with
a ``cos^k`` cone and ``1/d^2`` falloff, Lambertian floor of the texture's albedo, attenuation ``exp(-c_k d)`` per
colour channel along the light and the return path, a backscatter veil ``B_k (1 - exp(-c_k d))``, ambient light,
marine snow (bright blurred specks), and additive sensor noise (drawn from a bank of pre-generated frames, for
speed). The smooth radiometric terms are computed on a 1/8-resolution grid and interpolated.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .._malloc import Tuning, apply_tuning, worker_tuning
from ..errors import ConfigError, OutputError
from ..executor import _spawn_is_safe
from ..geometry import interp_rotations, interp_vectors, rpy_from_rotation
from ..types import CameraFrames, CameraSpec, Mount, Trajectory
from ..units import DEG
from .config import CameraSimConfig
from .trajectory import TruthTrajectory, sample_times
from .world import World

__all__ = [
    "camera_intrinsics",
    "camera_mount",
    "camera_poses",
    "floor_homography",
    "floor_homography_from_truth",
    "render_frames",
    "simulate_camera",
]

F64 = NDArray[np.float64]
MAX_MEMORY_BYTES = 2 * 1024**3
_GAIN_UNIT = 50.0  # radiometric gain quantum 1/50 (2 %), range up to 5.1


def camera_mount(cfg: CameraSimConfig) -> tuple[F64, Rotation]:
    """Lever arm ``r_bc_b`` (3,) m and mounting ``R_bc`` of a camera tilted ``tilt_deg`` below the bow.

    Camera axes (OpenCV): ``z_c = cos(t) x_b + sin(t) z_b`` (optical axis), ``x_c = y_b`` (image right =
    starboard), ``y_c = z_c x x_c`` (image down).
    """
    t = cfg.tilt_deg * DEG
    z_c = np.array([math.cos(t), 0.0, math.sin(t)])
    x_c = np.array([0.0, 1.0, 0.0])
    y_c = np.cross(z_c, x_c)
    return np.array(cfg.lever_arm_m, dtype=np.float64), Rotation.from_matrix(np.stack([x_c, y_c, z_c], axis=1))


def camera_intrinsics(cfg: CameraSimConfig) -> F64:
    """Intrinsic matrix ``K`` (3, 3), px."""
    cx = cfg.width / 2.0 if cfg.cx is None else cfg.cx
    cy = cfg.height / 2.0 if cfg.cy is None else cfg.cy
    return np.array([[cfg.fx, 0.0, cx], [0.0, cfg.fy, cy], [0.0, 0.0, 1.0]])


def camera_poses(pos_n: F64, att: Rotation, r_bc_b: F64, R_bc: Rotation) -> tuple[F64, Rotation]:
    """Camera centres ``C_n`` (N, 3), m, and orientations ``R_nc = R_nb R_bc`` from body poses."""
    return pos_n + att.apply(r_bc_b), att * R_bc


def floor_homography(
    R_nc1: Rotation, C1_n: F64, R_nc2: Rotation, C2_n: F64, K: F64, floor_down: float, K2: F64 | None = None
) -> F64:
    """Exact homography ``H_21`` of the floor plane ``down = floor_down`` between two camera poses.

    A floor point ``X = (north, east, floor_down)`` projects to ``x_i ~ K R_cn,i (X - C_i) = G_i (north, east, 1)``
    with ``G_i = K R_cn,i [[1, 0, -C_x], [0, 1, -C_y], [0, 0, floor_down - C_z]]``; so ``H_21 = G_2 G_1^-1``
    (Hartley & Zisserman 2004, eq. 13.2, written for a plane in world coordinates).

    Parameters
    ----------
    R_nc1, R_nc2 : Rotation
        Camera orientations (single rotations).
    C1_n, C2_n : array_like, shape (3,)
        Camera centres in ``n``, m.
    K : ndarray, shape (3, 3)
        Intrinsics of image 1 (and of image 2 unless ``K2``).
    floor_down : float
        Down coordinate of the floor plane, m.

    Returns
    -------
    ndarray, shape (3, 3)
        ``H_21`` in *undistorted* pixel coordinates (``cv2.undistortPoints(..., P=K)``), normalised so that
        ``H[2, 2] = 1``.
    """
    G1 = _plane_to_image(R_nc1, np.asarray(C1_n, float), K, floor_down)
    G2 = _plane_to_image(R_nc2, np.asarray(C2_n, float), K if K2 is None else K2, floor_down)
    H = G2 @ np.linalg.inv(G1)
    return H / H[2, 2]


def _plane_to_image(R_nc: Rotation, C: F64, K: F64, floor_down: float) -> F64:
    M = np.array([[1.0, 0.0, -C[0]], [0.0, 1.0, -C[1]], [0.0, 0.0, floor_down - C[2]]])
    return K @ R_nc.inv().as_matrix() @ M


def floor_homography_from_truth(truth: Trajectory, t1: float, t2: float, camera: CameraSpec, floor_down: float) -> F64:
    """``H_21`` of the floor between the camera frames at times ``t1`` and ``t2`` of a (sampled) truth trajectory.

    Works from a bundle alone: ``floor_homography_from_truth(b.truth, t1, t2, b.meta.camera, floor_down)`` with
    the pool's ``floor_down`` (``world.flat_floor_down``, or ``SimConfig.pool.depth_m``). Poses are interpolated
    (linear position, slerp attitude) when a time falls between truth samples; the simulator puts every camera frame
    on a truth sample time when the truth rate is a multiple of the frame rate (the defaults are).

    Returns
    -------
    ndarray, shape (3, 3)
        ``H_21`` in undistorted pixel coordinates (see :func:`floor_homography`).
    """
    if truth.att is None:
        raise ConfigError("floor_homography_from_truth: the truth trajectory has no attitude")
    tq = np.array([t1, t2], dtype=np.float64)
    pos = interp_vectors(truth.t, truth.pos_n, tq)
    att = interp_rotations(truth.t, truth.att, tq)
    R_bc = camera.mount.R_bs
    C, R_nc = camera_poses(pos, att, camera.mount.r_b, R_bc)
    return floor_homography(R_nc[0], C[0], R_nc[1], C[1], camera.K, floor_down)


class _Renderer:
    """Precomputed rays and radiometric constants for one camera configuration."""

    def __init__(self, world: World, cfg: CameraSimConfig, rng: np.random.Generator) -> None:
        self.world, self.cfg = world, cfg
        w, h = cfg.width, cfg.height
        self.K = camera_intrinsics(cfg)
        self.dist = np.array(cfg.dist, dtype=np.float64)
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        pts = np.stack([uu.ravel(), vv.ravel()], axis=-1).reshape(-1, 1, 2)
        und = cv2.undistortPoints(pts, self.K, self.dist).reshape(-1, 2)
        self.xn = und.astype(np.float32).reshape(-1, 1, 2)  # normalised undistorted coordinates of each pixel
        # coarse grid for radiometry and relief (every 8 px, plus the last row and column)
        self.gs = 8
        gu = np.r_[np.arange(0, w, self.gs), w - 1].astype(np.float32)
        gv = np.r_[np.arange(0, h, self.gs), h - 1].astype(np.float32)
        gx, gy = np.meshgrid(gu, gv)
        gpts = np.stack([gx.ravel(), gy.ravel()], -1).reshape(-1, 1, 2)
        gund = cv2.undistortPoints(gpts, self.K, self.dist).reshape(-1, 2)
        self.grid_shape = gx.shape
        # each pixel's fractional node index: cv2.resize would assume pixel-centred samples, but the nodes sit
        # on pixels 0, 8, ..., and the last one on w - 1 (h - 1), so interpolate between the nodes themselves
        fu = np.interp(np.arange(w), gu, np.arange(gu.size)).astype(np.float32)
        fv = np.interp(np.arange(h), gv, np.arange(gv.size)).astype(np.float32)
        self.node_u, self.node_v = np.meshgrid(fu, fv)  # (h, w) float32 maps for cv2.remap
        # pixels up to the last regular node (a multiple of 8) have the fractional node index coordinate / 8: there
        # cv2.warpAffine interpolates the smooth uint8 radiometric fields with fixed-point weights (1/32 steps),
        # about 10x faster than cv2.remap with float maps; the few pixels past it are remapped as before
        self.node_affine = np.array([[1.0 / self.gs, 0.0, 0.0], [0.0, 1.0 / self.gs, 0.0]])
        self.x_edge = int(gu[-2]) + 1 if gu[-1] > gu[-2] else w
        self.y_edge = int(gv[-2]) + 1 if gv[-1] > gv[-2] else h
        self.ray_c_grid = np.c_[gund, np.ones(len(gund))]  # (G, 3) rays in c
        self.att = np.array(cfg.attenuation_m, dtype=np.float64)[::-1]  # BGR order
        self.veil = np.array(cfg.veil, dtype=np.float64)[::-1]
        half = 0.5 * cfg.light_beam_deg * DEG
        self.k_spot = math.log(0.5) / math.log(max(math.cos(half), 1e-6))
        self.spot = (1.0 / np.linalg.norm(self.ray_c_grid, axis=1)) ** self.k_spot  # lamp cone, axis = optics
        self.noise_seed = int(rng.integers(2**62))
        self.noise_pos: list[NDArray[np.uint8]] = []
        self.noise_neg: list[NDArray[np.uint8]] = []
        self.tex = world.texture
        self.detail = world.detail

    def __getstate__(self) -> dict:
        # workers rebuild the noise bank from its seed instead of receiving 30 MB of noise
        state = dict(self.__dict__)
        state["noise_pos"], state["noise_neg"] = [], []
        return state

    def _noise_bank(self) -> None:
        cfg = self.cfg
        rng = np.random.default_rng(self.noise_seed)
        for _ in range(16):
            nz = np.round(rng.standard_normal((cfg.height, cfg.width, 3)) * cfg.noise_sigma)
            self.noise_pos.append(np.clip(nz, 0, 255).astype(np.uint8))
            self.noise_neg.append(np.clip(-nz, 0, 255).astype(np.uint8))

    def _upsample(self, coarse: NDArray) -> NDArray:
        """Bilinear interpolation of a coarse-grid array (grid_shape[, C]) to every pixel (h, w[, C])."""
        return cv2.remap(coarse, self.node_u, self.node_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def _upsample8(self, coarse: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """:meth:`_upsample` of a smooth uint8 field (fixed-point weights, 1/32 steps, up to the last regular node)."""
        w, h, x1, y1 = self.cfg.width, self.cfg.height, self.x_edge, self.y_edge
        fine = cv2.warpAffine(
            coarse,
            self.node_affine,
            (w, h),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        if x1 < w:
            fine[:, x1:] = cv2.remap(
                coarse, self.node_u[:, x1:], self.node_v[:, x1:], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
        if y1 < h:
            fine[y1:] = cv2.remap(
                coarse, self.node_u[y1:], self.node_v[y1:], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
        return fine

    def _grid_rays_n(self, R_nc: Rotation) -> F64:
        return R_nc.apply(self.ray_c_grid)

    def render(self, C: F64, R_nc: Rotation, rng: np.random.Generator) -> NDArray[np.uint8]:
        """One BGR frame from camera centre ``C`` (3,) and orientation ``R_nc``."""
        cfg, world = self.cfg, self.world
        w, h = cfg.width, cfg.height
        n0, _, e0, _ = world.extent
        d_g = self._grid_rays_n(R_nc)  # (G, 3)
        if np.any(d_g[:, 2] <= 1e-6):
            raise ConfigError("sim.camera: a pixel ray points above the horizon; increase camera.tilt_deg")
        if world.flat_floor_down is not None:
            zf = world.flat_floor_down
            lam_g = (zf - C[2]) / d_g[:, 2]
            # X = C + lam R d_c with lam = (zf - C_z) / (R d_c)_z: projective in d_c = (x, y, 1)
            P = R_nc.as_matrix()
            top = (zf - C[2]) * P[:2] + np.outer(C[:2], P[2])  # numerators of north, east (times (R d_c)_z)
            # rows (east, north, 1): the output is one contiguous (col, row) map, which cv2.remap takes whole,
            # instead of two strided views it would copy first
            Hm = np.vstack([top[::-1], P[2]])
            Hm[0] = (Hm[0] - e0 * Hm[2]) / world.texture_res
            Hm[1] = (Hm[1] - n0 * Hm[2]) / world.texture_res
            cr = cv2.perspectiveTransform(self.xn, Hm).reshape(h, w, 2)  # (col = east, row = north) texel coords
            map_col, map_row = cr[..., 0], cr[..., 1]
            tex_maps: tuple[NDArray, NDArray | None] = (cr, None)
        else:
            lam_g = (world.floor_at(C[0] + 0 * d_g[:, 0], C[1] + 0 * d_g[:, 1]) - C[2]) / d_g[:, 2]
            for _ in range(4):
                X = C + lam_g[:, None] * d_g
                lam_g = (world.floor_at(X[:, 0], X[:, 1]) - C[2]) / d_g[:, 2]
            # exact floor points on the coarse grid, interpolated between nodes (8 px apart)
            X = C + lam_g[:, None] * d_g
            coarse_row = ((X[:, 0] - n0) / world.texture_res).reshape(self.grid_shape).astype(np.float32)
            coarse_col = ((X[:, 1] - e0) / world.texture_res).reshape(self.grid_shape).astype(np.float32)
            map_row = self._upsample(coarse_row)
            map_col = self._upsample(coarse_col)
            tex_maps = (map_col, map_row)
        img = cv2.remap(self.tex, *tex_maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        if self.detail is not None:
            # fine periodic detail: the same map in detail texels, wrapped by the border mode
            sc = np.float32(world.texture_res / world.detail_res)
            size_d = self.detail.shape[0]
            dcol, drow = map_col * sc, map_row * sc
            dcol -= np.float32(size_d * math.floor(float(dcol.min()) / size_d))
            drow -= np.float32(size_d * math.floor(float(drow.min()) / size_d))
            det = cv2.remap(self.detail, dcol, drow, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            img = cv2.multiply(img, cv2.merge([det, det, det]), scale=1.0 / 128.0)
        if cfg.noiseless:
            return img
        # radiometry on the coarse grid, interpolated to full resolution
        norm_d = np.sqrt(np.einsum("ij,ij->i", d_g, d_g))
        dist = lam_g * norm_d  # range to the floor along each ray, m
        cos_floor = np.abs(d_g[:, 2]) / norm_d
        irr = cfg.light_power * self.spot * cos_floor / np.maximum(dist, 0.05) ** 2
        ext = np.exp(-np.outer(dist, self.att))  # (G, 3) one-way transmission
        gain = (irr[:, None] * ext + cfg.ambient) * ext
        veil = self.veil[None, :] * (1.0 - ext) * 255.0
        # gain in uint8 fixed point (1/GAIN_UNIT steps up to 255/GAIN_UNIT): a same-type multiply is 4x faster
        g8 = np.clip(gain * _GAIN_UNIT + 0.5, 0, 255).astype(np.uint8).reshape(*self.grid_shape, 3)
        gg = self._upsample8(g8)
        vv = self._upsample8(veil.reshape(*self.grid_shape, 3).astype(np.uint8))
        img8 = cv2.multiply(img, gg, scale=1.0 / _GAIN_UNIT)
        cv2.add(img8, vv, dst=img8)
        if not self.noise_pos:
            self._noise_bank()
        k = int(rng.integers(len(self.noise_pos)))
        cv2.add(img8, self.noise_pos[k], dst=img8)
        cv2.subtract(img8, self.noise_neg[k], dst=img8)
        # marine snow: bright blurred specks lit by the lamps
        n_snow = rng.poisson(cfg.snow_per_frame)
        if n_snow:
            xs = rng.integers(0, w, n_snow)
            ys = rng.integers(0, h, n_snow)
            rs = rng.integers(1, 4, n_snow)
            br = rng.integers(120, 255, n_snow)
            for x, y, r, b in zip(xs, ys, rs, br, strict=True):
                cv2.circle(img8, (int(x), int(y)), int(r), (int(b), int(b), int(b)), -1, lineType=cv2.LINE_AA)
        return img8


def render_frames(
    world: World, C_n: F64, R_nc: Rotation, cfg: CameraSimConfig, rng: np.random.Generator
) -> NDArray[np.uint8]:
    """Render N frames (N, H, W, 3) BGR uint8 from camera centres ``C_n`` (N, 3) and orientations ``R_nc``."""
    r = _Renderer(world, cfg, rng)
    return np.stack([r.render(C_n[i], R_nc[i], rng) for i in range(len(C_n))])


_BLOCK = 100
"""Frames per work block; each block draws from its own generator, so results do not depend on the workers."""

_JOB: dict = {}
"""The job of a camera worker process (received once, pickled, by the pool initializer)."""


def _encode_write(path: Path, img: NDArray[np.uint8], ext: str, params: list[int]) -> None:
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise OutputError(f"{path}: cannot encode image")
    try:
        path.write_bytes(buf.tobytes())
    except OSError as exc:
        raise OutputError(f"{path}: cannot write image ({exc.strerror or exc})") from None


def _render_block(b0: int, b1: int, job: dict, sink: Callable[[int, NDArray[np.uint8]], None]) -> None:
    rng = np.random.default_rng([job["base"], b0])
    s = job["truth"].state(job["t"][b0:b1])
    C, R_nc = camera_poses(s.pos_n, s.att, job["r_bc"], job["R_bc"])
    for i in range(b1 - b0):
        sink(b0 + i, job["renderer"].render(C[i], R_nc[i], rng))


def _worker_init(job: dict, malloc: Tuning = ()) -> None:
    apply_tuning(malloc)  # the parent's glibc heap tuning (auvnav._malloc.worker_tuning), if it has one
    cv2.setNumThreads(1)  # one process per core: no nested OpenCV threads
    _JOB.clear()
    _JOB.update(job)


def _worker_block(bounds: tuple[int, int]) -> int:
    job = _JOB
    b0, b1 = bounds
    root, names, ext, params = job["root"], job["names"], job["ext"], job["params"]
    _render_block(b0, b1, job, lambda k, img: _encode_write(root / names[k], img, ext, params))
    return b1 - b0


def _render_in_workers(
    blocks: list[tuple[int, int]], job: dict, workers: int, n: int, progress: Callable[[float], None] | None
) -> list[tuple[int, int]]:
    """Render and write blocks in spawned worker processes; return the blocks left for this process.

    Spawned, not forked: forking a process that runs OpenCV or BLAS threads can deadlock. A spawned worker imports
    the calling script again, so a script without an ``if __name__ == "__main__":`` guard would run itself in
    every worker: then (and if the pool breaks) the blocks are rendered by this process, with the same output.
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    if not _spawn_is_safe():
        return blocks
    done: set[tuple[int, int]] = set()
    try:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_worker_init, initargs=(job, worker_tuning())
        ) as ex:
            futures = {ex.submit(_worker_block, blk): blk for blk in blocks}
            count = 0
            for f in as_completed(futures):
                count += f.result()
                done.add(futures[f])
                if progress is not None:
                    progress(count / n)
    except (BrokenProcessPool, OSError):
        pass
    return [blk for blk in blocks if blk not in done]


def simulate_camera(
    truth: TruthTrajectory,
    world: World,
    cfg: CameraSimConfig,
    rng: np.random.Generator,
    *,
    camera_dir: str | Path | None = None,
    progress: Callable[[float], None] | None = None,
) -> tuple[CameraFrames, CameraSpec]:
    """Camera frames of a mission: written into ``camera_dir`` (``000000.jpg`` ...) or held in memory (RGB).

    Written frames are rendered and encoded by ``cfg.workers`` forked processes (blocks of frames, each block
    with its own seeded generator, so the images do not depend on the number of workers); in memory one process
    renders.
    """
    t = sample_times(truth.t0, truth.t1, cfg.fps)
    n = t.size
    if camera_dir is None and n * cfg.width * cfg.height * 3 > MAX_MEMORY_BYTES:
        raise ConfigError(
            f"sim.camera: {n} frames of {cfg.width}x{cfg.height} do not fit in memory; pass camera_dir "
            "(the CLI writes them into the bundle) or lower camera.fps"
        )
    r_bc, R_bc = camera_mount(cfg)
    ren = _Renderer(world, cfg, rng)
    ext = "." + cfg.image_format
    params = (
        [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality] if cfg.image_format == "jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    )
    names = tuple(f"{i:06d}{ext}" for i in range(n))
    root = None if camera_dir is None else Path(camera_dir)
    job = dict(
        base=int(rng.integers(2**62)),
        truth=truth,
        t=t,
        r_bc=r_bc,
        R_bc=R_bc,
        renderer=ren,
        root=root,
        names=names,
        ext=ext,
        params=params,
    )
    blocks = [(b0, min(n, b0 + _BLOCK)) for b0 in range(0, n, _BLOCK)]
    images = None
    if root is None:
        images = np.empty((n, cfg.height, cfg.width, 3), np.uint8)

        def keep(k: int, img: NDArray[np.uint8]) -> None:
            images[k] = img[:, :, ::-1]

        for b0, b1 in blocks:
            _render_block(b0, b1, job, keep)
            if progress is not None:
                progress(b1 / n)
    else:
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{root}: cannot create the camera folder ({exc.strerror or exc})") from None
        # worker processes pay about a second to start: worth it only for longer missions
        workers = min(cfg.workers, len(blocks) // 2) if len(blocks) >= 4 else 1
        todo = blocks
        if workers > 1:
            todo = _render_in_workers(blocks, job, workers, n, progress)
        if todo:
            with ThreadPoolExecutor(max_workers=1) as pool:
                for b0, b1 in todo:
                    futures: list = []

                    def put(k: int, img: NDArray[np.uint8], futures: list = futures) -> None:
                        futures.append(pool.submit(_encode_write, root / names[k], img, ext, params))

                    _render_block(b0, b1, job, put)
                    for f in futures:
                        f.result()
                    if progress is not None:
                        progress(b1 / n)
    R = R_bc
    spec = CameraSpec(
        file="camera.csv",
        mount=Mount(lever_arm_m=cfg.lever_arm_m, rotation_rpy_deg=tuple(float(x) for x in rpy_from_rotation(R) / DEG)),
        width=cfg.width,
        height=cfg.height,
        fx=cfg.fx,
        fy=cfg.fy,
        cx=float(ren.K[0, 2]),
        cy=float(ren.K[1, 2]),
        dist=cfg.dist,
        fps=cfg.fps,
    )
    if images is not None:
        return CameraFrames(t, images=images), spec
    return CameraFrames(t, files=names, root=root), spec
