"""Importer for ROS bags (ROS1 ``.bag``, ROS2 sqlite3 or MCAP folders) through the ``rosbags`` package.

No ROS installation is needed: ROS1 bags and recent ROS2 bags carry their message definitions; types a bag lacks
come from the ``rosbags`` type store or, for the marine types, from the ``.msg`` text shipped in
``auvnav/data/msgs`` (:func:`auvnav.io.rosmsgs.shipped_msgdefs`). Every type read has one decoder in the table
:data:`auvnav.io.rosmsgs.DECODERS`; what the rows become:

==================================================  ================  ===========================================
type                                                stream            conversion
==================================================  ================  ===========================================
``sensor_msgs/Imu``                                 ``imu``,          REP-103 body axes (x fwd, y left, z up, +g up
                                                    ``attitude``      at rest) -> FRD: ``(x, -y, -z)`` for rate and
                                                                      acceleration (``imu_axes = "frd"``: as is);
                                                                      orientation (ENU world, REP-145) -> roll,
                                                                      pitch, yaw of ``R_nb`` unless covariance[0]
                                                                      is -1
``sensor_msgs/FluidPressure``                       ``depth``         ``(p - offset) / (density * g0)``, Pa
``sensor_msgs/Range``                               ``altimeter``     range within [min_range, max_range]
``geometry_msgs/Twist[WithCovariance][Stamped]``    ``dvl``           linear velocity in the sensor frame; an axis
                                                                      is invalid where its variance is negative
``waterlinked A50 DVL`` (ROS 1 and ROS 2 drivers)   ``dvl``,          velocity, ``velocity_valid``, figure of
                                                    ``altimeter``     merit (as noise), altitude (> 0), beams
``marine_acoustic_msgs/Dvl``                        ``dvl``,          bottom track (mode 1; water track to extras),
                                                    ``altimeter``     covariance, altitude, beams
``uuv_sensor_ros_plugins_msgs/DVL``, COLA2 DVL      ``dvl``,          velocity, covariance (-1 = invalid),
                                                    ``altimeter``     altitude, beams
``std_msgs/Float64`` (map only)                     ``heading``       mavros ``compass_hdg``: degrees from north
``nav_msgs/Odometry``                               ``reference``     ENU world, FLU body -> NED and ``R_nb``
``sensor_msgs/Image``, ``CompressedImage``          ``camera``        raw images to PNG; compressed bytes as written
``sensor_msgs/CameraInfo``                          (camera spec)     K, D of the first message
``ping360_sonar[_msgs]/SonarEcho``                  ``sonar``         angle (rad), range / samples per bin
``micron_driver_ros/ScanLine``                      ``sonar``         :func:`auvnav.io.micron.read_micron_bag`
``tf2_msgs/TFMessage`` (``/tf``, ``/tf_static``)    (mountings)       base frame -> sensor frame: lever arm and
                                                                      ``R_bs`` of each stream's ``frame_id``
``NavSatFix``, ``PoseWithCovarianceStamped``,       extras            ``gps``, ``usbl``, ``magnetic_field``,
``MagneticField``, A50 ``DVLDR``                                      ``dvl_dead_reckoning`` side tables
==================================================  ================  ===========================================

Times are the message header stamps (the bag's receive time for types without a header), plus the map's
per-topic clock offset, made relative to ``start_unix_s`` = the whole second at or before the earliest stamp,
in integer nanoseconds. A map (TOML, :class:`RosbagMap`; shipped ones by name, ``--map bluerov2``) names the
topic of each role where a type appears on several topics. Every topic is reported (used, kept as extras,
dropped with the reason, or of an unknown type); a topic of a known sensor type that is not used is a warning
line, and ``strict=True`` makes it an error.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.spatial.transform import Rotation

from ..errors import ConfigError, DataError
from ..types import (
    AltimeterSamples,
    AltimeterSpec,
    AttitudeSamples,
    AttitudeSpec,
    CameraFrames,
    CameraSpec,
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
    SonarPings,
    SonarSpec,
    Trajectory,
)
from ..units import G0
from ._files import image_bytes_truncation
from .report import ImportReport, ReportBuilder, mission_errors
from .rosmsgs import CHANNELS, DECODERS, ROLES, STREAM_CHANNELS, shipped_msgdefs

__all__ = [
    "STREAM_TYPES",
    "BagInventory",
    "RosbagMap",
    "inspect_rosbag",
    "load_rosbag_map",
    "read_rosbag",
    "shipped_rosbag_maps",
]

F64 = NDArray[np.float64]

STREAM_TYPES: dict[str, tuple[str, ...]] = ROLES
"""Map role (``[topics] <role>``) -> the message types a topic of that role may have."""

_EXTRAS_ROLES = {"gps": "gps", "usbl": "usbl", "magnetic": "magnetic_field", "dvl_dr": "dvl_dead_reckoning"}
_HEADING_NAMES = ("hdg", "heading", "compass", "yaw")

_D = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD (180 deg about x), its own inverse
# R_ned_enu: NED vector from an ENU vector (n = e_y, e = e_x, d = -e_z); R_flu_frd = diag(1, -1, -1)
_R_NED_ENU = Rotation.from_matrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
_R_FLU_FRD = Rotation.from_matrix(_D)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # no NaN/inf offset or factor


class RosbagMap(_Model):
    """Which topic feeds which stream, and the conventions of the recording."""

    kind: Literal["rosbag"] = Field("rosbag", description="map kind (a shipped map folder holds several kinds)")
    name: str = Field("rosbag", description="vehicle / data-set name")
    description: str = Field("", description="free text written to mission.toml")
    topics: dict[str, str] = Field(
        default_factory=dict,
        description="role (imu, depth, dvl, altimeter, heading, reference, camera, camera_info, sonar, gps, usbl, "
        "magnetic, dvl_dr, tf) -> topic name",
    )
    ignore: tuple[str, ...] = Field((), description="topics deliberately not used (reported, no warning)")
    missing_ok: bool = Field(
        False, description="a topic named in [topics] may be absent (noted; the role falls back to the bag's only one)"
    )
    imu_axes: Literal["flu", "frd"] = Field("flu", description="body axes of the Imu messages (REP-103 is flu)")
    odometry_frames: Literal["enu", "ned"] = Field("enu", description="world/body frames of Odometry (REP-103: enu)")
    heading_unit: Literal["deg", "rad"] = Field("deg", description="unit of a Float64 heading (mavros: deg)")
    pressure_offset_pa: float = Field(101325.0, description="pressure at the surface, Pa (FluidPressure is absolute)")
    water_density_kg_m3: float = Field(1025.0, gt=900, lt=1100, description="water density for depth, kg/m^3")
    position_source: Literal["auto", "usbl", "gps"] = Field(
        "auto", description="what feeds the position stream: usbl, gps, or auto (usbl where the bag has both)"
    )
    position_sigma_m: float = Field(
        2.0, gt=0, description="one-sigma of a fix whose message has no usable covariance, m (noted)"
    )
    base_frame: str = Field("base_link", description="tf frame of the vehicle body (REP-103: FLU)")
    use_tf: bool = Field(True, description="take mountings from /tf and /tf_static where the map gives none")
    topic_time_offsets_s: dict[str, float] = Field(
        default_factory=dict, description="topic -> seconds added to its stamps (a per-topic clock offset)"
    )
    mounts: dict[str, Mount] = Field(default_factory=dict, description="stream -> mounting for mission.toml")


def shipped_rosbag_maps() -> list[str]:
    """Names of the rosbag maps shipped in ``auvnav/data/maps`` (``bluerov2``, ...)."""
    root = resources.files("auvnav") / "data" / "maps"
    out = []
    for p in sorted(root.iterdir(), key=lambda q: q.name):
        if p.name.endswith(".toml"):
            try:
                kind = tomllib.loads(p.read_text(encoding="utf-8")).get("kind")
            except tomllib.TOMLDecodeError:  # pragma: no cover - shipped maps are tested
                continue
            if kind == "rosbag":
                out.append(p.name[: -len(".toml")])
    return out


def load_rosbag_map(path: str | Path) -> RosbagMap:
    """Load a rosbag map: a TOML file, or the name of a shipped map (``"bluerov2"``).

    Raises
    ------
    ConfigError
        Unknown name, unreadable file, TOML syntax error, a misspelt key or an unknown role, naming the file.
    """
    p = Path(path)
    if p.is_file():
        label = str(p)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p}: cannot read ({exc})") from None
    else:
        name = str(path)
        res = resources.files("auvnav") / "data" / "maps" / f"{name}.toml"
        if "/" in name or "\\" in name or name.endswith(".toml") or not res.is_file():
            raise ConfigError(
                f"{path}: no such map file or shipped rosbag map (shipped: {', '.join(shipped_rosbag_maps())})"
            )
        label, text = f"{name}.toml (shipped)", res.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ConfigError(f"{label}: TOML syntax error: {exc}") from None
    if data.get("kind", "rosbag") != "rosbag":
        raise ConfigError(f"{label}: kind = {data.get('kind')!r}: not a rosbag map (use it with auvnav import roscsv)")
    try:
        m = RosbagMap.model_validate(data)
    except ValidationError as exc:
        err = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        raise ConfigError(f"{label}: {loc}: {msg}") from None
    bad = sorted(set(m.topics) - set(ROLES))
    if bad:
        raise ConfigError(f"{label}: topics.{bad[0]}: unknown stream (expected one of {', '.join(ROLES)})")
    return m


# ------------------------------------------------------------------------------------------------ opening a bag


def _open(path: Path) -> tuple[Any, Any]:
    """Open a bag; returns (reader, typestore) with every type the bag's topics need, or a one-line DataError."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise DataError(f"{path}: bag not found")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        # rosbags says "Expected metadata file 'eva' does not exist" of a folder of CSV files or a bundle
        what = "a mission bundle" if (path / "mission.toml").is_file() else "a folder"
        raise DataError(
            f"{path}: {what} without metadata.yaml, not a ROS 2 bag (a ROS 1 bag is a .bag file, an MCAP an .mcap; "
            "ROS CSV files: auvnav import roscsv)"
        )
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as exc:  # rosbags raises its own error family for corrupt or foreign files
        other = {".bin": "a Ping Viewer log? auvnav import ping360", ".csv": "CSV files: auvnav import roscsv"}
        hint = f"; {other[path.suffix.lower()]}" if path.suffix.lower() in other else ""
        raise DataError(
            f"{path}: not a readable ROS bag ({type(exc).__name__}: {exc}){hint}".replace("\n", " ")
        ) from None
    try:
        ts = _typestore(reader)
    except Exception as exc:
        reader.close()
        raise DataError(f"{path}: message definitions: {type(exc).__name__}: {exc}".replace("\n", " ")) from None
    return reader, ts


