"""Reading input files safely, with the one-line errors every reader shares.

- :func:`regular_file`: a path must be an existing regular file; a folder, a device (``/dev/zero``), a FIFO or a
  socket is refused before it is opened (opening a FIFO blocks, reading ``/dev/zero`` never ends).
- :func:`read_input_bytes`: the whole of a regular file, refused when it is larger than a bound
  (``max_bytes``, default :data:`MAX_FILE_BYTES`).
- :func:`inside`: a path named by an input (a stream file, an image) must resolve inside its folder, symbolic links
  followed, unless the user allows it (``--allow-outside``).
- :func:`npz_headers`: the shapes and dtypes an ``.npz`` archive declares, read from each member's ``.npy``
  header without inflating anything, so a decompression bomb (or a header claiming 643 GB) is refused before a byte
  of it is allocated.
- :func:`read_json_object`: a small JSON file that must hold an object (``run.json``, ``metrics.json``), or None
  when it is absent; invalid JSON or another JSON type is one line naming the file.
- :func:`image_truncation`: whether a JPEG or PNG file is cut short (OpenCV decodes a cut JPEG without an error,
  grey below the cut), from its last bytes; a file whose tail lacks the end marker (bytes appended after it) is
  walked segment by segment to it, and decoded only when the walk finds none.

The bounds can be raised with the environment variables ``AUVNAV_MAX_FILE_BYTES`` and ``AUVNAV_MAX_ARRAY_BYTES``.
"""

from __future__ import annotations

import json
import os
import re
import stat
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError

__all__ = [
    "MAX_ARRAY_BYTES",
    "MAX_FILE_BYTES",
    "image_bytes_truncation",
    "image_truncation",
    "inside",
    "npz_headers",
    "read_input_bytes",
    "read_json_object",
    "regular_file",
]


def _env_bytes(name: str, default: int) -> int:
    try:
        return int(float(os.environ.get(name, default)))
    except ValueError:
        return default


MAX_FILE_BYTES = _env_bytes("AUVNAV_MAX_FILE_BYTES", 8 << 30)
"""Largest input file read whole (8 GiB; ``AUVNAV_MAX_FILE_BYTES``)."""

MAX_ARRAY_BYTES = _env_bytes("AUVNAV_MAX_ARRAY_BYTES", 8 << 30)
"""Largest total an ``.npz`` archive may declare for its arrays (8 GiB; ``AUVNAV_MAX_ARRAY_BYTES``)."""


def _size(n: float) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} bytes"


