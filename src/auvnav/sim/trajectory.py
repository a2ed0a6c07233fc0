"""Truth motion, kept apart from the sensors that corrupt it (as GTSAM's ``Scenario`` / ``ScenarioRunner``).

A :class:`TruthTrajectory` gives the exact position, velocity, acceleration, attitude and angular rate at any time.
Its translation is a curve with analytic derivatives up to jerk (a quintic B-spline fitted to a planned path, or an
exact circle for closed-form tests). The attitude follows the motion the way a torpedo-shaped AUV does:

* yaw = course over ground + a slowly varying sideslip ``beta(t)``;
* pitch = minus the flight-path angle ``gamma = atan2(v_down, v_horizontal)`` plus a trim;
* roll = ``atan(k v chi_dot / g)``, a fraction ``k`` of the coordinated-turn bank angle.

The angular rate is obtained from the exact Euler-angle rates by the ZYX kinematic relation
(Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2011, eq. 2.29):
``p = phi' - psi' sin(theta)``, ``q = theta' cos(phi) + psi' sin(phi) cos(theta)``,
``r = -theta' sin(phi) + psi' cos(phi) cos(theta)``; the specific force is ``f_b = R_bn (a_n - g_n)``.
Earth rotation is neglected (flat-earth local NED, the project's convention).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.ndimage import gaussian_filter1d

from ..errors import ConfigError
from ..geometry import rotation_from_rpy
from ..types import Trajectory
from ..units import DEG, G0
from .config import TrajectoryConfig

__all__ = [
    "CircleCurve",
    "Curve",
    "SplineCurve",
    "TruthState",
    "TruthTrajectory",
    "plan_path",
]

F64 = NDArray[np.float64]


class Curve(Protocol):
    """A translation ``p_n(t)`` with analytic derivatives."""

    t0: float
    t1: float

    def derivs(self, t: F64) -> tuple[F64, F64, F64, F64]:
        """Position, velocity, acceleration and jerk in ``n`` at times ``t`` (M,), each (M, 3), SI units."""
        ...


@dataclass(frozen=True)
class CircleCurve:
    """Constant-speed horizontal circle at constant depth (closed-form kinematics).

    ``p(t) = c + R (cos(w t + a0), sin(w t + a0), 0)`` with centre ``c`` (3,) in ``n``, radius ``R`` (m), rate ``w``
    (rad/s; positive turns clockwise seen from above, i.e. towards starboard in NED).
    """

    center_n: tuple[float, float, float]
    radius_m: float
    rate_rad_s: float
    phase_rad: float = 0.0
    t0: float = 0.0
    t1: float = 600.0

    def derivs(self, t: F64) -> tuple[F64, F64, F64, F64]:
        t = np.asarray(t, dtype=np.float64)
        a = self.rate_rad_s * t + self.phase_rad
        w, r = self.rate_rad_s, self.radius_m
        c, s, z = np.cos(a), np.sin(a), np.zeros_like(t)
        p = np.stack([self.center_n[0] + r * c, self.center_n[1] + r * s, self.center_n[2] + z], axis=-1)
        v = np.stack([-r * w * s, r * w * c, z], axis=-1)
        acc = np.stack([-r * w * w * c, -r * w * w * s, z], axis=-1)
        j = np.stack([r * w**3 * s, -r * w**3 * c, z], axis=-1)
        return p, v, acc, j


@dataclass(frozen=True)
class SplineCurve:
    """Quintic B-spline ``p_n(t)`` (C4 continuous), evaluated with its exact derivatives."""

    spline: BSpline
    t0: float
    t1: float

    def derivs(self, t: F64) -> tuple[F64, F64, F64, F64]:
        t = np.clip(np.asarray(t, dtype=np.float64), self.t0, self.t1)
        return (self.spline(t, 0), self.spline(t, 1), self.spline(t, 2), self.spline(t, 3))

    @classmethod
    def fit(cls, t: F64, pos_n: F64, knot_interval_s: float) -> SplineCurve:
        """Least-squares quintic spline through samples ``pos_n`` (M, 3) at ``t`` (M,), knots every interval."""
        k = 5
        n_int = max(1, round((t[-1] - t[0]) / knot_interval_s))
        inner = np.linspace(t[0], t[-1], n_int + 1)[1:-1]
        knots = np.r_[[t[0]] * (k + 1), inner, [t[-1]] * (k + 1)]
        spl = make_lsq_spline(t, pos_n, knots, k=k)
        return cls(spl, float(t[0]), float(t[-1]))


@dataclass(frozen=True)
class TruthState:
    """The exact vehicle state at M times.

    Attributes
    ----------
    t : (M,) s.  pos_n, vel_n, acc_n : (M, 3) m, m/s, m/s^2 in ``n``.  att : Rotation ``R_nb`` (M stacked).
    rpy : (M, 3) rad.  rpy_rate : (M, 3) rad/s (Euler-angle rates).  omega_b : (M, 3) angular rate of ``b`` in
    ``b``, rad/s.  accel_b : (M, 3) specific force in ``b``, m/s^2.
    """

    t: F64
    pos_n: F64
    vel_n: F64
    acc_n: F64
    att: object
    rpy: F64
    rpy_rate: F64
    omega_b: F64
    accel_b: F64


@dataclass(frozen=True)
class TruthTrajectory:
    """Exact truth motion: a curve plus the attitude law of the module docstring.

    Parameters
    ----------
    curve : Curve
        Translation of the body origin.
    sideslip_rad : float
        Amplitude of ``beta(t) = A sin(2 pi t / T)``, rad.
    sideslip_period_s : float
        ``T``, s.
    roll_gain : float
        Fraction ``k`` of the coordinated-turn bank angle (1 = coordinated turn, no lateral specific force).
    pitch_trim_rad : float
        Constant pitch added, rad.
    gravity : float
        Gravity magnitude, m/s^2; ``g_n = (0, 0, +gravity)``.
    """

    curve: Curve
    sideslip_rad: float = 0.0
    sideslip_period_s: float = 60.0
    roll_gain: float = 0.0
    pitch_trim_rad: float = 0.0
    gravity: float = G0

    @property
    def t0(self) -> float:
        return float(self.curve.t0)

    @property
    def t1(self) -> float:
        return float(self.curve.t1)

    def state(self, t: ArrayLike) -> TruthState:
        """Exact state at times ``t`` (M,) s (values outside the curve's span are clamped)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        p, v, a, j = self.curve.derivs(t)
        g = self.gravity
        vh2 = v[:, 0] ** 2 + v[:, 1] ** 2
        vh = np.sqrt(vh2)
        if np.any(vh < 1e-3):
            raise ConfigError("sim.trajectory: the horizontal speed must stay above 1 mm/s (heading undefined)")
        # course over ground and its rates
        chi = np.arctan2(v[:, 1], v[:, 0])
        cross = v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]
        dot = v[:, 0] * a[:, 0] + v[:, 1] * a[:, 1]
        chi_d = cross / vh2
        chi_dd = (v[:, 0] * j[:, 1] - v[:, 1] * j[:, 0]) / vh2 - 2.0 * cross * dot / vh2**2
        vh_d = dot / vh
        # sideslip
        wb = 2.0 * math.pi / self.sideslip_period_s
        beta = self.sideslip_rad * np.sin(wb * t)
        beta_d = self.sideslip_rad * wb * np.cos(wb * t)
        yaw, yaw_d = chi + beta, chi_d + beta_d
        # pitch = -flight path angle + trim
        vd, ad = v[:, 2], a[:, 2]
        gam = np.arctan2(vd, vh)
        gam_d = (vh * ad - vd * vh_d) / (vh2 + vd**2)
        pitch, pitch_d = self.pitch_trim_rad - gam, -gam_d
        # roll: fraction of the coordinated-turn bank angle
        u = self.roll_gain * vh * chi_d / g
        u_d = self.roll_gain * (vh_d * chi_d + vh * chi_dd) / g
        roll, roll_d = np.arctan(u), u_d / (1.0 + u**2)
        rpy = np.stack([roll, pitch, yaw], axis=-1)
        rate = np.stack([roll_d, pitch_d, yaw_d], axis=-1)
        sf, cf = np.sin(roll), np.cos(roll)
        st, ct = np.sin(pitch), np.cos(pitch)
        omega = np.stack(
            [roll_d - yaw_d * st, pitch_d * cf + yaw_d * sf * ct, -pitch_d * sf + yaw_d * cf * ct],
            axis=-1,
        )
        att = rotation_from_rpy(rpy)
        f_n = a - np.array([0.0, 0.0, g])
        accel_b = att.inv().apply(f_n)
        return TruthState(t, p, v, a, att, rpy, rate, omega, accel_b)

    def sample(self, rate_hz: float, *, name: str = "truth") -> Trajectory:
        """The truth as an :class:`auvnav.types.Trajectory` sampled at ``rate_hz`` from ``t0`` to ``t1``."""
        t = sample_times(self.t0, self.t1, rate_hz)
        s = self.state(t)
        return Trajectory(t, s.pos_n, s.att, s.vel_n, name=name)


