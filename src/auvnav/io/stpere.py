"""Importer for the St Pere Pescador marina data set (Ictineu AUV, University of Girona, 2004-08-25).

The data set is described by Ribas, Ridao, Tardos and Neira, "Underwater SLAM in man-made structured
environments", J. Field Robotics 25(11-12), 2008, and published with the GPL-2.0 repository emilihb/stpere
(``experiment3/``). One mission is a folder of whitespace-separated text logs sharing a prefix
(``_040825_1735_``): ``MTI``, ``DVL``, ``DGPS``, ``PID``, ``SETUP`` and ``IS_timestamps``. ``%`` lines are headers,
blank lines occur, line ends are CRLF. Column 1 of every log is the logging PC's Unix time: the one vehicle clock.

What goes where (see ``docs/importers.md`` for the column tables)

* ``imu`` <- MTi angular rate and acceleration, **in the raw MTi sensor frame** (the sensor is mounted rotated
  about z with respect to the vehicle; this importer does not guess the mounting, ``mission.toml`` keeps an
  identity IMU mount so that ``b`` is the MTi frame). The MTi frame as logged is z-down: a level sensor at rest reads
  about (0, 0, -9.77) m/s^2, i.e. the specific force of our convention, and the rates follow the logged Euler angles
  with the same signs (checked in the tests).
* ``attitude`` <- MTi roll, pitch, yaw (deg -> rad) of the MTi frame, ZYX convention, yaw in [-pi, pi].
* ``dvl`` <- SonTek Argonaut bottom-track velocity (cm/s -> m/s) in the instrument's XYZ frame as logged
  (x forward, y to port, z up; velocity of the instrument over the bottom). ``mission.toml`` records the DVL
  mount as roll 180 deg (``R_bd`` flips y and z into FRD) and, by default, the yaw between the DVL and the MTi
  frames estimated from the data (the logs do not state it; estimate and uncertainty in the report;
  ``estimate_dvl_mount=False`` leaves it out).
  An axis is invalid where the value is the 32767 marker or the bottom status (c14) is not 1.
* ``depth`` <- DVL pressure counts, ``depth_m = 0.00377225 * (counts - 1440)`` (the conversion documented with the
  shared data, used by others with this data set; it is small here, the vehicle works near the surface).
* ``heading`` <- with the estimated mounting, the better of the MTi yaw and the DVL compass (re-expressed as the
  heading of the MTi frame), chosen from the data and declared with its measured noise (``read_stpere``); the
  other is in ``extras["heading_other"]``. Without the mounting: the DVL compass heading (deg -> rad), the heading
  of the DVL frame (vehicle x axis).
* ``altimeter`` <- mean of the valid DVL beam ranges c15-c17 (0 = no return), taken as reported.
* ``reference`` <- DGPS fixes (antenna on a surface buoy), ``ddmm.mmmm`` parsed, converted with
  ``pymap3d.geodetic2ned`` about the first valid fix at height 0 (planar: the buoy floats); hemisphere N/E.
* the sonar geometry of ``SETUP`` (range, bin size, angular step) -> :attr:`ImportReport.sonar_spec` (there are no
  intensities, so the bundle has no sonar stream); the sonar beam times and the PID log go to
  :attr:`ImportReport.extras`.

Times are made relative to ``start_unix_s`` (the whole second at or before the first navigation sample), which
is recorded in ``mission.toml`` (``mission.start_unix_s``), so the original log time is ``t + start_unix_s``
exactly to the printed precision.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import (
    AltimeterSamples,
    AltimeterSpec,
    AttitudeSamples,
    AttitudeSpec,
    DepthSamples,
    DepthSpec,
    DvlSamples,
    DvlSpec,
    HeadingSamples,
    HeadingSpec,
    ImuSamples,
    ImuSpec,
    MissionBundle,
    MissionInfo,
    MissionMeta,
    Mount,
    SonarSpec,
    Trajectory,
)
from ..units import DEG
from ._files import read_input_bytes
from .report import ImportReport, ReportBuilder, mission_errors

__all__ = [
    "DVL_INVALID",
    "ImportReport",
    "LogTable",
    "mission_errors",
    "parse_ddmm",
    "pressure_counts_to_depth",
    "read_log_table",
    "read_stpere",
]

F64 = NDArray[np.float64]
T = TypeVar("T")

DVL_INVALID = 32767.0
"""The SonTek Argonaut marker of an invalid velocity component (cm/s field)."""

PRESSURE_SCALE_M = 0.00377225
"""Metres of depth per pressure count of the Argonaut's pressure field (c26)."""
PRESSURE_ZERO_COUNTS = 1440.0
"""Pressure count read at the surface."""

