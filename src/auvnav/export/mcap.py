"""A run as a Foxglove MCAP recording: JSON messages under Foxglove's schema names, so Foxglove shows them natively.

Every channel uses message encoding ``json`` and a ``jsonschema`` schema named after the Foxglove schema it
follows (``foxglove.PoseInFrame`` ...); the schema text is written here from the field lists of Foxglove's
published message schemas (bytes fields are base64 strings in JSON, as Foxglove expects). Frame ``ned`` is the
navigation frame ``n`` (x north, y east, z down). Channels:

* ``/<estimator>/pose`` (``foxglove.PoseInFrame``): position and ``R_nb`` of every estimator and the truth;
* ``/<estimator>/covariance`` (``foxglove.SceneUpdate``): the 3-sigma position ellipsoid (a sphere primitive
  rotated onto the covariance's eigenvectors, sized ``2 * 3 * sqrt(eigenvalue)`` per axis);
* ``/<estimator>/fix`` (``foxglove.LocationFix``): latitude/longitude/height with the ENU position covariance,
  when the run is georeferenced; the map's part, so a diverged estimator
  (:func:`~auvnav.export.tracks.diverged_tracks`: the INS-only baseline, one that leaves the mission area) has
  none unless ``include_diverged``, as in the GeoJSON/KML, and a metadata record :data:`LEFT_OUT_METADATA`
  names them with why (their poses and covariances stay); a run whose north is its start heading has no
  ``/fix`` channel and a metadata record :data:`HEADING_METADATA` says so;
* ``/sonar/ping`` (``foxglove.LaserScan``): each ping as a one-beam scan (``ranges`` the bin ranges, m,
  ``intensities`` the echoes) in frame ``sonar`` at its head angle;
* ``/camera/image`` (``foxglove.CompressedImage``): the camera files as recorded (PNG/JPEG bytes);
* ``/map/<name>`` (``foxglove.Grid``): the run's north-up maps (``maps/*.tif``) as float32 grids in ``ned``;
* ``/tf`` (``foxglove.FrameTransform``): ``ned`` -> ``base_link`` at every pose of the run's primary estimate
  (``run.json`` ``primary``: the smoothed track when the run smoothed, else the fused, the track of
  ``trajectory.csv`` and of the maps; ``fused`` in a folder written before run.json named it,
  :func:`~auvnav.eval.run_primary`) (translation ``p_n``, rotation ``R_nb``), and, from the bundle's
  ``mission.toml``, the static ``base_link`` -> ``sonar`` / ``camera`` mountings (lever arm ``r_bs_b``, rotation
  ``R_bs``) at the first pose's time, so that Foxglove's 3D panel places the pings (a ping's ``start_angle`` turns
  about the ``sonar`` frame's z axis) and the camera in ``ned``. A metadata record :data:`TF_METADATA` names the
  estimate.

Log times are Unix nanoseconds when the start time is known, else mission time from 0.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_write_bytes
from ..errors import DataError
from ..eval import epoch_ns
from ..io import read_json_object
from ..types import Trajectory
from ..types.georef import Georef
from .tracks import diverged_tracks

__all__ = [
    "BODY_FRAME",
    "HEADING_METADATA",
    "LEFT_OUT_METADATA",
    "SCHEMAS",
    "TF_METADATA",
    "tf_source",
    "read_mcap_messages",
    "read_mcap_metadata",
    "write_run_mcap",
]

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in ("r", "g", "b", "a")}}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_NUMS = {"type": "array", "items": {"type": "number"}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": _POSE,
    },
    "foxglove.LocationFix": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": {"type": "number"},
        "longitude": {"type": "number"},
        "altitude": {"type": "number"},
        "position_covariance": {**_NUMS, "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"type": "integer"},
    },
    "foxglove.SceneUpdate": {
        "deletions": {"type": "array"},
        "entities": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": _TIME,
                    "frame_locked": {"type": "boolean"},
                    "spheres": {
                        "type": "array",
                        "items": {
                            "type": "object",
                            "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR},
                        },
                    },
                },
            },
        },
    },
    "foxglove.LaserScan": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": _POSE,
        "start_angle": {"type": "number"},
        "end_angle": {"type": "number"},
        "ranges": _NUMS,
        "intensities": _NUMS,
    },
    "foxglove.FrameTransform": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VEC3,
        "rotation": _QUAT,
    },
    "foxglove.CompressedImage": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "data": _BYTES,
        "format": {"type": "string"},
    },
    "foxglove.Grid": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": _POSE,
        "column_count": {"type": "integer"},
        "cell_size": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}},
        "row_stride": {"type": "integer"},
        "cell_stride": {"type": "integer"},
        "fields": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "name": {"type": "string"},
                    "offset": {"type": "integer"},
                    "type": {"type": "integer"},
                },
            },
        },
        "data": _BYTES,
    },
}
"""JSON Schemas (property lists) of the Foxglove messages written."""

_FLOAT32 = 7  # foxglove.NumericType.FLOAT32
_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _schema_bytes(name: str) -> bytes:
    return json.dumps({"title": name, "type": "object", "properties": SCHEMAS[name]}).encode()


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _pose(p: NDArray, q_xyzw: NDArray) -> dict[str, Any]:
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": float(q_xyzw[0]), "y": float(q_xyzw[1]), "z": float(q_xyzw[2]), "w": float(q_xyzw[3])},
    }


BODY_FRAME = "base_link"
"""The MCAP's frame of the vehicle body ``b`` (x forward, y starboard, z down), child of ``ned`` on ``/tf``."""
LEFT_OUT_METADATA = "auvnav.left_out"
"""The MCAP metadata record naming the estimators without a ``/fix`` channel as diverged: ``{name: reason}``."""
HEADING_METADATA = "auvnav.heading"
"""The MCAP metadata record of a run whose ``ned`` north is its start heading (``run.json`` ``heading_reference``
``start``: no compass, AHRS yaw or position fix was fused): ``{"heading_reference": "start", "note": ...}``."""
TF_METADATA = "auvnav.tf"
"""The MCAP metadata record naming the estimate whose poses give ``ned`` -> :data:`BODY_FRAME` on ``/tf``:
``{"source": name, "note": ...}`` (:func:`tf_source`)."""