def sample_times(t0: float, t1: float, rate_hz: float, *, offset: float = 0.0) -> F64:
    """Sample times ``t0 + offset + k / rate_hz`` inside ``[t0, t1]`` (computed from the index, no drift)."""
    n = int(math.floor((t1 - t0 - offset) * rate_hz + 1e-9)) + 1
    return t0 + offset + np.arange(max(n, 0), dtype=np.float64) / rate_hz


# ---------------------------------------------------------------------------------------------------------------
# Path planning: patterns -> dense smooth 2D path -> speed profile -> times -> quintic spline


def _arc(c: F64, r: float, a0: float, a1: float, ds: float) -> F64:
    n = max(2, int(abs(a1 - a0) * r / ds) + 1)
    a = np.linspace(a0, a1, n)
    return np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], axis=-1)


def _line(p0: F64, p1: F64, ds: float) -> F64:
    n = max(2, int(np.linalg.norm(p1 - p0) / ds) + 1)
    w = np.linspace(0.0, 1.0, n)[:, None]
    return p0 * (1 - w) + p1 * w


def _join(parts: list[F64]) -> F64:
    out = [parts[0]]
    for p in parts[1:]:
        out.append(p[1:] if np.allclose(p[0], out[-1][-1], atol=1e-6) else p)
    return np.concatenate(out)