_STREAM_FILES = {
    "mti": "MTI",
    "dvl": "DVL",
    "dgps": "DGPS",
    "pid": "PID",
    "setup": "SETUP",
    "is": "IS_timestamps",
}
_NCOLS = {"mti": 10, "dvl": 32, "dgps": 10, "pid": 13, "is": 2}


@dataclass(frozen=True, eq=False)
class LogTable:
    """Numeric rows of one whitespace-separated log, with the 1-based file line of each row.

    Attributes
    ----------
    path : Path
        The file.
    data : ndarray, shape (N, C)
        Values as float64.
    lines : ndarray of int, shape (N,)
        File line number (1-based) of each row.
    dropped : dict of str to int
        Reason -> number of lines dropped (only when read with ``strict=False``).
    """

    path: Path
    data: F64
    lines: NDArray[np.int64]
    dropped: dict[str, int]

    def line_of(self, index: int | None) -> int | None:
        """File line of row ``index`` (None when unknown)."""
        if index is None or not 0 <= index < len(self.lines):
            return None
        return int(self.lines[index])


def read_log_table(path: str | Path, ncols: int, *, strict: bool = True, min_rows: int = 1) -> LogTable:
    """Read a St Pere style text log: ``%`` headers, blank lines, CRLF, any whitespace between values.

    Parameters
    ----------
    path : str or Path
        The log file.
    ncols : int
        Number of values each data line must hold.
    strict : bool
        Raise on the first malformed line (wrong count, non-numeric, non-finite, time not increasing);
        with False such lines are dropped and counted in :attr:`LogTable.dropped`.
    min_rows : int
        Fewest data rows accepted.

    Returns
    -------
    LogTable

    Raises
    ------
    DataError
        ``"<file>:<line>: ..."`` naming the first bad line (strict), or the file when it is missing, not text or
        has fewer than ``min_rows`` data rows.
    """
    path = Path(path)
    raw = read_input_bytes(path, text="a whitespace-separated text log")
    text = raw.decode("latin-1")
    split = text.splitlines()
    data_lines = [i for i, ln in enumerate(split, start=1) if ln.strip()[:1] not in ("", "%")]
    # fast path: pandas' C parser (correctly rounded, checked against float() on the St Pere logs) when every
    # line is well formed; any doubt (a short or long row, a non-number, NaN, a time not increasing) falls
    # through to the line-by-line pass, which names the offending line
    arr = _fast_table(text, ncols)
    if (
        arr is not None
        and arr.shape == (len(data_lines), ncols)
        and len(data_lines) >= min_rows
        and np.isfinite(arr).all()
        and np.all(np.diff(arr[:, 0]) > 0)
    ):
        return LogTable(path, arr, np.array(data_lines, dtype=np.int64), {})
    numbered = [(i, split[i - 1].split()) for i in data_lines]
    rows: list[list[float]] = []
    lines: list[int] = []
    dropped = {"wrong number of values": 0, "not numeric or not finite": 0, "time not increasing": 0}
    last_t = before_t = -math.inf
    last_line, last_tok = 0, ""
    for lineno, tokens in numbered:
        if len(tokens) != ncols:
            if strict:
                raise DataError(f"{path}:{lineno}: {len(tokens)} values, expected {ncols}")
            dropped["wrong number of values"] += 1
            continue
        try:
            values = [float(x) for x in tokens]
        except ValueError:
            bad = next(x for x in tokens if not _is_float(x))
            if strict:
                raise DataError(f"{path}:{lineno}: value {bad[:20]!r} is not a number") from None
            dropped["not numeric or not finite"] += 1
            continue
        if not all(math.isfinite(v) for v in values):
            if strict:
                k = next(k for k, v in enumerate(values) if not math.isfinite(v))
                raise DataError(f"{path}:{lineno}: value {tokens[k][:20]!r} in column {k + 1} is not finite")
            dropped["not numeric or not finite"] += 1
            continue
        if values[0] <= last_t:
            if strict:
                kind = "duplicate" if values[0] == last_t else "decreasing"
                # the line before is the odd one out when this one is still after the one before it: a jump
                # ahead there, which this line (the first not increasing) would not show; the first line has one
                # side only, so it is not named so (as types._checks.check_time)
                ahead = kind == "decreasing" and before_t > -math.inf and values[0] > before_t
                jump = f"; line {last_line} is later than the lines on both sides (a time jump ahead?)"
                raise DataError(
                    f"{path}:{lineno}: {kind} log time {tokens[0]} (line {last_line}: {last_tok})"
                    + (jump if ahead else "")
                    + "; times must be strictly increasing"
                )
            dropped["time not increasing"] += 1
            continue
        before_t, last_t, last_line, last_tok = last_t, values[0], lineno, tokens[0]
        rows.append(values)
        lines.append(lineno)
    if len(rows) < min_rows:
        raise DataError(f"{path}: {len(rows)} data lines, expected at least {min_rows} lines of {ncols} values")
    data = np.array(rows, dtype=np.float64).reshape(len(rows), ncols)
    return LogTable(path, data, np.array(lines, dtype=np.int64), {k: v for k, v in dropped.items() if v})


