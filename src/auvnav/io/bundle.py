"""The mission bundle on disk: one folder, ``mission.toml`` plus one file per stream (see docs/mission-format.md).

Reading validates everything (header, every line, finite values, strictly increasing time, plausible units,
files present, shapes agreeing) and fails with one :class:`~auvnav.errors.DataError` whose message names the file
and line (or array/key). Writing is atomic: the bundle is built in a temporary folder beside the target and
renamed into place only when complete, so an interrupted or failed write leaves nothing half-written.

Time offsets: each sensor's ``mount.time_offset_s`` in ``mission.toml`` is *added* to the times stored in its file
on reading (files keep the sensor's own stamps; a :class:`~auvnav.types.MissionBundle` in memory is on the vehicle
clock) and subtracted again on writing, so ``read_bundle(write_bundle(b))`` gives back ``b``, time for time to the
bit: the stamp written is the shortest decimal that reads back to the same time (:func:`sensor_times`), so a stamp
recorded as ``12.3`` is written ``12.3``, not the subtraction's ``12.300000000000001``.

Every stream is read and written from its declaration in the stream registry (:data:`auvnav.sensors.STREAMS`):
its file name, its codec (``table``: the declared columns mapped onto the stream dataclass; ``sonar.npz``;
``images``) and its ``mission.toml`` section model. This module keeps no list of streams of its own.
"""

from __future__ import annotations

import logging
import shutil
import tomllib
import zipfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from functools import cache
from pathlib import Path, PurePosixPath
from types import TracebackType
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError
from scipy.spatial.transform import Rotation

from ..errors import DataError, OutputError
from ..outputs import output_dir, read_marker
from ..sensors.registry import STREAMS, StreamSchema, TableColumn
from ..types import CameraFrames, MissionBundle, MissionMeta, SonarPings
from ..types._toml import boolean_for_number, misspelt_key_hint, submodel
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
    "sensor_times",
    "stream_file",
    "write_bundle",
]

log = logging.getLogger(__name__)

MAX_MISSION_BYTES = 1 << 20
"""A mission.toml larger than this (1 MiB) is refused: it is a description, not data."""

MISSION_FILE = "mission.toml"
CAMERA_DIR = "camera"
"""Folder (inside the bundle) that holds the camera images; ``camera.csv`` names files relative to it."""


class _StreamView(Mapping[str, Any]):
    """A read-only mapping over the registered streams (live: a stream registered later is in it)."""

    def __init__(self, value: Any, keep: Any = None) -> None:
        self._value, self._keep = value, keep

    def _names(self) -> list[str]:
        return [n for n, sc in STREAMS.items() if self._keep is None or self._keep(sc)]

    def __getitem__(self, name: str) -> Any:
        sc = STREAMS[name]
        if self._keep is not None and not self._keep(sc):
            raise KeyError(name)
        return self._value(sc)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def __repr__(self) -> str:
        return repr(dict(self))


@cache
def _io_columns(schema: StreamSchema) -> tuple[Column, ...]:
    """The :mod:`.tables` schema of a declared table."""
    return tuple(
        Column(c.name, required=c.required, allow_nan=c.allow_nan, text=c.kind == "text") for c in schema.columns
    )


DEFAULT_FILES: Mapping[str, str] = _StreamView(lambda sc: sc.file)
"""Default file of every registered stream (``mission.toml``'s ``[name] file`` overrides it)."""

SCHEMAS: Mapping[str, tuple[Column, ...]] = _StreamView(_io_columns, lambda sc: sc.codec != "sonar.npz")
"""CSV schema of every table stream, from its declaration (column names carry their unit; docs/mission-format.md)."""

SONAR_ARRAYS = tuple(a.name for a in STREAMS["sonar"].arrays)
"""The arrays of ``sonar.npz`` (declared by :mod:`auvnav.sensors.sonar`)."""


def _schema(name: str, what: str) -> StreamSchema:
    sc = STREAMS.get(name)
    if sc is None:
        raise DataError(f"{what}: unknown stream {name!r}; expected one of {', '.join(STREAMS)}")
    return sc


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
    spec = meta.section(name)
    if spec is None:
        return None
    return _safe_relative(spec.file or STREAMS[name].file, f"{label}: {name}.file")


