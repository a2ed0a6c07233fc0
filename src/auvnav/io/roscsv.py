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

Times: ``time_column`` (default ``field.header.stamp``) in integer nanoseconds, made relative to
``start_unix_s`` (the whole second at or before the first sample of any stream), subtracted in integer arithmetic
so that no precision is lost; the original stamps are ``t + start_unix_s``.
"""

from __future__ import annotations

import csv
import io
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import ConfigError, DataError
from ..types import (
    AltimeterSamples,
    AltimeterSpec,
    DepthSamples,
    DepthSpec,
    DvlSamples,
    DvlSpec,
    ImuSamples,
    ImuSpec,
    MissionBundle,
    MissionInfo,
    MissionMeta,
    Mount,
)
from ._files import read_input_bytes
from .stpere import ImportReport, mission_errors

__all__ = [
    "AltimeterMap",
    "CsvTopic",
    "DepthMap",
    "DvlMap",
    "ImuMap",
    "RosCsvMap",
    "load_map",
    "read_roscsv",
    "read_topic_csv",
    "shipped_maps",
]

F64 = NDArray[np.float64]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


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
    """DVL topic: three velocity columns and optional per-axis figure-of-merit columns."""

    vel: tuple[str, str, str] = Field(description="velocity columns (m/s) of x, y, z in the DVL frame")
    fom: tuple[str, str, str] | None = Field(None, description="figure-of-merit column per axis")
    fom_max: float = Field(1.0, gt=0, description="an axis is invalid where its figure of merit is >= this")
    invalid_value: float | None = Field(-32.768, description="marker of an invalid velocity (Nortek: -32.768)")
    spec: dict[str, float] = Field(default_factory=dict, description="DvlSpec fields for mission.toml")


class DepthMap(_Stream):
    """Pressure topic: ``depth_m = scale * (value - offset)``."""

    value: str = Field(description="pressure column")
    scale: float = Field(description="metres of depth per unit of the column")
    offset: float = Field(0.0, description="column value at the surface")
    unit_note: str = Field("", description="how the unit was established")
    spec: dict[str, float] = Field(default_factory=dict, description="DepthSpec fields for mission.toml")


class AltimeterMap(_Stream):
    """Altitude from DVL beam ranges: mean of the valid slant ranges times cos(beam_angle)."""

    ranges: tuple[str, ...] = Field(description="slant range columns, m (0 or negative = no return)")
    beam_angle_deg: float = Field(0.0, ge=0, lt=90, description="beam angle from the vertical, deg")
    spec: dict[str, float] = Field(default_factory=dict, description="AltimeterSpec fields for mission.toml")


class RosCsvMap(_Model):
    """A ROS-CSV map: which topic file feeds which stream (``mission.toml`` sections are made from it)."""

    name: str = Field(description="vehicle / data-set name")
    description: str = Field("", description="free text written to mission.toml")
    imu: ImuMap | None = Field(None, description="IMU topic")
    dvl: DvlMap | None = Field(None, description="DVL topic")
    depth: DepthMap | None = Field(None, description="pressure/depth topic")
    altimeter: AltimeterMap | None = Field(None, description="altitude from DVL ranges")
    ignore: tuple[str, ...] = Field((), description="files present but deliberately not imported (reported)")


def shipped_maps() -> list[str]:
    """Names of the maps shipped in ``auvnav/data/maps`` (``eva_auv``, ...)."""
    root = resources.files("auvnav") / "data" / "maps"
    try:
        return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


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
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: TOML syntax error: {exc}") from None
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

    def __len__(self) -> int:
        return len(self.rows)

    def index(self, name: str) -> int:
        """Column index of ``name``; DataError naming the file when absent."""
        try:
            return self.header.index(name)
        except ValueError:
            raise DataError(f"{self.path}:1: no column {name!r} in the header") from None

    def numbers(self, spec: str) -> F64:
        """Column ``spec`` (``name`` or ``-name``) as float64 (N,); DataError naming file and line of a bad cell."""
        sign = -1.0 if spec.startswith("-") else 1.0
        j = self.index(spec.lstrip("-"))
        try:
            return sign * np.array([row[j] for row in self.rows], dtype=np.float64)
        except ValueError:
            pass  # find and name the bad cell
        out = np.empty(len(self.rows))
        for i, row in enumerate(self.rows):
            cell = row[j]
            try:
                out[i] = float(cell)
            except ValueError:
                raise DataError(
                    f"{self.path}:{self.lines[i]}: column {spec.lstrip('-')!r}: {cell[:30]!r} is not a number"
                ) from None
        return sign * out

    def stamps_ns(self, name: str) -> NDArray[np.int64]:
        """Integer nanosecond stamps of column ``name``; DataError on a non-integer cell."""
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
                ) from None
        return out


def read_topic_csv(path: str | Path) -> CsvTopic:
    """Read one ``rostopic echo -p`` CSV file (quoted fields may hold commas and newlines).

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
    if not header or header[0].lstrip("%").strip() != "time":
        raise DataError(f"{path}:1: header starts with {header[:1]!r}, expected 'time' (rostopic echo -p output)")
    header = [header[0].lstrip("%").strip(), *header[1:]]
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
    return CsvTopic(path, tuple(header), rows, lines)