def _fast_table(text: str, ncols: int) -> F64 | None:
    """Whitespace-separated numbers with ``%`` comments via pandas' C parser, or None when it cannot."""
    import io

    import pandas as pd

    try:
        df = pd.read_csv(io.StringIO(text), sep=r"\s+", header=None, comment="%", dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    return df.to_numpy(dtype=np.float64) if df.shape[1] == ncols else None


def _is_float(x: str) -> bool:
    try:
        float(x)
    except ValueError:
        return False
    return True


def parse_ddmm(value: F64 | float) -> F64:
    """Convert NMEA-style ``[d]ddmm.mmmm`` (degrees * 100 + minutes) into decimal degrees.

    Parameters
    ----------
    value : float or ndarray, shape (N,)
        Unsigned ``ddmm.mmmm`` (latitude) or ``dddmm.mmmm`` (longitude); the sign is kept.

    Returns
    -------
    ndarray, shape (N,) (or a 0-d array)
        Decimal degrees. The minutes are rounded to 1e-9 min (2 um) after ``a - 100 * deg``, whose float64 noise
        (``4212.225 - 4200 = 12.225000000000364``) otherwise reached the origin written to ``mission.toml`` and
        ``georef.json`` (``42.20375000000001``).

    Raises
    ------
    DataError
        When the minutes part is not in [0, 60).
    """
    v = np.asarray(value, dtype=np.float64)
    a = np.abs(v)
    deg = np.floor(a / 100.0)
    minutes = np.round(a - 100.0 * deg, 9)
    if np.any((minutes < 0) | (minutes >= 60.0)):
        raise DataError("ddmm.mmmm value with minutes outside [0, 60)")
    return np.sign(v) * (deg + minutes / 60.0)


def pressure_counts_to_depth(counts: F64 | float) -> F64:
    """Depth (m, positive down) from the Argonaut pressure field: ``0.00377225 * (counts - 1440)``."""
    return PRESSURE_SCALE_M * (np.asarray(counts, dtype=np.float64) - PRESSURE_ZERO_COUNTS)


def _find(folder: Path, key: str, *, required: bool) -> Path | None:
    # case-insensitive: copies of the data set exist as _MTI.log and as _MTi.log
    suffix = f"_{_STREAM_FILES[key]}.log"
    hits = sorted(p for p in folder.iterdir() if p.is_file() and p.name.lower().endswith(suffix.lower()))
    if key == "mti" or key == "dvl":
        hits = [p for p in hits if not p.name.lower().endswith("_is_timestamps.log")]
    if len(hits) > 1:
        raise DataError(f"{folder}: {len(hits)} files end in {suffix!r}, expected one mission per folder")
    if not hits:
        if required:
            raise DataError(f"{folder}: no *{suffix} file (is this a St Pere log folder?)")
        return None
    return hits[0]


def _build(table: LogTable, make: Callable[[], T]) -> T:
    """Build a stream; a DataError with a sample index is re-raised naming the file line."""
    try:
        return make()
    except DataError as exc:
        line = table.line_of(exc.index)
        loc = f"{table.path}:{line}" if line is not None else f"{table.path}"
        raise DataError(f"{loc}: {exc}", index=exc.index, field=exc.field) from None


@mission_errors
def read_stpere(
    folder: str | Path,
    *,
    strict: bool = True,
    name: str | None = None,
    estimate_dvl_mount: bool = True,
) -> tuple[MissionBundle, ImportReport]:
    """Read one St Pere Pescador mission folder into a :class:`~auvnav.types.MissionBundle`.

    Parameters
    ----------
    folder : str or Path
        Folder holding ``*_MTI.log``, ``*_DVL.log`` (required) and ``*_DGPS.log``, ``*_PID.log``, ``*_SETUP.log``,
        ``*_IS_timestamps.log`` (optional).
    strict : bool
        With True (default) the first malformed line raises; with False malformed lines are dropped and counted.
    name : str, optional
        Mission name (default: the file prefix, e.g. ``"stpere_040825_1735"``).
    estimate_dvl_mount : bool
        Write ``[dvl.mount] rotation_rpy_deg = [180, 0, offset]`` with ``offset`` the circular mean of DVL
        compass heading minus MTi yaw (about -25.4 deg here), i.e. ``R_bd = Rz(offset) Rx(180 deg)`` from the DVL
        frame into the MTi frame ``b`` (the vehicle's x axis, at heading ``yaw_mti + offset``, lies at angle
        ``offset`` in ``b``). On by default, because the logs do not state the mounting; the estimate and its
        uncertainty are in ``report.settings["dvl_mount_yaw"]``. False keeps ``[180, 0, 0]`` (the instrument's
        axis convention only) and the DVL compass as the heading of the DVL frame.

        With the mounting, both headings are the yaw of the MTi frame ``b`` and the importer picks the heading
        stream from the data: the one that agrees better with the MTi gyro (10-s windows, numbers in
        ``report.settings["heading_choice"]``), declared with its measured noise; the other goes to
        ``extras["heading_other"]`` (t, yaw rad).

    Returns
    -------
    bundle : MissionBundle
        Streams ``imu``, ``attitude``, ``dvl``, ``depth``, ``heading``, ``altimeter`` and ``reference`` (the
        ones whose files exist), times in s since ``bundle.meta.mission.start_unix_s``. See the module docstring
        for the frames.
    report : ImportReport
        Counts kept and dropped with reasons, notes, ``extras["is_timestamps"]`` (log time s, sensor time s since
        midnight; relative to ``start_unix_s`` for the first column), ``extras["pid"]`` and ``extras["dgps"]``
        (the raw course and speed), and ``sonar_spec`` from ``SETUP``.

    Raises
    ------
    DataError
        One line naming the file and line of the first problem.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: not a folder (expected a St Pere log folder)")
    paths = {k: _find(folder, k, required=k in ("mti", "dvl")) for k in _STREAM_FILES}
    files = {k: str(p) for k, p in paths.items() if p is not None}
    rb = ReportBuilder("stpere")
    dropped, notes, extras, extra_columns, kept = rb.dropped, rb.notes, rb.extras, rb.extra_columns, rb.kept
    if paths["dgps"] is None:
        notes.append(f"no *_DGPS.log in {folder}: the bundle has no reference, so run and eval have nothing to score")
    absent = [f"*_{_STREAM_FILES[k]}.log" for k in ("pid", "setup", "is") if paths[k] is None]
    if absent:
        notes.append(f"not in {folder} (optional, not imported): {', '.join(absent)}")

    tables: dict[str, LogTable] = {}
    for k in ("mti", "dvl", "dgps", "pid", "is"):
        p = paths[k]
        if p is not None:
            tables[k] = read_log_table(p, _NCOLS[k], strict=strict, min_rows=2 if k in ("mti", "dvl") else 1)
            if tables[k].dropped:
                dropped[f"{p.name}"] = dict(tables[k].dropped)

    nav_starts = [tables[k].data[0, 0] for k in ("mti", "dvl", "dgps", "pid") if k in tables]
    t0 = float(math.floor(min(nav_starts)))

    # --- MTi: attitude + rates + specific force, raw sensor frame -------------------------------------------------
    mti = tables["mti"]
    tm = _rel(mti.data[:, 0], t0)
    rpy = mti.data[:, 1:4] * DEG
    imu = _build(mti, lambda: ImuSamples(tm, mti.data[:, 4:7], mti.data[:, 7:10]))
    attitude = _build(mti, lambda: AttitudeSamples(tm, rpy))
    kept["imu"] = kept["attitude"] = len(imu)

    # --- DVL -------------------------------------------------------------------------------------------------------
    dvl_t = tables["dvl"]
    d = dvl_t.data
    td = _rel(d[:, 0], t0)
    vel_cm = d[:, 11:14]
    status_ok = d[:, 14] == 1.0
    marker = np.abs(vel_cm) == DVL_INVALID
    valid = status_ok[:, None] & ~marker
    vel_d = np.where(valid, np.round(vel_cm / 100.0, 6), np.nan)
    dvl = _build(dvl_t, lambda: DvlSamples(td, vel_d, valid))
    kept["dvl"] = len(dvl)
    kept["dvl valid (all axes)"] = int(valid.all(axis=1).sum())
    dropped["dvl"] = {
        "bottom status (c14) != 1: all axes invalid": int((~status_ok).sum()),
        "32767 marker with bottom status 1: axis invalid": int((marker & status_ok[:, None]).any(axis=1).sum()),
    }
    water_bad = (d[:, 10] != 1.0) | (np.abs(d[:, 7:10]) == DVL_INVALID).any(axis=1)
    notes.append(
        f"DVL water-track velocity (c7-c9, {int(water_bad.sum())} invalid rows) and the DVL clock (c1-c6) are not "
        "imported"
    )
    depth = _build(dvl_t, lambda: DepthSamples(td, pressure_counts_to_depth(d[:, 26])))
    kept["depth"] = len(depth)
    heading = _build(dvl_t, lambda: HeadingSamples(td, np.mod(d[:, 22], 360.0) * DEG))
    kept["heading"] = len(heading)
    beams = d[:, 15:18]
    beam_ok = beams > 0.0
    n_ok = beam_ok.sum(axis=1)
    alt = np.where(n_ok > 0, np.where(beam_ok, beams, 0.0).sum(axis=1) / np.maximum(n_ok, 1), np.nan)
    altimeter = _build(dvl_t, lambda: AltimeterSamples(td, alt, n_ok > 0))
    kept["altimeter"] = int((n_ok > 0).sum())
    dropped["altimeter"] = {"no beam range (all three 0)": int((n_ok == 0).sum())}

    # yaw between the DVL compass (vehicle x) and the MTi x axis: applied to [dvl.mount] unless estimate_dvl_mount=False
    yaw_m = np.unwrap(rpy[:, 2])
    yaw_at_dvl = np.interp(td, tm, yaw_m)
    inside = (td >= tm[0]) & (td <= tm[-1])
    if inside.any():
        diff = np.angle(np.exp(1j * (heading.yaw[inside] - yaw_at_dvl[inside])))
        off = math.degrees(float(np.angle(np.mean(np.exp(1j * diff)))))
    dvl_rpy = (180.0, 0.0, round(off, 2) if (estimate_dvl_mount and inside.any()) else 0.0)
    heading_sigma_deg, heading_rate = 2.0, _rate(td)
    if inside.any():
        # uncertainty of the mounting: the differences wander slowly (magnetic disturbance), so the standard error
        # comes from the scatter of 60-s block means, not from the sample count
        blocks = np.floor((td[inside] - td[inside][0]) / 60.0)
        bm = np.array([np.angle(np.mean(np.exp(1j * diff[blocks == b]))) for b in np.unique(blocks)])
        spread = math.degrees(math.sqrt(max(-2.0 * math.log(abs(np.mean(np.exp(1j * diff)))), 0.0)))
        se = math.degrees(float(np.std(np.angle(np.exp(1j * (bm - math.radians(off))))))) / math.sqrt(bm.size)
        rb.settings["dvl_mount_yaw"] = {
            "yaw_deg": off,
            "sigma_deg": se,
            "spread_deg": spread,
            "n": int(inside.sum()),
            "blocks_60s": int(bm.size),
            "applied": bool(dvl_rpy[2] != 0.0),
            "source": "estimated from the data (DVL compass minus MTi yaw): the logs do not state the mounting",
        }
        notes.append(  # one line: the figure, its uncertainty, and whether it went into mission.toml
            f"DVL compass heading minus MTi yaw: circular mean {off:+.2f} +- {se:.2f} deg (one sigma from 60-s block "
            f"means; spread {spread:.1f} deg; the MTi is rotated about z relative to the DVL/vehicle axes; b is the "
            "raw MTi frame); " + (f"applied: [dvl.mount] yaw {off:.1f} deg" if dvl_rpy[2] != 0.0 else "not applied")
        )
    if dvl_rpy[2] != 0.0:
        # the heading stream is the yaw of R_nb with b the MTi frame: re-express the DVL compass in it
        yaw_b = np.mod(heading.yaw - math.radians(dvl_rpy[2]), 2.0 * math.pi)
        heading = _build(dvl_t, lambda: HeadingSamples(td, yaw_b))
        # the choice needs minutes of data (10-s windows); a short log keeps the DVL compass as declared
        long_enough = tm[-1] - tm[0] >= 60.0 and int(inside.sum()) >= 20
        choice = _heading_choice(tm, rpy, mti.data[:, 4:7], td, yaw_b) if long_enough else {"chosen": "none"}
        rb.settings["heading_choice"] = choice
        rw = float(choice.get("offset_rw_deg_sqrt_h", 0.0))
        if rw > 0:
            # measured and reported, not declared: the variogram levels off after about 30 s (a bounded wander,
            # not a random walk), and declaring it made the fused track worse on the half not used for tuning
            notes.append(
                f"heading offset wander {rw:.1f} deg/sqrt(h) per compass (variogram of the two compasses' "
                "difference over 3-100 s); not declared in mission.toml (heading.offset_rw_deg_sqrt_h stays 0)"
            )
        if choice["chosen"] == "mti":
            extras["heading_other"] = np.column_stack([td, yaw_b])
            extra_columns["heading_other"] = ("t_s", "dvl_compass_yaw_b_rad")
            heading = _build(mti, lambda: HeadingSamples(tm, np.mod(rpy[:, 2], 2.0 * math.pi)))
            heading_sigma_deg, heading_rate = choice["mti"]["sigma_deg"], _rate(tm)
            notes.append(
                f"heading: MTi yaw (agrees with the MTi gyro to {choice['mti']['window_rms_deg']:.2f} deg over 10 s, "
                f"the DVL compass to {choice['dvl_compass']['window_rms_deg']:.2f} deg); the DVL compass minus "
                f"{dvl_rpy[2]:.2f} deg is in extras['heading_other']"
            )
        else:
            if choice["chosen"] == "dvl_compass":
                extras["heading_other"] = np.column_stack([tm, np.mod(rpy[:, 2], 2.0 * math.pi)])
                extra_columns["heading_other"] = ("t_s", "mti_yaw_rad")
                heading_sigma_deg = choice["dvl_compass"]["sigma_deg"]
            notes.append(f"heading: DVL compass minus {dvl_rpy[2]:.2f} deg, the yaw of the MTi frame b")
        kept["heading"] = len(heading)

    # --- DGPS -> reference -----------------------------------------------------------------------------------------
    reference = None
    origin: tuple[float, float] | None = None
    if "dgps" in tables:
        g = tables["dgps"]
        ok = g.data[:, 3] > 0
        nbad = int((~ok).sum())
        dropped["reference"] = {"DGPS status (column 4) is 0: no fix": nbad}
        gd = g.data[ok]
        if len(gd):
            try:
                lat = parse_ddmm(gd[:, 1])
                lon = parse_ddmm(gd[:, 2])
            except DataError as exc:
                raise DataError(f"{g.path}: latitude/longitude: {exc}") from None
            if np.any(np.abs(lat) > 90) or np.any(np.abs(lon) > 180):
                i = int(np.flatnonzero((np.abs(lat) > 90) | (np.abs(lon) > 180))[0])
                raise DataError(f"{g.path}:{g.lines[ok][i]}: latitude/longitude outside the globe")
            import pymap3d

            n_, e_, dn_ = pymap3d.geodetic2ned(lat, lon, np.zeros_like(lat), lat[0], lon[0], 0.0)
            pos = np.column_stack([n_, e_, dn_])
            gt = _rel(gd[:, 0], t0)
            reference = _build(g, lambda: Trajectory(gt, pos, name="dgps"))
            origin = (float(lat[0]), float(lon[0]))
            kept["reference"] = len(reference)
            extras["dgps"] = np.column_stack([gt, gd[:, 4:10]])
            extra_columns["dgps"] = (
                "t_s",
                "altitude_m",
                "geoid_altitude_m",
                "true_course_deg",
                "magnetic_course_deg",
                "speed_kn",
                "speed_km_h",
            )
            notes.append(
                "DGPS: ddmm.mmmm parsed as north latitude / east longitude; NED about the first fix at height 0 "
                "(pymap3d.geodetic2ned), antenna on a surface buoy, a few metres accurate"
            )

    # --- side data -------------------------------------------------------------------------------------------------
    if "pid" in tables:
        p = tables["pid"].data
        extras["pid"] = np.column_stack([_rel(p[:, 0], t0), p[:, 1:]])
        extra_columns["pid"] = (
            "t_s",
            "setpoint_u",
            "setpoint_v",
            "setpoint_w",
            "setpoint_r",
            "u_m_s",
            "u_quality",
            "v_m_s",
            "v_quality",
            "w_m_s",
            "w_quality",
            "r_rad_s",
            "r_quality",
        )
        kept["pid (extras)"] = len(p)
    if "is" in tables:
        s = tables["is"].data
        extras["is_timestamps"] = np.column_stack([_rel(s[:, 0], t0), s[:, 1] / 1000.0])
        extra_columns["is_timestamps"] = ("t_s", "sensor_time_s_since_midnight")
        kept["sonar beam times (extras)"] = len(s)
        notes.append("sonar: only the per-beam times exist (_IS.log intensities are not in the data set)")
    sonar_spec = None
    if paths["setup"] is not None:
        sonar_spec = _read_setup(paths["setup"])

    meta = MissionMeta(
        mission=MissionInfo(
            name=name or f"stpere{paths['mti'].name[: -len('_MTI.log')]}",  # type: ignore[union-attr]
            description=(
                "Ictineu AUV, abandoned marina of St Pere Pescador (Ribas et al., J. Field Robotics 2008). "
                "b = raw MTi sensor frame (rotated about z relative to the vehicle); dvl in the SonTek XYZ frame "
                "(x fwd, y port, z up); heading chosen from the data (import report)"
            ),
            origin_lat_deg=None if origin is None else origin[0],
            origin_lon_deg=None if origin is None else origin[1],
            origin_alt_m=0.0,
            start_unix_s=t0,
            source=f"stpere:{folder}",
        ),
        imu=ImuSpec(
            rate_hz=_rate(tm),
            gyro_arw_deg_sqrt_h=3.0,
            accel_vrw_m_s_sqrt_h=0.06,
            gyro_bias_instability_deg_h=360.0,
            accel_bias_instability_mg=2.0,
        ),
        attitude=AttitudeSpec(rate_hz=_rate(tm), sigma_deg=1.0, yaw_sigma_deg=3.0),
        # noise levels measured from first differences of this log (std(diff)/sqrt(2)): DVL about 0.15 m/s
        # horizontally, heading about 1.1 deg, depth below the 3.8 mm count step
        dvl=DvlSpec(rate_hz=_rate(td), sigma_m_s=0.15, mount=Mount(rotation_rpy_deg=dvl_rpy)),
        depth=DepthSpec(rate_hz=_rate(td), sigma_m=0.02),
        # the absolute offset from true north that nothing on board observes: the MTi/MTx manual (Xsens 2005,
        # MT0100P) gives 1 deg static heading accuracy in a homogeneous field and 2 deg RMS dynamic; a marina's
        # field is not homogeneous, so 2 deg, for either compass
        heading=HeadingSpec(rate_hz=heading_rate, sigma_deg=heading_sigma_deg, offset_sigma_deg=2.0),
        altimeter=AltimeterSpec(rate_hz=_rate(td), sigma_m=0.1),
        reference={} if reference is not None else None,  # type: ignore[arg-type]
    )
    bundle = MissionBundle(
        meta=meta,
        imu=imu,
        attitude=attitude,
        dvl=dvl,
        depth=depth,
        heading=heading,
        altimeter=altimeter,
        reference=reference,
    )
    rb.files.update(files)
    rb.sonar_spec = sonar_spec
    return bundle, rb.build()


def _heading_choice(tm: F64, rpy: F64, gyro: F64, td: F64, yaw_dvl: F64) -> dict:
    """Which heading agrees better with the MTi gyro: per candidate, the RMS over 10-s windows of (heading change
    minus the gyro's yaw change) and the per-sample noise (differences at the candidate's own rate against the
    gyro, / sqrt(2)); the declared sigma is the larger of the two (a slow wander is an error too), at least 0.5 deg.
    The gyro's own bias enters both candidates alike, so it does not decide."""
    phi, th = rpy[:, 0], rpy[:, 1]
    rate = (gyro[:, 1] * np.sin(phi) + gyro[:, 2] * np.cos(phi)) / np.cos(th)
    psi_g = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(tm))])
    out: dict = {}
    for key, t, y in (("mti", tm, rpy[:, 2]), ("dvl_compass", td, yaw_dvl)):
        m = (t >= tm[0]) & (t <= tm[-1])
        t, y = t[m], np.unwrap(y[m])
        g = np.interp(t, tm, psi_g)
        e = y - g
        edges = np.arange(t[0], t[-1], 10.0)
        k = np.searchsorted(t, edges)
        w = np.diff(e[k]) if k.size > 1 else np.zeros(1)
        w = w - np.median(w)  # the gyro bias is common to both candidates
        per = float(np.std(np.diff(e)) / math.sqrt(2.0))
        rms = float(np.sqrt(np.mean(w**2)))
        out[key] = {
            "window_rms_deg": math.degrees(rms),
            "sample_noise_deg": math.degrees(per),
            "sigma_deg": max(0.5, math.degrees(max(per, rms / math.sqrt(2.0)))),
            "n": int(t.size),
        }
    a, c = out["mti"]["window_rms_deg"], out["dvl_compass"]["window_rms_deg"]
    if max(a, c) > 1.25 * min(a, c):
        out["chosen"] = "mti" if a < c else "dvl_compass"
        out["decided_by"] = "agreement with the MTi gyro over 10 s (one is more than 1.25x the other)"
    else:
        # the MEMS gyro (bias about 360 deg/h) cannot tell them apart: prefer the AHRS, whose yaw is a
        # gyro-stabilised heading from a calibrated magnetometer, to the bare fluxgate inside the DVL housing
        out["chosen"] = "mti"
        out["decided_by"] = (
            "inconclusive against the MTi gyro (within 1.25x): the AHRS yaw (gyro-stabilised, calibrated "
            "magnetometer) is preferred to the DVL's fluxgate"
        )
    # semicircular structure of their difference (B sin + C cos of the heading), for the report
    d = np.angle(np.exp(1j * (np.interp(td, tm, np.unwrap(rpy[:, 2])) - yaw_dvl)))
    m = (td >= tm[0]) & (td <= tm[-1])
    A = np.column_stack([np.ones(int(m.sum())), np.sin(yaw_dvl[m]), np.cos(yaw_dvl[m])])
    coef = np.linalg.lstsq(A, d[m], rcond=None)[0]
    out["difference_semicircular_deg"] = [math.degrees(float(coef[1])), math.degrees(float(coef[2]))]
    out["offset_rw_deg_sqrt_h"] = _offset_random_walk(td[m], d[m] - A @ coef)
    return out