def tf_source(run_dir: str | Path, tracks: dict[str, Trajectory], info: Mapping[str, Any] | None = None) -> str | None:
    """The estimate of ``tracks`` whose poses ``/tf`` carries: the run folder's primary one
    (:func:`auvnav.eval.run_primary`: ``run.json`` ``primary``, else ``fused`` in an older folder), when it has an
    attitude; None otherwise (no ``/tf`` is written). ``info``: the folder's ``run.json`` when already read
    (:func:`run_info`)."""
    from ..eval import run_primary

    info = run_info(run_dir) if info is None else info
    name = run_primary(info, (n for n in tracks if n not in ("truth", "reference")))
    return name if name is not None and tracks[name].att is not None else None


def _tf_note(run_dir: Path, info: Mapping[str, Any], name: str) -> str:
    """Why ``/tf`` carries ``name``'s poses, for the :data:`TF_METADATA` record (``info``: ``run.json``)."""
    if info.get("primary") == name:
        if "placed_with" not in info and name != "fused" and (run_dir / "maps" / "sonar_map.tif").exists():
            # written after run.json named the primary and before the sonar map followed it
            return (
                f"{name}: the run's primary estimate (run.json primary), the track of trajectory.csv; this run's sonar "
                "map predates run.json placed_with and was placed with the fused track"
            )
        return f"{name}: the run's primary estimate (run.json primary), the track of trajectory.csv and the maps"
    if "primary" not in info:
        why = "its trajectory.csv and maps were the fused track's" if name == "fused" else "it has no fused track"
        return f"{name}: the run folder predates run.json primary, and {why}"
    return f"{name}: the run's primary estimate ({info['primary']!r}, run.json) is not among the exported tracks"


def _transform(stamp: int, parent: str, child: str, p: NDArray, q_xyzw: NDArray) -> dict[str, Any]:
    pose = _pose(p, q_xyzw)
    return {
        "timestamp": _stamp(stamp),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": pose["position"],
        "rotation": pose["orientation"],
    }


class _Out:
    def __init__(self, writer: Any) -> None:
        self.w = writer
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.count = 0

    def send(self, topic: str, schema: str, ns: int, msg: dict[str, Any]) -> None:
        if schema not in self.schemas:
            self.schemas[schema] = self.w.register_schema(schema, "jsonschema", _schema_bytes(schema))
        if topic not in self.channels:
            self.channels[topic] = self.w.register_channel(topic, "json", self.schemas[schema])
        data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
        self.w.add_message(self.channels[topic], log_time=ns, data=data, publish_time=ns)
        self.count += 1


