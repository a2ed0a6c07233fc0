"""Importer for ROS bags (ROS1 ``.bag``, ROS2 sqlite3 or MCAP folders) through the ``rosbags`` package.

No ROS installation is needed: ROS1 bags and recent ROS2 bags carry their message definitions, and the standard
message types come from the ``rosbags`` type store. Supported topic types and what they become:

==========================================================  ============  ===========================================
type                                                        stream        conversion
==========================================================  ============  ===========================================
``sensor_msgs/Imu``                                         ``imu``,      REP-103 body axes (x fwd, y left, z up, +g up
                                                            ``attitude``  at rest) -> FRD specific force:
                                                                          ``(x, -y, -z)`` for rate and acceleration
                                                                          (``imu_axes = "frd"`` in the map: as is);
                                                                          orientation (ENU world, REP-145) -> roll,
                                                                          pitch, yaw of ``R_nb`` unless its
                                                                          covariance[0] is -1
``sensor_msgs/FluidPressure``                               ``depth``     Pa (absolute, per the message definition):
                                                                          ``(p - offset) / (density * g0)``
``geometry_msgs/TwistWithCovarianceStamped``                ``dvl``       ``twist.linear`` in the sensor frame; an axis
                                                                          is invalid where its variance is negative
                                                                          or the value is not finite
``nav_msgs/Odometry``                                       ``reference`` pose in an ENU world frame with a FLU body
                                                                          (REP-103) -> NED position and ``R_nb``
                                                                          (``odometry_frames = "ned"``: as is)
``sensor_msgs/Image``, ``sensor_msgs/CompressedImage``      ``camera``    mono8/mono16/rgb8/bgr8/bgra8/rgba8 raw
                                                                          images to PNG; compressed bytes as written
``sensor_msgs/CameraInfo``                                  (camera spec) K, D, width, height of the first message
``micron_driver_ros/ScanLine``                              ``sonar``     via :func:`auvnav.io.micron.read_micron_bag`
==========================================================  ============  ===========================================

Times are the message header stamps (integer seconds + nanoseconds), made relative to ``start_unix_s`` = the whole
second at or before the earliest stamp, in integer arithmetic. A map (TOML, :class:`RosbagMap`) is needed only
when a type appears on more than one topic; it names the topic of each stream.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.spatial.transform import Rotation

from ..errors import ConfigError, DataError
from ..types import (
    AttitudeSamples,
    AttitudeSpec,
    CameraFrames,
    CameraSpec,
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
    SonarPings,
    SonarSpec,
    Trajectory,
)
from ..units import G0
from .report import ImportReport, mission_errors

__all__ = ["STREAM_TYPES", "RosbagMap", "load_rosbag_map", "read_rosbag"]

F64 = NDArray[np.float64]

STREAM_TYPES: dict[str, tuple[str, ...]] = {
    "imu": ("sensor_msgs/msg/Imu",),
    "depth": ("sensor_msgs/msg/FluidPressure",),
    "dvl": ("geometry_msgs/msg/TwistWithCovarianceStamped",),
    "reference": ("nav_msgs/msg/Odometry",),
    "camera": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "sonar": ("micron_driver_ros/msg/ScanLine",),
}
"""Stream name -> the rosbags message type names it is read from."""

_FLU_TO_FRD = np.array([1.0, -1.0, -1.0])
# R_ned_enu: NED vector from an ENU vector (n = e_y, e = e_x, d = -e_z); R_flu_frd = diag(1, -1, -1)
_R_NED_ENU = Rotation.from_matrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
_R_FLU_FRD = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RosbagMap(_Model):
    """Which topic feeds which stream, and the conventions of the recording."""

    name: str = Field("rosbag", description="vehicle / data-set name")
    description: str = Field("", description="free text written to mission.toml")
    topics: dict[str, str] = Field(
        default_factory=dict,
        description="stream (imu, depth, dvl, reference, camera, camera_info, sonar) -> topic name",
    )
    imu_axes: Literal["flu", "frd"] = Field("flu", description="body axes of the Imu messages (REP-103 is flu)")
    odometry_frames: Literal["enu", "ned"] = Field("enu", description="world/body frames of Odometry (REP-103: enu)")
    pressure_offset_pa: float = Field(101325.0, description="pressure at the surface, Pa (FluidPressure is absolute)")
    water_density_kg_m3: float = Field(1025.0, gt=900, lt=1100, description="water density for depth, kg/m^3")
    mounts: dict[str, Mount] = Field(default_factory=dict, description="stream -> mounting for mission.toml")


def load_rosbag_map(path: str | Path) -> RosbagMap:
    """Load a rosbag map TOML file; ConfigError naming the file and key on a problem."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: TOML syntax error: {exc}") from None
    try:
        m = RosbagMap.model_validate(data)
    except ValidationError as exc:
        err = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        raise ConfigError(f"{p}: {loc}: {msg}") from None
    bad = sorted(set(m.topics) - set(STREAM_TYPES))
    if bad:
        raise ConfigError(f"{p}: topics.{bad[0]}: unknown stream (expected one of {', '.join(STREAM_TYPES)})")
    return m


