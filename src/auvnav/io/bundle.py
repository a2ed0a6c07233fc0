"""The mission bundle on disk: one folder, ``mission.toml`` plus one file per stream (see docs/mission-format.md).

Reading validates everything (header, every line, finite values, strictly increasing time, plausible units,
files present, shapes agreeing) and fails with one :class:`~auvnav.errors.DataError` whose message names the file
and line (or array/key). Writing is atomic: the bundle is built in a temporary folder beside the target and
renamed into place only when complete, so an interrupted or failed write leaves nothing half-written.

Time offsets: each sensor's ``mount.time_offset_s`` in ``mission.toml`` is *added* to the times stored in its file
on reading (files keep the sensor's own stamps; a :class:`~auvnav.types.MissionBundle` in memory is on the vehicle
clock) and subtracted again on writing, so ``read_bundle(write_bundle(b))`` gives back ``b``.
"""

from __future__ import annotations

import logging
import shutil
import tomllib
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path, PurePosixPath
from types import TracebackType
from typing import Any

import numpy as np
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from ..errors import DataError, OutputError
from ..outputs import output_dir
from ..types import (
    AltimeterSamples,
    AttitudeSamples,
    CameraFrames,
    DepthSamples,
    DvlSamples,
    HeadingSamples,
    ImuSamples,
    MissionBundle,
    MissionMeta,
    PositionFixes,
    SonarPings,
    Trajectory,
)
from ..types.mission import _Sensor
from ._files import inside, npz_headers, read_input_bytes
from .tables import Column, format_table, read_table
from .tomlw import dumps_toml

__all__ = [
    "CAMERA_DIR",
    "DEFAULT_FILES",
    "MISSION_FILE",
    "SCHEMAS",
    "BundleWriter",
    "read_bundle",
    "read_meta",
    "stream_file",
    "write_bundle",
]

log = logging.getLogger(__name__)

MAX_MISSION_BYTES = 1 << 20
"""A mission.toml larger than this (1 MiB) is refused: it is a description, not data."""

MISSION_FILE = "mission.toml"
CAMERA_DIR = "camera"
"""Folder (inside the bundle) that holds the camera images; ``camera.csv`` names files relative to it."""

DEFAULT_FILES: dict[str, str] = {
    "imu": "imu.csv",
    "dvl": "dvl.csv",
    "depth": "depth.csv",
    "heading": "heading.csv",
    "attitude": "attitude.csv",
    "altimeter": "altimeter.csv",
    "position": "position.csv",
    "sonar": "sonar.npz",
    "camera": "camera.csv",
    "truth": "truth.csv",
    "reference": "reference.csv",
}

_TRAJ_COLUMNS = (
    Column("t_s"),
    Column("north_m"),
    Column("east_m"),
    Column("down_m"),
    Column("roll_rad", required=False),
    Column("pitch_rad", required=False),
    Column("yaw_rad", required=False),
    Column("vel_north_m_s", required=False),
    Column("vel_east_m_s", required=False),
    Column("vel_down_m_s", required=False),
    Column("cov_nn_m2", required=False),
    Column("cov_ne_m2", required=False),
    Column("cov_nd_m2", required=False),
    Column("cov_ee_m2", required=False),
    Column("cov_ed_m2", required=False),
    Column("cov_dd_m2", required=False),
)