def _offset(meta: MissionMeta, name: str) -> float:
    spec = meta.section(name)
    return float(spec.mount.time_offset_s) if spec is not None else 0.0


def _with_line(label: str, exc: DataError, *, header_lines: int = 1) -> DataError:
    """Prefix a dataclass error with the file, and the line when the error carries a sample index."""
    if exc.index is not None:
        line = exc.index + header_lines + 1
        return DataError(f"{label}:{line}: {exc}", index=exc.index, field=exc.field)
    return DataError(f"{label}: {exc}", field=exc.field)


def _unknown_key_hint(model: type[BaseModel] | None, loc: tuple[Any, ...]) -> str:
    """For an unknown key at ``loc`` under ``model``: the section's key it is likely a misspelling of, or the other
    sections that have it (a key put in the wrong section); empty when neither."""
    model, hint = misspelt_key_hint(model, loc)
    if hint or model is None or not loc:
        return hint
    key = str(loc[-1])
    where = [
        name
        for name, info in MissionMeta.model_fields.items()
        if (m := submodel(info.annotation)) is not None and key in m.model_fields and name != str(loc[0])
    ]
    return f"; {key!r} is a key of [{'], ['.join(where)}]" if where and len(loc) == 2 else ""


def _format_validation(
    exc: ValidationError, label: str, section: str | None = None, model: type[BaseModel] | None = None
) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in ((section,) if section else ()) + tuple(err["loc"])) or "(top level)"
    if err["type"] == "extra_forbidden":
        hint = _unknown_key_hint(model or MissionMeta, tuple(err["loc"]))
        msg = f"unknown key{hint} (see docs/mission-format.md for the keys of each section)"
    else:
        got = err.get("input")
        msg = err["msg"] + (f", got {got!r}" if not isinstance(got, dict) else "")
    more = f" (and {len(exc.errors()) - 1} more problems)" if len(exc.errors()) > 1 else ""
    return f"{label}: {loc}: {msg}{more}"


def _reject_booleans(data: Mapping[str, Any], model: type[BaseModel], label: str, where: str) -> None:
    """Refuse a TOML boolean where a section's model wants a number (pydantic would read ``true`` as 1)."""
    found = boolean_for_number(data, model, where)
    if found:
        raise DataError(f"{label}: {found}")