def _rebuild(topic: CsvTopic, exc: DataError) -> DataError:
    i = exc.index
    line = topic.lines[i] if i is not None and 0 <= i < len(topic.lines) else None
    loc = f"{topic.path}:{line}" if line is not None else f"{topic.path}"
    return DataError(f"{loc}: {exc}", index=i, field=exc.field)


@mission_errors
def read_roscsv(
    folder: str | Path,
    ros_map: RosCsvMap | str | Path,
    *,
    name: str | None = None,
) -> tuple[MissionBundle, ImportReport]:
    """Read a folder of ``rostopic echo -p`` CSV files into a :class:`~auvnav.types.MissionBundle`.

    Parameters
    ----------
    folder : str or Path
        Folder holding the topic files named in the map.
    ros_map : RosCsvMap, path or shipped map name
        Which file feeds which stream and how (see :class:`RosCsvMap`, ``auvnav/data/maps/eva_auv.toml``).
    name : str, optional
        Mission name (default: the map's name).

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
    for key in ("imu", "dvl", "depth", "altimeter"):
        sm = getattr(m, key)
        if sm is None:
            continue
        path = folder / sm.file
        if not path.is_file():
            raise DataError(f"{path}: file named by the map [{key}] is missing")
        same = [t for t in topics.values() if t.path == path]
        topics[key] = same[0] if same else read_topic_csv(path)
        stamps[key] = topics[key].stamps_ns(sm.time_column)
        files[key] = str(path)
    if not topics:
        raise ConfigError(f"map {m.name!r}: no stream sections ([imu], [dvl], [depth], [altimeter])")
    t0_ns = min(int(s[0]) for s in stamps.values())
    t0_s = t0_ns // 1_000_000_000
    base = t0_s * 1_000_000_000

    def rel(key: str) -> F64:
        return (stamps[key] - base).astype(np.float64) / 1e9

    kept: dict[str, int] = {}
    dropped: dict[str, dict[str, int]] = {}
    notes: list[str] = []
    streams: dict[str, Any] = {}
    specs: dict[str, Any] = {}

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
        t = rel("dvl")
        try:
            streams["dvl"] = DvlSamples(t, np.where(valid, vel, np.nan), valid)
        except DataError as exc:
            raise _rebuild(tp, exc) from None
        specs["dvl"] = DvlSpec(rate_hz=_rate(t), mount=md.mount, **md.spec)
        kept["dvl"] = len(t)
        kept["dvl valid (all axes)"] = int(valid.all(axis=1).sum())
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
    used = {Path(f).name for f in files.values()}
    for f in sorted(p.name for p in folder.iterdir() if p.is_file()):
        if f in m.ignore:
            notes.append(f"{f}: present, not imported (the map lists it under 'ignore')")
        elif f not in used and f.lower().endswith((".csv", ".txt")):
            notes.append(f"{f}: present, not named by the map: not imported")

    meta = MissionMeta(
        mission=MissionInfo(
            name=name or m.name,
            description=m.description,
            start_unix_s=float(t0_s),
            source=f"roscsv:{folder}",
        ),
        **specs,
    )
    bundle = MissionBundle(meta=meta, **streams)
    report = ImportReport(
        source="roscsv",
        files=files,
        kept=kept,
        dropped={k: v for k, v in dropped.items() if any(v.values())},
        notes=tuple(notes),
        settings={"map": m.name, "start_unix_s": t0_s},
    )
    return bundle, report


def _rate(t: F64) -> float:
    # six significant digits (never rounded to zero: a rate must stay positive)
    return float(f"{1.0 / np.median(np.diff(t)):.6g}") if t.size > 1 else 1.0