SCHEMAS: dict[str, tuple[Column, ...]] = {
    "imu": (
        Column("t_s"),
        Column("gyro_x_rad_s"),
        Column("gyro_y_rad_s"),
        Column("gyro_z_rad_s"),
        Column("accel_x_m_s2"),
        Column("accel_y_m_s2"),
        Column("accel_z_m_s2"),
    ),
    "dvl": (
        Column("t_s"),
        Column("vel_x_m_s", allow_nan=True),
        Column("vel_y_m_s", allow_nan=True),
        Column("vel_z_m_s", allow_nan=True),
        Column("valid_x"),
        Column("valid_y"),
        Column("valid_z"),
    ),
    "depth": (Column("t_s"), Column("depth_m")),
    "heading": (Column("t_s"), Column("yaw_rad")),
    "attitude": (Column("t_s"), Column("roll_rad"), Column("pitch_rad"), Column("yaw_rad", allow_nan=True)),
    "altimeter": (Column("t_s"), Column("altitude_m", allow_nan=True), Column("valid", required=False)),
    "position": (
        Column("t_s"),
        Column("north_m"),
        Column("east_m"),
        Column("down_m", allow_nan=True),
        Column("cov_nn_m2"),
        Column("cov_ne_m2"),
        Column("cov_nd_m2", allow_nan=True),
        Column("cov_ee_m2"),
        Column("cov_ed_m2", allow_nan=True),
        Column("cov_dd_m2", allow_nan=True),
    ),
    "camera": (Column("t_s"), Column("file", text=True)),
    "truth": _TRAJ_COLUMNS,
    "reference": _TRAJ_COLUMNS,
}
"""CSV schema of every table stream (column names carry their unit; see docs/mission-format.md)."""

_GROUPS = (
    ("roll_rad", "pitch_rad", "yaw_rad"),
    ("vel_north_m_s", "vel_east_m_s", "vel_down_m_s"),
    ("cov_nn_m2", "cov_ne_m2", "cov_nd_m2", "cov_ee_m2", "cov_ed_m2", "cov_dd_m2"),
)
_COV_IDX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

SONAR_ARRAYS = ("t", "angle", "bins", "n_bins", "range0", "bin_size")
_SONAR_REQUIRED = ("t", "angle", "bins", "bin_size")

_TYPES: dict[str, type] = {
    "imu": ImuSamples,
    "dvl": DvlSamples,
    "depth": DepthSamples,
    "heading": HeadingSamples,
    "attitude": AttitudeSamples,
    "altimeter": AltimeterSamples,
    "position": PositionFixes,
    "sonar": SonarPings,
    "camera": CameraFrames,
    "truth": Trajectory,
    "reference": Trajectory,
}


# ----------------------------------------------------------------------------------------------------- helpers


def _safe_relative(name: str, what: str) -> str:
    """A bundle-relative file name: non-empty, forward slashes, no absolute path, no ``..``."""
    p = PurePosixPath(name.replace("\\", "/"))
    if not name.strip() or p.is_absolute() or ".." in p.parts or any(c in name for c in ",\n\r"):
        raise DataError(f"{what}: file name {name!r} must be a plain relative path inside the bundle", field=what)
    return str(p)


def stream_file(meta: MissionMeta, name: str, *, label: str = MISSION_FILE) -> str | None:
    """The file (relative to the bundle root) that holds stream ``name``, or None when mission.toml has no section.

    ``label`` names the mission.toml in the error raised for an unsafe file name (absolute, ``..``, commas).
    """
    spec = getattr(meta, name)
    if spec is None:
        return None
    return _safe_relative(spec.file or DEFAULT_FILES[name], f"{label}: {name}.file")


def _offset(meta: MissionMeta, name: str) -> float:
    spec = getattr(meta, name)
    return float(spec.mount.time_offset_s) if spec is not None else 0.0


def _with_line(label: str, exc: DataError, *, header_lines: int = 1) -> DataError:
    """Prefix a dataclass error with the file, and the line when the error carries a sample index."""
    if exc.index is not None:
        line = exc.index + header_lines + 1
        return DataError(f"{label}:{line}: {exc}", index=exc.index, field=exc.field)
    return DataError(f"{label}: {exc}", field=exc.field)


def _format_validation(exc: ValidationError, label: str) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
    if err["type"] == "extra_forbidden":
        msg = "unknown key (see docs/mission-format.md for the keys of each section)"
    else:
        got = err.get("input")
        msg = err["msg"] + (f", got {got!r}" if not isinstance(got, dict) else "")
    more = f" (and {len(exc.errors()) - 1} more problems)" if len(exc.errors()) > 1 else ""
    return f"{label}: {loc}: {msg}{more}"


