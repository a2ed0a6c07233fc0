"""Scenario worlds: the pool and the survey seabed (geometry for the sonar, texture for the camera).

A :class:`World` is a 2.5-D description: a height field ``floor_down`` (the down coordinate, m, of the top surface:
bare floor plus the objects lying on it) on a regular grid, the bare floor without objects, optional vertical walls
(the pool), the water surface at ``down = 0`` and a colour texture of the floor. Grids are indexed
``[row, col] = [north index, east index]``: cell ``(i, j)`` is at ``north = n0 + i * res``, ``east = e0 + j * res``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..atomic import atomic_write_bytes
from ..errors import OutputError
from .config import PoolConfig, SurveyConfig

__all__ = ["World", "make_pool", "make_survey"]

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class World:
    """A scenario map.

    Attributes
    ----------
    name : str
        ``"pool"`` or ``"survey"``.
    extent : tuple of 4 float
        ``(n0, n1, e0, e1)``: the mapped rectangle in ``n``, m.
    floor_down : ndarray, shape (H, W), float32
        Down coordinate of the top surface (floor and objects), m, at resolution ``height_res``.
    bare_down : ndarray, shape (H, W), float32
        Down coordinate of the bare floor, m.
    height_res : float
        m per height cell.
    texture : ndarray, shape (Ht, Wt, 3), uint8
        Floor colour (BGR, OpenCV order) at ``texture_res`` m per texel, same origin.
    texture_res : float
    detail : ndarray, shape (Hd, Wd), uint8, or None
        Periodic fine-detail tile multiplied onto the texture (128 = 1), at ``detail_res`` m per texel (the survey's
        coarse sand texture gets grain from it; the pool's 1 cm texture needs none).
    detail_res : float
    walls : bool
        Vertical walls on the four sides of ``extent`` (the pool).
    objects : tuple of dict
        Landmarks for plots: ``{"kind", "center_n", "size_m", "yaw_deg"}``.
    flat_floor_down : float or None
        The floor depth when the bare floor is a plane (the pool), else None.
    """

    name: str
    extent: tuple[float, float, float, float]
    floor_down: NDArray[np.float32]
    bare_down: NDArray[np.float32]
    height_res: float
    texture: NDArray[np.uint8]
    texture_res: float
    detail: NDArray[np.uint8] | None
    detail_res: float
    walls: bool
    objects: tuple[dict, ...] = field(default=())
    flat_floor_down: float | None = None

    @property
    def operating_area(self) -> tuple[float, float, float, float]:
        """The mapped rectangle (same as ``extent``)."""
        return self.extent

    def floor_at(self, north: ArrayLike, east: ArrayLike, *, bare: bool = False) -> F64:
        """Bilinear floor down-coordinate (m) at the given points (any equal shapes); edge values outside."""
        n = np.asarray(north, dtype=np.float64)
        e = np.asarray(east, dtype=np.float64)
        grid = self.bare_down if bare else self.floor_down
        r = np.clip((n - self.extent[0]) / self.height_res, 0, grid.shape[0] - 1.000001)
        c = np.clip((e - self.extent[2]) / self.height_res, 0, grid.shape[1] - 1.000001)
        r0, c0 = np.floor(r).astype(np.intp), np.floor(c).astype(np.intp)
        fr, fc = r - r0, c - c0
        g = grid
        return (
            g[r0, c0] * (1 - fr) * (1 - fc)
            + g[r0 + 1, c0] * fr * (1 - fc)
            + g[r0, c0 + 1] * (1 - fr) * fc
            + g[r0 + 1, c0 + 1] * fr * fc
        ).astype(np.float64)

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``world.npz``: arrays and metadata) and a PNG map beside it (``world.png``), atomically.

        Returns the npz path.
        """
        path = Path(path)
        meta = {
            "name": self.name,
            "extent": list(self.extent),
            "height_res": self.height_res,
            "texture_res": self.texture_res,
            "detail_res": self.detail_res,
            "walls": self.walls,
            "flat_floor_down": self.flat_floor_down,
            "objects": list(self.objects),
        }
        import io

        buf = io.BytesIO()
        step = max(1, int(round(0.05 / self.texture_res)))
        np.savez_compressed(
            buf,
            floor_down=self.floor_down,
            bare_down=self.bare_down,
            texture_preview=self.texture[::step, ::step],
            meta=np.array(json.dumps(meta)),
        )
        atomic_write_bytes(path, buf.getvalue())
        ok, png = cv2.imencode(".png", self.map_image())
        if not ok:  # pragma: no cover - cv2 failure
            raise OutputError(f"{path.with_suffix('.png')}: cannot encode the world map")
        atomic_write_bytes(path.with_suffix(".png"), png.tobytes())
        return path

    def map_image(self, *, px_per_m: float = 10.0) -> NDArray[np.uint8]:
        """A top view (BGR uint8): texture shaded by height, objects outlined, north up."""
        n0, n1, e0, e1 = self.extent
        h, w = int((n1 - n0) * px_per_m), int((e1 - e0) * px_per_m)
        tex = cv2.resize(self.texture, (w, h), interpolation=cv2.INTER_AREA)
        hf = cv2.resize(self.floor_down, (w, h), interpolation=cv2.INTER_LINEAR)
        gy, gx = np.gradient(hf)
        shade = np.clip(1.0 - 6.0 * (gx + gy), 0.4, 1.6)[..., None]
        img = np.clip(tex * shade, 0, 255).astype(np.uint8)
        for ob in self.objects:
            cn, ce = ob["center_n"][0], ob["center_n"][1]
            c = (int((ce - e0) * px_per_m), int((cn - n0) * px_per_m))
            cv2.circle(img, c, max(3, int(0.5 * max(ob["size_m"][:2]) * px_per_m)), (0, 0, 255), 1)
        return img[::-1].copy()  # north up


def fractal_noise(shape: tuple[int, int], rng: np.random.Generator, *, scale_px: float, octaves: int = 5) -> F64:
    """Zero-mean unit-std fractal noise (sum of upsampled random fields, amplitude halving per octave)."""
    h, w = shape
    out = np.zeros(shape, dtype=np.float32)
    amp, s = 1.0, float(scale_px)
    for _ in range(octaves):
        gh, gw = max(2, int(h / s) + 2), max(2, int(w / s) + 2)
        g = rng.standard_normal((gh, gw)).astype(np.float32)
        out += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        amp *= 0.5
        s /= 2.0
        if s < 1.0:
            break
    out -= out.mean()
    return out / max(float(out.std()), 1e-9)


def _detail_tile(rng: np.random.Generator, size: int = 2048, contrast: float = 0.35) -> NDArray[np.uint8]:
    """Periodic fine grain (128 = neutral): random field blurred with wrap-around so the tile repeats seamlessly."""

    def wrap_blur(a: NDArray[np.float32], sigma: float) -> NDArray[np.float32]:
        m = int(4 * sigma) + 1
        p = np.pad(a, m, mode="wrap")
        return cv2.GaussianBlur(p, (0, 0), sigma)[m:-m, m:-m]

    g = wrap_blur(rng.standard_normal((size, size)).astype(np.float32), 1.2)
    g2 = wrap_blur(rng.standard_normal((size, size)).astype(np.float32), 6.0)
    f = g / g.std() + 0.7 * g2 / g2.std()
    f = f / f.std()
    return np.clip(128 * (1 + contrast * f / 2.5), 0, 255).astype(np.uint8)


def _paint_disc(
    tex: NDArray[np.uint8], res: float, cn: float, ce: float, r: float, color: tuple[int, int, int]
) -> None:
    cv2.circle(tex, (int(ce / res), int(cn / res)), max(1, int(r / res)), color, -1, lineType=cv2.LINE_AA)


def _box_polygon(cn: float, ce: float, ln: float, we: float, yaw: float) -> F64:
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[ln, we], [ln, -we], [-ln, -we], [-ln, we]]) / 2
    rot = np.array([[c, -s], [s, c]])
    return corners @ rot.T + [cn, ce]