def _ellipsoids(cov: NDArray) -> tuple[NDArray, NDArray]:
    """Rotation quaternions (N, 4, xyzw) onto the eigenvectors and the 3-sigma full axis lengths (N, 3) of
    covariances (N, 3, 3), all at once (one eigen-decomposition and one rotation conversion per track)."""
    from scipy.spatial.transform import Rotation

    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    flip = np.linalg.det(V) < 0
    V[flip, :, 0] = -V[flip, :, 0]
    return Rotation.from_matrix(V).as_quat(), 6.0 * np.sqrt(np.clip(w, 0.0, None))


def write_run_mcap(
    run_dir: str | Path,
    path: str | Path,
    *,
    tracks: dict[str, Trajectory],
    georef: Georef,
    bundle: str | Path | None = None,
    max_images: int = 600,
    max_pings: int = 200_000,
    include_diverged: bool = False,
) -> Path:
    """Write a run folder (its tracks, maps and, from its bundle, sonar pings and camera images) as MCAP.

    Parameters
    ----------
    run_dir : str or Path
        The run folder (``maps/*.tif``; ``run.json``'s ``bundle`` is the default ``bundle``).
    path : str or Path
        The ``.mcap`` file (written atomically).
    tracks : dict of str to Trajectory
        The estimators (and truth) to write.
    georef : Georef
    bundle : str or Path, optional
        The mission bundle with the sonar and camera streams; without one (or a missing one) those channels
        are left out.
    max_images, max_pings : int
        At most this many camera images / sonar pings, evenly spaced.
    include_diverged : bool
        Give the diverged estimators (:func:`~auvnav.export.tracks.diverged_tracks`) a ``/fix`` channel too; by
        default they have none and the :data:`LEFT_OUT_METADATA` record names them (as the GeoJSON/KML leave
        them out). Their poses and covariances are written either way.

    Returns
    -------
    Path
    """
    from io import BytesIO

    from mcap.writer import Writer

    run_dir = Path(run_dir)
    t_all = np.concatenate([tr.t for tr in tracks.values()]) if tracks else np.zeros(1)
    unix0 = georef.start_unix_s
    shift = float(unix0) if unix0 is not None else -min(0.0, float(t_all.min()))

    def ns(t: float) -> int:
        return int(epoch_ns(t, shift))  # exact to the nanosecond: no float64 noise of t + start_unix_s

    buf = BytesIO()
    w = Writer(buf)
    w.start(profile="", library="auvnav")
    out = _Out(w)
    left = {} if include_diverged or not georef.geodetic else diverged_tracks(tracks)
    if left:
        w.add_metadata(LEFT_OUT_METADATA, dict(left))
    info = run_info(run_dir)
    if info.get("heading_reference") == "start":
        from .tracks import START_HEADING_NOTE

        w.add_metadata(HEADING_METADATA, {"heading_reference": "start", "note": START_HEADING_NOTE})
    for name, tr in tracks.items():
        q = tr.att.as_quat() if tr.att is not None else np.tile([0.0, 0.0, 0.0, 1.0], (len(tr), 1))
        geo = georef.ned_to_geodetic(tr.pos_n) if georef.geodetic and name not in left else None
        ell = _ellipsoids(tr.pos_cov_n) if tr.pos_cov_n is not None else None
        stamps = epoch_ns(tr.t, shift).tolist()
        if geo is not None:  # NED covariance -> ENU (swap north/east, negate down), row-major
            P = tr.pos_cov_n if tr.pos_cov_n is not None else np.zeros((len(tr), 3, 3))
            cov_enu = (_NED_TO_ENU @ P @ _NED_TO_ENU.T).reshape(len(tr), 9).tolist()
        for k in range(len(tr)):
            stamp = stamps[k]
            out.send(
                f"/{name}/pose",
                "foxglove.PoseInFrame",
                stamp,
                {"timestamp": _stamp(stamp), "frame_id": "ned", "pose": _pose(tr.pos_n[k], q[k])},
            )
            if ell is not None:
                qe, size = ell[0][k], ell[1][k]
                sphere = {
                    "pose": _pose(tr.pos_n[k], qe),
                    "size": {"x": float(size[0]), "y": float(size[1]), "z": float(size[2])},
                    "color": {"r": 1.0, "g": 0.3, "b": 0.2, "a": 0.35},
                }
                ent = {
                    "timestamp": _stamp(stamp),
                    "frame_id": "ned",
                    "id": f"{name}-3sigma",
                    "lifetime": _stamp(0),
                    "frame_locked": False,
                    "spheres": [sphere],
                }
                out.send(f"/{name}/covariance", "foxglove.SceneUpdate", stamp, {"deletions": [], "entities": [ent]})
            if geo is not None:
                fix = {
                    "timestamp": _stamp(stamp),
                    "frame_id": "ned",
                    "latitude": float(geo[0][k]),
                    "longitude": float(geo[1][k]),
                    "altitude": float(geo[2][k]),
                    "position_covariance": cov_enu[k],
                    "position_covariance_type": 3 if tr.pos_cov_n is not None else 0,
                }
                out.send(f"/{name}/fix", "foxglove.LocationFix", stamp, fix)
    tf_name = tf_source(run_dir, tracks, info)
    body = tracks[tf_name] if tf_name is not None else None
    if tf_name is not None:
        w.add_metadata(TF_METADATA, {"source": tf_name, "note": _tf_note(run_dir, info, tf_name)})
    if body is not None:
        qb = body.att.as_quat()
        for stamp, p, q in zip(epoch_ns(body.t, shift).tolist(), body.pos_n, qb, strict=True):
            out.send("/tf", "foxglove.FrameTransform", stamp, _transform(stamp, "ned", BODY_FRAME, p, q))
    t_map = ns(float(t_all.min()))
    maps = sorted((run_dir / "maps").glob("*.tif")) if (run_dir / "maps").is_dir() else []
    for tif in maps:
        from .rasters import read_geotiff

        bands, _, tr_aff, _ = read_geotiff(tif)
        if bands.shape[0] != 1:
            grid = bands.mean(axis=0)
        else:
            grid = bands[0]
        south_up = np.asarray(grid[::-1], dtype=np.float32)  # row = north index from the south edge
        h, wd = south_up.shape
        cell = float(tr_aff.a)
        north_min = float(tr_aff.f) - h * cell
        # Grid cells: x (columns) along ned x = north, y (rows) along ned y = east
        data = np.ascontiguousarray(south_up.T)
        out.send(
            f"/map/{tif.stem}",
            "foxglove.Grid",
            t_map,
            {
                "timestamp": _stamp(t_map),
                "frame_id": "ned",
                "pose": _pose(np.array([north_min, float(tr_aff.c), 0.0]), np.array([0.0, 0.0, 0.0, 1.0])),
                "column_count": int(h),
                "cell_size": {"x": cell, "y": cell},
                "row_stride": int(h * 4),
                "cell_stride": 4,
                "fields": [{"name": "intensity", "offset": 0, "type": _FLOAT32}],
                "data": base64.b64encode(data.astype("<f4").tobytes()).decode("ascii"),
            },
        )
        del wd
    bpath = _bundle_path(run_dir, bundle)
    if bpath is not None:
        from ..io import read_bundle

        b = read_bundle(bpath, streams=("sonar", "camera"))
        if body is not None:  # the static mountings, at the first pose: the pings' and images' frames in ned
            t_tf = int(epoch_ns(body.t[:1], shift)[0])
            for frame, spec, stream in (("sonar", b.meta.sonar, b.sonar), ("camera", b.meta.camera, b.camera)):
                if spec is not None and stream is not None:
                    m = spec.mount
                    msg = _transform(t_tf, BODY_FRAME, frame, m.r_b, m.R_bs.as_quat())
                    out.send("/tf", "foxglove.FrameTransform", t_tf, msg)
        if b.sonar is not None:
            s = b.sonar
            for k in np.unique(np.linspace(0, len(s.t) - 1, min(len(s.t), max_pings)).round().astype(int)):
                nb = int(s.n_bins[k])
                stamp = ns(s.t[k])
                out.send(
                    "/sonar/ping",
                    "foxglove.LaserScan",
                    stamp,
                    {
                        "timestamp": _stamp(stamp),
                        "frame_id": "sonar",
                        "pose": _IDENTITY,
                        "start_angle": float(s.angle[k]),
                        "end_angle": float(s.angle[k]),
                        "ranges": (s.range0[k] + s.bin_size[k] * np.arange(nb)).round(4).tolist(),
                        "intensities": np.asarray(s.bins[k, :nb], dtype=np.float64).round(3).tolist(),
                    },
                )
        if b.camera is not None and b.camera.files:
            c = b.camera
            for k in np.unique(np.linspace(0, len(c.t) - 1, min(len(c.t), max_images)).round().astype(int)):
                f = c.path(int(k))
                fmt = f.suffix.lower().lstrip(".").replace("jpg", "jpeg")
                stamp = ns(c.t[k])
                out.send(
                    "/camera/image",
                    "foxglove.CompressedImage",
                    stamp,
                    {
                        "timestamp": _stamp(stamp),
                        "frame_id": "camera",
                        "data": base64.b64encode(f.read_bytes()).decode("ascii"),
                        "format": fmt,
                    },
                )
    w.finish()
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def run_info(run_dir: str | Path) -> dict[str, Any]:
    """A run folder's ``run.json`` as a dict (empty when the folder has none).

    Raises
    ------
    DataError
        ``run.json`` is not valid JSON, or not a JSON object.
    """
    return read_json_object(Path(run_dir) / "run.json") or {}


