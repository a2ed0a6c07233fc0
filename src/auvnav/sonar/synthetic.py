"""A small planted-truth sonar renderer for tests and benchmarks (point scatterers on a plane).

This is not the simulator (``auvnav.sim`` owns realistic scenarios); it renders the echo of a set of point
scatterers for a head moving along given planar poses, so that registration can be checked against an exactly
known motion. Echo model: a scatterer at range ``r`` and bearing ``beta`` off the beam axis adds
``reflectivity * exp(-beta^2 / (2 sigma_b^2))`` spread over range bins by a Gaussian of ``range_sigma_m``,
``sigma_b = beam_width / 2.355`` (the beam's full width at half maximum); speckle is multiplicative
exponential noise (fully developed speckle) plus an additive floor.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..geometry import interp_vectors
from ..types import SonarPings, Trajectory

__all__ = ["circle_pair", "pool_scene", "render_pings", "sweep_angles"]


def pool_scene(
    *,
    rng: np.random.Generator | int | None = 0,
    size_m: tuple[float, float] = (20.0, 12.0),
    n_objects: int = 25,
    wall_spacing_m: float = 0.1,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Scatterers of a rectangular pool centred on the origin: walls plus random objects.

    Parameters
    ----------
    rng : Generator or int, optional
        Seed or generator (``np.random.default_rng``).
    size_m : (float, float)
        Pool length (north) and width (east), m.
    n_objects : int
        Clusters of scatterers on the floor (rocks, a chain).
    wall_spacing_m : float
        Spacing of the wall scatterers, m.

    Returns
    -------
    xy : ndarray, shape (K, 2)
        Scatterer positions in ``n`` (north, east), m.
    reflectivity : ndarray, shape (K,)
        Echo strength of each scatterer.
    """
    rng = np.random.default_rng(rng)
    L, W = size_m
    walls = []
    for x0, y0, x1, y1 in (
        (-L / 2, -W / 2, L / 2, -W / 2),
        (L / 2, -W / 2, L / 2, W / 2),
        (L / 2, W / 2, -L / 2, W / 2),
        (-L / 2, W / 2, -L / 2, -W / 2),
    ):
        n = int(np.hypot(x1 - x0, y1 - y0) / wall_spacing_m)
        s = np.linspace(0.0, 1.0, n, endpoint=False)
        walls.append(np.column_stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0)]))
    wall = np.concatenate(walls)
    wall_r = rng.uniform(0.5, 1.0, wall.shape[0])
    centers = rng.uniform([-L / 2 + 1, -W / 2 + 1], [L / 2 - 1, W / 2 - 1], size=(n_objects, 2))
    pts = [wall]
    refl = [wall_r]
    for c in centers:
        k = int(rng.integers(5, 30))
        pts.append(c + rng.normal(0.0, rng.uniform(0.1, 0.5), size=(k, 2)))
        refl.append(rng.uniform(0.5, 2.0, k))
    return np.concatenate(pts), np.concatenate(refl)


def sweep_angles(
    n_pings: int, *, step: float, sector: float | None = None, center: float = 0.0, start: float = 0.0
) -> NDArray[np.float64]:
    """Head angles of a sweeping head, rad: continuous rotation (``sector=None``) or back-and-forth sector."""
    k = np.arange(n_pings)
    if sector is None:
        return np.mod(start + k * step, 2.0 * np.pi)
    m = int(round(sector / step))
    period = 2 * m
    ph = k % period
    pos = np.where(ph <= m, ph, period - ph)
    return center - sector / 2 + pos * step