def _offset_random_walk(t: F64, r: F64) -> float:
    """Random walk of each compass's offset, deg/sqrt(h), from the variogram of the two compasses' difference ``r``
    (rad, semicircular part removed; the gyro is not in it): ``E[(r(t + tau) - r(t))^2] = 2 s^2 + q tau`` fitted
    on lags 3-100 s, the slope ``q`` shared equally by the two compasses (0 when the difference does not grow)."""
    if t.size < 20 or t[-1] - t[0] < 200.0:
        return 0.0
    taus = np.array([3.0, 10.0, 30.0, 100.0])
    v = []
    for tau in taus:
        k = np.searchsorted(t, t + tau)
        ok = k < t.size
        v.append(float(np.mean((r[k[ok]] - r[ok]) ** 2)))
    q = float(np.polyfit(taus, np.degrees(np.sqrt(v)) ** 2, 1)[0])  # deg^2/s
    return math.sqrt(max(q, 0.0) * 3600.0 / 2.0)


def _rel(t_log: F64, t0: float) -> F64:
    """Log time -> s since ``t0``, rounded to the microsecond (the logs print milliseconds)."""
    return np.round(t_log - t0, 6)


def _rate(t: F64) -> float:
    # six significant digits (never rounded to zero: a rate must stay positive)
    return float(f"{1.0 / np.median(np.diff(t)):.6g}") if t.size > 1 else 1.0


def _read_setup(path: Path) -> SonarSpec:
    """``SETUP``: ``range_m bin_m step_rad`` on one line (e.g. ``50 0.1 0.0314159``)."""
    table = read_log_table(path, 3)
    rng, bin_m, step = (float(x) for x in table.data[0])
    if not (0 < rng <= 500 and 0 < bin_m < rng and 0 < step < math.pi):
        raise DataError(
            f"{path}:{table.lines[0]}: expected 'range_m bin_m step_rad' with 0 < bin < range <= 500 m and "
            f"0 < step < pi, got {rng:g} {bin_m:g} {step:g}"
        )
    return SonarSpec(
        max_range_m=rng,
        n_bins=round(rng / bin_m),
        step_deg=round(math.degrees(step), 9),
        sector_deg=360.0,
    )