def _binary(label: str, a: np.ndarray, col: str) -> np.ndarray:
    bad = ~np.isin(a, (0.0, 1.0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"{label}:{i + 2}: column {col!r}: expected 0 or 1, got {float(a[i])!r}", index=i, field=col)
    return a.astype(bool)


def _group(label: str, cols: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray | None:
    present = [n for n in names if n in cols]
    if not present:
        return None
    if len(present) != len(names):
        missing = [n for n in names if n not in cols]
        raise DataError(f"{label}:1: columns {', '.join(names)} go together; missing {', '.join(missing)}")
    return np.column_stack([cols[n] for n in names])


# ----------------------------------------------------------------------------------------------------- reading


def read_meta(path: str | Path) -> MissionMeta:
    """Read and validate a ``mission.toml`` (a bundle folder or the file itself).

    Raises
    ------
    DataError
        Missing or unreadable file, invalid TOML (with its line), an unknown key or an out-of-range value (named by
        its dotted key).
    """
    path = Path(path)
    if path.is_dir():
        path = path / MISSION_FILE
    label = str(path)
    if not path.exists() and not path.is_symlink():
        raise DataError(f"{label}: not found; a mission bundle needs a {MISSION_FILE}")
    raw = read_input_bytes(path, max_bytes=MAX_MISSION_BYTES, what="TOML text file")
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (Windows editors) is accepted
    except UnicodeDecodeError as exc:
        raise DataError(f"{label}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"{label}: invalid TOML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise DataError(f"{label}: invalid TOML (arrays or tables nested too deeply)") from None
    try:
        meta = MissionMeta.model_validate(data)
    except ValidationError as exc:
        raise DataError(_format_validation(exc, label)) from None
    for name in MissionBundle.STREAMS:
        stream_file(meta, name, label=label)  # checks the file names
    return meta


def _read_csv_stream(name: str, path: Path, offset: float) -> Any:
    label = str(path)
    c = read_table(path, SCHEMAS[name], label=label)
    t = c["t_s"] + offset
    try:
        if name == "imu":
            return ImuSamples(
                t,
                np.column_stack([c["gyro_x_rad_s"], c["gyro_y_rad_s"], c["gyro_z_rad_s"]]),
                np.column_stack([c["accel_x_m_s2"], c["accel_y_m_s2"], c["accel_z_m_s2"]]),
            )
        if name == "dvl":
            valid = np.column_stack([_binary(label, c[f"valid_{a}"], f"valid_{a}") for a in "xyz"])
            vel = np.column_stack([c["vel_x_m_s"], c["vel_y_m_s"], c["vel_z_m_s"]])
            bad = ~np.isfinite(vel) & valid
            if bad.any():
                i, j = (int(v) for v in np.argwhere(bad)[0])
                raise DataError(
                    f"{label}:{i + 2}: column 'vel_{'xyz'[j]}_m_s': nan but valid_{'xyz'[j]} is 1; "
                    "a valid velocity must be a number",
                    index=i,
                )
            return DvlSamples(t, vel, valid)
        if name == "depth":
            return DepthSamples(t, c["depth_m"])
        if name == "heading":
            return HeadingSamples(t, c["yaw_rad"])
        if name == "attitude":
            return AttitudeSamples(t, np.column_stack([c["roll_rad"], c["pitch_rad"], c["yaw_rad"]]))
        if name == "altimeter":
            alt = c["altitude_m"]
            valid = _binary(label, c["valid"], "valid") if "valid" in c else np.isfinite(alt)
            bad = ~np.isfinite(alt) & valid
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DataError(f"{label}:{i + 2}: column 'altitude_m': nan but valid is 1", index=i)
            return AltimeterSamples(t, alt, valid)
        if name == "position":
            pos = np.column_stack([c["north_m"], c["east_m"], c["down_m"]])
            cov = np.empty((len(t), 3, 3))
            for k, (i, j) in enumerate(_COV_IDX):
                cov[:, i, j] = cov[:, j, i] = c[_GROUPS[2][k]]
            flat = ~np.isfinite(pos[:, 2])
            bad = ~np.isfinite(cov).all(axis=(1, 2)) & ~flat
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DataError(
                    f"{label}:{i + 2}: a fix with a down_m needs finite cov_nd_m2, cov_ed_m2, cov_dd_m2", index=i
                )
            return PositionFixes(t, pos, cov)
        if name in ("truth", "reference"):
            rpy = _group(label, c, _GROUPS[0])
            vel = _group(label, c, _GROUPS[1])
            cov6 = _group(label, c, _GROUPS[2])
            cov = None
            if cov6 is not None:
                cov = np.empty((len(t), 3, 3))
                for k, (i, j) in enumerate(_COV_IDX):
                    cov[:, i, j] = cov6[:, k]
                    cov[:, j, i] = cov6[:, k]
            att = None
            if rpy is not None:
                att = Rotation.from_euler("ZYX", rpy[:, ::-1])
            pos = np.column_stack([c["north_m"], c["east_m"], c["down_m"]])
            return Trajectory(t, pos, att=att, vel_n=vel, pos_cov_n=cov, name=name)
    except DataError as exc:
        if str(exc).startswith(label):
            raise
        raise _with_line(label, exc) from None
    raise AssertionError(name)  # pragma: no cover


def _read_camera(path: Path, offset: float, *, allow_outside: bool = False) -> CameraFrames:
    label = str(path)
    c = read_table(path, SCHEMAS["camera"], label=label)
    root = path.parent / CAMERA_DIR
    bundle_root = path.parent
    files = []
    for i, f in enumerate(c["file"]):
        try:
            f = _safe_relative(str(f), "file")
        except DataError:
            raise DataError(
                f"{label}:{i + 2}: column 'file': {f!r} must be a plain relative path inside {CAMERA_DIR}/",
                index=i,
            ) from None
        img = inside(bundle_root, Path(CAMERA_DIR) / f, label=f"{label}:{i + 2}", allow_outside=allow_outside)
        if not img.is_file():
            if img.exists():
                raise DataError(f"{label}:{i + 2}: column 'file': {img} is not a regular file (an image)", index=i)
            raise DataError(f"{label}:{i + 2}: column 'file': image {f!r} not found in {root}", index=i)
        files.append(f)
    try:
        return CameraFrames(c["t_s"] + offset, files=tuple(files), root=root)
    except DataError as exc:
        raise _with_line(label, exc) from None


def _read_sonar(path: Path, offset: float) -> SonarPings:
    label = str(path)
    npz_headers(path)  # shapes and sizes from the headers: a bomb is refused before anything is inflated
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                if k not in SONAR_ARRAYS:
                    raise DataError(f"{label}: unknown array {k!r}; expected arrays {', '.join(SONAR_ARRAYS)}")
                arrays[k] = np.asarray(z[k])
    except DataError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError, NotImplementedError) as exc:
        raise DataError(f"{label}: not a readable .npz archive ({type(exc).__name__}: {exc})") from None
    for k in _SONAR_REQUIRED:
        if k not in arrays:
            raise DataError(f"{label}: array {k!r} is missing; expected arrays {', '.join(SONAR_ARRAYS)}", field=k)
    for k, a in arrays.items():
        if a.dtype.kind not in "biuf":
            raise DataError(f"{label}: array {k!r} has dtype {a.dtype}, expected numbers", field=k)
    t = arrays["t"]
    if t.ndim != 1:
        raise DataError(f"{label}: array 't' has shape {t.shape}, expected (N,) ping times", field="t")
    n = t.shape[0]
    if n == 0:
        raise DataError(f"{label}: no pings; expected at least one", field="t")
    for k in ("angle", "n_bins", "range0", "bin_size"):
        if k in arrays and arrays[k].shape != (n,):
            if k in ("range0", "bin_size") and arrays[k].ndim == 0:
                continue
            raise DataError(
                f"{label}: array {k!r} has shape {arrays[k].shape} but 't' has {n} ping times; expected ({n},)",
                field=k,
            )
    b = arrays["bins"]
    if b.ndim != 2 or b.shape[0] != n:
        raise DataError(
            f"{label}: array 'bins' has shape {b.shape} but 't' has {n} ping times; expected ({n}, B)", field="bins"
        )
    nb = arrays.get("n_bins")
    if nb is not None and nb.dtype.kind == "f":
        if not np.all(np.isfinite(nb) & (nb == np.round(nb))):
            raise DataError(f"{label}: array 'n_bins' must hold whole numbers", field="n_bins")
        nb = nb.astype(np.int64)
    try:
        return SonarPings(
            t.astype(np.float64) + offset,
            arrays["angle"],
            b.astype(np.float32, copy=False),
            nb,
            arrays.get("range0"),
            arrays["bin_size"],
        )
    except DataError as exc:
        where = f"ping {exc.index}: " if exc.index is not None else ""
        raise DataError(f"{label}: {where}{exc}", index=exc.index, field=exc.field) from None


def read_bundle(
    path: str | Path, *, streams: Iterable[str] | None = None, allow_outside: bool = False
) -> MissionBundle:
    """Read and validate a mission bundle folder.

    Parameters
    ----------
    path : str or Path
        The bundle folder (holding ``mission.toml``).
    streams : iterable of str, optional
        Load only these streams (names of :attr:`MissionBundle.STREAMS`); default all that mission.toml declares.
    allow_outside : bool
        Follow stream files and images whose symbolic links lead outside the bundle folder (refused by default).

    Returns
    -------
    MissionBundle
        Streams on the vehicle clock (each sensor's ``mount.time_offset_s`` added), ``root`` set to ``path``.

    Raises
    ------
    DataError
        The first problem found, one line naming the file and line, array or key, and what was expected.
    """
    root = Path(path)
    if not root.exists():
        raise DataError(f"{root}: bundle folder not found")
    if not root.is_dir():
        raise DataError(f"{root}: not a folder; a mission bundle is a folder holding {MISSION_FILE}")
    meta = read_meta(root)
    wanted = set(MissionBundle.STREAMS if streams is None else streams)
    unknown = wanted - set(MissionBundle.STREAMS)
    if unknown:
        raise DataError(f"streams: unknown stream {sorted(unknown)[0]!r}; expected {', '.join(MissionBundle.STREAMS)}")
    out: dict[str, Any] = {}
    for name in MissionBundle.STREAMS:
        fname = stream_file(meta, name)
        if fname is None or name not in wanted:
            continue
        fpath = inside(root, fname, label=f"{root / MISSION_FILE}: {name}.file", allow_outside=allow_outside)
        if not fpath.exists():
            raise DataError(f"{fpath}: file not found; {MISSION_FILE} has a [{name}] section naming it")
        off = _offset(meta, name)
        if name == "sonar":
            out[name] = _read_sonar(fpath, off)
        elif name == "camera":
            out[name] = _read_camera(fpath, off, allow_outside=allow_outside)
        else:
            out[name] = _read_csv_stream(name, fpath, off)
    return MissionBundle(meta=meta, root=root, **out)


# ----------------------------------------------------------------------------------------------------- writing


def _csv_columns(name: str, s: Any, offset: float) -> dict[str, np.ndarray]:
    t = s.t - offset
    if name == "imu":
        g, a = s.gyro_b, s.accel_b
        return {
            "t_s": t,
            "gyro_x_rad_s": g[:, 0],
            "gyro_y_rad_s": g[:, 1],
            "gyro_z_rad_s": g[:, 2],
            "accel_x_m_s2": a[:, 0],
            "accel_y_m_s2": a[:, 1],
            "accel_z_m_s2": a[:, 2],
        }
    if name == "dvl":
        v, ok = s.vel_d, s.valid.astype(np.float64)
        return {
            "t_s": t,
            "vel_x_m_s": v[:, 0],
            "vel_y_m_s": v[:, 1],
            "vel_z_m_s": v[:, 2],
            "valid_x": ok[:, 0],
            "valid_y": ok[:, 1],
            "valid_z": ok[:, 2],
        }
    if name == "depth":
        return {"t_s": t, "depth_m": s.depth}
    if name == "heading":
        return {"t_s": t, "yaw_rad": s.yaw}
    if name == "attitude":
        return {"t_s": t, "roll_rad": s.rpy[:, 0], "pitch_rad": s.rpy[:, 1], "yaw_rad": s.rpy[:, 2]}
    if name == "altimeter":
        return {"t_s": t, "altitude_m": s.altitude, "valid": s.valid.astype(np.float64)}
    if name == "position":
        p, cv = s.pos_n, s.cov_n
        flat = s.horizontal_only
        cols = {"t_s": t, "north_m": p[:, 0], "east_m": p[:, 1], "down_m": p[:, 2]}
        for k, (i, j) in zip(_GROUPS[2], _COV_IDX, strict=True):
            cols[k] = np.where(flat & ((i == 2) | (j == 2)), np.nan, cv[:, i, j])
        return cols
    if name in ("truth", "reference"):
        p = s.pos_n
        cols: dict[str, np.ndarray] = {"t_s": t, "north_m": p[:, 0], "east_m": p[:, 1], "down_m": p[:, 2]}
        if s.att is not None:
            rpy = s.rpy
            cols.update(roll_rad=rpy[:, 0], pitch_rad=rpy[:, 1], yaw_rad=rpy[:, 2])
        if s.vel_n is not None:
            cols.update(vel_north_m_s=s.vel_n[:, 0], vel_east_m_s=s.vel_n[:, 1], vel_down_m_s=s.vel_n[:, 2])
        if s.pos_cov_n is not None:
            for k, (i, j) in zip(_GROUPS[2], _COV_IDX, strict=True):
                cols[k] = s.pos_cov_n[:, i, j]
        return cols
    raise AssertionError(name)  # pragma: no cover


def _int_dtype_for(b: np.ndarray) -> np.dtype:
    """Smallest dtype that stores the intensities exactly (uint8/uint16 when they are whole numbers)."""
    if b.size and np.all(b == np.round(b)):
        lo, hi = float(b.min()), float(b.max())
        if lo >= 0 and hi <= 255:
            return np.dtype(np.uint8)
        if lo >= 0 and hi <= 65535:
            return np.dtype(np.uint16)
    return np.dtype(np.float32)


class BundleWriter:
    """Write a mission bundle stream by stream, atomically (a context manager).

    Everything goes into a temporary folder beside ``path``; on a clean exit ``mission.toml`` is written and the
    folder is renamed into place (replacing an old bundle only then); on an exception it is removed and ``path``
    is left as it was.

    Parameters
    ----------
    path : str or Path
        The bundle folder to create.
    overwrite : bool
        Replace an earlier auvnav bundle at ``path`` (only once the new bundle is complete). Whatever it says, a
        folder auvnav did not write, or one holding another kind of output, is never replaced
        (:func:`auvnav.outputs.output_dir`).
    command : str, optional
        The command writing the bundle, recorded in its ``.auvnav-output`` marker.
    inputs : sequence of path
        Files and folders the bundle is made from: ``path`` may not be, be inside or contain any of them.

    Attributes
    ----------
    path : Path
        The final bundle folder.
    camera_dir : Path
        Folder (inside the temporary bundle) into which a producer writes image files directly; register them
        afterwards with ``write("camera", CameraFrames(t, files=names_relative_to_camera_dir))``.

    Examples
    --------
    >>> with BundleWriter(out) as w:                        # doctest: +SKIP
    ...     w.write_meta(meta)
    ...     w.write("imu", imu)
    ...     cv2.imwrite(str(w.camera_dir / "000000.png"), img)
    ...     w.write("camera", CameraFrames(t, files=("000000.png",)))
    """

    def __init__(
        self,
        path: str | Path,
        *,
        overwrite: bool = True,
        command: str | None = None,
        inputs: Sequence[str | Path | None] = (),
    ) -> None:
        self.path = Path(path)
        self._overwrite = overwrite
        self._command = command
        self._inputs = tuple(inputs)
        self._cm: Any = None
        self._tmp: Path | None = None
        self._meta: MissionMeta | None = None
        self._pending: list[tuple[str, Any]] = []
        self._written: set[str] = set()

    # context management
    def __enter__(self) -> BundleWriter:
        self._cm = output_dir(
            self.path, kind="bundle", command=self._command, inputs=self._inputs, overwrite=self._overwrite
        )
        self._tmp = self._cm.__enter__()
        (self._tmp / CAMERA_DIR).mkdir()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> bool:
        cm = self._cm
        try:
            if exc_type is None:
                try:
                    self._finish()
                except BaseException as err:
                    cm.__exit__(type(err), err, err.__traceback__)
                    raise
                cm.__exit__(None, None, None)
            else:
                cm.__exit__(exc_type, exc, tb)
        finally:
            self._cm = None
        return False

    @property
    def camera_dir(self) -> Path:
        """The images folder inside the bundle being written."""
        return self._root() / CAMERA_DIR

    def _root(self) -> Path:
        if self._tmp is None or self._cm is None:
            raise OutputError(f"{self.path}: BundleWriter used outside its 'with' block")
        return self._tmp

    # writing
    def write_meta(self, meta: MissionMeta) -> None:
        """Set the vehicle description (written as ``mission.toml`` when the block ends)."""
        self._root()
        if not isinstance(meta, MissionMeta):
            raise DataError(f"write_meta: expected a MissionMeta, got {type(meta).__name__}")
        if self._meta is not None and self._written:
            for name in self._written:
                if stream_file(meta, name) != stream_file(self._meta, name) or _offset(meta, name) != _offset(
                    self._meta, name
                ):
                    raise DataError(f"write_meta: [{name}] file or time offset changed after the stream was written")
        for name in MissionBundle.STREAMS:
            stream_file(meta, name)
        self._meta = meta
        pending, self._pending = self._pending, []
        for name, stream in pending:
            self.write(name, stream)

    def write(self, name: str, stream: Any) -> Path:
        """Write one stream (on the vehicle clock; the sensor's time offset is removed in the file).

        Parameters
        ----------
        name : str
            One of :attr:`MissionBundle.STREAMS`.
        stream : the matching dataclass
            ``ImuSamples`` for ``"imu"``, ``Trajectory`` for ``"truth"``/``"reference"``, ...

        Returns
        -------
        Path
            Final path of the stream file (valid once the block ends).
        """
        root = self._root()
        if name not in _TYPES:
            raise DataError(f"write: unknown stream {name!r}; expected one of {', '.join(MissionBundle.STREAMS)}")
        if not isinstance(stream, _TYPES[name]):
            raise DataError(f"write: stream {name!r} must be a {_TYPES[name].__name__}, got {type(stream).__name__}")
        if name in self._written or any(n == name for n, _ in self._pending):
            raise DataError(f"write: stream {name!r} was already written")
        if self._meta is None:
            self._pending.append((name, stream))
            return self.path / DEFAULT_FILES[name]
        meta = self._ensure_section(name)
        fname = stream_file(meta, name)
        assert fname is not None
        off = _offset(meta, name)
        dest = root / fname
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            if name == "sonar":
                self._write_sonar(dest, stream, off)
            elif name == "camera":
                self._write_camera(dest, stream, off)
            else:
                text = format_table(_csv_columns(name, stream, off))
                dest.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{self.path / fname}: cannot write ({exc.strerror or exc})") from None
        self._written.add(name)
        return self.path / fname

    def _ensure_section(self, name: str) -> MissionMeta:
        meta = self._meta
        assert meta is not None
        if getattr(meta, name) is None:
            if name in ("truth", "reference"):
                meta = meta.model_copy(update={name: _Sensor()})
                self._meta = meta
            else:
                raise DataError(
                    f"write: stream {name!r} has no [{name}] section in the mission description (MissionMeta.{name})"
                )
        return meta

    def _write_sonar(self, dest: Path, s: SonarPings, off: float) -> None:
        b = s.bins
        bins = b.astype(_int_dtype_for(b))
        with open(dest, "wb") as f:
            np.savez(
                f,
                t=s.t - off,
                angle=s.angle,
                bins=bins,
                n_bins=s.n_bins,
                range0=s.range0,
                bin_size=s.bin_size,
            )

    def _write_camera(self, dest: Path, cam: CameraFrames, off: float) -> None:
        cdir = self.camera_dir
        files: list[str]
        if cam.images is not None and not cam.files:
            import cv2

            files = []
            for i in range(len(cam)):
                f = f"frame_{i:06d}.png"
                img = np.asarray(cam.images[i])
                if img.ndim == 3:
                    img = img[:, :, ::-1]  # RGB in memory, BGR for OpenCV
                if not cv2.imwrite(str(cdir / f), np.ascontiguousarray(img)):
                    raise OutputError(f"{cdir / f}: cannot write image")
                files.append(f)
        else:
            files = [_safe_relative(f, "camera.files") for f in cam.files]
            src_root = None if cam.root is None else Path(cam.root)
            same = src_root is None or (src_root.exists() and src_root.resolve() == cdir.resolve())
            for f in files:
                if same:
                    if not (cdir / f).is_file():
                        raise DataError(f"write: camera image {f!r} is not in {cdir}; write it there first")
                else:
                    assert src_root is not None
                    src = src_root / f
                    if not src.is_file():
                        raise DataError(f"write: camera image {src} not found")
                    (cdir / f).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(src, cdir / f)
        text = format_table({"t_s": cam.t - off, "file": np.array(files, dtype=object)}, text=("file",))
        dest.write_text(text, encoding="utf-8")

    def _finish(self) -> None:
        root = self._root()
        if self._meta is None:
            raise OutputError(f"{self.path}: BundleWriter closed without write_meta(); nothing was written")
        for name in MissionBundle.STREAMS:
            if getattr(self._meta, name) is not None and name not in self._written:
                raise DataError(
                    f"{self.path}: mission description has a [{name}] section but no {name} stream was written"
                )
        cdir = root / CAMERA_DIR
        if "camera" not in self._written and cdir.is_dir() and not any(cdir.iterdir()):
            cdir.rmdir()
        data = self._meta.model_dump(mode="python", exclude_none=True)
        text = dumps_toml(data, header="auvnav mission bundle: vehicle description (see docs/mission-format.md)")
        (root / MISSION_FILE).write_text(text, encoding="utf-8")


def write_bundle(
    bundle: MissionBundle,
    path: str | Path,
    *,
    overwrite: bool = True,
    command: str | None = None,
    inputs: Sequence[str | Path | None] = (),
) -> Path:
    """Write a mission bundle atomically.

    Parameters
    ----------
    bundle : MissionBundle
        Streams on the vehicle clock; camera images are copied from ``bundle.camera.root`` (or encoded as PNG
        when held in memory).
    path : str or Path
        Bundle folder to create.
    overwrite : bool
        Replace an earlier auvnav bundle (only once the new bundle is complete); see :class:`BundleWriter`.
    command, inputs
        As :class:`BundleWriter`.

    Returns
    -------
    Path
        The bundle folder.

    Raises
    ------
    DataError
        A stream without its mission.toml section (or the reverse), a camera image not found.
    OutputError
        The folder cannot be written, or exists and ``overwrite`` is false, or is not auvnav's to replace
        (:class:`~auvnav.outputs.UnsafeOutputError`). Rewriting a bundle onto its own folder is allowed: the new
        one is complete, images copied, before the old one is removed.
    """
    with BundleWriter(path, overwrite=overwrite, command=command, inputs=inputs) as w:
        w.write_meta(bundle.meta)
        for name, stream in bundle.streams().items():
            w.write(name, stream)
    return Path(path)