def _typestore(reader: Any) -> Any:
    """The bag's own types, then the missing ones from the rosbags store and the shipped ``.msg`` texts."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.EMPTY)
    ts.register(dict(reader.typestore.fielddefs))
    need = {c.msgtype for c in reader.connections if c.msgtype in DECODERS}
    if need <= set(ts.fielddefs):
        return ts
    fallback = get_typestore(Stores.LATEST if reader.is2 else Stores.ROS1_NOETIC)
    ts.register({k: v for k, v in fallback.fielddefs.items() if k not in ts.fielddefs})
    for name, text in shipped_msgdefs():
        if name not in ts.fielddefs:
            ts.register(get_types_from_msg(text, name))
    return ts


# --------------------------------------------------------------------------------------------- topic selection


@dataclass(frozen=True)
class _Topic:
    name: str
    msgtype: str
    count: int
    conns: tuple[Any, ...]


def _topics(reader: Any) -> dict[str, _Topic]:
    by: dict[str, list[Any]] = {}
    for c in reader.connections:
        by.setdefault(c.topic, []).append(c)
    return {k: _Topic(k, v[0].msgtype, sum(int(c.msgcount) for c in v), tuple(v)) for k, v in sorted(by.items())}


def _choose(
    topics: dict[str, _Topic], path: Path, m: RosbagMap, notes: list[str] | None = None
) -> dict[str, list[_Topic]]:
    """Role -> the topics that feed it (several only for tf)."""
    chosen: dict[str, list[_Topic]] = {}
    for role, types in ROLES.items():
        if role in m.topics and m.topics[role] not in topics and m.missing_ok:
            if notes is not None:
                notes.append(f"map topic {m.topics[role]} for {role} is not in the bag")
        elif role in m.topics:
            t = topics.get(m.topics[role])
            if t is None:
                have = ", ".join(topics)
                raise DataError(f"{path}: map topic {m.topics[role]!r} for {role} is not in the bag ({have})")
            if t.msgtype not in types:
                raise DataError(
                    f"{path}: topic {t.name!r} has type {t.msgtype}, expected {' or '.join(types)} for {role}"
                )
            chosen[role] = [t]
            continue
        cands = [
            t
            for t in topics.values()
            if t.msgtype in types and DECODERS[t.msgtype].auto and t.name not in m.ignore and t.count > 0
        ]
        if role == "tf":
            cands = [t for t in cands if t.name.rstrip("/").endswith(("tf", "tf_static"))]
            if cands and m.use_tf:
                chosen[role] = cands
            continue
        if len(cands) > 1:
            raise DataError(
                f"{path}: {len(cands)} topics could feed {role} ({', '.join(t.name for t in cands)}); "
                f"name one in a map ([topics] {role} = ...) or see auvnav import rosbag BAG --inspect"
            )
        if cands:
            chosen[role] = cands
    return chosen


def _why_unused(t: _Topic, chosen: dict[str, list[_Topic]], m: RosbagMap) -> tuple[str, str]:
    """(status, reason) of a topic that feeds nothing."""
    dec = DECODERS.get(t.msgtype)
    if dec is None:
        return "unknown", "no decoder for this message type"
    if t.name in m.ignore:
        return "ignored", "listed under ignore in the map"
    if t.count == 0:
        return "dropped", "no messages"
    if dec.role == "tf":
        return "dropped", "use_tf = false in the map" if not m.use_tf else "not a /tf or /tf_static topic"
    if t.msgtype == "std_msgs/msg/Float64" and not any(k in t.name.lower() for k in _HEADING_NAMES):
        return "unknown", f"{t.msgtype} is read only where the map names it ([topics] heading = ...)"
    if dec.role in chosen:
        return "dropped", f"{dec.role} is read from {chosen[dec.role][0].name}" + (
            " (the map's choice)" if dec.role in m.topics else ""
        )
    if not dec.auto:
        return "dropped", f"{t.msgtype} is read only where the map names it ([topics] {dec.role} = {t.name!r})"
    return "dropped", "not chosen"  # pragma: no cover - every auto type of an unchosen role is chosen


# ------------------------------------------------------------------------------------------------- accumulating


@dataclass
class _Acc:
    """One channel: integer stamps (ns), rows, its topic and the frame of its first message."""

    topic: str = ""
    frame: str = ""
    ns: list[int] = field(default_factory=list)
    rows: list[Any] = field(default_factory=list)


def _stamp_ns(msg: Any) -> tuple[int, str]:
    h = msg.header
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec), str(getattr(h, "frame_id", ""))


@mission_errors
def read_rosbag(
    path: str | Path,
    *,
    ros_map: RosbagMap | str | Path | None = None,
    image_dir: str | Path | None = None,
    name: str | None = None,
    strict: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[MissionBundle, ImportReport]:
    """Read a ROS1/ROS2 bag into a :class:`~auvnav.types.MissionBundle`.

    Parameters
    ----------
    path : str or Path
        A ROS1 ``.bag`` file or a ROS2 bag folder (sqlite3 or MCAP).
    ros_map : RosbagMap, path or shipped map name, optional
        Topic per role and conventions; needed only where a type appears on several topics.
    image_dir : str or Path, optional
        Folder into which camera images are written (``camera.files`` are relative to it); without it the
        images are decoded and kept in memory.
    name : str, optional
        Mission name (default: the bag's stem; the map's name was the same for every bag read with it).
    strict : bool
        Make the first unused topic of a known sensor type an error instead of a warning.
    progress : callable, optional
        ``progress(done, total)`` called every 200 messages (for a progress bar).

    Returns
    -------
    bundle : MissionBundle
    report : ImportReport
        Counts kept and dropped per stream with reasons, every topic (used, extras, dropped, unknown) and the
        warnings.

    Raises
    ------
    DataError
        Not a readable bag, an ambiguous type without a map, a map topic that is absent, a truncated bag, an
        unused sensor topic with ``strict``, a bad message.
    """
    path = Path(path)
    m = RosbagMap() if ros_map is None else ros_map if isinstance(ros_map, RosbagMap) else load_rosbag_map(ros_map)
    reader, ts = _open(path)
    try:
        return _read(reader, ts, path, m, image_dir, name, strict, progress)
    finally:
        reader.close()


def _read(
    reader: Any,
    ts: Any,
    path: Path,
    m: RosbagMap,
    image_dir: str | Path | None,
    name: str | None,
    strict: bool,
    progress: Callable[[int, int], None] | None,
) -> tuple[MissionBundle, ImportReport]:
    rb = ReportBuilder("rosbag")
    rb.file("bag", path)
    topics = _topics(reader)
    chosen = _choose(topics, path, m, rb.notes)
    used = {t.name for ts_ in chosen.values() for t in ts_}
    for t in topics.values():
        if t.name not in used:
            status, why = _why_unused(t, chosen, m)
            if status == "ignored":
                rb.topic(t.name, t.msgtype, "dropped", reason=why, messages=t.count, warn=False)
            else:
                rb.topic(t.name, t.msgtype, status, reason=why, messages=t.count)
    unknown = [f"{t.name} ({t.msgtype})" for t in topics.values() if t.msgtype not in DECODERS]
    if unknown:
        rb.note("topics of a type no decoder reads, not imported: " + ", ".join(unknown))
    if strict and rb.warnings:
        more = f" (and {len(rb.warnings) - 1} more)" if len(rb.warnings) > 1 else ""
        raise DataError(f"{path}: strict: {rb.warnings[0]}{more}")

    acc: dict[str, _Acc] = {}
    cam_info: Any = None
    transforms: dict[tuple[str, str], tuple[F64, F64]] = {}
    img_root = None if image_dir is None else Path(image_dir)
    if img_root is not None:
        img_root.mkdir(parents=True, exist_ok=True)
    role_of = {t.name: r for r, ts_ in chosen.items() for t in ts_}
    # a Range topic (or the map's altimeter) beats the altitude a DVL message carries
    skip_channels = {"altimeter"} if "altimeter" in chosen else set()
    conns = [
        c for r, ts_ in chosen.items() if r != "sonar" or ts_[0].msgtype != _SCANLINE for t in ts_ for c in t.conns
    ]
    total = sum(int(c.msgcount) for c in conns)
    is2 = bool(reader.is2)
    done = 0
    it = reader.messages(connections=conns) if conns else iter(())
    while True:
        try:
            conn, t_bag, raw = next(it)
        except StopIteration:
            break
        except Exception as exc:  # a truncated or corrupt bag body
            raise DataError(
                f"{path}: bag unreadable after {done} of {total} messages ({type(exc).__name__}: {exc})".replace(
                    "\n", " "
                )
            ) from None
        done += 1
        if progress is not None and done % 200 == 0:
            progress(done, total)
        topic, dec = conn.topic, DECODERS[conn.msgtype]
        try:
            msg = ts.deserialize_cdr(raw, conn.msgtype) if is2 else ts.deserialize_ros1(raw, conn.msgtype)
        except Exception as exc:  # a corrupt message body
            rb.drop(topic, f"cannot deserialize ({type(exc).__name__})")
            continue
        offset_ns = round(m.topic_time_offsets_s.get(topic, 0.0) * 1e9)
        if dec.role == "tf":
            _collect_tf(msg, transforms)
            continue
        if dec.role == "camera_info":
            cam_info = msg if cam_info is None else cam_info
            continue
        try:
            ns, frame = _stamp_ns(msg) if dec.stamped else (int(t_bag), "")
        except Exception:  # a header without a stamp
            rb.drop(topic, "no header stamp")
            continue
        ns += offset_ns
        if dec.role == "camera":
            a = acc.setdefault("camera", _Acc(topic, frame))
            row = _image(msg, conn.msgtype, img_root, len(a.rows), ns // 1_000_000_000, ns % 1_000_000_000)
            if isinstance(row, str) and row.startswith("!"):
                rb.drop("camera", row[1:])
                continue
            a.ns.append(ns)
            a.rows.append(row)
            continue
        try:
            rows = dec.decode(msg)  # type: ignore[misc]
        except Exception as exc:  # a message whose fields do not match its decoder
            rb.drop(topic, f"cannot decode ({type(exc).__name__}: {exc})"[:120])
            continue
        for ch, row in rows.items():
            if ch in skip_channels and role_of.get(topic) != ch:
                continue
            a = acc.setdefault(ch, _Acc(topic, frame))
            a.ns.append(ns)
            a.rows.append(row)

    micron = None
    if "sonar" in chosen and chosen["sonar"][0].msgtype == _SCANLINE:
        from .micron import read_micron_bag

        micron = read_micron_bag(path, topic=chosen["sonar"][0].name)
        acc.setdefault("sonar_micron", _Acc(chosen["sonar"][0].name))

    firsts = [min(a.ns) for a in acc.values() if a.ns]
    if micron is not None:
        firsts.append(math.floor(micron[1].t_first_unix_s) * 1_000_000_000)
    if not firsts:
        known = sorted({t for v in ROLES.values() for t in v})
        raise DataError(f"{path}: no message of a supported type ({', '.join(known)})")
    t0 = min(firsts) // 1_000_000_000
    b = _Build(rb, m, t0, acc, path, transforms)

    for ch in STREAM_CHANNELS:
        if ch in acc and acc[ch].rows:
            getattr(b, ch)()
    if "camera" in acc and acc["camera"].rows:
        b.camera(img_root, cam_info)
    if "sonar" in acc and acc["sonar"].rows:
        b.sonar_echo()
    if micron is not None:
        b.sonar_micron(*micron)
    for ch, a in acc.items():
        if ch in CHANNELS and ch not in STREAM_CHANNELS and a.rows:
            b.extra(ch)
    b.position()
    for role, ts_ in chosen.items():
        t = ts_[0]
        if role == "tf":
            for x in ts_:
                rb.topic(x.name, x.msgtype, "used", streams=("mountings",), reason=b.tf_note, messages=x.count)
            continue
        feeds = tuple(sorted({ch for ch, a in acc.items() if a.topic == t.name and a.rows} | b.fed.get(t.name, set())))
        if role == "camera_info":
            feeds = ("camera spec",) if cam_info is not None else ()
        extras_only = bool(feeds) and all(ch in CHANNELS and ch not in STREAM_CHANNELS for ch in feeds)
        status = "extras" if extras_only else "used" if feeds else "dropped"
        reason = {
            "extras": "kept as side tables (extras/<name>.csv); "
            + (
                f"the position stream is read from {b.position_topic}"
                if role in ("gps", "usbl") and b.position_topic
                else "no bundle stream for it"
            ),
            "used": "",
            "dropped": "no message could be decoded",
        }[status]
        rb.topic(t.name, t.msgtype, status, streams=feeds, reason=reason, messages=t.count)
    if strict and rb.warnings:
        raise DataError(f"{path}: strict: {rb.warnings[0]}")
    if not b.streams:
        raise DataError(f"{path}: no message of a supported type was decoded into a stream")
    rb.settings["topics"] = {r: v[0].name for r, v in chosen.items() if r != "tf"}
    rb.settings["start_unix_s"] = t0
    meta = MissionMeta(
        mission=MissionInfo(
            name=name or Path(os.path.abspath(path)).stem or m.name,  # two bags read with one map: two missions
            description=m.description,
            start_unix_s=float(t0),
            source=f"rosbag:{path}",
            origin_lat_deg=rb.settings.get("mission_origin", {}).get("lat_deg"),
            origin_lon_deg=rb.settings.get("mission_origin", {}).get("lon_deg"),
        ),
        **b.specs,
    )
    return MissionBundle(meta=meta, **b.streams), rb.build()


_SCANLINE = "micron_driver_ros/msg/ScanLine"


def _collect_tf(msg: Any, out: dict[tuple[str, str], tuple[F64, F64]]) -> None:
    """First transform of every (parent, child) pair: translation and quaternion (x, y, z, w)."""
    for tr in msg.transforms:
        key = (str(tr.header.frame_id).lstrip("/"), str(tr.child_frame_id).lstrip("/"))
        if key not in out:
            t, q = tr.transform.translation, tr.transform.rotation
            out[key] = (np.array([t.x, t.y, t.z], dtype=np.float64), np.array([q.x, q.y, q.z, q.w], dtype=np.float64))


def _tf_lookup(tfs: dict[tuple[str, str], tuple[F64, F64]], base: str, frame: str) -> tuple[Rotation, F64] | None:
    """``(R, t)`` with ``p_base = R p_frame + t`` through the tf tree, or None when not connected."""
    if frame == base:
        return Rotation.identity(), np.zeros(3)
    edges: dict[str, list[tuple[str, Rotation, F64]]] = {}
    for (parent, child), (t, q) in tfs.items():
        if np.linalg.norm(q) < 1e-9:
            continue
        r = Rotation.from_quat(q)
        edges.setdefault(parent, []).append((child, r, t))  # p_parent = r p_child + t
        inv = r.inv()
        edges.setdefault(child, []).append((parent, inv, -inv.apply(t)))
    seen = {base: (Rotation.identity(), np.zeros(3))}
    todo = [base]
    while todo:
        cur = todo.pop()
        r0, t0 = seen[cur]
        for nxt, r, t in edges.get(cur, ()):
            if nxt not in seen:
                seen[nxt] = (r0 * r, r0.apply(t) + t0)
                todo.append(nxt)
    return seen.get(frame)


@dataclass(frozen=True)
class BagInventory:
    """What ``auvnav import rosbag BAG --inspect`` prints: every topic, and a proposed map.

    Attributes
    ----------
    path : Path
        The bag.
    topics : tuple of (str, str, int, str)
        ``(topic, type, messages, role)``; role ``""`` for a type no decoder reads.
    proposal : dict
        A map (``RosbagMap`` fields) choosing one topic per role: the only one of its role, else the one with
        the most messages (the others go under ``ignore``); a ``Float64`` topic whose name says heading is
        proposed as the heading.
    shipped : tuple of (str, int, int)
        ``(map name, topics of the map found in the bag with the right type, topics the map names)`` for each
        shipped rosbag map, best first.
    """

    path: Path
    topics: tuple[tuple[str, str, int, str], ...]
    proposal: dict[str, Any]
    shipped: tuple[tuple[str, int, int], ...]

    def summary(self) -> str:
        """Lines for the terminal: the topic table, the shipped maps that fit, the proposed map as TOML."""
        from .tomlw import dumps_toml

        w = max([len(t[0]) for t in self.topics] + [5])
        lines = [f"{self.path}: {len(self.topics)} topics", f"  {'topic':<{w}}  {'messages':>8}  role  type"]
        for topic, typ, n, role in self.topics:
            lines.append(f"  {topic:<{w}}  {n:>8}  {role or '-':<4}  {typ}")
        for name, hit, of in self.shipped:
            lines.append(f"shipped map {name}: {hit} of its {of} topics are in the bag (--map {name})")
        lines.append("proposed map (save as a .toml file, check it, pass it with --map):")
        lines.append(dumps_toml(self.proposal).rstrip())
        return "\n".join(lines)


def inspect_rosbag(path: str | Path) -> BagInventory:
    """List a bag's topics and types and propose a map (no message is decoded).

    Raises
    ------
    DataError
        Not a readable bag.
    """
    path = Path(path)
    reader, _ts = _open(path)
    try:
        topics = _topics(reader)
    finally:
        reader.close()
    rows = tuple(
        (t.name, t.msgtype, t.count, DECODERS[t.msgtype].role if t.msgtype in DECODERS else "") for t in topics.values()
    )
    chosen: dict[str, str] = {}
    ignore: list[str] = []
    for role in ROLES:
        if role == "tf":
            continue
        cands = [
            t for t in topics.values() if DECODERS.get(t.msgtype, None) is not None and DECODERS[t.msgtype].role == role
        ]
        if role == "heading":
            cands = [t for t in cands if any(k in t.name.lower() for k in _HEADING_NAMES)]
        if not cands:
            continue
        # most messages; then a specific type over a generic geometry_msgs one; then the shorter name (data, not
        # data_raw)
        best = max(cands, key=lambda t: (t.count, not t.msgtype.startswith("geometry_msgs/"), -len(t.name), t.name))
        chosen[role] = best.name
        ignore.extend(t.name for t in cands if t is not best)
    proposal: dict[str, Any] = {"kind": "rosbag", "name": path.stem, "topics": chosen}
    if ignore:
        proposal["ignore"] = sorted(ignore)
    shipped = []
    for name in shipped_rosbag_maps():
        mp = load_rosbag_map(name)
        hit = sum(
            1 for role, topic in mp.topics.items() if topic in topics and topics[topic].msgtype in ROLES.get(role, ())
        )
        shipped.append((name, hit, len(mp.topics)))
    shipped.sort(key=lambda x: (-x[1] / max(x[2], 1), x[0]))
    return BagInventory(path, rows, proposal, tuple(s for s in shipped if s[1] > 0))


class _Build:
    """Turns the channel accumulators into bundle streams, specs, side tables and report entries."""

    def __init__(
        self,
        rb: ReportBuilder,
        m: RosbagMap,
        t0: int,
        acc: dict[str, _Acc],
        path: Path,
        transforms: dict[tuple[str, str], tuple[F64, F64]],
    ) -> None:
        self.rb, self.m, self.t0, self.acc, self.path, self.tfs = rb, m, t0, acc, path, transforms
        self.streams: dict[str, Any] = {}
        self.specs: dict[str, Any] = {}
        self.fed: dict[str, set[str]] = {}
        self.noise: dict[str, dict[str, float]] = {}
        self.tf_note = ""
        self.position_topic = ""
        if transforms:
            self.tf_note = f"{len(transforms)} transforms; base frame {m.base_frame!r}"

    # ---------------------------------------------------------------- helpers
    def offset(self, stream: str) -> float:
        # a mount's time offset puts the stream on the vehicle clock: a bundle in memory is on it (as read_bundle)
        return float(self.m.mounts[stream].time_offset_s) if stream in self.m.mounts else 0.0

    def times(self, ch: str) -> F64:
        ns = np.array(self.acc[ch].ns, dtype=np.int64) - self.t0 * 1_000_000_000
        return ns.astype(np.float64) / 1e9

    def ordered(self, ch: str, stream: str | None = None) -> tuple[F64, list[Any]]:
        a = self.acc[ch]
        t = self.times(ch) + self.offset(stream or ch)
        order = np.argsort(t, kind="stable")
        t, rows = t[order], [a.rows[i] for i in order]
        keep = np.ones(len(t), dtype=bool)
        keep[1:] = np.diff(t) > 0
        self.rb.drop(stream or ch, "duplicate stamp", int((~keep).sum()))
        if np.any(order != np.arange(len(order))):
            self.rb.note(f"{stream or ch}: messages out of stamp order were sorted")
        return t[keep], [r for r, k in zip(rows, keep, strict=True) if k]

    def build(self, ch: str, make: Callable[[], Any]) -> Any:
        try:
            return make()
        except DataError as exc:
            raise DataError(
                f"{self.path}: topic {self.acc[ch].topic}: {exc}", index=exc.index, field=exc.field
            ) from None

    def mount(self, stream: str, ch: str, flip: bool = False) -> Mount:
        """The map's mount; else the tf mounting of the channel's frame (``flip``: data were turned FLU -> FRD)."""
        if stream in self.m.mounts:
            return self.m.mounts[stream]
        frame = self.acc[ch].frame.lstrip("/")
        if not self.tfs or not frame:
            return Mount()
        got = _tf_lookup(self.tfs, self.m.base_frame, frame)
        if got is None:
            self.rb.note(f"{stream}: no tf path from {self.m.base_frame!r} to its frame {frame!r}: identity mount")
            return Mount()
        r, t = got
        # the base frame is FLU (REP-103), b is FRD: r_b = D t; R_bs = D R_base_sensor S (S: the importer's flip)
        s = _D if flip else np.eye(3)
        rbs = Rotation.from_matrix(_D @ r.as_matrix() @ s)
        yaw, pitch, roll = rbs.as_euler("ZYX", degrees=True)
        lever = _D @ t
        mt = Mount(
            lever_arm_m=tuple(round(float(x), 9) for x in lever),  # type: ignore[arg-type]
            rotation_rpy_deg=tuple(round(float(x), 9) for x in (roll, pitch, yaw)),  # type: ignore[arg-type]
        )
        self.rb.note(
            f"{stream}: mount from tf {self.m.base_frame} -> {frame}: lever arm {list(mt.lever_arm_m)} m (FRD), "
            f"rpy {list(mt.rotation_rpy_deg)} deg"
        )
        return mt

    def add(self, stream: str, ch: str, value: Any, spec: Any, n: int) -> None:
        self.streams[stream] = value
        self.specs[stream] = spec
        self.rb.keep(stream, n)
        self.fed.setdefault(self.acc[ch].topic, set()).add(stream)

    def noted_noise(self, stream: str, values: dict[str, float], source: str) -> dict[str, float]:
        """Noise fields taken from the messages: recorded in settings and a note, marked as such."""
        vals = {k: float(f"{v:.6g}") for k, v in values.items() if math.isfinite(v) and v > 0}
        if vals:
            self.noise[stream] = vals
            self.rb.settings.setdefault("noise_from_messages", {})[stream] = {**vals, "source": source}
            self.rb.note(
                f"{stream}: noise from the messages' {source} (marked in settings.noise_from_messages): "
                + ", ".join(f"{k} = {v:g}" for k, v in vals.items())
            )
        return vals

    # ---------------------------------------------------------------- streams
    def imu(self) -> None:
        t, rows = self.ordered("imu")
        r = np.array(rows, dtype=np.float64).reshape(-1, len(CHANNELS["imu"]))
        ok = np.all(np.isfinite(r[:, :6]), axis=1)
        self.rb.drop("imu", "non-finite values", int((~ok).sum()))
        t, r = t[ok], r[ok]
        flu = self.m.imu_axes == "flu"
        sign = np.array([1.0, -1.0, -1.0]) if flu else np.ones(3)
        rate = _rate(t)
        dt = 1.0 / rate
        noise = self.noted_noise(
            "imu",
            {
                # white-noise density from the per-sample variance: ARW = sigma sqrt(dt), in deg/sqrt(h)
                "gyro_arw_deg_sqrt_h": math.degrees(math.sqrt(np.nanmedian(r[:, 10]) * dt)) * 60.0
                if np.isfinite(r[:, 10]).any()
                else math.nan,
                "accel_vrw_m_s_sqrt_h": math.sqrt(np.nanmedian(r[:, 11]) * dt) * 60.0
                if np.isfinite(r[:, 11]).any()
                else math.nan,
            },
            "angular_velocity_covariance / linear_acceleration_covariance",
        )
        mt = self.mount("imu", "imu", flip=flu)
        imu = self.build("imu", lambda: ImuSamples(t, r[:, :3] * sign, r[:, 3:6] * sign))
        self.add("imu", "imu", imu, ImuSpec(rate_hz=rate, mount=mt, **noise), len(t))
        self.rb.note(f"imu: {self.m.imu_axes.upper()} axes" + (" -> FRD as (x, -y, -z)" if flu else ""))
        q = r[:, 6:10]
        qn = np.linalg.norm(q, axis=1)
        has_q = np.isfinite(qn) & (np.abs(qn - 1.0) < 1e-3)
        if has_q.any():
            # REP-145: orientation of the FLU body in an ENU world -> R_nb = R_ned_enu R_enu_flu R_flu_frd
            rot = Rotation.from_quat(q[has_q])
            att = _R_NED_ENU * rot * _R_FLU_FRD if flu else rot
            rpy = att.as_euler("ZYX")[:, ::-1]
            t_att = t[has_q] - self.offset("imu") + self.offset("attitude")
            an = self.noted_noise(
                "attitude",
                {
                    "sigma_deg": math.degrees(math.sqrt(np.nanmedian(r[has_q, 12])))
                    if np.isfinite(r[has_q, 12]).any()
                    else math.nan,
                    "yaw_sigma_deg": math.degrees(math.sqrt(np.nanmedian(r[has_q, 13])))
                    if np.isfinite(r[has_q, 13]).any()
                    else math.nan,
                },
                "orientation_covariance",
            )
            att_s = self.build("imu", lambda: AttitudeSamples(t_att, rpy))
            spec = AttitudeSpec(rate_hz=_rate(t[has_q]), mount=self.m.mounts.get("attitude", mt), **an)
            self.add("attitude", "imu", att_s, spec, int(has_q.sum()))
            self.rb.drop("attitude", "Imu orientation absent (covariance[0] = -1) or not unit", int((~has_q).sum()))

    def depth(self) -> None:
        t, rows = self.ordered("depth")
        r = np.array(rows, dtype=np.float64).reshape(-1, 2)
        ok = np.isfinite(r[:, 0])
        self.rb.drop("depth", "non-finite values", int((~ok).sum()))
        t, r = t[ok], r[ok]
        k = self.m.water_density_kg_m3 * G0
        d = (r[:, 0] - self.m.pressure_offset_pa) / k
        noise = self.noted_noise(
            "depth",
            {"sigma_m": math.sqrt(np.nanmedian(r[:, 1])) / k if np.isfinite(r[:, 1]).any() else math.nan},
            "FluidPressure variance",
        )
        dep = self.build("depth", lambda: DepthSamples(t, d))
        self.add(
            "depth", "depth", dep, DepthSpec(rate_hz=_rate(t), mount=self.mount("depth", "depth"), **noise), len(t)
        )
        self.rb.note(
            f"depth = (p - {self.m.pressure_offset_pa:g} Pa) / ({self.m.water_density_kg_m3:g} kg/m^3 * g0) "
            "from FluidPressure"
        )

    def dvl(self) -> None:
        t, rows = self.ordered("dvl")
        r = np.array(rows, dtype=np.float64).reshape(-1, 7)
        valid = (r[:, 3:6] > 0.5) & np.isfinite(r[:, :3])
        self.rb.drop(
            "dvl (axes marked invalid)", "flagged invalid by the message or non-finite", int((~valid.all(axis=1)).sum())
        )
        vel = np.where(valid, r[:, :3], np.nan)
        noise = self.noted_noise(
            "dvl",
            {"sigma_m_s": math.sqrt(np.nanmedian(r[:, 6])) if np.isfinite(r[:, 6]).any() else math.nan},
            "velocity covariance (or the A50 figure of merit)",
        )
        dvl = self.build("dvl", lambda: DvlSamples(t, vel, valid))
        self.add("dvl", "dvl", dvl, DvlSpec(rate_hz=_rate(t), mount=self.mount("dvl", "dvl"), **noise), len(t))
        self.rb.keep("dvl valid (all axes)", int(valid.all(axis=1).sum()))

    def altimeter(self) -> None:
        t, rows = self.ordered("altimeter")
        r = np.array(rows, dtype=np.float64).reshape(-1, 2)
        valid = (r[:, 1] > 0.5) & np.isfinite(r[:, 0])
        alt = np.where(valid, r[:, 0], np.nan)
        self.rb.drop("altimeter", "no valid range", int((~valid).sum()))
        s = self.build("altimeter", lambda: AltimeterSamples(t, alt, valid))
        self.add(
            "altimeter",
            "altimeter",
            s,
            AltimeterSpec(rate_hz=_rate(t), mount=self.mount("altimeter", "altimeter")),
            int(valid.sum()),
        )
        src = self.acc["altimeter"].topic
        self.rb.note(f"altimeter from {src}")

    def heading(self) -> None:
        t, rows = self.ordered("heading")
        y = np.array(rows, dtype=np.float64).reshape(-1)
        ok = np.isfinite(y)
        self.rb.drop("heading", "non-finite values", int((~ok).sum()))
        t, y = t[ok], y[ok]
        yaw = np.radians(y) if self.m.heading_unit == "deg" else y
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        s = self.build("heading", lambda: HeadingSamples(t, yaw))
        self.add("heading", "heading", s, HeadingSpec(rate_hz=_rate(t), mount=self.mount("heading", "heading")), len(t))
        self.rb.note(f"heading: Float64 in {self.m.heading_unit} clockwise from north (mavros compass_hdg)")

    def reference(self) -> None:
        t, rows = self.ordered("reference")
        r = np.array(rows, dtype=np.float64).reshape(-1, 7)
        ok = np.all(np.isfinite(r[:, :3]), axis=1)
        self.rb.drop("reference", "non-finite values", int((~ok).sum()))
        t, r = t[ok], r[ok]
        pos, quat = r[:, :3], r[:, 3:]
        qn = np.linalg.norm(quat, axis=1)
        att = None
        enu = self.m.odometry_frames == "enu"
        if np.all(np.isfinite(qn)) and np.all(np.abs(qn - 1.0) < 1e-3):
            rot = Rotation.from_quat(quat)
            att = _R_NED_ENU * rot * _R_FLU_FRD if enu else rot
        else:
            self.rb.note("reference: orientation quaternions not unit: attitude not imported")
        if enu:
            pos = np.column_stack([pos[:, 1], pos[:, 0], -pos[:, 2]])
        s = self.build("reference", lambda: Trajectory(t, pos, att=att, name="reference"))
        self.add("reference", "reference", s, {}, len(t))
        self.rb.note(f"reference: Odometry pose, {self.m.odometry_frames.upper()} world" + (" -> NED" if enu else ""))

    def camera(self, img_root: Path | None, cam_info: Any) -> None:
        t, rows = self.ordered("camera")
        if img_root is not None:
            cam = self.build("camera", lambda: CameraFrames(t, files=tuple(rows), root=img_root))
            first = _imread(img_root / rows[0])
        else:
            cam = self.build("camera", lambda: CameraFrames(t, images=np.stack(rows)))
            first = rows[0]
        notes: list[str] = []
        try:
            spec = _camera_spec(cam_info, first, t, self.mount("camera", "camera"), notes)
        except ValidationError as exc:
            err = exc.errors()[0]
            raise DataError(
                f"{self.path}: topic {self.acc['camera'].topic}: camera {'.'.join(map(str, err['loc']))}: {err['msg']}"
            ) from None
        for n in notes:
            self.rb.note(n)
        self.add("camera", "camera", cam, spec, len(t))

    def sonar_echo(self) -> None:
        t, rows = self.ordered("sonar")
        ok = [i for i, r in enumerate(rows) if math.isfinite(r[0]) and r[1] > 0 and r[2] > 0 and r[3].size > 0]
        self.rb.drop("sonar", "SonarEcho with no samples or a zero range", len(rows) - len(ok))
        if not ok:
            raise DataError(f"{self.path}: topic {self.acc['sonar'].topic}: no SonarEcho with samples")
        t = t[ok]
        rows = [rows[i] for i in ok]
        width = max(min(r[2], r[3].size) for r in rows)
        bins = np.zeros((len(rows), width), dtype=np.float32)
        nb = np.empty(len(rows), dtype=np.int64)
        for i, r in enumerate(rows):
            n = min(r[2], r[3].size)
            bins[i, :n] = r[3][:n]
            nb[i] = n
        rng = np.array([r[1] for r in rows], dtype=np.float64)
        angle = np.array([r[0] for r in rows], dtype=np.float64)
        sp = self.build("sonar", lambda: SonarPings(t, angle, bins, nb, np.zeros(len(t)), rng / nb))
        step = float(np.median(np.abs(np.diff(np.unwrap(angle))))) if len(t) > 1 else math.radians(0.9)
        mt = self.mount("sonar", "sonar")
        if mt == Mount():  # the Ping360 head's zero points backwards (as in auvnav.io.ping360)
            mt = Mount(rotation_rpy_deg=(0.0, 0.0, 180.0))
        spec = SonarSpec(
            frequency_hz=750e3,
            max_range_m=float(np.median(rng)),
            n_bins=int(np.median(nb)),
            step_deg=round(math.degrees(step), 3) if step > 0 else 0.9,
            sector_deg=360.0,
            mount=mt,
        )
        self.add("sonar", "sonar", sp, spec, len(t))
        self.rb.note(
            "sonar: ping360_sonar SonarEcho, bin k at k * range / number_of_samples; head angle as published "
            "(rad), mounted with the head's 200 grad forward unless the map or tf says otherwise"
        )

    def sonar_micron(self, sonar: Any, rep: Any) -> None:
        topic_offset = self.m.topic_time_offsets_s.get(self.acc["sonar_micron"].topic, 0.0)
        sp = SonarPings(
            sonar.t - self.t0 + self.offset("sonar") + topic_offset,
            sonar.angle,
            sonar.bins,
            sonar.n_bins,
            sonar.range0,
            sonar.bin_size,
        )
        step = float(np.median(np.abs(np.diff(np.unwrap(sp.angle))))) if len(sp) > 1 else math.radians(1.8)
        spec = SonarSpec(
            max_range_m=round(float(np.median(sp.max_range)), 6),
            n_bins=int(rep.n_bins),
            step_deg=round(math.degrees(step), 3) if step > 0 else 1.8,
            sector_deg=360.0,
            mount=self.m.mounts.get("sonar", Mount()),
        )
        self.add("sonar", "sonar_micron", sp, spec, len(sp))
        self.rb.drop("sonar", "ScanLine messages dropped by read_micron_bag", int(rep.n_dropped))
        self.rb.note(rep.summary())

    def position(self) -> None:
        """USBL fixes (PoseWithCovarianceStamped) or NavSatFix fixes -> the position stream (the other: extras)."""
        have = [c for c in ("usbl", "gps") if c in self.acc and self.acc[c].rows]
        if not have:
            return
        src = self.m.position_source
        ch = have[0] if src == "auto" else src
        if ch not in have:
            self.rb.note(f"position: position_source = {src!r} but the bag has no such fixes")
            return
        if len(have) > 1:
            other = [c for c in have if c != ch][0]
            self.rb.note(f"position: from {ch} ({self.acc[ch].topic}); {other} kept as extras only")
        t, rows = self.ordered(ch, "position")
        r = np.array(rows, dtype=np.float64).reshape(len(t), -1)
        sig2 = self.m.position_sigma_m**2
        n_nominal = 0
        if ch == "usbl":
            ok = np.all(np.isfinite(r[:, :3]), axis=1)
            p = r[:, :3]
            if self.m.odometry_frames == "enu":  # a local world frame per REP-103: ENU -> NED
                p = np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])
                var = r[:, [4, 3, 5]]
            else:
                var = r[:, 3:6]
            kind = "usbl"
        else:
            import pymap3d

            ok = np.all(np.isfinite(r[:, :2]), axis=1) & (r[:, 3] >= 0)  # status -1: no fix
            self.rb.drop("position", "NavSatFix status -1 (no fix) or no latitude/longitude", int((~ok).sum()))
            if not ok.any():
                self.rb.note("position: no NavSatFix with a fix")
                return
            lat0, lon0 = float(r[ok][0, 0]), float(r[ok][0, 1])
            n_, e_, _ = pymap3d.geodetic2ned(r[:, 0], r[:, 1], np.zeros(len(t)), lat0, lon0, 0.0)
            # horizontal only: the depth sensor gives the depth of a vehicle that surfaced for the fix
            p = np.column_stack([n_, e_, np.full(len(t), np.nan)])
            var = np.column_stack([r[:, 5], r[:, 4], np.ones(len(t))])  # NavSatFix covariance is ENU: (n, e) = (5, 4)
            kind = "gps"
            self.rb.note(
                f"position: NavSatFix latitude/longitude -> NED about the first fix ({lat0:.7f}, {lon0:.7f}) with "
                "pymap3d.geodetic2ned; horizontal only (down from the depth sensor)"
            )
        bad_var = ~np.all(np.isfinite(var) & (var > 0), axis=1)
        n_nominal = int((bad_var & ok).sum())
        var = np.where(bad_var[:, None], sig2, var)
        t, p, var = t[ok], p[ok], var[ok]
        cov = np.zeros((len(t), 3, 3))
        for i in range(3):
            cov[:, i, i] = var[:, i]
        if n_nominal:
            self.rb.note(
                f"position: {n_nominal} fixes without a usable covariance get sigma {self.m.position_sigma_m:g} m "
                "(position_sigma_m in the map)"
            )
        else:
            self.rb.note("position: per-fix covariance from the messages (diagonal; marked as message noise)")
        from ..types import PositionFixes, PositionSpec

        fixes = self.build(ch, lambda: PositionFixes(t, p, cov))
        spec = PositionSpec(kind=kind, rate_hz=_rate(t), mount=self.mount("position", ch))
        self.add("position", ch, fixes, spec, len(t))
        self.position_topic = self.acc[ch].topic
        if ch == "gps" and "mission_origin" not in self.rb.settings:
            self.rb.settings["mission_origin"] = {"lat_deg": lat0, "lon_deg": lon0}

    def extra(self, ch: str) -> None:
        a = self.acc[ch]
        t = self.times(ch)
        r = np.array(a.rows, dtype=np.float64).reshape(len(t), -1)
        self.rb.extra(ch, np.column_stack([t, r]), ("t_s", *CHANNELS[ch]))
        self.rb.keep(f"{ch} (extras)", len(t))
        self.fed.setdefault(a.topic, set()).add(ch)
        if ch == "dvl_water_track":
            self.rb.note(
                "dvl: water-track messages (velocity_mode 2) kept as extras['dvl_water_track'], not as ground velocity"
            )


def _imread(p: Path) -> NDArray[np.uint8]:
    import cv2

    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataError(f"{p}: cannot decode the image")
    return img


_ENCODINGS = {
    "mono8": (1, np.uint8),
    "mono16": (1, np.uint16),
    "rgb8": (3, np.uint8),
    "bgr8": (3, np.uint8),
    "rgba8": (4, np.uint8),
    "bgra8": (4, np.uint8),
    "8UC1": (1, np.uint8),
    "16UC1": (1, np.uint16),
}


def _image(msg: Any, msgtype: str, root: Path | None, i: int, sec: int, nsec: int) -> Any:
    """Decode or store one image message; a string starting with ``!`` is a drop reason."""
    import cv2

    if msgtype.endswith("CompressedImage"):
        data = bytes(np.asarray(msg.data, dtype=np.uint8))
        fmt = str(msg.format).lower()
        ext = ".png" if "png" in fmt else ".jpg"
        if image_bytes_truncation(data, ext) is not None:  # OpenCV would decode it grey below the cut
            return "!compressed image cut short (no end marker)"
        if root is not None:
            f = f"{sec:010d}_{nsec:09d}{ext}"
            (root / f).write_bytes(data)
            return f
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            return "!compressed image does not decode"
        return img[:, :, ::-1].copy() if img.ndim == 3 else img
    enc = str(msg.encoding)
    if enc not in _ENCODINGS:
        return f"!unsupported image encoding {enc!r}"
    ch, dt = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.asarray(msg.data, dtype=np.uint8)
    if buf.size < h * step or step < w * ch * np.dtype(dt).itemsize:
        return "!image data shorter than height * step"
    rows = buf[: h * step].reshape(h, step)[:, : w * ch * np.dtype(dt).itemsize]
    img = rows.copy().view(dt).reshape(h, w, ch) if ch > 1 else rows.copy().view(dt).reshape(h, w)
    if bool(msg.is_bigendian) and np.dtype(dt).itemsize > 1:
        img = img.byteswap()
    if ch == 4:
        img = img[:, :, :3]
    if root is not None:
        f = f"{sec:010d}_{nsec:09d}.png"
        out = img[:, :, ::-1] if (ch >= 3 and enc.startswith("rgb")) else img
        if not cv2.imwrite(str(root / f), np.ascontiguousarray(out)):
            raise DataError(f"{root / f}: cannot write the image")
        return f
    rgb = img[:, :, ::-1] if (ch >= 3 and enc.startswith("bgr")) else img
    if rgb.dtype != np.uint8:
        rgb = (rgb >> 8).astype(np.uint8)
    return np.ascontiguousarray(rgb)


def _camera_spec(info: Any, first: NDArray[Any], t: F64, mount: Mount, notes: list[str]) -> CameraSpec:
    h, w = first.shape[:2]
    fps = float(f"{1.0 / np.median(np.diff(t)):.6g}") if len(t) > 1 else 1.0
    if info is not None:
        K = np.asarray(info.k if hasattr(info, "k") else info.K, dtype=np.float64).reshape(3, 3)
        D = np.asarray(info.d if hasattr(info, "d") else info.D, dtype=np.float64).ravel()
        if K[0, 0] > 0 and K[1, 1] > 0:
            d5 = np.zeros(5)
            d5[: min(5, D.size)] = D[:5]
            notes.append("camera: intrinsics from the first CameraInfo message")
            return CameraSpec(
                width=w,
                height=h,
                fx=K[0, 0],
                fy=K[1, 1],
                cx=K[0, 2],
                cy=K[1, 2],
                dist=tuple(float(x) for x in d5),
                fps=fps,
                mount=mount,  # type: ignore[arg-type]
            )
    f = (w / 2.0) / math.tan(math.radians(70.0) / 2.0)
    notes.append(f"camera: no CameraInfo; nominal pinhole with a 70 deg horizontal field of view (fx = fy = {f:.1f})")
    return CameraSpec(width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, fps=fps, mount=mount)


def _rate(t: F64) -> float:
    # six significant digits (never rounded to zero: a rate must stay positive)
    return float(f"{1.0 / np.median(np.diff(t)):.6g}") if t.size > 1 else 1.0
