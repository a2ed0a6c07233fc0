"""Importer for ROS topics exported with ``rostopic echo -p`` (one CSV file per topic) driven by a map file.

``rostopic echo -p /topic > file`` writes a comma-separated table with a header row: ``time`` (the receive time,
epoch nanoseconds), then the flattened message fields ``field.header.seq``, ``field.header.stamp`` (epoch ns),
``field.<name>`` ... A string field that holds commas or newlines is quoted, so a real CSV parser (Python's
:mod:`csv`) is used, and the file line named in an error is the physical line where the bad record starts.

Which file and which columns feed which stream, and how axes and units are converted, is given by a *map*
(a TOML file, :class:`RosCsvMap`). The map for the EVA hovering AUV (INESC TEC) ships with the package:
``auvnav/data/maps/eva_auv.toml`` (``--map eva_auv``). Each column entry is a column name, optionally preceded by
``-`` to flip its sign: that is how an IMU that follows ROS REP-103 (x forward, y left, z up, an accelerometer
reading +g upwards at rest) is brought into the FRD body frame and our specific-force convention:
``f_frd = (ax, -ay, -az)``, ``omega_frd = (gx, -gy, -gz)`` (a rotation of 180 deg about x, so the specific force
of a level vehicle at rest reads (0, 0, -g)).

DVL: a map's ``[dvl] track`` says whether the velocity is bottom track (the ``dvl`` stream: over the sea floor)
or water track (kept out of it, as a side table). With the beam geometry in the map the importer also runs
:func:`bottom_track_check` (the velocity against the bottom plane and altitude that the beam ranges give, and the
vehicle depth) and :func:`dvl_yaw_from_tilt` (the DVL's yaw in the IMU frame from the tilt both see) and reports
them; they never change a sample.

Times: ``time_column`` (default ``field.header.stamp``) in integer nanoseconds, made relative to
``start_unix_s`` (the whole second at or before the first sample of any stream), subtracted in integer arithmetic
so that no precision is lost; the original stamps are ``t + start_unix_s - mount.time_offset_s`` (a stream's
``[<stream>.mount] time_offset_s`` in the map is added, as when a bundle is read: the in-memory bundle is on the
vehicle clock, and a written bundle keeps the file stamps).
"""

from __future__ import annotations

import csv
import io
import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import ConfigError, DataError
from ..types import (
    AltimeterSamples,
    AltimeterSpec,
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
)
from ._files import inside, read_input_bytes
from .report import ImportReport, ReportBuilder, mission_errors

__all__ = [
    "AltimeterMap",
    "BottomTrackCheck",
    "CsvTopic",
    "DepthMap",
    "DvlMap",
    "HeadingMap",
    "ImuMap",
    "RosCsvMap",
    "TiltYaw",
    "bottom_track_check",
    "dvl_yaw_from_tilt",
    "load_map",
    "read_roscsv",
    "read_topic_csv",
    "shipped_maps",
]

F64 = NDArray[np.float64]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # no NaN/inf offset or factor


class _Stream(_Model):
    file: str = Field(description="CSV file of the topic, relative to the source folder")
    time_column: str = Field("field.header.stamp", description="column of integer epoch nanoseconds")
    mount: Mount = Field(Mount(), description="mounting written to mission.toml")


class ImuMap(_Stream):
    """IMU topic: three gyro and three accelerometer columns, each optionally ``-``-prefixed."""

    gyro: tuple[str, str, str] = Field(description="angular rate columns (rad/s) giving x, y, z of FRD")
    accel: tuple[str, str, str] = Field(description="acceleration columns (m/s^2) giving the specific force in FRD")
    gyro_scale: float = Field(1.0, description="multiplier into rad/s")
    accel_scale: float = Field(1.0, description="multiplier into m/s^2")
    spec: dict[str, float] = Field(default_factory=dict, description="ImuSpec noise fields for mission.toml")


class DvlMap(_Stream):
    """DVL topic: three velocity columns, optional per-axis figure-of-merit columns and the beam geometry.

    ``track`` says what the velocity is measured against. Only a bottom-track velocity is a velocity over the sea
    floor (the ``dvl`` stream); a water-track velocity is relative to a layer of water that moves with the current,
    so it is kept as the side table ``extras["dvl_water_track"]`` and never fed to the filter as ground velocity.
    ``beam_ranges``, ``beam_angle_deg`` and ``beam_azimuths_deg`` (all three or none) enable the bottom-track check
    (:func:`bottom_track_check`) reported by the importer.
    """

    vel: tuple[str, str, str] = Field(description="velocity columns (m/s) of x, y, z in the DVL frame")
    fom: tuple[str, str, str] | None = Field(None, description="figure-of-merit column per axis")
    fom_max: float = Field(1.0, gt=0, description="an axis is invalid where its figure of merit is >= this")
    valid: str | None = Field(
        None,
        description="validity-flag column (True/False, 1/0; an A50 velocity_valid): all axes invalid where false",
    )
    invalid_value: float | None = Field(-32.768, description="marker of an invalid velocity (Nortek: -32.768)")
    track: Literal["bottom", "water"] = Field(
        "bottom", description="'bottom': velocity over the sea floor (the dvl stream); 'water': relative to water"
    )
    beam_ranges: tuple[str, ...] | None = Field(None, description="slant range column per beam, m (<= 0: no echo)")
    beam_angle_deg: float | None = Field(None, gt=0, lt=90, description="beam angle from the DVL z axis, deg")
    beam_azimuths_deg: tuple[float, ...] | None = Field(
        None, description="azimuth of each beam about the DVL z axis, from x towards y, deg (same order as ranges)"
    )
    spec: dict[str, float] = Field(default_factory=dict, description="DvlSpec fields for mission.toml")

    @model_validator(mode="after")
    def _beams(self) -> DvlMap:
        given = [self.beam_ranges is not None, self.beam_angle_deg is not None, self.beam_azimuths_deg is not None]
        if any(given) and not all(given):
            raise ValueError("beam_ranges, beam_angle_deg and beam_azimuths_deg go together (all three or none)")
        if self.beam_ranges is not None and (
            len(self.beam_ranges) < 3 or len(self.beam_ranges) != len(self.beam_azimuths_deg or ())
        ):
            raise ValueError("beam_ranges and beam_azimuths_deg need the same length, at least 3")
        return self