def _bundle_path(run_dir: Path, bundle: str | Path | None) -> Path | None:
    """The mission bundle a run was made from: ``bundle`` (checked), else the one ``run.json`` names, else the demo
    layout's ``RUN/bundle``; None when none is found.

    ``run.json`` keeps the bundle path resolved (``bundle_abs``) and as it was given to ``auvnav run``
    (``bundle``, relative to the folder it ran in): the resolved one is looked for first, then the given one as is
    and beside the run folder (run folders written before ``bundle_abs`` existed). A bundle whose mission is not
    the run's (``run.json`` ``mission``) is never taken for it: given as ``bundle``, it is refused.
    """
    info = run_info(run_dir)
    mission = info.get("mission")
    if bundle is not None:
        p = Path(bundle)
        if not (p / "mission.toml").exists():
            raise DataError(f"{p}: --bundle is not a mission bundle (no mission.toml)")
        name = _mission_of(p)
        if isinstance(mission, str) and name != mission:
            raise DataError(
                f"{p}: --bundle holds mission {name!r}, but {run_dir} is a run of {mission!r} (run.json); "
                "pass the bundle the run was made from"
            )
        return p
    named = info.get("bundle")
    found = []
    resolved = info.get("bundle_abs")
    if isinstance(resolved, str) and resolved:
        found.append(Path(resolved))
    if isinstance(named, str) and named:
        found.append(Path(named))
        if not Path(named).is_absolute():
            found.append(run_dir.parent / named)  # `auvnav run B --out R` in one folder, exported from another
    found.append(run_dir / "bundle")  # auvnav demo's layout
    for p in found:
        if (p / "mission.toml").exists() and (not isinstance(mission, str) or _mission_of(p) == mission):
            return p
    return None


def _mission_of(bundle: Path) -> str | None:
    """The mission name in a bundle's mission.toml, or None when it cannot be read."""
    from ..errors import AuvnavError
    from ..io import read_meta

    try:
        return read_meta(bundle).mission.name
    except AuvnavError:
        return None


def read_mcap_messages(path: str | Path) -> list[tuple[str, str, int, dict[str, Any]]]:
    """Every message of an MCAP file: (topic, schema name, log time ns, decoded JSON), in log-time order."""
    from mcap.reader import make_reader

    out = []
    try:
        with open(path, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
                out.append((channel.topic, schema.name if schema else "", message.log_time, json.loads(message.data)))
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a readable MCAP file ({exc})") from None
    return out


def read_mcap_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record of an MCAP file: ``{name: {key: value}}`` (a later record of a name wins)."""
    from mcap.reader import make_reader

    out: dict[str, dict[str, str]] = {}
    try:
        with open(path, "rb") as f:
            for rec in make_reader(f).iter_metadata():
                out[rec.name] = dict(rec.metadata)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a readable MCAP file ({exc})") from None
    return out
