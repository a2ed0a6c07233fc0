"""The scan matcher of a configuration, and the choice per pair between correlation and points.

:func:`make_matcher` builds, once, what ``[sonar] matcher`` asks for; each matcher has ``match_scans(a, b, *,
spec=None, trajectory=None, height=None, float32_returns=False) -> ScanMatch`` and runs the one-way flow scans ->
:func:`prepare_pair` (returns, footprints, per-beam points, prior) -> matcher -> match.

* ``"correlation"``: :class:`~auvnav.sonar.scanmatch.CorrelationMatcher` (or the polar form, ``method="polar"``).
* ``"points"``: :class:`PointMatcher`, probabilistic ICP on per-beam returns (:mod:`auvnav.sonar.points`).
* ``"auto"``: :class:`AutoMatcher`: the cheap method first (``auto_first``, the correlation by default), the
  other when the first declines or, with a prior, disagrees with it beyond the two covariances
  (``agreement_chi2``). When the first declined, the second serves (or the pair is rejected with both
  reasons). When both measured: the second serves if it agrees with the prior; else the first if the two agree
  with each other (the prior is what is off); else the pair is rejected, saying so. ``ScanMatch.tried`` says
  which ran, ``method`` which served the pair, ``agreement`` how far apart the two were where both measured.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, EstimationError
from ..geometry import wrap_angle
from ..types import SonarSpec, Trajectory
from .config import SonarConfig
from .points import pic_register
from .scanmatch import (
    CorrelationMatcher,
    PolarMatcher,
    PreparedPair,
    ScanCache,
    ScanMatch,
    _fail,
    _floor_cov,
    _prior_gate,
    pair_refusal,
    prepare_pair,
    rotation_profile,
)
from .scans import Scan

__all__ = ["AutoMatcher", "PointMatcher", "make_matcher", "match_distance"]


def _prior_cov(cfg: SonarConfig) -> NDArray[np.float64]:
    return np.diag([cfg.prior_sigma_m**2, cfg.prior_sigma_m**2, math.radians(cfg.prior_sigma_deg) ** 2])


def match_distance(
    d1: NDArray[np.float64], c1: NDArray[np.float64], d2: NDArray[np.float64], c2: NDArray[np.float64], dof: int = 3
) -> float:
    """Squared Mahalanobis distance between two planar motions ``(dx, dy, dyaw)`` with covariances, on the
    first ``dof`` components (2: the translation only)."""
    e = np.asarray(d1, dtype=np.float64) - np.asarray(d2, dtype=np.float64)
    e[2] = wrap_angle(e[2])
    k = slice(0, dof)
    S = np.asarray(c1)[k, k] + np.asarray(c2)[k, k]
    try:
        return float(e[k] @ np.linalg.solve(S, e[k]))
    except np.linalg.LinAlgError:
        return float("inf")


class PointMatcher:
    """Scan matching by probabilistic ICP on per-beam returns (:func:`~auvnav.sonar.points.pic_register`).

    Starts: the prior (the trajectory's motion, zero without one); with ``rotation_range="wide"`` also every
    candidate rotation of the polar profile (:func:`~auvnav.sonar.scanmatch.rotation_profile`) at the prior's
    translation. The start's spread, used in the first association: ``prior_sigma_m`` / ``prior_sigma_deg`` with
    a trajectory, ``max_shift_m / 2`` and two bearing steps (candidates) or ``max_rotation_deg / 2`` without.
    Among the converged solutions the one with the most associations wins (then the lower chi-square per
    association); a distinct solution (more than two bearing steps or 3 sigma of translation away) with at least
    ``1 - rotation_tie_fraction`` as many associations makes the scene ambiguous unless the prior's heading
    separates them (as for the correlation's wide rotation). Covariance: the pIC's times ``point_cov_scale``, then
    the floors and ``cov_scale``; a match farther from the prior than the gates is rejected.
    """

    name = "points"

    def __init__(self, config: SonarConfig) -> None:
        self.cfg = config
        self.cache = ScanCache()  # consecutive pairs share a scan: its returns are extracted once

    def match_scans(
        self,
        a: Scan,
        b: Scan,
        *,
        spec: SonarSpec | None = None,
        trajectory: Trajectory | None = None,
        height: float | None = None,
        float32_returns: bool = False,
    ) -> ScanMatch:
        why = pair_refusal(a, b, self.cfg)
        if why:
            return _fail(a, b, why, self.name)
        pair = prepare_pair(
            a, b, self.cfg, spec=spec, trajectory=trajectory, height=height, points=True, grids=False, cache=self.cache
        )
        return self.match(pair)

    def match(self, pair: PreparedPair) -> ScanMatch:
        """Register ``pair.b`` onto ``pair.a`` from their per-beam returns."""
        from scipy.spatial import cKDTree

        cfg = self.cfg
        a, b, prior = pair.a, pair.b, pair.prior
        ca, cb = pair.cloud_a, pair.cloud_b
        if ca is None or cb is None:
            raise EstimationError("PointMatcher.match: the pair has no point clouds (prepare_pair(..., points=True))")
        if len(ca) < cfg.point_min_matches or len(cb) < cfg.point_min_matches:
            return _fail(a, b, f"too few returns ({len(ca)} and {len(cb)}, need {cfg.point_min_matches})", self.name)
        step = a.bearing_step
        if pair.has_prior:
            cov0 = _prior_cov(cfg)
        else:
            cov0 = np.diag([(0.5 * pair.max_shift) ** 2] * 2 + [math.radians(0.5 * cfg.max_rotation_deg) ** 2])
        starts = [(prior.copy(), cov0)]
        if cfg.rotation_range == "wide":
            cov_c = cov0.copy()
            cov_c[2, 2] = (2.0 * step) ** 2
            for th, _ in rotation_profile(pair, cfg).candidates:
                if all(abs(wrap_angle(th - s[0][2])) > 2 * step for s in starts):
                    starts.append((np.array([prior[0], prior[1], th]), cov_c))
        tree = cKDTree(ca.xy)
        kw = {
            "gate_chi2": cfg.point_gate_chi2,
            "max_iterations": cfg.point_max_iterations,
            "min_matches": cfg.point_min_matches,
            "min_fraction": cfg.point_min_fraction,
            "min_information": cfg.point_min_information,
            "tree": tree,
            "line_neighbours": cfg.point_line_neighbours,
            "line_ratio": cfg.point_line_ratio,
        }
        results = [pic_register(ca, cb, init=q0, init_cov=c0, **kw) for q0, c0 in starts]
        good = [r for r in results if r]
        if not good:
            return _fail(a, b, results[0].reason, self.name)
        good.sort(key=lambda r: (-r.n_matches, r.chi2 / max(r.n_matches, 1)))
        best = good[0]
        sd_t = math.sqrt(max(best.cov[0, 0], best.cov[1, 1]))
        distinct = [
            r
            for r in good[1:]
            if r.n_matches >= (1.0 - cfg.rotation_tie_fraction) * best.n_matches
            and (
                abs(wrap_angle(r.delta[2] - best.delta[2])) > 2 * step
                or math.hypot(*(r.delta[:2] - best.delta[:2])) > 3 * sd_t + cfg.point_sigma_floor_m
            )
        ]
        if distinct:
            sig = math.radians(cfg.prior_sigma_deg if pair.has_prior else cfg.unaided_yaw_sigma_deg)
            group = [best, *distinct]
            maha = np.array([(wrap_angle(r.delta[2] - prior[2]) / sig) ** 2 for r in group])
            order = np.argsort(maha)
            if maha[order[1]] - maha[order[0]] < 4.0:
                listed = ", ".join(f"{math.degrees(wrap_angle(r.delta[2])):.1f}" for r in group)
                return _fail(
                    a,
                    b,
                    f"ambiguous point alignment: solutions at {listed} deg associate alike and the prior's heading "
                    f"does not separate them",
                    self.name,
                )
            best = group[int(order[0])]
        if cfg.rotation_range == "window":
            # the window bounds the rotation as the correlation's search does (its limit is a rejection there);
            # an ICP started at the prior is not bounded by it otherwise: on the Ping360 pool log, about the
            # sonar's own extrapolated twist, it claimed 25-78 deg between consecutive sweeps
            dev = math.degrees(abs(wrap_angle(best.delta[2] - prior[2])))
            if dev > cfg.max_rotation_deg:
                return _fail(
                    a,
                    b,
                    f"rotation {dev:.1f} deg from the prior's, beyond the +-{cfg.max_rotation_deg:g} deg window",
                    self.name,
                )
        cov = _floor_cov(best.cov * cfg.point_cov_scale, cfg)
        ok, reason = True, ""
        if pair.has_prior:
            ok, reason = _prior_gate(best.delta[:2], float(best.delta[2]), prior, cfg)
        d = best.delta.copy()
        d[2] = wrap_angle(d[2])
        frac = best.n_matches / max(min(len(ca), len(cb)), 1)
        return ScanMatch(
            ok, reason, a.index, b.index, a.t_mid, b.t_mid, d, cov, frac, best.information_ratio, 0.0, self.name
        )


class AutoMatcher:
    """The cheap matcher first, the other when it declines or disagrees with the prior (module docstring)."""

    name = "auto"

    def __init__(self, config: SonarConfig, first, second) -> None:
        self.cfg, self.first, self.second = config, first, second
        self.cache = ScanCache()  # consecutive pairs share a scan: its products are formed once

    def match_scans(
        self,
        a: Scan,
        b: Scan,
        *,
        spec: SonarSpec | None = None,
        trajectory: Trajectory | None = None,
        height: float | None = None,
        float32_returns: bool = False,
    ) -> ScanMatch:
        cfg = self.cfg
        why = pair_refusal(a, b, cfg)
        if why:
            return _fail(a, b, why, "cartesian")
        pair = prepare_pair(
            a,
            b,
            cfg,
            spec=spec,
            trajectory=trajectory,
            height=height,
            points=True,
            cache=self.cache,
            float32_returns=float32_returns,
        )
        m1 = self.first.match(pair)
        names = (self.first.name, self.second.name)
        why = ""
        if not m1:
            why = f"{self.first.name} declined: {m1.reason}"
        elif pair.has_prior:
            dof = 3 if m1.rotation_observed else 2
            d_prior = match_distance(m1.delta_s, m1.cov_s, pair.prior, _prior_cov(cfg), dof)
            if d_prior > cfg.agreement_chi2:
                why = f"{self.first.name} disagrees with the prior (chi-square {d_prior:.1f})"
        if not why:
            return replace(m1, tried=names[:1])
        m2 = self.second.match(pair)
        agree = float("nan")
        if m1 and m2:
            dof = 3 if (m1.rotation_observed and m2.rotation_observed) else 2
            agree = match_distance(m1.delta_s, m1.cov_s, m2.delta_s, m2.cov_s, dof)
        if not m2:
            if m1:  # the first disagreed with the prior and the second has nothing better: keep the first
                return replace(m1, tried=names, agreement=agree)
            return replace(m1, reason=f"{m1.reason}; {self.second.name}: {m2.reason}", tried=names, agreement=agree)
        if not m1:
            return replace(m2, tried=names, agreement=agree)
        # both measured, the first against the prior: the second serves if it agrees with the prior; if the two
        # agree with each other (the prior is what is off), the first serves; otherwise nothing is sure
        d2 = match_distance(m2.delta_s, m2.cov_s, pair.prior, _prior_cov(cfg), 3 if m2.rotation_observed else 2)
        if d2 <= cfg.agreement_chi2:
            return replace(m2, tried=names, agreement=agree)
        if agree <= cfg.agreement_chi2:
            return replace(m1, tried=names, agreement=agree)
        return replace(
            m1,
            ok=False,
            reason=f"{why}; {self.second.name} disagrees with it (chi-square {agree:.1f}) and with the prior "
            f"(chi-square {d2:.1f})",
            tried=names,
            agreement=agree,
        )


def make_matcher(config: SonarConfig | None = None, *, crop_search: bool = False, couple_rotation: bool = False):
    """The scan matcher ``[sonar] matcher`` (and ``method``) asks for, its strategies fixed once.

    Returns an object with ``match_scans(a, b, *, spec=None, trajectory=None, height=None,
    float32_returns=False) -> ScanMatch`` and a ``name`` (``float32_returns``:
    :func:`~auvnav.sonar.scanmatch.prepare_pair`'s; the point matcher keeps no sub-bearing returns and ignores it).
    """
    from .scanmatch import make_matcher as correlation_matcher

    cfg = config or SonarConfig()
    corr = correlation_matcher(cfg, crop_search=crop_search, couple_rotation=couple_rotation)
    if cfg.matcher == "correlation":
        return corr
    points = PointMatcher(cfg)
    if cfg.matcher == "points":
        return points
    if isinstance(corr, PolarMatcher):
        raise ConfigError("[sonar] matcher = 'auto' needs method = 'cartesian' (got 'polar')")
    inner = CorrelationMatcher(cfg, crop_search=crop_search, couple_rotation=couple_rotation)
    first, second = (inner, points) if cfg.auto_first == "correlation" else (points, inner)
    return AutoMatcher(cfg, first, second)