class DepthMap(_Stream):
    """Pressure topic: ``depth_m = scale * (value - offset)``."""

    value: str = Field(description="pressure column")
    scale: float = Field(description="metres of depth per unit of the column")
    offset: float = Field(0.0, description="column value at the surface")
    unit_note: str = Field("", description="how the unit was established")
    spec: dict[str, float] = Field(default_factory=dict, description="DepthSpec fields for mission.toml")


class HeadingMap(_Stream):
    """Heading topic: one column, clockwise from north (a compass, or mavros ``compass_hdg``)."""

    yaw: str = Field(description="heading column")
    unit: Literal["deg", "rad"] = Field("deg", description="unit of the column")
    offset_deg: float = Field(0.0, description="added to the heading (e.g. a declination), deg")
    spec: dict[str, float] = Field(default_factory=dict, description="HeadingSpec fields for mission.toml")


class AltimeterMap(_Stream):
    """Altitude from DVL beam ranges: mean of the valid slant ranges times cos(beam_angle)."""

    ranges: tuple[str, ...] = Field(description="slant range columns, m (0 or negative = no return)")
    beam_angle_deg: float = Field(0.0, ge=0, lt=90, description="beam angle from the vertical, deg")
    spec: dict[str, float] = Field(default_factory=dict, description="AltimeterSpec fields for mission.toml")


class RosCsvMap(_Model):
    """A ROS-CSV map: which topic file feeds which stream (``mission.toml`` sections are made from it)."""

    kind: Literal["roscsv"] = Field("roscsv", description="map kind (a shipped map folder holds several kinds)")
    name: str = Field(description="vehicle / data-set name")
    description: str = Field("", description="free text written to mission.toml")
    imu: ImuMap | None = Field(None, description="IMU topic")
    dvl: DvlMap | None = Field(None, description="DVL topic")
    depth: DepthMap | None = Field(None, description="pressure/depth topic")
    altimeter: AltimeterMap | None = Field(None, description="altitude from DVL ranges")
    heading: HeadingMap | None = Field(None, description="compass heading")
    ignore: tuple[str, ...] = Field((), description="files present but deliberately not imported (reported)")


def shipped_maps() -> list[str]:
    """Names of the maps shipped in ``auvnav/data/maps`` (``eva_auv``, ...)."""
    root = resources.files("auvnav") / "data" / "maps"
    try:
        files = sorted((p for p in root.iterdir() if p.name.endswith(".toml")), key=lambda p: p.name)
    except (FileNotFoundError, NotADirectoryError):
        return []
    out = []
    for p in files:
        try:
            kind = tomllib.loads(p.read_text(encoding="utf-8")).get("kind", "roscsv")
        except tomllib.TOMLDecodeError:  # pragma: no cover - shipped maps are tested
            continue
        if kind == "roscsv":
            out.append(p.name[: -len(".toml")])
    return out