def regular_file(path: str | Path, *, what: str = "file") -> os.stat_result:
    """``os.stat`` of ``path`` (symbolic links followed) when it is a regular file.

    Raises
    ------
    DataError
        ``"<path>: cannot read (file not found)"``, ``"<path>: is a folder, expected a <what>"`` or
        ``"<path>: is a device / FIFO / socket, not a regular file; expected a <what>"``.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DataError(f"{path}: cannot read (file not found)") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    mode = st.st_mode
    if stat.S_ISDIR(mode):
        raise DataError(f"{path}: is a folder, expected a {what}")
    if not stat.S_ISREG(mode):
        kind = (
            "a FIFO (named pipe)"
            if stat.S_ISFIFO(mode)
            else "a socket"
            if stat.S_ISSOCK(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a special file"
        )
        raise DataError(f"{path}: is {kind}, not a regular file; expected a {what}")
    return st


def read_input_bytes(
    path: Path, *, text: str | None = None, max_bytes: int | None = None, what: str | None = None
) -> bytes:
    """Return the bytes of the regular file ``path``; ``text`` names the expected text format and rejects binary.

    Parameters
    ----------
    path : Path
    text : str, optional
        The expected text format: a NUL byte in the first 4 KiB is refused as binary data.
    max_bytes : int, optional
        Refuse a larger file (default :data:`MAX_FILE_BYTES`).
    what : str, optional
        What the file should be, for the messages (default ``text`` or "file").

    Raises
    ------
    DataError
        Not found, not a regular file (folder, device, FIFO), larger than ``max_bytes``, unreadable, or binary
        when ``text`` is given.
    """
    limit = MAX_FILE_BYTES if max_bytes is None else int(max_bytes)
    st = regular_file(path, what=what or text or "file")
    if st.st_size > limit:
        raise DataError(f"{path}: {_size(st.st_size)}, more than the {_size(limit)} a {what or text or 'file'} may be")
    try:
        with open(path, "rb") as f:
            raw = f.read(limit + 1)
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(raw) > limit:  # grew while being read
        raise DataError(f"{path}: more than the {_size(limit)} a {what or text or 'file'} may be")
    if text is not None and b"\x00" in raw[:4096]:
        raise DataError(f"{path}: binary data, expected {text}")
    return raw


def inside(root: str | Path, path: str | Path, *, label: str, allow_outside: bool = False) -> Path:
    """``path`` (relative to ``root`` or absolute), checked to resolve inside ``root`` with links followed.

    Raises
    ------
    DataError
        ``"<label>: <path> resolves to <target>, outside <root>; ..."`` unless ``allow_outside``.
    """
    p = Path(root) / path
    if allow_outside:
        return p
    try:
        real_root = Path(root).resolve()
        real = p.resolve()
    except (OSError, RuntimeError) as exc:  # a symbolic-link loop
        raise DataError(f"{label}: {p}: cannot resolve ({exc})") from None
    if not real.is_relative_to(real_root):
        raise DataError(
            f"{label}: {p} resolves to {real}, outside {root}; inputs stay inside their folder "
            "(pass --allow-outside to allow it)"
        )
    return p


def npz_headers(path: Path, *, max_bytes: int | None = None) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shape and dtype of every array of an ``.npz`` archive, from the ``.npy`` headers only.

    Raises
    ------
    DataError
        Not a regular file; a ``.npy`` file (not an archive); not a zip archive; a member that is not ``.npy``, a
        pickled object array, a bad header; arrays declaring more than ``max_bytes`` together (default
        :data:`MAX_ARRAY_BYTES`), or a member whose declared size disagrees with the size stored in the archive.
    """
    limit = MAX_ARRAY_BYTES if max_bytes is None else int(max_bytes)
    regular_file(path, what=".npz archive")
    try:
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if magic == b"\x93NUMPY":
        raise DataError(f"{path}: is a single .npy array, not a .npz archive of named arrays")
    if not zipfile.is_zipfile(path):
        raise DataError(f"{path}: not a readable .npz archive (not a zip file)")
    out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    total = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                name = info.filename
                if not name.endswith(".npy"):
                    raise DataError(f"{path}: member {name!r} is not a .npy array")
                with zf.open(info) as m:
                    version = np.lib.format.read_magic(m)
                    if version == (1, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_1_0(m, max_header_size=10_000)
                    elif version in ((2, 0), (3, 0)):
                        shape, fortran, dtype = np.lib.format.read_array_header_2_0(m, max_header_size=10_000)
                    else:
                        raise DataError(f"{path}: array {name[:-4]!r}: .npy format version {version} is not known")
                    header_len = m.tell()
                if dtype.hasobject:
                    raise DataError(f"{path}: array {name[:-4]!r} holds Python objects; expected numbers")
                n = int(np.prod(shape, dtype=object)) * dtype.itemsize
                total += n
                if total > limit:
                    raise DataError(
                        f"{path}: array {name[:-4]!r} of shape {tuple(shape)} declares {_size(n)}; the archive "
                        f"may hold at most {_size(limit)} (refused before inflating it)"
                    )
                if info.file_size != header_len + n:
                    raise DataError(
                        f"{path}: array {name[:-4]!r} declares shape {tuple(shape)} ({_size(n)}) but the archive "
                        f"stores {_size(max(info.file_size - header_len, 0))}; corrupt or forged"
                    )
                out[name[:-4]] = (tuple(int(s) for s in shape), dtype)
    except DataError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError, NotImplementedError) as exc:
        raise DataError(f"{path}: not a readable .npz archive ({type(exc).__name__}: {exc})") from None
    return out


_END_MARKERS = {
    ".jpg": ("JPEG", b"\xff\xd9", "end-of-image marker FF D9"),
    ".jpeg": ("JPEG", b"\xff\xd9", "end-of-image marker FF D9"),
    ".png": ("PNG", b"IEND\xaeB`\x82", "IEND chunk"),
}

IMAGE_SCAN_BYTES = 64 << 20
"""Largest JPEG or PNG whose segments :func:`image_truncation` walks to find an end marker that is not at the end
(64 MiB); a larger one is decoded to tell."""

_JPEG_NEXT_MARKER = re.compile(rb"\xff[^\x00\xd0-\xd7\xff]")  # in entropy-coded data: not a stuffed FF 00, not RSTn


