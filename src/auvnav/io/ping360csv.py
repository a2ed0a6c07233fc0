"""Ping360 pings logged as CSV by scripts around Blue Robotics' ``brping`` library (one row per ping).

Scripts that drive a Ping360 with ``brping.Ping360.transmitAngle`` (or ``control_transducer`` and
``wait_message``) and log each returned ``device_data`` message write one CSV row per ping: a time, the head
angle, the ping's settings (``mode``, ``gain_setting``, ``transmit_duration``, ``sample_period``,
``transmit_frequency``, ``number_of_samples``: the message's own field names) and the samples. No single layout
is standard, so the header row decides, with these names (case-insensitive):

* time: ``timestamp``, ``time``, ``t`` or ``Time``; float seconds (Unix time when above 1e8, else seconds since the
  log started) or ``hh:mm:ss.zzz`` elapsed. Optional: without it the row index times 1 s is used, and said so.
* angle: ``angle`` (gradians 0-399, the message's unit), ``angle_deg`` or ``angle_rad``.
* settings: ``sample_period`` (25 ns ticks) is required (it gives the range of each sample); the others are kept
  per ping in the side table ``ping360_settings`` when present (``gain`` is accepted for ``gain_setting``).
* samples: one ``data`` cell holding the bytes as a list (``[12, 40, 3]``), separated numbers (``12 40 3``,
  ``12;40;3``), hex (``0c2803``) or a Python bytes literal (``b'\\x0c(\\x03'``, what ``str(msg.data)`` writes);
  or one column per sample (``data_0``, ``data_1``, ... or ``s0``, ``s1``, ...).

Conventions are those of :mod:`auvnav.io.ping360`: ``angle = grad * pi / 200`` about +z of the head frame (the
front of the head at 200 grad, so the spec mounts the head with a 180 deg yaw), sample ``k`` at
``c * k * T / 2`` with ``T = sample_period * 25 ns``. A malformed cell is an error naming file, line and column;
a ping whose sample count disagrees with its ``number_of_samples``, or whose angle is outside 0-399 grad, is
dropped and counted.
"""

from __future__ import annotations

import ast
import csv
import io
import math
import re
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import MissionBundle, MissionInfo, MissionMeta, Mount, SonarPings, SonarSpec
from ..units import SOUND_SPEED
from ._files import read_input_bytes
from .report import ImportReport, ReportBuilder, mission_errors

__all__ = ["SETTING_COLUMNS", "parse_samples", "read_ping360_csv"]

SETTING_COLUMNS = (
    "mode",
    "gain_setting",
    "transmit_duration",
    "sample_period",
    "transmit_frequency",
    "number_of_samples",
)
"""The ``device_data`` settings kept per ping (``ping360_settings`` side table), in this order."""

_TIME = ("timestamp", "time", "t")
_SAMPLE_COL = re.compile(r"^(?:data|sample|s)_?(\d+)$")
_HMS = re.compile(r"^(\d+):(\d{2}):(\d{2}(?:\.\d+)?)$")


def parse_samples(cell: str) -> NDArray[np.uint8]:
    """The samples of one ``data`` cell (list, separated numbers, hex or a bytes literal); ValueError if none."""
    c = cell.strip()
    if c.startswith(("b'", 'b"')):
        v = ast.literal_eval(c)
        if not isinstance(v, bytes):
            raise ValueError("not a bytes literal")
        return np.frombuffer(v, dtype=np.uint8).copy()
    if c.startswith(("[", "(")):
        c = c.strip("[]()")
    parts = [p for p in re.split(r"[\s,;]+", c) if p]
    if len(parts) == 1 and len(parts[0]) > 3 and len(parts[0]) % 2 == 0 and re.fullmatch(r"[0-9a-fA-F]+", parts[0]):
        return np.frombuffer(bytes.fromhex(parts[0]), dtype=np.uint8).copy()
    vals = np.array([int(p) for p in parts], dtype=np.int64)
    if vals.size == 0 or vals.min() < 0 or vals.max() > 255:
        raise ValueError("samples must be 0-255")
    return vals.astype(np.uint8)