def _lawnmower(area: tuple[float, float, float, float], cfg: TrajectoryConfig, ds: float, need: float) -> F64:
    """Legs along north spaced across east joined by semicircular turns in the direction of travel.

    Pass 1 flies legs at ``e0, e0 + s, ...``; pass 2 comes back on the interleaved legs ``... e0 + s/2`` (so
    every place is revisited from the neighbouring track); the passes repeat until ``need`` metres are flown.
    """
    n0, n1, e0, e1 = area
    spacing = max(cfg.leg_spacing_m, 4 * cfg.turn_radius_m)
    n_legs = max(2, int((e1 - e0) // spacing) + 1)
    fwd = list(e0 + spacing * np.arange(n_legs))
    back = list((e0 + spacing * (np.arange(n_legs - 1) + 0.5))[::-1])
    rmax = spacing / 2
    lo, hi = n0 + rmax, n1 - rmax
    parts: list[F64] = []
    length, i, d = 0.0, 0, 1.0
    cycle = fwd + back
    e_prev: float | None = None
    while length < need:
        e = float(cycle[i % len(cycle)])
        if e_prev is not None:
            b = parts[-1][-1][0]
            de = e - e_prev
            rho = abs(de) / 2
            phi = np.linspace(0.0, math.pi, max(3, int(math.pi * rho / ds) + 1))
            arc = np.stack([b + rho * d * np.sin(phi), e_prev + de / 2 - np.sign(de) * rho * np.cos(phi)], axis=-1)
            parts.append(arc)
            d = -d
        a, b = (lo, hi) if d > 0 else (hi, lo)
        parts.append(_line(np.array([a, e]), np.array([b, e]), ds))
        length += (hi - lo) + math.pi * (abs(e - e_prev) / 2 if e_prev is not None else 0.0)
        e_prev = e
        i += 1
    return _join(parts)


def _loops(area: tuple[float, float, float, float], cfg: TrajectoryConfig, ds: float) -> F64:
    """A rounded rectangle around the area and a smaller one inside it (revisits every lap)."""
    n0, n1, e0, e1 = area
    r = cfg.turn_radius_m

    def rounded(n0: float, n1: float, e0: float, e1: float) -> F64:
        c = [
            np.array([n1 - r, e0 + r]),
            np.array([n1 - r, e1 - r]),
            np.array([n0 + r, e1 - r]),
            np.array([n0 + r, e0 + r]),
        ]
        parts = [
            _line(np.array([n0 + r, e0]), np.array([n1 - r, e0]), ds),
            _arc(c[0], r, -math.pi / 2, 0.0, ds),
            _line(np.array([n1, e0 + r]), np.array([n1, e1 - r]), ds),
            _arc(c[1], r, 0.0, math.pi / 2, ds),
            _line(np.array([n1 - r, e1]), np.array([n0 + r, e1]), ds),
            _arc(c[2], r, math.pi / 2, math.pi, ds),
            _line(np.array([n0, e1 - r]), np.array([n0, e0 + r]), ds),
            _arc(c[3], r, math.pi, 1.5 * math.pi, ds),
        ]
        return _join(parts)

    outer = rounded(n0, n1, e0, e1)
    return outer


def _figure8(area: tuple[float, float, float, float], cfg: TrajectoryConfig, ds: float) -> F64:
    """Gerono lemniscate filling the area: ``n = A sin(s)``, ``e = B sin(s) cos(s)``."""
    n0, n1, e0, e1 = area
    cn, ce = 0.5 * (n0 + n1), 0.5 * (e0 + e1)
    A, B = 0.5 * (n1 - n0), (e1 - e0)
    s = np.linspace(0.0, 2 * math.pi, 20000)
    pts = np.stack([cn + A * np.sin(s), ce + B * np.sin(s) * np.cos(s)], axis=-1)
    return pts


def plan_path(
    area: tuple[float, float, float, float],
    cfg: TrajectoryConfig,
    *,
    duration_s: float,
    floor_down: float,
    gravity: float = G0,
    floor_fn: Callable[[F64, F64], F64] | None = None,
) -> TruthTrajectory:
    """Plan a truth trajectory of the configured pattern inside ``area`` = (n_min, n_max, e_min, e_max), m.

    The pattern repeats (reversed on every other pass, so that places are revisited from the other direction)
    until the duration is covered. Speed is the cruise speed on straight legs and slows to ``turn_speed_m_s`` in the
    tightest turns; depth oscillates about ``floor_down - altitude_m`` with the configured amplitude. The samples
    are fitted by a least-squares quintic spline, so every derivative used by the sensors is exact and consistent.

    Parameters
    ----------
    area : tuple of 4 float
        Operating rectangle in ``n`` (north min, north max, east min, east max), m.
    cfg : TrajectoryConfig
    duration_s : float
        Mission length, s.
    floor_down : float
        Reference floor depth (m, positive down) that sets the mean depth.
    gravity : float
        m/s^2.
    floor_fn : callable, optional
        ``floor_fn(north, east) -> down`` of the floor; when given the vehicle follows the terrain (the floor
        smoothed over 10 m of path) at ``altitude_m``.
    """
    n0, n1, e0, e1 = area
    if n1 - n0 < 2 * cfg.turn_radius_m + 1 or e1 - e0 < 2 * cfg.turn_radius_m + 1:
        raise ConfigError(
            f"sim.trajectory.turn_radius_m: the operating area {n1 - n0:.1f} x {e1 - e0:.1f} m is too small "
            f"for turns of radius {cfg.turn_radius_m} m"
        )
    ds = 0.05
    maker = {"loops": _loops, "figure8": _figure8}.get(cfg.pattern, _loops)
    need = duration_s * cfg.speed_m_s * 1.2 + 50.0
    if cfg.pattern == "lawnmower":
        path = _lawnmower(area, cfg, ds, need)
    else:
        one = maker(area, cfg, ds)
        path = _join([one] * (int(need // _length(one)) + 1))
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-9]
    path = path[keep]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    su = np.arange(0.0, s[-1], ds)
    pu = np.stack([np.interp(su, s, path[:, 0]), np.interp(su, s, path[:, 1])], axis=-1)
    # smooth the corners slightly (C2 joins of line and arc) and get curvature
    pu = gaussian_filter1d(pu, sigma=0.5 / ds, axis=0, mode="nearest")
    d1 = np.gradient(pu, ds, axis=0)
    d2 = np.gradient(d1, ds, axis=0)
    kappa = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(np.linalg.norm(d1, axis=1) ** 3, 1e-9)
    kappa = gaussian_filter1d(kappa, sigma=1.5 / ds, mode="nearest")
    kmax = 1.0 / cfg.turn_radius_m
    frac = np.clip(kappa / kmax, 0.0, 1.0)
    speed = cfg.speed_m_s - (cfg.speed_m_s - cfg.turn_speed_m_s) * frac
    speed = gaussian_filter1d(speed, sigma=3.0 / ds, mode="nearest")
    speed = np.clip(speed, 0.2, 1.5)
    # time along the path
    ts = np.r_[0.0, np.cumsum(ds / (0.5 * (speed[1:] + speed[:-1])))]
    if ts[-1] < duration_s + 2.0:
        raise ConfigError("sim.trajectory: internal path planning produced too short a path")
    dt = 0.1
    t = np.arange(0.0, duration_s + 2.0 + dt / 2, dt)
    sn = np.interp(t, ts, su)
    pn = np.interp(sn, su, pu[:, 0])
    pe = np.interp(sn, su, pu[:, 1])
    if floor_fn is None:
        depth0 = floor_down - cfg.altitude_m
    else:
        fl = gaussian_filter1d(floor_fn(pu[:, 0], pu[:, 1]), sigma=10.0 / ds, mode="nearest")
        fl = np.minimum(fl, gaussian_filter1d(fl, sigma=3.0 / ds, mode="nearest"))
        depth0 = np.interp(sn, su, fl) - cfg.altitude_m
    dd = depth0 + cfg.depth_amplitude_m * np.sin(2 * math.pi * sn / cfg.depth_period_m)
    pos = np.stack([pn, pe, dd], axis=-1)
    curve = SplineCurve.fit(t, pos, cfg.knot_interval_s)
    curve = SplineCurve(curve.spline, 0.0, float(duration_s))
    return TruthTrajectory(
        curve,
        sideslip_rad=cfg.sideslip_deg * DEG,
        sideslip_period_s=cfg.sideslip_period_s,
        roll_gain=cfg.roll_gain,
        pitch_trim_rad=cfg.pitch_trim_deg * DEG,
        gravity=gravity,
    )


def _length(p: F64) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