def _binary(label: str, a: np.ndarray, col: str) -> np.ndarray:
    bad = ~np.isin(a, (0.0, 1.0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"{label}:{i + 2}: column {col!r}: expected 0 or 1, got {float(a[i])!r}", index=i, field=col)
    return a.astype(bool)


def _not_a_bundle_hint(folder: Path) -> str:
    """When ``folder`` is another auvnav output (a run, an export, ...), a clause saying so; else empty."""
    try:
        marker = read_marker(folder)
    except OutputError:
        return ""
    if marker is None or marker.kind == "bundle":
        return ""
    return f" ({folder} is {marker.command}'s output, not a mission bundle: give the bundle it was made from)"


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
        raise DataError(f"{label}: not found; a mission bundle needs a {MISSION_FILE}{_not_a_bundle_hint(path.parent)}")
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
    other = {}
    for name, sc in STREAMS.items():  # sections of registered streams without a MissionMeta field
        if name in MissionMeta.model_fields or name not in data:
            continue
        section = data.pop(name)
        if isinstance(section, Mapping):
            _reject_booleans(section, sc.spec, label, name)
        try:
            other[name] = sc.spec.model_validate(section)
        except ValidationError as exc:
            raise DataError(_format_validation(exc, label, name, sc.spec)) from None
    _reject_booleans(data, MissionMeta, label, "")
    try:
        meta = MissionMeta.model_validate(data)
    except ValidationError as exc:
        raise DataError(_format_validation(exc, label)) from None
    if other:
        meta = meta.with_other_sections(other)
    for name in STREAMS:
        stream_file(meta, name, label=label)  # checks the file names
    return meta


def _decode_table(schema: StreamSchema, c: dict[str, np.ndarray], label: str) -> dict[str, Any]:
    """The stream dataclass's keywords from the columns read, as the schema declares them."""
    by_attr: dict[str, list[TableColumn]] = {}
    for col in schema.columns:
        by_attr.setdefault(col.attr, []).append(col)
    values: dict[str, np.ndarray] = {}
    kw: dict[str, Any] = {}
    for attr, cols in by_attr.items():
        present = [k for k in cols if k.name in c]
        if present and len(present) != len(cols):
            missing = [k.name for k in cols if k.name not in c]
            names = ", ".join(k.name for k in cols)
            raise DataError(f"{label}:1: columns {names} go together; missing {', '.join(missing)}")
        for k in cols:
            if k.name in c:
                values[k.name] = _binary(label, c[k.name], k.name) if k.kind == "flag" else c[k.name]
            elif k.default_finite_of is not None:
                values[k.name] = np.isfinite(c[k.default_finite_of])
        if not all(k.name in values for k in cols):
            continue  # an optional attribute the file does not hold
        kw[attr] = _assemble(cols, values)
    flagged = [k for k in schema.columns if k.nan_unless_flag is not None and k.name in c]
    if flagged:
        bad = np.column_stack([np.isnan(c[k.name]) & values[k.nan_unless_flag] for k in flagged])  # type: ignore[index]
        if bad.any():
            i, j = (int(v) for v in np.argwhere(bad)[0])
            k = flagged[j]
            raise DataError(
                f"{label}:{i + 2}: column {k.name!r}: nan but {k.nan_unless_flag} is 1; a valid value must be a number",
                index=i,
            )
    for target in dict.fromkeys(k.nan_with for k in schema.columns if k.nan_with is not None and k.name in c):
        cols = [k.name for k in schema.columns if k.nan_with == target and k.name in c]
        assert target is not None
        bad = ~np.isfinite(np.column_stack([c[n] for n in cols])).all(axis=1) & np.isfinite(c[target])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(f"{label}:{i + 2}: a row with a {target} needs finite {', '.join(cols)}", index=i)
    for src, dest in schema.rotations:
        if src in kw:
            rpy = kw.pop(src)
            kw[dest] = Rotation.from_euler("ZYX", rpy[:, ::-1])
    kw.update(schema.constants)
    return kw


def _assemble(cols: list[TableColumn], values: dict[str, np.ndarray]) -> np.ndarray:
    """One attribute from its columns: 1-D, stacked ``(N, K)`` or a symmetric ``(N, M, M)``."""
    first = cols[0]
    if first.index is None:
        return values[first.name]
    if isinstance(first.index, int):
        return np.column_stack([values[k.name] for k in sorted(cols, key=lambda k: k.index)])  # type: ignore[arg-type,return-value]
    m = 1 + max(max(k.index) for k in cols)  # type: ignore[arg-type]
    out = np.empty((len(values[first.name]), m, m))
    for k in cols:
        i, j = k.index  # type: ignore[misc]
        out[:, i, j] = out[:, j, i] = values[k.name]
    return out


def _read_table_stream(schema: StreamSchema, path: Path, offset: float) -> Any:
    label = str(path)
    c = read_table(path, _io_columns(schema), label=label)
    try:
        kw = _decode_table(schema, c, label)
        kw["t"] = kw["t"] + offset
        return schema.data_type(**kw)
    except DataError as exc:
        if str(exc).startswith(label):
            raise
        raise _with_line(label, exc) from None


def _read_camera(schema: StreamSchema, path: Path, offset: float, *, allow_outside: bool = False) -> CameraFrames:
    label = str(path)
    c = read_table(path, _io_columns(schema), label=label)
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


def _read_sonar(schema: StreamSchema, path: Path, offset: float) -> SonarPings:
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
    for k in (a.name for a in schema.arrays if a.required):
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
        Load only these streams (names of :data:`auvnav.sensors.STREAMS`); default all that mission.toml declares.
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
    wanted = set(STREAMS if streams is None else streams)
    unknown = wanted - set(STREAMS)
    if unknown:
        raise DataError(f"streams: unknown stream {sorted(unknown)[0]!r}; expected {', '.join(STREAMS)}")
    out: dict[str, Any] = {}
    for name, schema in STREAMS.items():
        fname = stream_file(meta, name)
        if fname is None or name not in wanted:
            continue
        fpath = inside(root, fname, label=f"{root / MISSION_FILE}: {name}.file", allow_outside=allow_outside)
        if not fpath.exists():
            raise DataError(f"{fpath}: file not found; {MISSION_FILE} has a [{name}] section naming it")
        off = _offset(meta, name)
        if schema.codec == "sonar.npz":
            out[name] = _read_sonar(schema, fpath, off)
        elif schema.codec == "images":
            out[name] = _read_camera(schema, fpath, off, allow_outside=allow_outside)
        else:
            out[name] = _read_table_stream(schema, fpath, off)
    return MissionBundle.with_streams(meta, out, root=root)


# ----------------------------------------------------------------------------------------------------- writing


_NS_EXACT_S = float(2**22)
"""Below this (s), nanosecond stamps are exact integers over 1e9 and a float64 step is finer than a nanosecond."""


def sensor_times(t: np.ndarray, offset: float) -> np.ndarray:
    """The sensor's own stamps to store for vehicle-clock times ``t``: for each, the float with the shortest
    decimal form ``x`` such that ``x + offset == t`` exactly in float64 (what reading adds back).

    ``t - offset`` alone carries the subtraction's rounding (a stamp recorded as ``12.3`` with an offset of
    0.1 s comes back as ``12.300000000000001``) although ``12.3 + 0.1`` reads back to the same ``t``; this picks
    ``12.3``. A stamp exact in decimal is therefore written as it was recorded, and every time reads back to the
    same bits (lossless by construction). Where no such ``x`` is found (an offset much larger than the times, so
    that float64 cannot hit ``t`` exactly), ``t - offset`` is kept. With a zero offset ``t`` is returned as is.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times on the vehicle clock, s.
    offset : float
        The sensor's ``mount.time_offset_s``, s.

    Returns
    -------
    ndarray, shape (N,)
        The stamps, s (float64; ``repr`` of each prints the short decimal).
    """
    t = np.asarray(t, dtype=np.float64)
    if offset == 0.0:
        return t
    off = float(offset)
    d = t - off
    out = d.copy()
    # fast path, below 2**22 s (48 days: mission clocks): d rounded to the nanosecond, (s * 1e9 + ns) / 1e9 being
    # one correctly rounded division of exact integers (the float of that decimal). A float64 step is finer than
    # a nanosecond there, so at most one nanosecond stamp reads back to t, and it is the shortest decimal that does.
    small = np.abs(d) < _NS_EXACT_S
    sec = np.floor(d[small])
    grid = (sec * 1e9 + np.round((d[small] - sec) * 1e9)) / 1e9
    hit = np.zeros(d.shape, dtype=bool)
    hit[small] = (grid + off == t[small]) & (np.abs(t[small]) < _NS_EXACT_S)
    out[hit] = grid[hit[small]]
    # the rest (Unix-epoch stamps, stamps finer than a nanosecond): d rounded to k = 1..16 significant digits, the
    # shortest that reads back to t (d itself, 17 digits, when none does); where d does not read back to t, its two
    # float neighbours are rounded too
    todo = np.flatnonzero(~hit & np.isfinite(d))
    off_by = todo[d[todo] + off != t[todo]]
    for direction in (np.inf, -np.inf):  # a float step off: the neighbour that does read back
        nb = np.nextafter(d[off_by], direction)
        ok = nb + off == t[off_by]
        out[off_by[ok]] = nb[ok]
    for k in range(1, 17):
        if not todo.size:
            break
        c = np.char.mod(f"%.{k}g", out[todo]).astype(np.float64)
        ok = c + off == t[todo]
        out[todo[ok]] = c[ok]
        todo = todo[~ok]
    return out


def _table_columns(schema: StreamSchema, s: Any, offset: float) -> dict[str, np.ndarray]:
    """The columns of a table stream to write, from the stream dataclass, as the schema declares them."""
    attrs: dict[str, Any] = {}
    cols: dict[str, np.ndarray] = {}
    for k in schema.columns:
        if k.attr not in attrs:
            v = getattr(s, k.attr)
            attrs[k.attr] = sensor_times(v, offset) if k.attr == "t" else v
        v = attrs[k.attr]
        if v is None:
            continue  # an optional attribute the stream does not hold
        x = v if k.index is None else v[:, k.index] if isinstance(k.index, int) else v[:, k.index[0], k.index[1]]
        if k.kind == "flag":
            x = np.asarray(x).astype(np.float64)
        if k.nan_with is not None:
            x = np.where(~np.isfinite(cols[k.nan_with]), np.nan, x)
        cols[k.name] = x
    return cols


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
    ...     sim = simulate(cfg, camera_dir=w.camera_dir)
    ...     w.write_all(sim.bundle)                         # meta, then every stream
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
    def write_all(self, bundle: MissionBundle) -> list[Path]:
        """Write a whole bundle: its meta (:meth:`write_meta`), then each of its streams (:meth:`write`).

        What :func:`write_bundle` does, for a producer that needs the writer before the bundle exists (a
        simulation writing its camera images into :attr:`camera_dir`, whose ``CameraFrames`` name them relative
        to it).

        Parameters
        ----------
        bundle : MissionBundle
            The vehicle description and the streams, on the vehicle clock.

        Returns
        -------
        list of Path
            The final paths of the stream files, in the order written (valid once the block ends).
        """
        if not isinstance(bundle, MissionBundle):
            raise DataError(f"write_all: expected a MissionBundle, got {type(bundle).__name__}")
        self.write_meta(bundle.meta)
        return [self.write(name, stream) for name, stream in bundle.streams().items()]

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
        unknown = [k for k in meta.other_sections if k not in STREAMS]
        if unknown:
            raise DataError(f"write_meta: [{unknown[0]}] is no registered stream; expected one of {', '.join(STREAMS)}")
        for name in STREAMS:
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
            One of :data:`auvnav.sensors.STREAMS`.
        stream : the matching dataclass
            ``ImuSamples`` for ``"imu"``, ``Trajectory`` for ``"truth"``/``"reference"``, ...

        Returns
        -------
        Path
            Final path of the stream file (valid once the block ends).
        """
        root = self._root()
        schema = _schema(name, "write")
        if not isinstance(stream, schema.data_type):
            raise DataError(
                f"write: stream {name!r} must be a {schema.data_type.__name__}, got {type(stream).__name__}"
            )
        if name in self._written or any(n == name for n, _ in self._pending):
            raise DataError(f"write: stream {name!r} was already written")
        if self._meta is None:
            self._pending.append((name, stream))
            return self.path / schema.file
        meta = self._ensure_section(name)
        fname = stream_file(meta, name)
        assert fname is not None
        off = _offset(meta, name)
        dest = root / fname
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            if schema.codec == "sonar.npz":
                self._write_sonar(dest, stream, off)
            elif schema.codec == "images":
                self._write_camera(dest, stream, off)
            else:
                text = format_table(
                    _table_columns(schema, stream, off), text=tuple(k.name for k in schema.columns if k.kind == "text")
                )
                dest.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{self.path / fname}: cannot write ({exc.strerror or exc})") from None
        self._written.add(name)
        return self.path / fname

    def _ensure_section(self, name: str) -> MissionMeta:
        meta = self._meta
        assert meta is not None
        if meta.section(name) is None:
            schema = STREAMS[name]
            if not schema.mission_keys():  # a section of file and mount only (truth, reference): made here
                spec = schema.spec()
                if name in MissionMeta.model_fields:
                    meta = meta.model_copy(update={name: spec})
                else:
                    meta = meta.with_other_sections({**meta.other_sections, name: spec})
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
                t=sensor_times(s.t, off),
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
        text = format_table({"t_s": sensor_times(cam.t, off), "file": np.array(files, dtype=object)}, text=("file",))
        dest.write_text(text, encoding="utf-8")

    def _finish(self) -> None:
        root = self._root()
        if self._meta is None:
            raise OutputError(f"{self.path}: BundleWriter closed without write_meta(); nothing was written")
        for name in STREAMS:
            if self._meta.section(name) is not None and name not in self._written:
                raise DataError(
                    f"{self.path}: mission description has a [{name}] section but no {name} stream was written"
                )
        cdir = root / CAMERA_DIR
        if "camera" not in self._written and cdir.is_dir() and not any(cdir.iterdir()):
            cdir.rmdir()
        data = self._meta.model_dump(mode="python", exclude_none=True)
        for name, sec in self._meta.other_sections.items():
            data[name] = sec.model_dump(mode="python", exclude_none=True)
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
        w.write_all(bundle)
    return Path(path)