def _jpeg_end(data: bytes) -> int | None:
    """Offset just past a JPEG's end-of-image marker, found by walking its segments (no pixel decoded), or None.

    Segments with a length (APPn, DQT, DHT, SOFn, ...) are skipped by it, so an end marker inside one (an EXIF
    thumbnail) is not taken for the file's; after each start of scan the entropy-coded data run to the next marker
    that is neither a stuffed ``FF 00`` nor a restart marker (ITU-T T.81, B.1.1.2 and B.1.1.5).
    """
    n = len(data)
    if not data.startswith(b"\xff\xd8"):
        return None
    pos = 2
    while pos < n:
        if data[pos] != 0xFF:
            return None
        while pos + 1 < n and data[pos + 1] == 0xFF:  # fill bytes before a marker
            pos += 1
        if pos + 1 >= n:
            return None
        marker = data[pos + 1]
        pos += 2
        if marker == 0xD9:
            return pos
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # TEM, RSTn: no length
            continue
        if pos + 2 > n:
            return None
        length = int.from_bytes(data[pos : pos + 2], "big")
        if length < 2:
            return None
        pos += length
        if marker == 0xDA:  # start of scan: its entropy-coded data end at the next marker
            hit = _JPEG_NEXT_MARKER.search(data, pos)
            if hit is None:
                return None
            pos = hit.start()
    return None


def _png_end(data: bytes) -> int | None:
    """Offset just past a PNG's IEND chunk, found by walking its chunks by their lengths, or None."""
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return None
    pos, n = 8, len(data)
    while pos + 8 <= n:
        length = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        pos += 12 + length
        if kind == b"IEND":
            return pos if pos <= n else None
    return None


def image_truncation(path: str | Path) -> str | None:
    """Why a JPEG or PNG file is cut short, or None when it is complete (or of another format).

    The last 64 bytes are read: a file ending with its format's end marker (JPEG ``FF D9``, PNG ``IEND``; trailing
    NUL or whitespace padding allowed) is complete, which costs one small read per image. A file whose tail lacks
    the marker (some cameras append data after it) is read whole, up to :data:`IMAGE_SCAN_BYTES`, and its segments
    (JPEG) or chunks (PNG) are walked to the end marker without decoding a pixel: found, the file is complete. Only
    when the walk finds none is the file decoded in full (Pillow, which, unlike OpenCV, raises on a cut file) to
    tell a cut file from one the walk does not understand. The format is the file name's suffix.

    Returns
    -------
    str or None
        E.g. ``"truncated JPEG (no end-of-image marker FF D9 at the end of the file; image file is truncated)"``.
    """
    path = Path(path)
    kind = _END_MARKERS.get(path.suffix.lower())
    if kind is None:
        return None
    with path.open("rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        fh.seek(max(0, size - 64))
        if _ends_with_marker(fh.read(), kind[1]):
            return None
        data = None
        if size <= IMAGE_SCAN_BYTES:
            fh.seek(0)
            data = fh.read()
    return _why_cut(data, path, kind)


def image_bytes_truncation(data: bytes, suffix: str) -> str | None:
    """:func:`image_truncation` of an encoded image held in memory (e.g. a ROS ``CompressedImage``); ``suffix``
    (``".jpg"``, ``".png"``) names its format."""
    kind = _END_MARKERS.get(suffix.lower())
    if kind is None or _ends_with_marker(data[-64:], kind[1]):
        return None
    return _why_cut(data if len(data) <= IMAGE_SCAN_BYTES else None, data, kind)


def _ends_with_marker(tail: bytes, marker: bytes) -> bool:
    return tail.rstrip(b"\x00\r\n\t ").endswith(marker)


def _why_cut(data: bytes | None, source: Path | bytes, kind: tuple[str, bytes, str]) -> str | None:
    """The verdict on an image whose tail lacks its end marker: the walk over ``data`` (None: too large to walk),
    else a full Pillow decode of ``source`` (a path or the bytes)."""
    name, _, what = kind
    if data is not None and (_jpeg_end if name == "JPEG" else _png_end)(data) is not None:
        return None
    import io

    from PIL import Image

    try:
        with Image.open(io.BytesIO(source) if isinstance(source, bytes) else source) as im:
            im.load()
    except (OSError, ValueError, SyntaxError) as exc:
        text = str(exc) if isinstance(source, bytes) else str(exc).replace(f" {str(source)!r}", "")  # path: once
        why = " ".join(text.split()) or type(exc).__name__
        return f"truncated {name} (no {what} at the end of the file; {why})"
    return None


def read_json_object(path: str | Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None when there is no such file.

    Raises
    ------
    DataError
        The file is not valid JSON (or nested too deeply to parse), or holds another JSON type than an object.
    """
    path = Path(path)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise DataError(f"{path}: not valid JSON (nested too deeply)") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def run_folder_hint(path: str | Path) -> str:
    """What a command that reads a run folder says of ``path`` when it is none: a mission bundle (its
    ``mission.toml``) is named as such with the command that makes a run of it, anything else is asked about."""
    p = Path(path)
    if (p / "mission.toml").is_file():
        return f"{p} is a mission bundle, not a run folder: auvnav run {p} --out RUN makes one"
    return "is it an auvnav run folder?"