def load_map(path_or_name: str | Path) -> RosCsvMap:
    """Load a map: a TOML file path, or the name of a shipped map (``"eva_auv"``).

    Raises
    ------
    ConfigError
        Unknown name, unreadable file, TOML syntax error or a key that is misspelt or missing.
    """
    p = Path(path_or_name)
    if p.is_file():
        label, text = str(p), p.read_bytes().decode("utf-8", errors="replace")
    else:
        name = str(path_or_name)
        res = resources.files("auvnav") / "data" / "maps" / f"{name}.toml"
        if "/" in name or "\\" in name or not res.is_file():
            known = ", ".join(shipped_maps()) or "none"
            raise ConfigError(f"{path_or_name}: no such map file or shipped map (shipped: {known})")
        label, text = f"{name}.toml (shipped)", res.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ConfigError(f"{label}: TOML syntax error: {exc}") from None
    if data.get("kind", "roscsv") != "roscsv":
        raise ConfigError(f"{label}: kind = {data.get('kind')!r}: not a ROS CSV map (use it with auvnav import rosbag)")
    try:
        return RosCsvMap.model_validate(data)
    except ValidationError as exc:
        errs = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")  # a misspelt key first
        err = errs[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        raise ConfigError(f"{label}: {loc}: {msg}") from None


@dataclass(frozen=True, eq=False)
class CsvTopic:
    """One ``rostopic echo -p`` table: header names, the raw text cells and the physical line of each record."""

    path: Path
    header: tuple[str, ...]
    rows: list[list[str]]
    lines: list[int]
    layout: str = "echo"

    def __len__(self) -> int:
        return len(self.rows)

    def has(self, name: str) -> bool:
        """Whether ``name`` (in either layout's spelling) is a column."""
        return self._find(name) is not None

    def _find(self, name: str) -> int | None:
        # one map serves both layouts: rostopic echo -p writes field.velocity.x, bagpy velocity.x
        bare = name[len("field.") :] if name.startswith("field.") else name
        for cand in (name, bare, f"field.{bare}"):
            if cand in self.header:
                return self.header.index(cand)
        return None

    def index(self, name: str) -> int:
        """Column index of ``name`` (``field.`` prefix optional); DataError naming the file when absent."""
        j = self._find(name)
        if j is None:
            import difflib

            # the family a misnamed column belongs to (field.acc0, field.acc2, field.accY for field.acc1), not one
            # guess: the nearest name may be another axis the map reads
            close = difflib.get_close_matches(name, self.header, n=4, cutoff=0.75)
            like = ", ".join(repr(c) for c in close)
            hint = f"; columns with a like name: {like}" if close else f" (the header: {self._listed()})"
            raise DataError(f"{self.path}:1: no column {name!r} in the header{hint}")
        return j

    def _listed(self, most: int = 8) -> str:
        """The header's first ``most`` column names, for a message."""
        more = f", ... (+{len(self.header) - most})" if len(self.header) > most else ""
        return ", ".join(self.header[:most]) + more

    def _cells(self, name: str) -> tuple[list[str], str]:
        """Cells of ``name`` or ``name[i]`` (element ``i`` of a cell holding ``(a, b, ...)`` or ``[a, b, ...]``)."""
        if name.endswith("]") and "[" in name:
            base, _, idx = name[:-1].rpartition("[")
            j, k = self.index(base), int(idx)
            cells = []
            for i, row in enumerate(self.rows):
                parts = row[j].strip().strip("()[]").split(",")
                if k >= len(parts):
                    raise DataError(f"{self.path}:{self.lines[i]}: column {base!r}: no element {k} in {row[j][:30]!r}")
                cells.append(parts[k].strip())
            return cells, name
        j = self.index(name)
        return [row[j] for row in self.rows], name

    def numbers(self, spec: str) -> F64:
        """Column ``spec`` (``name``, ``-name``, ``name[i]``) as float64 (N,); DataError naming file and line of a
        bad cell."""
        sign = -1.0 if spec.startswith("-") else 1.0
        cells, name = self._cells(spec.lstrip("-"))
        try:
            return sign * np.array(cells, dtype=np.float64)
        except ValueError:
            pass  # find and name the bad cell
        out = np.empty(len(cells))
        for i, cell in enumerate(cells):
            try:
                out[i] = float(cell)
            except ValueError:
                raise DataError(
                    f"{self.path}:{self.lines[i]}: column {name!r}: {cell[:30]!r} is not a number"
                ) from None
        return sign * out

    def flags(self, name: str) -> NDArray[np.bool_]:
        """A validity-flag column: True/true/1 (and any non-zero number) are set, False/false/0 are not."""
        cells, _ = self._cells(name)
        out = np.empty(len(cells), dtype=bool)
        for i, c in enumerate(cells):
            v = c.strip().lower()
            if v in ("true", "1", "yes"):
                out[i] = True
            elif v in ("false", "0", "no", ""):
                out[i] = False
            else:
                try:
                    out[i] = float(v) != 0.0
                except ValueError:
                    raise DataError(
                        f"{self.path}:{self.lines[i]}: column {name!r}: {c[:30]!r} is not a flag (True/False/1/0)"
                    ) from None
        return out

    def stamps_ns(self, name: str) -> NDArray[np.int64]:
        """Integer nanosecond stamps of column ``name``; DataError on a non-integer cell.

        In the bagpy layout, a header stamp is the pair ``header.stamp.secs`` + ``header.stamp.nsecs`` and
        ``Time`` is float seconds (read digit by digit, so no precision is lost).
        """
        bare = name[len("field.") :] if name.startswith("field.") else name
        if self._find(name) is None and self.has(f"{bare}.secs") and self.has(f"{bare}.nsecs"):
            return self._int_col(f"{bare}.secs") * 1_000_000_000 + self._int_col(f"{bare}.nsecs")
        if self.layout == "bagpy" and bare == "Time":
            return self._seconds_col("Time")
        return self._int_col(name)

    def _seconds_col(self, name: str) -> NDArray[np.int64]:
        j = self.index(name)
        out = np.empty(len(self.rows), dtype=np.int64)
        for i, row in enumerate(self.rows):
            cell = row[j].strip()
            whole, _, frac = cell.partition(".")
            if not whole.isdigit() or (frac and not frac.isdigit()):
                raise DataError(
                    f"{self.path}:{self.lines[i]}: column {name!r}: {cell[:30]!r} is not seconds (digits[.digits])"
                )
            out[i] = int(whole) * 1_000_000_000 + round(int((frac + "0" * 10)[:10]) / 10)
        return out

    def _int_col(self, name: str) -> NDArray[np.int64]:
        j = self.index(name)
        try:
            return np.array([row[j] for row in self.rows], dtype=object).astype(np.int64)
        except (ValueError, OverflowError):
            pass  # find and name the bad cell
        out = np.empty(len(self.rows), dtype=np.int64)
        for i, row in enumerate(self.rows):
            cell = row[j].strip()
            try:
                out[i] = int(cell)
            except ValueError:
                raise DataError(
                    f"{self.path}:{self.lines[i]}: column {name!r}: {cell[:30]!r} is not integer nanoseconds"
                    if name.endswith("stamp") or name == "time"
                    else f"{self.path}:{self.lines[i]}: column {name!r}: {cell[:30]!r} is not an integer"
                ) from None
        return out


def read_topic_csv(path: str | Path) -> CsvTopic:
    """Read one ``rostopic echo -p`` or bagpy CSV file (quoted fields may hold commas and newlines).

    The bagpy layout (``bagreader.message_by_topic``) starts with ``Time`` (float seconds) and names fields
    without the ``field.`` prefix (``header.stamp.secs``, ``velocity.x``); :class:`CsvTopic` resolves a map's
    column names in either spelling.

    Raises
    ------
    DataError
        ``"<file>:<line>: ..."``: missing or binary file, no ``time`` header, a record with the wrong number of
        fields (a truncated last line included), an unterminated quote.
    """
    path = Path(path)
    raw = read_input_bytes(path, text="a 'rostopic echo -p' CSV file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"{path}: empty file, expected a header row starting with 'time'") from None
    except csv.Error as exc:
        raise DataError(f"{path}:1: {exc}") from None
    first = header[0].lstrip("%").strip() if header else ""
    if first not in ("time", "Time"):
        raise DataError(
            f"{path}:1: header starts with {header[:1]!r}, expected 'time' (rostopic echo -p) or 'Time' (bagpy)"
        )
    layout = "echo" if first == "time" else "bagpy"
    header = [first, *header[1:]]
    rows: list[list[str]] = []
    lines: list[int] = []
    n = len(header)
    start = reader.line_num + 1
    try:
        for row in reader:
            if row:
                if len(row) != n:
                    raise DataError(f"{path}:{start}: {len(row)} fields, expected {n} (as in the header)")
                rows.append(row)
                lines.append(start)
            start = reader.line_num + 1
    except csv.Error as exc:
        raise DataError(f"{path}:{start}: {exc}") from None
    if not rows:
        raise DataError(f"{path}: header only, no records")
    return CsvTopic(path, tuple(header), rows, lines, layout)


def _rebuild(topic: CsvTopic, exc: DataError) -> DataError:
    i = exc.index
    line = topic.lines[i] if i is not None and 0 <= i < len(topic.lines) else None
    loc = f"{topic.path}:{line}" if line is not None else f"{topic.path}"
    return DataError(f"{loc}: {exc}", index=i, field=exc.field)


@dataclass(frozen=True, eq=False)
class BottomTrackCheck:
    """A navigator's check of a DVL velocity against the bottom that its own beams range to.

    The beam unit vectors in the DVL frame ``d`` are ``u_i = (sin a cos z_i, sin a sin z_i, cos a)`` (beam angle
    ``a`` from the z axis, azimuth ``z_i``; ``d``'s z axis points from the transducer face towards the bottom).
    The footprints ``p_i = r_i u_i`` of the slant ranges ``r_i`` give the bottom plane (least squares through the
    footprints, exact for three beams): unit normal ``n`` (towards the bottom) and altitude ``h = n . p`` along it.
    A velocity of the instrument over that bottom has ``v . n = -dh/dt`` and its along-bottom part
    ``v - (v . n) n`` is the motion over the ground. A DVL that holds still over a static bottom therefore reads
    a near-zero velocity and a constant ``h + depth``; a DVL that moves over it sees its altitude follow the
    terrain. (The beam vectors are the standard Janus geometry behind the beam-to-instrument transform, e.g.
    Brokloff, "Matrix algorithm for Doppler sonar navigation", OCEANS 1994; the plane is the total-least-squares
    fit through the footprints.)

    Attributes
    ----------
    t : ndarray, shape (N,)
        DVL sample times, s.
    normal_d : ndarray, shape (N, 3)
        Bottom normal in ``d`` per sample (NaN where fewer than 3 beams have an echo or the velocity is invalid).
    altitude_m : ndarray, shape (N,)
        Distance to the bottom plane along its normal, m (NaN as ``normal_d``).
    n_used : int
        Samples with a plane and a valid velocity.
    mean_normal_d : ndarray, shape (3,)
        Mean unit bottom normal in ``d``.
    tilt_deg : float
        Angle between the mean normal and ``d``'s z axis, deg.
    speed_along_m_s : float
        Mean magnitude of the along-bottom velocity, m/s.
    normal_velocity_m_s : float
        Mean ``v . n`` (positive towards the bottom), m/s.
    altitude_rate_m_s : float
        Least-squares slope of the altitude over time, m/s.
    altitude_change_m : float
        Mean altitude over the last ``window_s`` minus that over the first, m.
    displacement_along_m : float
        Straight-line length of the integrated along-bottom velocity in ``d``, m (a displacement over the
        ground while the heading is steady).
    depth_change_m : float or None
        Same-window change of the vehicle depth, m (None without a depth stream).
    seabed_change_m : float or None
        ``depth_change_m + altitude_change_m``: change of the bottom depth below the DVL for a near-level bottom
        (positive: deeper), m. Zero within the altitude noise for a vehicle that hovers in place.
    """

    t: F64
    normal_d: F64
    altitude_m: F64
    n_used: int
    mean_normal_d: F64
    tilt_deg: float
    speed_along_m_s: float
    normal_velocity_m_s: float
    altitude_rate_m_s: float
    altitude_change_m: float
    displacement_along_m: float
    depth_change_m: float | None
    seabed_change_m: float | None

    def summary(self) -> str:
        """One sentence with the numbers (used as an import-report note)."""
        text = (
            f"dvl bottom-track check ({self.n_used} samples with >= 3 beam echoes): bottom plane tilted "
            f"{self.tilt_deg:.1f} deg in the DVL frame; velocity along the bottom {self.speed_along_m_s:.3f} m/s, "
            f"across it {self.normal_velocity_m_s:+.4f} m/s; altitude {self.altitude_change_m:+.3f} m over the record"
        )
        if self.depth_change_m is not None and self.seabed_change_m is not None:
            text += (
                f" while the depth changed {self.depth_change_m:+.3f} m (seabed below {self.seabed_change_m:+.3f} m)"
            )
        return text + f"; along-bottom displacement {self.displacement_along_m:.2f} m"

    def to_dict(self) -> dict[str, Any]:
        """Scalar results as plain values (for JSON)."""
        return {
            "n_used": self.n_used,
            "mean_normal_d": [round(float(v), 6) for v in self.mean_normal_d],
            "tilt_deg": round(self.tilt_deg, 4),
            "speed_along_m_s": round(self.speed_along_m_s, 6),
            "normal_velocity_m_s": round(self.normal_velocity_m_s, 6),
            "altitude_rate_m_s": round(self.altitude_rate_m_s, 6),
            "altitude_change_m": round(self.altitude_change_m, 6),
            "displacement_along_m": round(self.displacement_along_m, 4),
            "depth_change_m": None if self.depth_change_m is None else round(self.depth_change_m, 6),
            "seabed_change_m": None if self.seabed_change_m is None else round(self.seabed_change_m, 6),
        }


def _window_means(t: F64, x: F64, window_s: float) -> tuple[float, float]:
    ok = np.isfinite(x)
    first = ok & (t <= t[0] + window_s)
    last = ok & (t >= t[-1] - window_s)
    if not first.any() or not last.any():
        return math.nan, math.nan
    return float(x[first].mean()), float(x[last].mean())


def bottom_track_check(
    t: F64,
    vel_d: F64,
    ranges: F64,
    *,
    beam_angle_deg: float,
    beam_azimuths_deg: tuple[float, ...] | list[float],
    depth_t: F64 | None = None,
    depth_m: F64 | None = None,
    window_s: float = 8.0,
) -> BottomTrackCheck:
    """Check a DVL velocity against the bottom plane seen by its beams (see :class:`BottomTrackCheck`).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s (increasing).
    vel_d : ndarray, shape (N, 3)
        Velocity in the DVL frame, m/s (NaN where invalid).
    ranges : ndarray, shape (N, B)
        Slant range per beam, m; values <= 0 or NaN mean no echo. ``B >= 3``.
    beam_angle_deg : float
        Beam angle from the DVL z axis, deg (keyword-only).
    beam_azimuths_deg : sequence of B floats
        Azimuth of each beam about z, from x towards y, deg.
    depth_t, depth_m : ndarray, shape (M,), optional
        Vehicle depth samples (s, m, positive down) on the same clock, for ``seabed_change_m``.
    window_s : float
        Length of the first and last windows whose means give the changes, s.

    Returns
    -------
    BottomTrackCheck

    Raises
    ------
    DataError
        Shapes that do not match, fewer than three beams, or no sample with a plane and a velocity.
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(vel_d, dtype=np.float64)
    r = np.asarray(ranges, dtype=np.float64)
    az = np.radians(np.asarray(beam_azimuths_deg, dtype=np.float64))
    n_beams = az.size
    if v.shape != (t.size, 3) or r.shape != (t.size, n_beams) or n_beams < 3:
        raise DataError(
            f"bottom_track_check: vel_d {v.shape}, ranges {r.shape} for {t.size} times and {n_beams} beam azimuths "
            "(expected (N, 3) and (N, B) with B >= 3)"
        )
    a = math.radians(beam_angle_deg)
    u = np.column_stack([np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), np.full(n_beams, np.cos(a))])
    echo = np.isfinite(r) & (r > 0)
    normals = np.full((t.size, 3), np.nan)
    alt = np.full(t.size, np.nan)
    ok_v = np.isfinite(v).all(axis=1)
    for i in np.flatnonzero((echo.sum(axis=1) >= 3) & ok_v):
        pts = r[i, echo[i], None] * u[echo[i]]
        c = pts.mean(axis=0)
        n = np.linalg.svd(pts - c)[2][-1]
        n = -n if n[2] < 0 else n
        normals[i], alt[i] = n, float(n @ c)
    used = np.isfinite(alt)
    if not used.any():
        raise DataError("bottom_track_check: no sample has 3 beam echoes and a valid velocity")
    vn = np.einsum("ij,ij->i", np.where(used[:, None], v, 0.0), np.nan_to_num(normals))
    v_along = np.where(used[:, None], v - vn[:, None] * np.nan_to_num(normals), 0.0)
    mean_n = np.nanmean(normals, axis=0)
    mean_n /= np.linalg.norm(mean_n)
    tu = t[used]
    rate = float(np.polyfit(tu - tu[0], alt[used], 1)[0]) if used.sum() > 1 else 0.0
    a0, a1 = _window_means(t, alt, window_s)
    disp = np.trapezoid(v_along, t, axis=0) if t.size > 1 else np.zeros(3)
    depth_change = seabed = None
    if depth_t is not None and depth_m is not None:
        dt_ = np.asarray(depth_t, dtype=np.float64)
        d_at = np.interp(t, dt_, np.asarray(depth_m, dtype=np.float64), left=np.nan, right=np.nan)
        d0, d1 = _window_means(t, np.where(used, d_at, np.nan), window_s)
        if math.isfinite(d0) and math.isfinite(d1):
            depth_change = d1 - d0
            seabed = depth_change + (a1 - a0)
    return BottomTrackCheck(
        t=t,
        normal_d=normals,
        altitude_m=alt,
        n_used=int(used.sum()),
        mean_normal_d=mean_n,
        tilt_deg=math.degrees(math.acos(min(1.0, float(mean_n[2])))),
        speed_along_m_s=float(np.linalg.norm(v_along[used], axis=1).mean()),
        normal_velocity_m_s=float(vn[used].mean()),
        altitude_rate_m_s=rate,
        altitude_change_m=a1 - a0,
        displacement_along_m=float(np.linalg.norm(disp)),
        depth_change_m=depth_change,
        seabed_change_m=seabed,
    )


@dataclass(frozen=True)
class TiltYaw:
    """Yaw of the DVL frame in the IMU body frame from the tilt both see (:func:`dvl_yaw_from_tilt`).

    ``yaw_deg`` is the yaw of ``R_bd`` (``[dvl.mount] rotation_rpy_deg = [0, 0, yaw_deg]`` when both z axes point
    down); ``scale`` the ratio of the tilt changes seen by the DVL and by the accelerometer (1 when both are
    right); ``r2`` the share of the DVL's tilt changes explained by the rotated accelerometer tilt, and
    ``r2_mirrored`` the same for the best mirror image (a frame with one axis flipped): a rotation is supported
    when ``r2`` is clearly the larger. ``reason`` is empty when a fit was made; the object is falsy otherwise.
    """

    yaw_deg: float
    scale: float
    r2: float
    r2_mirrored: float
    n_windows: int
    reason: str = ""

    def __bool__(self) -> bool:
        return not self.reason


def dvl_yaw_from_tilt(check: BottomTrackCheck, imu: ImuSamples, *, window_s: float = 2.0) -> TiltYaw:
    """Yaw of the DVL relative to the IMU from how the tilt changes: the beams' bottom normal against gravity.

    Over a planar bottom the normal seen by the beams (``check.normal_d``) and the gravity direction seen by the
    accelerometer (``-f_b/|f_b|``, FRD) change together when the vehicle rolls and pitches: the changes in
    ``d`` are those in ``b`` turned by ``R_db``. The horizontal parts of the window-mean changes are fitted as
    ``z_d = c z_b`` in complex form (least squares); ``yaw_deg = -arg(c)``. The bottom's own slope only adds a
    constant, which the de-meaning removes. Needs tilt that varies by more than the range quantisation.

    Parameters
    ----------
    check : BottomTrackCheck
        From :func:`bottom_track_check` on the DVL (times on the IMU's clock).
    imu : ImuSamples
        Specific force ``accel_b`` (N, 3) in the FRD body frame, m/s^2.
    window_s : float
        Averaging window, s (keyword-only).

    Returns
    -------
    TiltYaw
        Falsy with a reason when there are fewer than 8 windows or the tilt does not vary.
    """
    f = imu.accel_b
    g_b = -f / np.linalg.norm(f, axis=1, keepdims=True)
    # the gravity direction averaged over one DVL interval around each DVL time (the same instants on both sides)
    half = 0.5 * float(np.median(np.diff(check.t))) if check.t.size > 1 else window_s
    csum = np.vstack([np.zeros(3), np.cumsum(g_b, axis=0)])
    lo_i = np.searchsorted(imu.t, check.t - half)
    hi_i = np.searchsorted(imu.t, check.t + half)
    count = (hi_i - lo_i)[:, None]
    g_at = np.where(count > 0, (csum[hi_i] - csum[lo_i]) / np.maximum(count, 1), np.nan)
    have = np.isfinite(check.altitude_m) & np.isfinite(g_at).all(axis=1)
    edges = np.arange(check.t[0], check.t[-1] + window_s, window_s)
    zb, zd = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sd = (check.t >= lo) & (check.t < hi) & have
        if sd.sum() >= 2:
            nd, gb = check.normal_d[sd].mean(axis=0), g_at[sd].mean(axis=0)
            zd.append(complex(nd[0], nd[1]))
            zb.append(complex(gb[0], gb[1]))
    if len(zb) < 8:
        return TiltYaw(math.nan, math.nan, math.nan, math.nan, len(zb), f"{len(zb)} windows with data (need 8)")
    b = np.array(zb) - np.mean(zb)
    d = np.array(zd) - np.mean(zd)
    if np.vdot(b, b).real < 1e-10:
        return TiltYaw(math.nan, math.nan, math.nan, math.nan, len(zb), "the accelerometer tilt does not vary")
    c = np.vdot(b, d) / np.vdot(b, b)
    cm = np.sum(b * d) / np.vdot(b, b)  # mirror image: z_d = c conj(z_b)
    total = float(np.vdot(d, d).real)
    return TiltYaw(
        yaw_deg=-math.degrees(float(np.angle(c))),
        scale=float(abs(c)),
        r2=1.0 - float(np.sum(np.abs(d - c * b) ** 2)) / total,
        r2_mirrored=1.0 - float(np.sum(np.abs(d - cm * np.conj(b)) ** 2)) / total,
        n_windows=len(zb),
    )


@mission_errors
def read_roscsv(
    folder: str | Path,
    ros_map: RosCsvMap | str | Path,
    *,
    name: str | None = None,
    allow_outside: bool = False,
) -> tuple[MissionBundle, ImportReport]:
    """Read a folder of ``rostopic echo -p`` CSV files into a :class:`~auvnav.types.MissionBundle`.

    Parameters
    ----------
    folder : str or Path
        Folder holding the topic files named in the map.
    ros_map : RosCsvMap, path or shipped map name
        Which file feeds which stream and how (see :class:`RosCsvMap`, ``auvnav/data/maps/eva_auv.toml``).
    name : str, optional
        Mission name (default: the folder's name; the map's was the same for every log read with it).
    allow_outside : bool
        Allow map file names that resolve outside ``folder`` (``..``, absolute, links leading out).

    Returns
    -------
    bundle : MissionBundle
        ``imu`` (FRD, specific force), ``dvl`` (DVL frame), ``depth`` and ``altimeter`` as the map gives them,
        times in s since ``meta.mission.start_unix_s``.
    report : ImportReport
        Counts kept and dropped (with reasons) and the conventions applied.

    Raises
    ------
    DataError
        One line naming the file and line of the first problem.
    ConfigError
        A bad map.
    """
    folder = Path(folder)
    m = ros_map if isinstance(ros_map, RosCsvMap) else load_map(ros_map)
    if not folder.is_dir():
        raise DataError(f"{folder}: not a folder (expected the CSV files of the map {m.name!r})")
    topics: dict[str, CsvTopic] = {}
    stamps: dict[str, NDArray[np.int64]] = {}
    files: dict[str, str] = {}
    for key in ("imu", "dvl", "depth", "altimeter", "heading"):
        sm = getattr(m, key)
        if sm is None:
            continue
        path = inside(folder, sm.file, label=f"map [{key}] file", allow_outside=allow_outside)
        if not path.is_file():
            raise DataError(f"{path}: file named by the map [{key}] is missing")
        same = [t for t in topics.values() if t.path == path]
        topics[key] = same[0] if same else read_topic_csv(path)
        # the mount's time offset puts the sensor's stamps on the vehicle clock (a bundle in memory is on it)
        stamps[key] = topics[key].stamps_ns(sm.time_column) + round(sm.mount.time_offset_s * 1e9)
        files[key] = str(path)
    if not topics:
        raise ConfigError(f"map {m.name!r}: no stream sections ([imu], [dvl], [depth], [altimeter], [heading])")
    t0_ns = min(int(s[0]) for s in stamps.values())
    t0_s = t0_ns // 1_000_000_000
    base = t0_s * 1_000_000_000

    def rel(key: str) -> F64:
        return (stamps[key] - base).astype(np.float64) / 1e9

    rb = ReportBuilder("roscsv")
    kept, dropped, notes = rb.kept, rb.dropped, rb.notes
    streams: dict[str, Any] = {}
    specs: dict[str, Any] = {}
    extras, extra_columns, settings = rb.extras, rb.extra_columns, rb.settings
    settings.update({"map": m.name, "start_unix_s": t0_s})

    if m.imu is not None:
        tp, mi = topics["imu"], m.imu
        gyro = np.column_stack([tp.numbers(c) for c in mi.gyro]) * mi.gyro_scale
        accel = np.column_stack([tp.numbers(c) for c in mi.accel]) * mi.accel_scale
        t = rel("imu")
        try:
            streams["imu"] = ImuSamples(t, gyro, accel)
        except DataError as exc:
            raise _rebuild(tp, exc) from None
        specs["imu"] = ImuSpec(rate_hz=_rate(t), mount=mi.mount, **mi.spec)
        kept["imu"] = len(t)
        notes.append(f"imu: gyro = ({', '.join(mi.gyro)}), accel = ({', '.join(mi.accel)}) into FRD")
    if m.dvl is not None:
        tp, md = topics["dvl"], m.dvl
        vel = np.column_stack([tp.numbers(c) for c in md.vel])
        valid = np.isfinite(vel)
        reasons: dict[str, int] = {}
        if md.invalid_value is not None:
            marker = np.isclose(vel, md.invalid_value, rtol=0.0, atol=1e-6)
            reasons[f"velocity == {md.invalid_value:g} (invalid marker)"] = int(marker.any(axis=1).sum())
            valid &= ~marker
        if md.fom is not None:
            fom = np.column_stack([tp.numbers(c) for c in md.fom])
            bad_fom = ~(fom < md.fom_max)
            reasons[f"figure of merit >= {md.fom_max:g}"] = int((bad_fom & valid).any(axis=1).sum())
            valid &= ~bad_fom
        if md.valid is not None:
            flag = tp.flags(md.valid)
            reasons[f"validity flag {md.valid} false"] = int((~flag & valid.any(axis=1)).sum())
            valid &= flag[:, None]
        t = rel("dvl")
        try:
            dvl = DvlSamples(t, np.where(valid, vel, np.nan), valid)
        except DataError as exc:
            raise _rebuild(tp, exc) from None
        if md.track == "bottom":
            streams["dvl"] = dvl
            specs["dvl"] = DvlSpec(rate_hz=_rate(t), mount=md.mount, **md.spec)
            kept["dvl"] = len(t)
            kept["dvl valid (all axes)"] = int(valid.all(axis=1).sum())
        else:
            extras["dvl_water_track"] = np.column_stack([t, dvl.vel_d, valid.all(axis=1)])
            extra_columns["dvl_water_track"] = ("t_s", "vx_m_s", "vy_m_s", "vz_m_s", "valid")
            kept["dvl water track (extras only)"] = len(t)
            notes.append(
                "dvl: the map marks this velocity as water track (relative to a water layer, not the sea floor): "
                "kept as extras['dvl_water_track'], not imported as the dvl stream"
            )
        dropped["dvl (axes marked invalid)"] = reasons
    if m.depth is not None:
        tp, mp = topics["depth"], m.depth
        depth = mp.scale * (tp.numbers(mp.value) - mp.offset)
        t = rel("depth")
        try:
            streams["depth"] = DepthSamples(t, depth)
        except DataError as exc:
            raise _rebuild(tp, exc) from None
        specs["depth"] = DepthSpec(rate_hz=_rate(t), mount=mp.mount, **mp.spec)
        kept["depth"] = len(t)
        notes.append(
            f"depth = {mp.scale:g} * ({mp.value} - {mp.offset:g}) m" + (f": {mp.unit_note}" if mp.unit_note else "")
        )
    if m.altimeter is not None:
        tp, ma = topics["altimeter"], m.altimeter
        r = np.column_stack([tp.numbers(c) for c in ma.ranges])
        ok = np.isfinite(r) & (r > 0)
        n_ok = ok.sum(axis=1)
        mean = np.where(ok, r, 0.0).sum(axis=1) / np.maximum(n_ok, 1)
        alt = np.where(n_ok > 0, mean * math.cos(math.radians(ma.beam_angle_deg)), np.nan)
        t = rel("altimeter")
        try:
            streams["altimeter"] = AltimeterSamples(t, alt, n_ok > 0)
        except DataError as exc:
            raise _rebuild(tp, exc) from None
        specs["altimeter"] = AltimeterSpec(rate_hz=_rate(t), mount=ma.mount, **ma.spec)
        kept["altimeter"] = int((n_ok > 0).sum())
        dropped["altimeter"] = {"no valid beam range": int((n_ok == 0).sum())}
        notes.append(f"altitude = mean valid slant range * cos({ma.beam_angle_deg:g} deg)")
    if m.heading is not None:
        tp, mh = topics["heading"], m.heading
        y = tp.numbers(mh.yaw)
        yaw = (np.radians(y + mh.offset_deg) if mh.unit == "deg" else y + math.radians(mh.offset_deg)) + math.pi
        yaw = yaw % (2 * math.pi) - math.pi
        t = rel("heading")
        try:
            streams["heading"] = HeadingSamples(t, yaw)
        except DataError as exc:
            raise _rebuild(tp, exc) from None
        specs["heading"] = HeadingSpec(rate_hz=_rate(t), mount=mh.mount, **mh.spec)
        kept["heading"] = len(t)
        notes.append(f"heading = {mh.yaw} ({mh.unit}, clockwise from north) + {mh.offset_deg:g} deg")
    if m.dvl is not None and m.dvl.track == "bottom" and m.dvl.beam_ranges is not None:
        notes.extend(_dvl_checks(m.dvl, topics["dvl"], streams, settings))
    used = {Path(f).name for f in files.values()}
    for f in sorted(p.name for p in folder.iterdir() if p.is_file()):
        if f in m.ignore:
            notes.append(f"{f}: present, not imported (the map lists it under 'ignore')")
        elif f not in used and f.lower().endswith((".csv", ".txt")):
            notes.append(f"{f}: present, not named by the map: not imported")

    meta = MissionMeta(
        mission=MissionInfo(
            name=name or Path(os.path.abspath(folder)).name or m.name,  # two logs, one map: two missions
            description=m.description,
            start_unix_s=float(t0_s),
            source=f"roscsv:{folder}",
        ),
        **specs,
    )
    bundle = MissionBundle(meta=meta, **streams)
    rb.files.update(files)
    return bundle, rb.build()


def _dvl_checks(md: DvlMap, tp: CsvTopic, streams: dict[str, Any], settings: dict[str, Any]) -> list[str]:
    """Bottom-track check and the tilt-based DVL yaw, as report notes and settings (never changes a stream)."""
    assert md.beam_ranges is not None and md.beam_angle_deg is not None and md.beam_azimuths_deg is not None
    ranges = np.column_stack([tp.numbers(c) for c in md.beam_ranges])
    dvl, dep = streams["dvl"], streams.get("depth")
    try:
        chk = bottom_track_check(
            dvl.t,
            dvl.vel_d,
            ranges,
            beam_angle_deg=md.beam_angle_deg,
            beam_azimuths_deg=md.beam_azimuths_deg,
            depth_t=None if dep is None else dep.t,
            depth_m=None if dep is None else dep.depth,
        )
    except DataError as exc:
        return [f"dvl bottom-track check not made: {exc}"]
    settings["dvl_bottom_check"] = chk.to_dict()
    notes = [chk.summary()]
    if "imu" in streams:
        ty = dvl_yaw_from_tilt(chk, streams["imu"])
        fit = {k: getattr(ty, k) for k in ("yaw_deg", "scale", "r2", "r2_mirrored", "n_windows")}
        settings["dvl_tilt_yaw"] = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in fit.items()
        }
        if ty:
            notes.append(
                f"dvl tilt against accelerometer tilt: DVL yaw {ty.yaw_deg:+.1f} deg in the IMU frame (scale "
                f"{ty.scale:.2f}, R^2 {ty.r2:.2f}, mirrored {ty.r2_mirrored:.2f}, {ty.n_windows} windows); the "
                f"map's [dvl.mount] yaw is {md.mount.rotation_rpy_deg[2]:g} deg"
            )
        else:
            notes.append(f"dvl tilt against accelerometer tilt: no fit ({ty.reason})")
    return notes


def _rate(t: F64) -> float:
    # six significant digits (never rounded to zero: a rate must stay positive)
    return float(f"{1.0 / np.median(np.diff(t)):.6g}") if t.size > 1 else 1.0