def render_pings(
    t: NDArray[np.float64],
    angle: NDArray[np.float64],
    head_poses: tuple[NDArray[np.float64], NDArray[np.float64]],
    scene: tuple[NDArray[np.float64], NDArray[np.float64]],
    *,
    n_bins: int = 200,
    bin_size: float = 0.1,
    range0: float = 0.0,
    beam_width: float = np.radians(3.0),
    range_sigma_m: float = 0.1,
    speckle: bool = True,
    noise: float = 0.02,
    ringing_m: float = 0.0,
    rng: np.random.Generator | int | None = 0,
) -> SonarPings:
    """Render one ping per time from a head moving through a scatterer scene.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Ping times, s.
    angle : ndarray, shape (N,)
        Head angles in the head frame ``s``, rad.
    head_poses : (ndarray (M,), ndarray (M, 3))
        Times and planar poses ``(north, east, yaw)`` of the head frame in ``n``; interpolated at ``t``.
    scene : (ndarray (K, 2), ndarray (K,))
        Scatterer positions in ``n`` and reflectivities (:func:`pool_scene`).
    n_bins, bin_size, range0 : int, float, float
        Ping geometry (bin ``k`` at ``range0 + k * bin_size``), m.
    beam_width : float
        Horizontal beam width (FWHM), rad.
    range_sigma_m : float
        Range spread of one echo, m.
    speckle : bool
        Multiply by unit-mean exponential speckle.
    noise : float
        Additive noise floor (uniform, relative to a unit echo).
    ringing_m : float
        Add a decaying transducer ring over this near range, m (0: none).
    rng : Generator or int, optional

    Returns
    -------
    SonarPings
    """
    rng = np.random.default_rng(rng)
    t = np.asarray(t, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    tp, P = head_poses
    P = np.asarray(P, dtype=np.float64)
    poses = interp_vectors(tp, P, t, extrapolate=True) if len(tp) > 1 else np.repeat(P[:1], t.size, 0)
    xy, refl = scene
    sb = beam_width / 2.355
    r_axis = range0 + bin_size * np.arange(n_bins)
    bins = np.zeros((t.size, n_bins))
    for i in range(t.size):
        dx = xy[:, 0] - poses[i, 0]
        dy = xy[:, 1] - poses[i, 1]
        c, s = np.cos(poses[i, 2]), np.sin(poses[i, 2])
        xs, ys = c * dx + s * dy, -s * dx + c * dy
        r = np.hypot(xs, ys)
        beta = np.angle(np.exp(1j * (np.arctan2(ys, xs) - angle[i])))
        sel = (np.abs(beta) < 3 * sb) & (r < r_axis[-1] + 3 * range_sigma_m) & (r > range0)
        if not sel.any():
            continue
        wgt = refl[sel] * np.exp(-0.5 * (beta[sel] / sb) ** 2)
        prof = np.exp(-0.5 * ((r_axis[None, :] - r[sel][:, None]) / range_sigma_m) ** 2)
        bins[i] = wgt @ prof
    if speckle:
        bins *= rng.exponential(1.0, bins.shape)
    bins += noise * rng.uniform(0.0, 1.0, bins.shape)
    if ringing_m > 0:
        bins += 3.0 * np.exp(-r_axis / (ringing_m / 3.0))[None, :] * (r_axis < ringing_m)[None, :]
    return SonarPings(
        t=t,
        angle=angle,
        bins=(bins * 100.0).astype(np.float32),
        n_bins=np.full(t.size, n_bins),
        range0=np.full(t.size, range0),
        bin_size=np.full(t.size, bin_size),
    )


def circle_pair(
    d_s: NDArray[np.float64],
    *,
    seed: int = 0,
    n_beams: int = 200,
    n_bins: int = 200,
    bin_size: float = 0.05,
    ping_dt: float = 0.04,
) -> tuple[SonarPings, Trajectory]:
    """Two consecutive full-circle scans of a scatterer pool, the head jumping by ``d_s`` between them.

    Micron geometry by default (200 beams at 1.8 deg, 200 bins x 0.05 m); the pool of :func:`pool_scene` (30 m x
    24 m, 70 objects, seeded by ``seed``); the first scan from the head pose ``(-2, 1, 0.3)`` in ``n``, the second
    from that pose moved by ``d_s = (x, y, yaw)`` in its own frame, one right after the other.

    Parameters
    ----------
    d_s : ndarray, shape (3,)
        Motion of the head between the scans, in the first scan's head frame, m and rad.
    seed : int
        Seed of the scene and of the speckle.
    n_beams, n_bins, bin_size : int, int, float
        Beams per scan, bins per ping, range step (m).
    ping_dt : float
        Time between pings, s.

    Returns
    -------
    pings : SonarPings
        The two scans' raw pings, ``2 n_beams`` of them.
    truth : Trajectory
        The head's trajectory in the first scan's head frame: still at zero during the first scan, at ``d_s`` from
        just before the second (the head is the body).
    """
    from scipy.spatial.transform import Rotation

    d_s = np.asarray(d_s, dtype=np.float64)
    scene = pool_scene(rng=seed, size_m=(30.0, 24.0), n_objects=70)
    ang = sweep_angles(n_beams, step=2 * math.pi / n_beams)
    p0 = np.array([-2.0, 1.0, 0.3])
    c, s = math.cos(p0[2]), math.sin(p0[2])
    p1 = np.array([p0[0] + c * d_s[0] - s * d_s[1], p0[1] + s * d_s[0] + c * d_s[1], p0[2] + d_s[2]])
    kw = {"n_bins": n_bins, "bin_size": bin_size, "rng": seed}
    a = render_pings(np.arange(n_beams) * ping_dt, ang, (np.array([0.0]), p0[None]), scene, **kw)
    b = render_pings(n_beams * ping_dt + np.arange(n_beams) * ping_dt, ang, (np.array([0.0]), p1[None]), scene, **kw)
    pings = SonarPings(np.r_[a.t, b.t], np.r_[a.angle, b.angle], np.r_[a.bins, b.bins], None, 0.0, bin_size)
    tt = np.array([-1.0, n_beams * ping_dt - 0.03, n_beams * ping_dt - 0.01, 30.0])
    poses = np.array([[0, 0, 0], [0, 0, 0], d_s, d_s], dtype=np.float64)
    att = Rotation.from_euler("ZYX", np.column_stack([poses[:, 2], np.zeros(4), np.zeros(4)]))
    truth = Trajectory(tt, np.column_stack([poses[:, :2], np.zeros(4)]), att=att, name="truth")
    return pings, truth