@dataclass
class _Acc:
    """Accumulates one stream: integer stamps and rows."""

    sec: list[int] = field(default_factory=list)
    nsec: list[int] = field(default_factory=list)
    rows: list[Any] = field(default_factory=list)


def _stamp(msg: Any) -> tuple[int, int]:
    s = msg.header.stamp
    return int(s.sec), int(s.nanosec)


@mission_errors
def read_rosbag(
    path: str | Path,
    *,
    ros_map: RosbagMap | str | Path | None = None,
    image_dir: str | Path | None = None,
    name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[MissionBundle, ImportReport]:
    """Read a ROS1/ROS2 bag into a :class:`~auvnav.types.MissionBundle`.

    Parameters
    ----------
    path : str or Path
        A ROS1 ``.bag`` file or a ROS2 bag folder (sqlite3 or MCAP).
    ros_map : RosbagMap or path, optional
        Topic per stream and conventions; needed only where a type appears on several topics.
    image_dir : str or Path, optional
        Folder into which camera images are written (``camera.files`` are relative to it); without it the
        images are decoded and kept in memory.
    name : str, optional
        Mission name (default: the map's name, else the bag's stem).
    progress : callable, optional
        ``progress(done, total)`` called every 200 messages (for a progress bar).

    Returns
    -------
    bundle : MissionBundle
    report : ImportReport
        Counts kept and dropped per stream with reasons, topics used and ignored.

    Raises
    ------
    DataError
        Not a readable bag, an ambiguous type without a map, a map topic that is absent, a bad message.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    m = RosbagMap() if ros_map is None else ros_map if isinstance(ros_map, RosbagMap) else load_rosbag_map(ros_map)
    if not path.exists():
        raise DataError(f"{path}: bag not found")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as exc:  # rosbags raises its own error family for corrupt or foreign files
        raise DataError(f"{path}: not a readable ROS bag ({type(exc).__name__}: {exc})".replace("\n", " ")) from None
    try:
        return _read(reader, path, m, image_dir, name, progress)
    finally:
        reader.close()


def _choose(reader: Any, path: Path, m: RosbagMap) -> dict[str, list[Any]]:
    chosen: dict[str, list[Any]] = {}
    for stream, types in STREAM_TYPES.items():
        if stream in m.topics:
            conns = [c for c in reader.connections if c.topic == m.topics[stream]]
            if not conns:
                have = ", ".join(sorted({c.topic for c in reader.connections}))
                raise DataError(f"{path}: map topic {m.topics[stream]!r} for {stream} is not in the bag ({have})")
            if conns[0].msgtype not in types:
                raise DataError(
                    f"{path}: topic {conns[0].topic!r} has type {conns[0].msgtype}, expected {' or '.join(types)} "
                    f"for {stream}"
                )
        else:
            conns = [c for c in reader.connections if c.msgtype in types]
            topics = sorted({c.topic for c in conns})
            if len(topics) > 1:
                raise DataError(
                    f"{path}: {len(topics)} topics could feed {stream} ({', '.join(topics)}); "
                    f"name one in a map ([topics] {stream} = ...)"
                )
        if conns:
            chosen[stream] = conns
    return chosen


def _read(
    reader: Any,
    path: Path,
    m: RosbagMap,
    image_dir: str | Path | None,
    name: str | None,
    progress: Callable[[int, int], None] | None,
) -> tuple[MissionBundle, ImportReport]:
    chosen = _choose(reader, path, m)
    used = {c.id for conns in chosen.values() for c in conns}
    ignored = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections if c.id not in used})
    acc: dict[str, _Acc] = {k: _Acc() for k in chosen if k != "sonar"}
    dropped: dict[str, dict[str, int]] = {}
    notes: list[str] = []
    cam_info: Any = None
    img_root = None if image_dir is None else Path(image_dir)
    if img_root is not None:
        img_root.mkdir(parents=True, exist_ok=True)

    def drop(stream: str, why: str) -> None:
        d = dropped.setdefault(stream, {})
        d[why] = d.get(why, 0) + 1

    by_conn = {c.id: k for k, conns in chosen.items() if k != "sonar" for c in conns}
    conns = [c for k, cs in chosen.items() if k != "sonar" for c in cs]
    total = sum(c.msgcount for c in conns)
    done = 0
    for conn, _t_bag, raw in reader.messages(connections=conns) if conns else ():
        done += 1
        if progress is not None and done % 200 == 0:
            progress(done, total)
        stream = by_conn[conn.id]
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception as exc:  # a corrupt message body
            drop(stream, f"cannot deserialize ({type(exc).__name__})")
            continue
        if stream == "camera_info":
            if cam_info is None:
                cam_info = msg
            continue
        a = acc[stream]
        sec, nsec = _stamp(msg)
        if stream == "imu":
            w, f, q = msg.angular_velocity, msg.linear_acceleration, msg.orientation
            has_q = float(np.asarray(msg.orientation_covariance, dtype=np.float64).ravel()[0]) != -1.0
            qv = (q.x, q.y, q.z, q.w) if has_q else (math.nan,) * 4
            row: Any = (w.x, w.y, w.z, f.x, f.y, f.z, *qv)
        elif stream == "depth":
            row = (msg.fluid_pressure,)
        elif stream == "dvl":
            v, cov = msg.twist.twist.linear, np.asarray(msg.twist.covariance, dtype=np.float64)
            row = (v.x, v.y, v.z, cov[0], cov[7], cov[14])
        elif stream == "reference":
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            row = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        else:  # camera
            row = _image(msg, conn.msgtype, img_root, len(a.rows), sec, nsec)
            if isinstance(row, str) and row.startswith("!"):
                drop("camera", row[1:])
                continue
        if stream in ("imu", "depth", "reference") and not all(math.isfinite(x) for x in row[:6]):
            drop(stream, "non-finite values")
            continue
        a.sec.append(sec)
        a.nsec.append(nsec)
        a.rows.append(row)

    sonar = None
    sonar_report = None
    if "sonar" in chosen:
        try:
            from .micron import read_micron_bag
        except ImportError:  # pragma: no cover - the sonar engineer's module is part of the package
            raise DataError(f"{path}: ScanLine topics need auvnav.io.micron, which is not installed") from None
        sonar, sonar_report = read_micron_bag(path, topic=chosen["sonar"][0].topic)

    # common time origin (whole second at or before the earliest stamp), integer arithmetic
    firsts = [min(s for s in a.sec) for a in acc.values() if a.sec]
    if sonar is not None:
        firsts.append(math.floor(sonar_report.t_first_unix_s))  # type: ignore[union-attr]
    if not firsts:
        raise DataError(
            f"{path}: no message of a supported type ({', '.join(t for v in STREAM_TYPES.values() for t in v)})"
        )
    t0 = min(firsts)

    def times(a: _Acc) -> F64:
        ns = (np.array(a.sec, dtype=np.int64) - t0) * 1_000_000_000 + np.array(a.nsec, dtype=np.int64)
        return ns.astype(np.float64) / 1e9

    streams: dict[str, Any] = {}
    specs: dict[str, Any] = {}
    kept: dict[str, int] = {}
    mounts = m.mounts

    def offset(stream: str) -> float:
        # a mount's time offset puts the stream on the vehicle clock: a bundle in memory is on it (as read_bundle)
        return float(mounts.get(stream, Mount()).time_offset_s)

    def ordered(stream: str) -> tuple[F64, list[Any]]:
        a = acc[stream]
        t = times(a) + offset(stream)
        order = np.argsort(t, kind="stable")
        t, rows = t[order], [a.rows[i] for i in order]
        keep = np.ones(len(t), dtype=bool)
        keep[1:] = np.diff(t) > 0
        n_dup = int((~keep).sum())
        if n_dup:
            dropped.setdefault(stream, {})["duplicate header stamp"] = n_dup
        if np.any(order != np.arange(len(order))):
            notes.append(f"{stream}: messages out of stamp order were sorted")
        return t[keep], [r for r, k in zip(rows, keep, strict=True) if k]

    def build(stream: str, make: Callable[[], Any]) -> Any:
        try:
            return make()
        except DataError as exc:
            topic = chosen[stream][0].topic
            raise DataError(f"{path}: topic {topic}: {exc}", index=exc.index, field=exc.field) from None

    if acc.get("imu") and acc["imu"].rows:
        t, rows = ordered("imu")
        r = np.array(rows, dtype=np.float64).reshape(-1, 10)
        sign = _FLU_TO_FRD if m.imu_axes == "flu" else np.ones(3)
        streams["imu"] = build("imu", lambda: ImuSamples(t, r[:, :3] * sign, r[:, 3:6] * sign))
        specs["imu"] = ImuSpec(rate_hz=_rate(t), mount=mounts.get("imu", Mount()))
        kept["imu"] = len(t)
        notes.append(f"imu: {m.imu_axes.upper()} axes" + (" -> FRD as (x, -y, -z)" if m.imu_axes == "flu" else ""))
        q = r[:, 6:]
        qn = np.linalg.norm(q, axis=1)
        has_q = np.isfinite(qn) & (np.abs(qn - 1.0) < 1e-3)
        if has_q.any():
            # REP-145: orientation of the FLU body in an ENU world -> R_nb = R_ned_enu R_enu_flu R_flu_frd
            rot = Rotation.from_quat(q[has_q])
            att = _R_NED_ENU * rot * _R_FLU_FRD if m.imu_axes == "flu" else rot
            rpy = att.as_euler("ZYX")[:, ::-1]
            t_att = t[has_q] - offset("imu") + offset("attitude")
            streams["attitude"] = build("imu", lambda: AttitudeSamples(t_att, rpy))
            specs["attitude"] = AttitudeSpec(rate_hz=_rate(t[has_q]), mount=mounts.get("attitude", Mount()))
            kept["attitude (Imu orientation)"] = int(has_q.sum())
            if (~has_q).any():
                dropped["attitude"] = {"Imu orientation absent (covariance[0] = -1) or not unit": int((~has_q).sum())}
    if acc.get("depth") and acc["depth"].rows:
        t, rows = ordered("depth")
        p = np.array(rows, dtype=np.float64).reshape(-1)
        d = (p - m.pressure_offset_pa) / (m.water_density_kg_m3 * G0)
        streams["depth"] = build("depth", lambda: DepthSamples(t, d))
        specs["depth"] = DepthSpec(rate_hz=_rate(t), mount=mounts.get("depth", Mount()))
        kept["depth"] = len(t)
        notes.append(
            f"depth = (p - {m.pressure_offset_pa:g} Pa) / ({m.water_density_kg_m3:g} kg/m^3 * g0) from FluidPressure"
        )
    if acc.get("dvl") and acc["dvl"].rows:
        t, rows = ordered("dvl")
        r = np.array(rows, dtype=np.float64).reshape(-1, 6)
        valid = np.isfinite(r[:, :3]) & ~(r[:, 3:] < 0)
        n_bad = int((~valid.all(axis=1)).sum())
        if n_bad:
            dropped.setdefault("dvl (axes marked invalid)", {})["negative variance or non-finite"] = n_bad
        vel = np.where(valid, r[:, :3], np.nan)
        streams["dvl"] = build("dvl", lambda: DvlSamples(t, vel, valid))
        specs["dvl"] = DvlSpec(rate_hz=_rate(t), mount=mounts.get("dvl", Mount()))
        kept["dvl"] = len(t)
    if acc.get("reference") and acc["reference"].rows:
        t, rows = ordered("reference")
        r = np.array(rows, dtype=np.float64).reshape(-1, 7)
        pos, quat = r[:, :3], r[:, 3:]
        qn = np.linalg.norm(quat, axis=1)
        att = None
        if np.all(np.isfinite(qn)) and np.all(np.abs(qn - 1.0) < 1e-3):
            rot = Rotation.from_quat(quat)
            att = _R_NED_ENU * rot * _R_FLU_FRD if m.odometry_frames == "enu" else rot
        else:
            notes.append("reference: orientation quaternions not unit: attitude not imported")
        if m.odometry_frames == "enu":
            pos = np.column_stack([pos[:, 1], pos[:, 0], -pos[:, 2]])
        streams["reference"] = build("reference", lambda: Trajectory(t, pos, att=att, name="reference"))
        specs["reference"] = {}
        kept["reference"] = len(t)
        notes.append(
            f"reference: Odometry pose, {m.odometry_frames.upper()} world"
            + (" -> NED" if m.odometry_frames == "enu" else "")
        )
    if acc.get("camera") and acc["camera"].rows:
        t, rows = ordered("camera")
        if img_root is not None:
            cam = build("camera", lambda: CameraFrames(t, files=tuple(rows), root=img_root))
            first = _imread(img_root / rows[0])
        else:
            cam = build("camera", lambda: CameraFrames(t, images=np.stack(rows)))
            first = rows[0]
        streams["camera"] = cam
        try:
            specs["camera"] = _camera_spec(cam_info, first, t, mounts.get("camera", Mount()), notes)
        except ValidationError as exc:
            err = exc.errors()[0]
            raise DataError(
                f"{path}: topic {chosen['camera'][0].topic}: camera {'.'.join(map(str, err['loc']))}: {err['msg']}"
            ) from None
        kept["camera"] = len(t)
    if sonar is not None:
        sp = SonarPings(
            sonar.t - t0 + offset("sonar"), sonar.angle, sonar.bins, sonar.n_bins, sonar.range0, sonar.bin_size
        )
        streams["sonar"] = sp
        step = float(np.median(np.abs(np.diff(np.unwrap(sp.angle))))) if len(sp) > 1 else math.radians(1.8)
        specs["sonar"] = SonarSpec(
            max_range_m=round(float(np.median(sp.max_range)), 6),
            n_bins=int(sonar_report.n_bins),  # type: ignore[union-attr]
            step_deg=round(math.degrees(step), 3) if step > 0 else 1.8,
            sector_deg=360.0,
            mount=mounts.get("sonar", Mount()),
        )
        kept["sonar"] = len(sp)
        if sonar_report.n_dropped:  # type: ignore[union-attr]
            dropped["sonar"] = {"ScanLine messages dropped by read_micron_bag": int(sonar_report.n_dropped)}  # type: ignore[union-attr]
        notes.append(sonar_report.summary())  # type: ignore[union-attr]
    if ignored:
        notes.append("topics not imported: " + ", ".join(ignored))
    if not streams:
        raise DataError(f"{path}: no message of a supported type")
    meta = MissionMeta(
        mission=MissionInfo(
            name=name or (m.name if m.name != "rosbag" else path.stem),
            description=m.description,
            start_unix_s=float(t0),
            source=f"rosbag:{path}",
        ),
        **specs,
    )
    bundle = MissionBundle(meta=meta, **streams)
    report = ImportReport(
        source="rosbag",
        files={"bag": str(path)},
        kept=kept,
        dropped=dropped,
        notes=tuple(notes),
        settings={"topics": {k: v[0].topic for k, v in chosen.items()}, "start_unix_s": t0},
    )
    return bundle, report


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
