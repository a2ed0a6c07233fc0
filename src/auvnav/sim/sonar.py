"""Mechanically scanned imaging sonar (MSIS), paper Section V-B: one ping per head step, each at its own time.

Schedule. The head steps through a sector centred ahead (back and forth) or turns continuously (360 deg); one ping
per step, the next ping leaving when the last echo of the previous one is back: ``dt = 2 R_max / c + overhead``.
Every ping is computed from the vehicle pose at its own time, so a sweep is distorted by the motion as a real one is.

Echo model (a 2.5-D ray model over the world's height field, in the sonar equation's terms; Urick, *Principles of
Underwater Sound*, 3rd ed., 1983, ch. 8-9 and eq. 9.1 for area backscatter):

* each ping is a fan of ``horizontal_rays`` rays across the horizontal main lobe (two-way Gaussian pattern of
  -3 dB width ``beam_width_h_deg``) plus two side-lobe rays at ``+-sidelobe_offset_deg`` weighted by
  ``sidelobe_db``;
* along each ray the floor/object surface is sampled every ``bin / range_oversample`` in horizontal distance;
  points hidden behind nearer terrain are shadowed (running minimum of the depression angle); each visible patch
  returns ``s * cos(i)^2 * dA`` (Lambert's rule, strength ``s`` = ``floor_strength_db`` on bare floor,
  ``wall_strength_db`` on objects), weighted by the vertical beam pattern (two-way Gaussian, -3 dB width
  ``beam_width_v_deg``, axis tilted down by ``tilt_deg`` plus the vehicle's attitude);
* the pool walls are vertical planes sampled across the vertical beam; their echo depends on the incidence angle
  (``cos(i)^2``) and is hidden where objects in front shadow it;
* transmission loss: two-way spherical spreading ``r^-4`` and absorption ``10^(-2 alpha r / 10)``
  (``absorption_db_m``, about 0.2 dB/m at 675 kHz in sea water: Francois & Garrison, JASA 72, 1982);
* multipath: every echo is repeated at the bistatic range ``(r + r')/2`` of the path that bounces once off the
  surface (image method), attenuated by ``multipath_db`` and the beam pattern in that direction;
* the receiver applies a time-varying gain ``tvg_log_coeff * log10(r)`` dB, then adds near-range crosstalk
  (exponentially decaying with range, as the bright first metre of the paper's Fig. 6) and a noise floor; the
  intensity is multiplied by Gamma speckle with ``speckle_looks`` looks (Rayleigh amplitude for 1 look) and mapped
  from [display_min_db, display_max_db] to [0, 255] like an 8-bit MSIS.

Approximations, stated: the beam is treated as a cone about its axis (roll does not rotate the fan), the vehicle is
frozen during the 27 ms of one ping, shadowing is judged per ray in the vertical plane.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from ..geometry import rotation_from_rpy
from ..types import Mount, SonarPings, SonarSpec
from ..units import DEG
from .config import SonarSimConfig
from .trajectory import TruthTrajectory
from .world import World

__all__ = ["head_angles", "ping_times", "render_pings", "simulate_sonar"]

F64 = NDArray[np.float64]
_LN2x4 = 4.0 * math.log(2.0)


def ping_times(t0: float, t1: float, cfg: SonarSimConfig) -> F64:
    """Ping times, s: one ping per two-way travel time over the full range plus the step overhead."""
    dt = 2.0 * cfg.max_range_m / cfg.sound_speed_m_s + cfg.ping_overhead_s
    n = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    return t0 + dt * np.arange(n)


def head_angles(n: int, cfg: SonarSimConfig) -> F64:
    """Head angle of each of ``n`` pings, rad: back and forth over the sector, or continuous turns for 360 deg."""
    k = np.arange(n)
    step = cfg.step_deg * DEG
    if cfg.sector_deg >= 360.0:
        return (k * step + math.pi) % (2 * math.pi) - math.pi
    m = max(1, int(math.floor(cfg.sector_deg / cfg.step_deg + 1e-9)))
    tri = np.abs(((k + m) % (2 * m)) - m)  # 0, 1, ..., m, m-1, ..., 1, 0, ...: starts at the left edge
    return -0.5 * m * step + tri * step


def _gauss(x: F64, width: float) -> F64:
    """Two-way Gaussian beam power pattern with -3 dB full width ``width`` (same unit as x)."""
    return np.exp(-_LN2x4 * (x / width) ** 2)


def _wall_distance(world: World, x: F64, y: F64, cx: F64, cy: F64) -> tuple[F64, F64]:
    """Horizontal distance to the pool wall along (cx, cy) from (x, y) and the cosine of horizontal incidence."""
    n0, n1, e0, e1 = world.extent
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(cx > 1e-12, (n1 - x) / cx, np.where(cx < -1e-12, (n0 - x) / cx, np.inf))
        ty = np.where(cy > 1e-12, (e1 - y) / cy, np.where(cy < -1e-12, (e0 - y) / cy, np.inf))
    hit_x = tx <= ty
    dist = np.where(hit_x, tx, ty)
    cos_h = np.where(hit_x, np.abs(cx), np.abs(cy))
    return np.maximum(dist, 0.0), cos_h


def render_pings(
    world: World,
    pos_s_n: F64,
    R_ns: Rotation,
    angles: F64,
    cfg: SonarSimConfig,
    rng: np.random.Generator | None = None,
) -> NDArray[np.float32]:
    """Echo intensities of pings from given head poses (the physics of the module docstring).

    Parameters
    ----------
    world : World
    pos_s_n : ndarray, shape (N, 3)
        Head position in ``n`` at each ping, m.
    R_ns : Rotation
        N stacked head-frame orientations ``R_ns = R_nb R_bs``.
    angles : ndarray, shape (N,)
        Head angles about ``s`` +z, rad.
    cfg : SonarSimConfig
    rng : numpy.random.Generator, optional
        Required unless ``cfg.noiseless``.

    Returns
    -------
    ndarray, shape (N, n_bins), float32
        Intensities 0-255; bin ``k`` covers ranges ``[k, k+1) * max_range / n_bins``.
    """
    n, nb = angles.size, cfg.n_bins
    bin_size = cfg.max_range_m / nb
    tilt = cfg.tilt_deg * DEG
    bw_h, bw_v = cfg.beam_width_h_deg * DEG, cfg.beam_width_v_deg * DEG
    # beam axis in n
    a_s = np.stack([np.cos(angles) * math.cos(tilt), np.sin(angles) * math.cos(tilt), np.full(n, math.sin(tilt))], -1)
    a_n = R_ns.apply(a_s)
    psi0 = np.arctan2(a_n[:, 1], a_n[:, 0])
    dep0 = np.arcsin(np.clip(a_n[:, 2], -1, 1))
    # rays: main-lobe fan + side lobes
    nh = cfg.horizontal_rays
    offs = np.linspace(-0.5, 0.5, nh) * bw_h if nh > 1 else np.zeros(1)
    wts = _gauss(offs, bw_h)
    dpsi = bw_h / nh
    if not cfg.noiseless:
        so = cfg.sidelobe_offset_deg * DEG
        offs = np.r_[offs, -so, so]
        wts = np.r_[wts, [10 ** (cfg.sidelobe_db / 10)] * 2]
    nr = offs.size
    mp = 0.0 if cfg.noiseless else 10 ** (cfg.multipath_db / 10)
    d_rho = bin_size / cfg.range_oversample
    rho = (np.arange(int(round(cfg.max_range_m / d_rho))) + 0.5) * d_rho  # (J,)
    J = rho.size
    s_floor = 10 ** (cfg.floor_strength_db / 10)
    s_obj = 10 ** (cfg.wall_strength_db / 10)
    k_abs = np.float32(2 * cfg.absorption_db_m * math.log(10) / 10)  # 10^(-2 alpha r / 10) = exp(-k r)
    # height-field layers for one remap: floor, normal terms h_n/N, h_e/N, 1/N (negative on objects)
    fd = world.floor_down.astype(np.float32)
    gn, ge = np.gradient(fd, world.height_res)
    inv_norm = 1.0 / np.sqrt(1.0 + gn**2 + ge**2)
    is_obj = (world.bare_down - fd) > cfg.object_threshold_m
    layers = cv2.merge(
        [
            fd,
            (gn * inv_norm).astype(np.float32),
            (ge * inv_norm).astype(np.float32),
            np.where(is_obj, -inv_norm, inv_norm).astype(np.float32),
        ]
    )
    n0, e0 = world.extent[0], world.extent[2]
    out = np.zeros(n * nb)
    k_beam = np.float32(_LN2x4 / bw_v**2)
    rho32 = rho.astype(np.float32)
    rho2 = rho32**2
    area = (rho32 * np.float32(d_rho * dpsi)).astype(np.float32)
    # vertical samples across the wall
    n_wall = 24
    wall_dep = np.linspace(-1.2, 1.2, n_wall) * bw_v
    d_wall = wall_dep[1] - wall_dep[0]
    chunk = max(1, int(1_500_000 // (nr * J)))
    for c0 in range(0, n, chunk):
        c1 = min(n, c0 + chunk)
        m = c1 - c0
        psi = psi0[c0:c1, None] + offs[None, :]  # (m, nr)
        w_h = np.broadcast_to(wts, (m, nr)).astype(np.float32)
        cx, cy = np.cos(psi), np.sin(psi)
        xs, ys, zs = pos_s_n[c0:c1, 0], pos_s_n[c0:c1, 1], pos_s_n[c0:c1, 2]
        mr = ((xs[:, None] - n0) / world.height_res)[..., None] + (cx / world.height_res)[..., None] * rho
        mc = ((ys[:, None] - e0) / world.height_res)[..., None] + (cy / world.height_res)[..., None] * rho
        lay = cv2.remap(
            layers,
            mc.astype(np.float32).reshape(-1, J),
            mr.astype(np.float32).reshape(-1, J),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).reshape(m, nr, J, 4)
        z, an, ae, cn = lay[..., 0], lay[..., 1], lay[..., 2], lay[..., 3]
        zs32 = zs.astype(np.float32)[:, None, None]
        dz = z - zs32
        inv_r = 1.0 / np.sqrt(rho2 + dz * dz)
        r = 1.0 / inv_r
        q = dz / rho32  # tan of the depression: monotonic, so shadows use it directly
        if world.walls:
            rho_w, cos_h = _wall_distance(world, xs[:, None], ys[:, None], cx, cy)  # (m, nr)
            inside = rho32 < rho_w[..., None].astype(np.float32)
            q = np.where(inside, q, np.float32(np.inf))
        runmin = np.minimum.accumulate(q, axis=-1)
        visible = (q <= runmin) & (dz > 0)
        # incidence on z = h(n, e): cos i = (u_z - h_n u_n - h_e u_e) / N
        cx3 = cx.astype(np.float32)[..., None]
        cy3 = cy.astype(np.float32)[..., None]
        cos_i = (dz * np.abs(cn) - (an * cx3 + ae * cy3) * rho32) * inv_r
        np.clip(cos_i, 0.0, 1.0, out=cos_i)
        strength = np.where(cn < 0, np.float32(s_obj), np.float32(s_floor))
        sd0 = np.sin(dep0[c0:c1]).astype(np.float32)[:, None, None]
        cd0 = np.cos(dep0[c0:c1]).astype(np.float32)[:, None, None]
        sin_d = (dz * cd0 - rho32 * sd0) * inv_r  # sine of the angle off the beam axis, vertical plane
        w_v = np.exp(-k_beam * sin_d * sin_d)
        loss = np.exp(-k_abs * r) * inv_r**4
        e = strength * cos_i * cos_i * area * w_v * w_h[..., None] * loss
        e = np.where(visible, e, np.float32(0.0))
        ping_idx = np.arange(c0, c1)[:, None, None] * nb
        _deposit(out, ping_idx, r, e, bin_size, nb)
        if mp > 0:
            zi = z + zs32  # depth of the point below the image of the head in the surface
            inv_rm = 1.0 / np.sqrt(rho2 + zi * zi)
            sin_m = (-zi * cd0 - rho32 * sd0) * inv_rm
            ghost = e * np.float32(mp) * np.exp(-0.5 * k_beam * (sin_m * sin_m - sin_d * sin_d))
            _deposit(out, ping_idx, 0.5 * (r + 1.0 / inv_rm), ghost, bin_size, nb)
        if world.walls:
            # wall samples across the vertical beam: (m, nr, n_wall)
            depw = np.broadcast_to(dep0[c0:c1, None, None] + wall_dep[None, None, :], (m, nr, n_wall))
            rw = rho_w[..., None] / np.cos(depw)
            zw = zs[:, None, None] + rho_w[..., None] * np.tan(depw)
            wx = xs[:, None] + cx * rho_w
            wy = ys[:, None] + cy * rho_w
            floor_w = world.floor_at(wx, wy)[..., None]
            # the terrain in front of the wall shadows the wall below its lowest line of sight
            last = runmin[..., -1:]
            vis_w = (zw > 0) & (zw < floor_w) & (np.tan(depw) <= last) & (rw <= cfg.max_range_m)
            vis_w &= np.abs(depw) < 1.45
            cos_iw = np.cos(depw) * cos_h[..., None]
            area_w = (rw * d_wall) * (rw * dpsi)
            loss_w = np.exp(-float(k_abs) * rw) / np.maximum(rw, 0.1) ** 4
            w_vw = _gauss(depw - dep0[c0:c1, None, None], bw_v)
            ew = np.where(vis_w, s_obj * cos_iw**2 * area_w * w_vw * w_h[..., None] * loss_w, 0.0)
            _deposit(out, ping_idx, rw, ew, bin_size, nb)
            if mp > 0:
                rmw = np.sqrt(rho_w[..., None] ** 2 + (zw + zs[:, None, None]) ** 2)
                dep_mw = -np.arctan2(zw + zs[:, None, None], rho_w[..., None])
                gw = ew * mp * np.sqrt(_gauss(dep_mw - dep0[c0:c1, None, None], bw_v) / np.maximum(w_vw, 1e-12))
                _deposit(out, ping_idx, 0.5 * (rw + rmw), gw, bin_size, nb)
    inten = out.reshape(n, nb)
    rb = (np.arange(nb) + 0.5) * bin_size
    inten = inten * rb ** (cfg.tvg_log_coeff / 10.0)
    if not cfg.noiseless:
        if rng is None:
            raise ConfigError("render_pings: a random generator (rng=) is needed unless sonar.noiseless is set")
        ct = 10 ** (cfg.crosstalk_db / 10) * np.exp(-rb / cfg.crosstalk_range_m)
        ct = ct[None, :] * rng.gamma(4.0, 0.25, (n, 1)) * (1.0 + 0.3 * np.sin(rb / bin_size * 1.7))[None, :]
        noise = 10 ** (cfg.noise_floor_db / 10) * rng.exponential(1.0, (n, nb))
        inten = inten * rng.gamma(cfg.speckle_looks, 1.0 / cfg.speckle_looks, (n, nb)) + ct + noise
    db = 10.0 * np.log10(np.maximum(inten, 1e-30))
    scaled = (db - cfg.display_min_db) / (cfg.display_max_db - cfg.display_min_db)
    return (255.0 * np.clip(scaled, 0.0, 1.0)).astype(np.float32)


def _deposit(out: F64, ping_idx: NDArray[np.intp], r: F64, e: F64, bin_size: float, nb: int) -> None:
    """Add echo energies ``e`` at ranges ``r`` into the flat (ping, bin) accumulator ``out``."""
    k = (r * np.float32(1.0 / bin_size)).astype(np.intp)
    ok = (k < nb) & (e > 0)
    idx = (ping_idx + k)[ok]
    out += np.bincount(idx, weights=e[ok].astype(np.float64), minlength=out.size)


def simulate_sonar(
    truth: TruthTrajectory, world: World, cfg: SonarSimConfig, rng: np.random.Generator, *, progress=None
) -> tuple[SonarPings, SonarSpec]:
    """The MSIS pings of a mission (module docstring) and the spec of the instrument for ``mission.toml``.

    ``progress(fraction)`` is called after each block of pings when given.
    """
    t = ping_times(truth.t0, truth.t1, cfg)
    ang = head_angles(t.size, cfg)
    R_bs = rotation_from_rpy(np.array(cfg.rotation_rpy_deg) * DEG)
    bins = np.zeros((t.size, cfg.n_bins), dtype=np.float32)
    block = 2000
    for b0 in range(0, t.size, block):
        b1 = min(t.size, b0 + block)
        s = truth.state(t[b0:b1])
        pos = s.pos_n + s.att.apply(np.array(cfg.lever_arm_m))
        bins[b0:b1] = render_pings(world, pos, s.att * R_bs, ang[b0:b1], cfg, rng)
        if progress is not None:
            progress(b1 / t.size)
    bin_size = cfg.max_range_m / cfg.n_bins
    pings = SonarPings(t, ang, bins, None, np.full(t.size, 0.5 * bin_size), np.full(t.size, bin_size))
    spec = SonarSpec(
        file="sonar.npz",
        mount=Mount(lever_arm_m=cfg.lever_arm_m, rotation_rpy_deg=cfg.rotation_rpy_deg),
        frequency_hz=cfg.frequency_hz,
        beam_width_h_deg=cfg.beam_width_h_deg,
        beam_width_v_deg=cfg.beam_width_v_deg,
        tilt_deg=cfg.tilt_deg,
        max_range_m=cfg.max_range_m,
        n_bins=cfg.n_bins,
        sector_deg=cfg.sector_deg,
        step_deg=cfg.step_deg,
        sound_speed_m_s=cfg.sound_speed_m_s,
    )
    return pings, spec
