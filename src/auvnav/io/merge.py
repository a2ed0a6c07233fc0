"""Merging two bundles of one mission recorded apart (a Ping360 log and a bag, two loggers), on one clock.

``merge_bundles(a, b, offset_s=...)`` puts every stream of ``b`` on ``a``'s clock: a sample of ``b`` stamped
``t_b`` (seconds since ``b.meta.mission.start_unix_s``) happened at ``a``-time
``t_b + (start_b - start_a) + offset_s``, so ``offset_s`` is how far ``b``'s clock runs *behind* ``a``'s. Streams of
the same kind in both are refused where their time spans overlap, unless the caller says which one wins
(``prefer={"imu": "a"}``); same-kind streams that do not overlap in time are joined (samples of ``a`` then ``b``)
where the stream is a plain table (IMU, DVL, depth, heading, attitude, altimeter), refused otherwise.

The offset may be estimated (:func:`estimate_clock_offset`) by cross-correlating a motion cue both bundles see: the
yaw rate, from the gyro z axis, the derivative of the heading, or of the attitude yaw, whichever each bundle has.
A sonar-only bundle has no such cue (its head bearing is in the sonar frame and shows the vehicle's turns only
through scan registration), so its offset must be given.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..sensors.registry import STREAMS
from ..types import MissionBundle, MissionMeta
from ..units import decimal_ns
from .summary import check_clocks

__all__ = ["ClockOffset", "MergeReport", "estimate_clock_offset", "merge_bundles", "yaw_rate_cue"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ClockOffset:
    """An estimated clock offset.

    Attributes
    ----------
    offset_s : float
        Seconds ``b``'s clock runs behind ``a``'s (add it to ``b``'s absolute times).
    correlation : float
        Pearson correlation of the two cues at the offset (1 = identical shapes).
    next_best : float
        Highest correlation more than one cue correlation length away from the peak (an ambiguity measure).
    overlap_s : float
        Length of the overlap the correlation was computed on, s.
    cue_a, cue_b : str
        Which signal each bundle gave.
    """

    offset_s: float
    correlation: float
    next_best: float
    overlap_s: float
    cue_a: str
    cue_b: str


@dataclass(frozen=True)
class MergeReport:
    """What :func:`merge_bundles` did: the offset used, where each stream came from, notes."""

    offset_s: float
    estimated: ClockOffset | None
    sources: dict[str, str]
    notes: tuple[str, ...]

    def summary(self) -> str:
        """Lines for the terminal."""
        lines = [f"merge: offset {self.offset_s:+.4f} s (b behind a)"]
        if self.estimated is not None:
            e = self.estimated
            lines.append(
                f"  estimated from {e.cue_a} (a) against {e.cue_b} (b): correlation {e.correlation:.3f}, next best "
                f"{e.next_best:.3f}, over {e.overlap_s:.1f} s"
            )
        lines.append("  streams: " + ", ".join(f"{k} <- {v}" for k, v in self.sources.items()))
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def yaw_rate_cue(bundle: MissionBundle) -> tuple[F64, F64, str] | None:
    """``(t, yaw rate rad/s, name)`` from the gyro z axis, else the heading or attitude-yaw derivative; None."""
    if bundle.imu is not None and len(bundle.imu) > 10:
        return bundle.imu.t, bundle.imu.gyro_b[:, 2], "imu gyro z"
    for name, get in (("heading", lambda s: s.yaw), ("attitude", lambda s: s.rpy[:, 2])):
        s = getattr(bundle, name)
        if s is not None and len(s) > 10:
            y = np.asarray(get(s), dtype=np.float64)
            ok = np.isfinite(y)
            if ok.sum() > 10:
                t = s.t[ok]
                return t, np.gradient(np.unwrap(y[ok]), t), f"{name} yaw derivative"
    return None


def _base(a: MissionBundle, b: MissionBundle) -> float:
    """``start_b - start_a`` when both are known, else 0 (both taken to start at t = 0).

    The difference of the decimals the start times were written as (:func:`auvnav.units.decimal_ns`): two
    Ping360 starts ``1630196668.306`` and ``1630195257.895`` give 1410.411 s, where the float64 difference is
    ``1410.4110000133514`` (each Unix time is a float64 with a 0.24 us step)."""
    sa, sb = a.meta.mission.start_unix_s, b.meta.mission.start_unix_s
    if sa is None or sb is None:
        return 0.0
    return float(int(decimal_ns(float(sb))) - int(decimal_ns(float(sa)))) / 1e9


def estimate_clock_offset(
    a: MissionBundle,
    b: MissionBundle,
    *,
    around_s: float = 0.0,
    max_offset_s: float = 60.0,
    rate_hz: float = 20.0,
) -> ClockOffset:
    """Estimate how far ``b``'s clock runs behind ``a``'s from the yaw rate both see.

    Both cues are resampled on a ``rate_hz`` grid (linear interpolation); the Pearson correlation of
    ``cue_a(t + offset)`` with ``cue_b(t)`` is computed over their overlap for every offset on the grid within
    ``around_s +- max_offset_s`` (the stamps' own alignment plus ``around_s``), and the peak is refined by a
    parabola through its neighbours.

    Raises
    ------
    DataError
        A bundle without a yaw-rate cue, cues that do not overlap, or no clear peak (correlation below 0.3).
    """
    ca, cb = yaw_rate_cue(a), yaw_rate_cue(b)
    for label, c in (("a", ca), ("b", cb)):
        if c is None:
            raise DataError(
                f"merge: bundle {label} has no yaw-rate cue (imu, heading or attitude) to estimate the clock offset; "
                "give the offset (--offset SECONDS)"
            )
    assert ca is not None and cb is not None
    base = _base(a, b)
    dt = 1.0 / rate_hz
    ta, ya = ca[0], ca[1]
    tb, yb = cb[0] + base, cb[1]
    grid_b = np.arange(tb[0], tb[-1], dt)
    sb = np.interp(grid_b, tb, yb)
    n_lag = int(round(max_offset_s * rate_hz))
    lags = around_s + np.arange(-n_lag, n_lag + 1) * dt
    corr = np.full(lags.size, np.nan)
    overlap = np.zeros(lags.size)
    min_n = max(int(5.0 * rate_hz), 20)
    for i, lag in enumerate(lags):
        g = grid_b + lag
        m = (g >= ta[0]) & (g <= ta[-1])
        if m.sum() < min_n:
            continue
        x, y = np.interp(g[m], ta, ya), sb[m]
        x, y = x - x.mean(), y - y.mean()
        den = math.sqrt(float(x @ x) * float(y @ y))
        if den > 0:
            corr[i] = float(x @ y) / den
            overlap[i] = m.sum() * dt
    if not np.isfinite(corr).any():
        raise DataError("merge: the yaw-rate cues of a and b do not overlap within the offset search range")
    k = int(np.nanargmax(corr))
    peak = float(corr[k])
    off = float(lags[k])
    if 0 < k < lags.size - 1 and np.isfinite(corr[k - 1]) and np.isfinite(corr[k + 1]):
        den = corr[k - 1] - 2 * corr[k] + corr[k + 1]
        if den < 0:
            off += 0.5 * (corr[k - 1] - corr[k + 1]) / den * dt
    # ambiguity: the best correlation outside the main lobe (where the correlation first falls below half the peak)
    lo = k
    while lo > 0 and np.isfinite(corr[lo]) and corr[lo] > peak / 2:
        lo -= 1
    hi = k
    while hi < lags.size - 1 and np.isfinite(corr[hi]) and corr[hi] > peak / 2:
        hi += 1
    rest = np.concatenate([corr[:lo], corr[hi + 1 :]])
    nxt = float(np.nanmax(rest)) if np.isfinite(rest).any() else math.nan
    if peak < 0.3:
        raise DataError(
            f"merge: no clear clock offset (best yaw-rate correlation {peak:.2f} < 0.3); give --offset SECONDS"
        )
    return ClockOffset(off, peak, nxt, float(overlap[k]), ca[2], cb[2])


def _shift(stream: Any, dt: float) -> Any:
    """``stream`` with ``dt`` added to its times, in integer nanoseconds of their decimals (``decimal_ns``), so
    that a stamp ``2.644`` moved by 1410.411 s is ``1413.055`` and is written so, not ``1413.0550000000001``."""
    t = stream.t
    if t.size and float(np.abs(t).max()) + abs(dt) < 9e6:  # the ns sums below 2**53: exact as float64 on the way
        return dataclasses.replace(stream, t=(decimal_ns(t) + decimal_ns(dt)) / 1e9)
    return dataclasses.replace(stream, t=t + dt)


def _join(x: Any, y: Any) -> Any:
    kw = {}
    for f in dataclasses.fields(x):
        vx, vy = getattr(x, f.name), getattr(y, f.name)
        kw[f.name] = np.concatenate([vx, vy]) if isinstance(vx, np.ndarray) else vx
    return type(x)(**kw)


def merge_bundles(
    a: MissionBundle,
    b: MissionBundle,
    *,
    offset_s: float | None = None,
    estimate: bool = False,
    prefer: Mapping[str, Literal["a", "b"]] | None = None,
    max_offset_s: float = 60.0,
    name: str | None = None,
) -> tuple[MissionBundle, MergeReport]:
    """Combine two bundles of one mission on ``a``'s clock.

    Parameters
    ----------
    a, b : MissionBundle
        The bundles (streams on their vehicle clocks, as read).
    offset_s : float, optional
        Seconds ``b``'s clock runs behind ``a``'s (default 0 unless ``estimate``).
    estimate : bool
        Estimate the offset from the yaw rate both bundles see (:func:`estimate_clock_offset`); with
        ``offset_s`` as well, the estimate searches around it.
    prefer : mapping of stream to "a" or "b", optional
        Which bundle wins for a stream both have (the other one's stream is left out).
    max_offset_s : float
        Search range of the estimate, s.
    name : str, optional
        Mission name (default ``"<a>+<b>"``).

    Returns
    -------
    bundle : MissionBundle
    report : MergeReport

    Raises
    ------
    DataError
        Overlapping streams of one kind with no ``prefer``, an unknown stream or side in ``prefer``, a failed
        estimate.
    """
    prefer = dict(prefer or {})
    for k, v in prefer.items():
        if k not in STREAMS or v not in ("a", "b"):
            raise DataError(f"merge: prefer {k}={v}: expected a stream ({', '.join(STREAMS)}) = a or b")
    notes: list[str] = []
    est = None
    off = float(offset_s or 0.0)
    if estimate:
        est = estimate_clock_offset(a, b, around_s=off, max_offset_s=max_offset_s)
        off = est.offset_s
    if (a.meta.mission.start_unix_s is None) != (b.meta.mission.start_unix_s is None):
        notes.append("start_unix_s is known for one bundle only: both taken to start at t = 0 (plus the offset)")
    dt = _base(a, b) + off
    streams: dict[str, Any] = {}
    specs: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for s, schema in STREAMS.items():
        sa, sb = a.stream(s), b.stream(s)
        sb = None if sb is None else _shift(sb, dt)
        if sa is not None and sb is not None:
            side = prefer.get(s)
            if side is None:
                a0, a1, b0, b1 = float(sa.t[0]), float(sa.t[-1]), float(sb.t[0]), float(sb.t[-1])
                overlap = min(a1, b1) - max(a0, b0)
                if overlap >= 0:
                    raise DataError(
                        f"merge: both bundles have {s} over {max(a0, b0):.3f} .. {min(a1, b1):.3f} s (on a's clock); "
                        f"say which wins (--prefer {s}=a or {s}=b)"
                    )
                if not schema.joinable:
                    raise DataError(
                        f"merge: both bundles have {s}, apart in time, and a {s} stream is not joined (only the "
                        f"plain tables are); say which to keep (--prefer {s}=a or {s}=b)"
                    )
                first, second = (sa, sb) if a0 < b0 else (sb, sa)
                streams[s] = _join(first, second)
                specs[s] = a.meta.section(s)
                sources[s] = "a + b (joined)"
                notes.append(f"{s}: a and b do not overlap in time: joined, with a's mission.toml section")
                continue
            if s not in prefer:  # pragma: no cover - handled above
                continue
            win = sa if side == "a" else sb
            streams[s] = win
            specs[s] = (a if side == "a" else b).meta.section(s)
            sources[s] = side
            notes.append(f"{s}: in both; {side} wins as asked")
            continue
        if sa is not None:
            streams[s], specs[s], sources[s] = sa, a.meta.section(s), "a"
        elif sb is not None:
            streams[s], specs[s], sources[s] = sb, b.meta.section(s), "b"
    unused = sorted(k for k in prefer if k not in sources or sources[k] not in ("a", "b"))
    if unused:
        notes.append(f"prefer given for {', '.join(unused)}, which is not in both bundles")
    ma, mb = a.meta.mission, b.meta.mission
    mission = ma.model_copy(
        update={
            "name": name or f"{ma.name}+{mb.name}",
            "description": f"merged: a = {ma.source or ma.name}, b = {mb.source or mb.name}, b offset {off:+.6f} s",
            "source": f"merge:{ma.source}|{mb.source}",
        }
    )
    meta = MissionMeta.with_sections(specs, mission=mission)
    merged = MissionBundle.with_streams(meta, streams)
    try:
        check_clocks(merged)  # what read_bundle/validate refuse: a stream that shares no time with the rest
    except DataError as exc:
        what = str(exc).split("; are they on different clocks?")[0]  # its mission.toml remedy is not merge's
        starts = f"start_unix_s a {ma.start_unix_s}, b {mb.start_unix_s}; b moved by {dt:+.6g} s"
        raise DataError(
            f"merge: {what} ({starts}): pass --offset S or --estimate-offset to put b on a's clock",
            field=exc.field,
        ) from None
    return merged, MergeReport(off, est, sources, tuple(notes))