def _seconds(cell: str) -> Decimal:
    """Exact seconds (Unix times keep their microseconds, which a float64 of 1.7e9 s would round)."""
    c = cell.strip()
    m = _HMS.match(c)
    try:
        if m:
            return int(m.group(1)) * 3600 + int(m.group(2)) * 60 + Decimal(m.group(3))
        v = Decimal(c)
    except InvalidOperation:
        raise ValueError("not seconds") from None
    if not v.is_finite():
        raise ValueError("not finite")
    return v


@mission_errors
def read_ping360_csv(
    path: str | Path, *, sound_speed_m_s: float = SOUND_SPEED, name: str | None = None
) -> tuple[MissionBundle, ImportReport]:
    """Read a brping-script Ping360 CSV (one row per ping) into a bundle with a ``sonar`` stream.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    sound_speed_m_s : float
        Sound speed for the sample ranges, m/s (not in the file).
    name : str, optional
        Mission name (default: the file's stem).

    Returns
    -------
    bundle : MissionBundle
    report : ImportReport
        Pings kept and dropped (with reasons), the per-ping settings as ``extras["ping360_settings"]``.

    Raises
    ------
    DataError
        ``"<file>:<line>: ..."``: no header, no angle or sample_period column, no samples, a malformed cell.
    """
    path = Path(path)
    raw = read_input_bytes(path, text="a Ping360 CSV file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise DataError(f"{path}: empty file, expected a header row (angle, sample_period, data, ...)") from None
    except csv.Error as exc:
        raise DataError(f"{path}:1: {exc}") from None
    low = [h.lower() for h in header]

    def col(*names: str) -> int | None:
        for n in names:
            if n in low:
                return low.index(n)
        return None

    j_t = col(*_TIME)
    j_ang = col("angle", "angle_grad")
    ang_scale = math.pi / 200.0
    if j_ang is None and col("angle_deg") is not None:
        j_ang, ang_scale = col("angle_deg"), math.pi / 180.0
    if j_ang is None and col("angle_rad") is not None:
        j_ang, ang_scale = col("angle_rad"), 1.0
    if j_ang is None:
        raise DataError(f"{path}:1: no angle column (angle in gradians, angle_deg or angle_rad) in {header[:8]}")
    j_set = {k: col(k, "gain") if k == "gain_setting" else col(k) for k in SETTING_COLUMNS}
    if j_set["sample_period"] is None:
        raise DataError(f"{path}:1: no sample_period column (25 ns ticks; it gives the range of each sample)")
    j_data = col("data")
    sample_cols = sorted(
        ((int(m.group(1)), j) for j, h in enumerate(low) if (m := _SAMPLE_COL.match(h))), key=lambda x: x[0]
    )
    if j_data is None and not sample_cols:
        raise DataError(f"{path}:1: no samples: expected a 'data' column or data_0, data_1, ... columns")

    rb = ReportBuilder("ping360csv")
    rb.file("csv", path)
    t_list: list[Decimal] = []
    ang_list: list[float] = []
    samples: list[NDArray[np.uint8]] = []
    settings: list[list[float]] = []
    line = reader.line_num + 1
    try:
        for row in reader:
            if not row or all(not c.strip() for c in row):
                line = reader.line_num + 1
                continue
            if len(row) != len(header):
                raise DataError(f"{path}:{line}: {len(row)} fields, expected {len(header)} (as in the header)")

            def num(j: int, what: str, row: list[str] = row, line: int = line) -> float:
                try:
                    v = float(row[j])
                except ValueError:
                    raise DataError(f"{path}:{line}: column {header[j]!r}: {row[j][:30]!r} is not a number") from None
                if not math.isfinite(v):
                    raise DataError(f"{path}:{line}: column {header[j]!r}: {what} is not finite")
                return v

            if j_t is not None:
                try:
                    t = _seconds(row[j_t])
                except ValueError:
                    raise DataError(
                        f"{path}:{line}: column {header[j_t]!r}: {row[j_t][:30]!r} is not seconds or hh:mm:ss.zzz"
                    ) from None
            else:
                t = Decimal(len(t_list))
            ang = num(j_ang, "angle")
            st = [num(j, k) if j is not None else math.nan for k, j in j_set.items()]
            if j_data is not None:
                try:
                    s = parse_samples(row[j_data])
                except (ValueError, SyntaxError):
                    raise DataError(
                        f"{path}:{line}: column {header[j_data]!r}: {row[j_data][:30]!r} is not a list of samples "
                        "(0-255), hex or a bytes literal"
                    ) from None
            else:
                s = np.array([num(j, "sample") for _, j in sample_cols], dtype=np.float64)
                if s.min() < 0 or s.max() > 255:
                    raise DataError(f"{path}:{line}: samples outside 0-255")
                s = s.astype(np.uint8)
            nsamp = st[5]
            if ang_scale == math.pi / 200.0 and not 0 <= ang < 400:
                rb.drop("sonar", "angle outside 0-399 gradians")
            elif math.isfinite(nsamp) and int(nsamp) != s.size:
                rb.drop("sonar", "sample count differs from number_of_samples")
            elif s.size == 0 or not st[3] > 0:
                rb.drop("sonar", "no samples or a zero sample_period")
            else:
                t_list.append(t)
                ang_list.append(ang * ang_scale)
                samples.append(s)
                settings.append(st)
            line = reader.line_num + 1
    except csv.Error as exc:
        raise DataError(f"{path}:{line}: {exc}") from None
    if not samples:
        raise DataError(f"{path}: no valid ping (every row was dropped or the file has a header only)")

    start: float | None = None
    t0 = Decimal(0)
    if t_list[0] > 100_000_000:  # Unix time
        t0 = Decimal(math.floor(t_list[0]))
        start = float(t0)
    t = np.array([float(x - t0) for x in t_list])
    if start is not None:
        rb.note(f"times: Unix seconds, relative to start_unix_s = {start:.0f}")
    elif j_t is None:
        rb.note("no time column: pings taken 1 s apart (row index)")
    else:
        rb.note("times: seconds since the log started (no wall-clock start in the file)")
    order = np.argsort(t, kind="stable")
    if np.any(order != np.arange(t.size)):
        rb.note("pings out of time order were sorted")
    keep = np.ones(t.size, dtype=bool)
    ts = t[order]
    keep[1:] = np.diff(ts) > 0
    rb.drop("sonar", "duplicate time", int((~keep).sum()))
    idx = order[keep]
    width = max(samples[i].size for i in idx)
    bins = np.zeros((idx.size, width), dtype=np.float32)
    nb = np.empty(idx.size, dtype=np.int64)
    for r, i in enumerate(idx):
        bins[r, : samples[i].size] = samples[i]
        nb[r] = samples[i].size
    st_arr = np.array(settings, dtype=np.float64)[idx]
    period_s = st_arr[:, 3] * 25e-9
    pings = SonarPings(t[idx], np.array(ang_list)[idx], bins, nb, np.zeros(idx.size), sound_speed_m_s * period_s / 2.0)
    rb.keep("sonar", len(pings))
    rb.extra("ping360_settings", np.column_stack([pings.t, st_arr]), ("t_s", *SETTING_COLUMNS))
    rb.note(f"sample k at {sound_speed_m_s:g} m/s * k * sample_period * 25 ns / 2; angle in {header[j_ang]}")
    rb.settings["sound_speed_m_s"] = sound_speed_m_s
    d = np.abs(np.diff(np.unwrap(pings.angle)))
    d = d[d > 1e-9]
    step = float(np.median(d)) if d.size else 2 * math.pi / 400
    freq = st_arr[:, 4]
    spec = SonarSpec(
        mount=Mount(rotation_rpy_deg=(0.0, 0.0, 180.0)),
        frequency_hz=float(np.nanmedian(freq)) * 1e3 if np.isfinite(freq).any() else 750e3,
        beam_width_h_deg=2.0,
        beam_width_v_deg=25.0,
        tilt_deg=0.0,
        max_range_m=round(float(np.median(pings.max_range)), 4),
        n_bins=int(np.median(nb)),
        sector_deg=360.0,
        step_deg=round(math.degrees(step), 6),
        sound_speed_m_s=sound_speed_m_s,
    )
    meta = MissionMeta(
        mission=MissionInfo(
            name=name or path.stem,
            description="Ping360 pings from a brping-script CSV",
            start_unix_s=start,
            source=f"ping360csv:{path}",
        ),
        sonar=spec,
    )
    return MissionBundle(meta=meta, sonar=pings), rb.build()