def make_pool(cfg: PoolConfig, rng: np.random.Generator) -> World:
    """Build the ``pool`` scenario (paper Section V: a test pool), origin at the south-west corner, surface at 0.

    Floor: square tiles with grout lines, dark lane lines along the length, per-tile colour variation and stains
    (so that the texture does not repeat); boxes, upright cylinders and a pipe on the floor raise the height field
    and are painted on the texture (seen from above).
    """
    L, W, D = cfg.length_m, cfg.width_m, cfg.depth_m
    hr = cfg.height_res_m
    hh, hw = int(round(L / hr)) + 1, int(round(W / hr)) + 1
    bare = np.full((hh, hw), D, dtype=np.float32)
    top = bare.copy()
    tr = cfg.texture_res_m
    th, tw = int(round(L / tr)) + 1, int(round(W / tr)) + 1
    # tiles: per-tile colour jitter, grout, lane lines, stains
    n_tn, n_te = int(L / cfg.tile_m) + 2, int(W / cfg.tile_m) + 2
    tile_jit = rng.normal(0.0, 0.06, (n_tn, n_te)).astype(np.float32)
    ii = (np.arange(th) * tr / cfg.tile_m).astype(np.intp)
    jj = (np.arange(tw) * tr / cfg.tile_m).astype(np.intp)
    base = 1.0 + tile_jit[ii][:, jj]
    stains = fractal_noise((th, tw), rng, scale_px=2.0 / tr)
    grain = fractal_noise((th, tw), rng, scale_px=0.05 / tr, octaves=3)
    lum = base * (1.0 + 0.12 * stains + 0.08 * grain)
    grout_w = max(1, int(round(0.008 / tr)))
    gn = (np.arange(th) * tr) % cfg.tile_m < grout_w * tr
    ge = (np.arange(tw) * tr) % cfg.tile_m < grout_w * tr
    lum[gn, :] *= 0.55
    lum[:, ge] *= 0.55
    b = np.clip(200 * lum, 0, 255)
    g = np.clip(150 * lum, 0, 255)
    r = np.clip(70 * lum, 0, 255)
    tex = np.stack([b, g, r], axis=-1).astype(np.uint8)
    # lane lines along north, dark blue, 0.25 m wide, ending 2 m from the walls with a T
    n_lanes = max(1, int(W // 2.5) - 1)
    for k in range(n_lanes):
        e = (k + 1) * W / (n_lanes + 1)
        p0 = (int((e - 0.125) / tr), int(2.0 / tr))
        p1 = (int((e + 0.125) / tr), int((L - 2.0) / tr))
        cv2.rectangle(tex, p0, p1, (90, 30, 20), -1)
        for nn in (2.0, L - 2.0):
            cv2.rectangle(
                tex,
                (int((e - 0.5) / tr), int((nn - 0.125) / tr)),
                (int((e + 0.5) / tr), int((nn + 0.125) / tr)),
                (90, 30, 20),
                -1,
            )
    objects: list[dict] = []

    # object positions: spread along the pool, away from the walls
    def spot() -> tuple[float, float]:
        return float(rng.uniform(5.0, L - 5.0)), float(rng.uniform(3.0, W - 3.0))

    gn_h = np.arange(hh)[:, None] * hr
    ge_h = np.arange(hw)[None, :] * hr
    for _ in range(cfg.n_boxes):
        cn, ce = spot()
        ln, we, hgt = rng.uniform(0.6, 1.4), rng.uniform(0.4, 1.0), rng.uniform(0.3, 0.7)
        yaw = float(rng.uniform(0, math.pi))
        poly = _box_polygon(cn, ce, ln, we, yaw)
        mask = np.zeros((hh, hw), np.uint8)
        cv2.fillPoly(mask, [np.round(poly[:, ::-1] / hr).astype(np.int32)], 1)
        top[mask > 0] = np.minimum(top[mask > 0], D - hgt)
        col = tuple(int(x) for x in rng.integers(60, 200, 3))
        cv2.fillPoly(tex, [np.round(poly[:, ::-1] / tr).astype(np.int32)], col, lineType=cv2.LINE_AA)
        inner = _box_polygon(cn, ce, ln * 0.6, we * 0.6, yaw)
        cv2.polylines(tex, [np.round(inner[:, ::-1] / tr).astype(np.int32)], True, (20, 20, 20), max(1, int(0.03 / tr)))
        objects.append(
            dict(kind="box", center_n=[cn, ce, D - hgt / 2], size_m=[ln, we, hgt], yaw_deg=math.degrees(yaw))
        )
    for _ in range(cfg.n_cylinders):
        cn, ce = spot()
        rad, hgt = rng.uniform(0.2, 0.45), rng.uniform(0.4, 1.0)
        d2 = (gn_h - cn) ** 2 + (ge_h - ce) ** 2
        m = d2 <= rad**2
        top[m] = np.minimum(top[m], D - hgt)
        _paint_disc(tex, tr, cn, ce, rad, (40, 40, 200))
        _paint_disc(tex, tr, cn, ce, rad * 0.5, (30, 160, 230))
        objects.append(
            dict(kind="cylinder", center_n=[cn, ce, D - hgt / 2], size_m=[2 * rad, 2 * rad, hgt], yaw_deg=0.0)
        )
    if cfg.pipe:
        cn0, ce0 = L * 0.62, 2.0
        cn1, ce1 = L * 0.7, W - 2.0
        rad = 0.15
        dn, de = cn1 - cn0, ce1 - ce0
        ll = math.hypot(dn, de)
        u = ((gn_h - cn0) * dn + (ge_h - ce0) * de) / ll
        dist = np.abs((gn_h - cn0) * de - (ge_h - ce0) * dn) / ll
        m = (u >= 0) & (u <= ll) & (dist < rad)
        hgt = rad + np.sqrt(np.maximum(rad**2 - dist**2, 0.0))
        top = np.where(m, np.minimum(top, D - hgt), top).astype(np.float32)
        cv2.line(
            tex,
            (int(ce0 / tr), int(cn0 / tr)),
            (int(ce1 / tr), int(cn1 / tr)),
            (40, 180, 220),
            max(1, int(2 * rad / tr)),
            cv2.LINE_AA,
        )
        cv2.line(
            tex,
            (int(ce0 / tr), int(cn0 / tr)),
            (int(ce1 / tr), int(cn1 / tr)),
            (90, 230, 250),
            max(1, int(0.6 * rad / tr)),
            cv2.LINE_AA,
        )
        objects.append(
            dict(
                kind="pipe",
                center_n=[(cn0 + cn1) / 2, (ce0 + ce1) / 2, D - rad],
                size_m=[ll, 2 * rad, 2 * rad],
                yaw_deg=math.degrees(math.atan2(de, dn)),
            )
        )
    return World(
        name="pool",
        extent=(0.0, L, 0.0, W),
        floor_down=top,
        bare_down=bare,
        height_res=hr,
        texture=tex,
        texture_res=tr,
        detail=None,
        detail_res=0.0,
        walls=True,
        objects=tuple(objects),
        flat_floor_down=D,
    )


def make_survey(cfg: SurveyConfig, rng: np.random.Generator) -> World:
    """Build the ``survey`` scenario: a fractal seabed with sand ripples, scattered rocks and man-made targets.

    The area is ``[0, size] x [0, size]`` in ``n``; the mean floor lies at ``depth_m``.
    """
    S, D = cfg.size_m, cfg.depth_m
    hr = cfg.height_res_m
    n = int(round(S / hr)) + 1
    relief = fractal_noise((n, n), rng, scale_px=cfg.relief_scale_m / hr).astype(np.float32)
    gn = (np.arange(n)[:, None] * hr).astype(np.float32)
    ge = (np.arange(n)[None, :] * hr).astype(np.float32)
    ripple_dir = rng.uniform(0, math.pi)
    ripples = 0.04 * np.sin(2 * math.pi * (gn * math.cos(ripple_dir) + ge * math.sin(ripple_dir)) / 0.8)
    bare = (D - cfg.relief_m * relief + ripples).astype(np.float32)
    top = bare.copy()
    objects: list[dict] = []
    rocks = []
    for _ in range(cfg.n_rocks):
        cn, ce = rng.uniform(2, S - 2, 2)
        rad = float(rng.uniform(0.3, 1.2))
        hgt = float(rad * rng.uniform(0.4, 0.9))
        i0, i1 = max(0, int((cn - rad) / hr)), min(n, int((cn + rad) / hr) + 2)
        j0, j1 = max(0, int((ce - rad) / hr)), min(n, int((ce + rad) / hr) + 2)
        d2 = ((gn[i0:i1] - cn) ** 2 + (ge[:, j0:j1] - ce) ** 2) / rad**2
        bump = hgt * np.sqrt(np.maximum(1 - d2, 0.0))
        sub = top[i0:i1, j0:j1]
        top[i0:i1, j0:j1] = np.minimum(sub, bare[i0:i1, j0:j1] - bump)
        rocks.append((cn, ce, rad))
        objects.append(
            dict(kind="rock", center_n=[float(cn), float(ce), D], size_m=[2 * rad, 2 * rad, hgt], yaw_deg=0.0)
        )
    for k in range(cfg.n_targets):
        cn, ce = rng.uniform(8, S - 8, 2)
        if k % 2 == 0:
            ln, we, hgt = 2.0, 1.0, 0.8
            yaw = float(rng.uniform(0, math.pi))
            poly = _box_polygon(cn, ce, ln, we, yaw)
            mask = np.zeros((n, n), np.uint8)
            cv2.fillPoly(mask, [np.round(poly[:, ::-1] / hr).astype(np.int32)], 1)
            base_d = float(np.median(bare[mask > 0])) if mask.any() else D
            top[mask > 0] = np.minimum(top[mask > 0], base_d - hgt)
            objects.append(
                dict(
                    kind="box",
                    center_n=[float(cn), float(ce), base_d - hgt / 2],
                    size_m=[ln, we, hgt],
                    yaw_deg=math.degrees(yaw),
                )
            )
        else:
            rad = 0.5
            ll, yaw = 3.0, float(rng.uniform(0, math.pi))
            dn, de = math.cos(yaw), math.sin(yaw)
            u = (gn - cn) * dn + (ge - ce) * de
            dist = np.abs((gn - cn) * de - (ge - ce) * dn)
            m = (np.abs(u) <= ll / 2) & (dist < rad)
            hgt = rad + np.sqrt(np.maximum(rad**2 - dist**2, 0.0))
            top = np.where(m, np.minimum(top, bare - hgt), top).astype(np.float32)
            objects.append(
                dict(
                    kind="cylinder",
                    center_n=[float(cn), float(ce), D - rad],
                    size_m=[ll, 2 * rad, 2 * rad],
                    yaw_deg=math.degrees(yaw),
                )
            )
    tr = cfg.texture_res_m
    th = int(round(S / tr)) + 1
    sand = fractal_noise((th, th), rng, scale_px=3.0 / tr, octaves=7)
    # shading by the relief slope gives the texture structure that follows the terrain
    hf = cv2.resize(top, (th, th), interpolation=cv2.INTER_LINEAR)
    gy, gx = np.gradient(hf, tr)
    shade = np.clip(1.0 - 1.5 * (gx * 0.6 + gy * 0.8), 0.3, 1.7)
    lum = (1.0 + 0.18 * sand) * shade
    b = np.clip(120 * lum, 0, 255)
    g = np.clip(165 * lum, 0, 255)
    r = np.clip(185 * lum, 0, 255)
    tex = np.stack([b, g, r], axis=-1).astype(np.uint8)
    for cn, ce, rad in rocks:
        _paint_disc(tex, tr, cn, ce, rad, tuple(int(x) for x in rng.integers(40, 100, 3)))
        _paint_disc(tex, tr, cn + rad * 0.2, ce - rad * 0.2, rad * 0.5, tuple(int(x) for x in rng.integers(70, 140, 3)))
    for ob in objects:
        if ob["kind"] == "box":
            poly = _box_polygon(
                ob["center_n"][0], ob["center_n"][1], ob["size_m"][0], ob["size_m"][1], math.radians(ob["yaw_deg"])
            )
            cv2.fillPoly(tex, [np.round(poly[:, ::-1] / tr).astype(np.int32)], (50, 90, 160), lineType=cv2.LINE_AA)
        elif ob["kind"] == "cylinder":
            yaw = math.radians(ob["yaw_deg"])
            cn, ce, ll = ob["center_n"][0], ob["center_n"][1], ob["size_m"][0]
            p0 = (int((ce - ll / 2 * math.sin(yaw)) / tr), int((cn - ll / 2 * math.cos(yaw)) / tr))
            p1 = (int((ce + ll / 2 * math.sin(yaw)) / tr), int((cn + ll / 2 * math.cos(yaw)) / tr))
            cv2.line(tex, p0, p1, (60, 60, 60), max(1, int(1.0 / tr)), cv2.LINE_AA)
    return World(
        name="survey",
        extent=(0.0, S, 0.0, S),
        floor_down=top,
        bare_down=bare,
        height_res=hr,
        texture=tex,
        texture_res=tr,
        detail=_detail_tile(rng, contrast=0.45),
        detail_res=0.003,
        walls=False,
        objects=tuple(objects),
        flat_floor_down=None,
    )
