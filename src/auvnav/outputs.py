"""Output-folder guard: an auvnav command writes only folders it owns, and never one that holds its inputs.

Every command that writes a folder (``run``, ``demo``, ``simulate``, ``import *``, ``eval``, and the commands
other subsystems add) writes it through :func:`output_dir`:

>>> with output_dir(out, kind="run", command="auvnav run", inputs=[bundle]) as tmp:   # doctest: +SKIP
...     (tmp / "trajectory.csv").write_text(...)

The folder is built under a hidden temporary name beside ``out``
(``.<name>.auvnav-tmp.<pid>.<random>``) holding an incomplete marker; when the block succeeds the marker file
``.auvnav-output`` (JSON: ``kind``, ``command``, ``version``, ``created_utc``, ``complete``) is completed and the
folder is swapped into place in one rename (``renameat2(RENAME_EXCHANGE)`` on Linux, two renames elsewhere). On
any exception, ``KeyboardInterrupt`` included, the temporary folder is removed and ``out`` is left as it was.

Refused with :class:`UnsafeOutputError` (an :class:`~auvnav.errors.OutputError`: one line, exit code 2 on the
command line), before anything is written:

- ``out`` is the current directory (``.``) or contains it, or is a symbolic link, a file or another non-folder;
- ``out`` is equal to, inside, or contains any of ``inputs`` (compared after resolving symbolic links);
- ``out`` is a non-empty folder without a marker (not an auvnav output: the user's own files);
- ``out`` holds an auvnav output of another ``kind`` (a bundle is never replaced by a run);
- ``out`` holds an auvnav output of the same kind and ``overwrite`` is false (``--overwrite`` on the CLI).

An empty existing folder is taken over. The hidden temporary folder of a run that was killed (its process is
gone) is removed the next time anything is written to the same ``out``; if the kill fell between the two renames
of the fallback swap, the previous output is put back first.

Single files (``report --out FILE``, ``config dump --out FILE``) go through :func:`check_output_file`.

A foundation utility (layer L0+, above :mod:`auvnav.atomic`), so that every layer can use it.
"""

from __future__ import annotations

import contextlib
import ctypes
import datetime as _dt
import errno
import json
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from .atomic import publish_tree
from .errors import OutputError

__all__ = [
    "MARKER",
    "OutputMarker",
    "UnsafeOutputError",
    "check_output_dir",
    "check_output_file",
    "clean_stale",
    "mark_output",
    "output_dir",
    "read_marker",
]

MARKER = ".auvnav-output"
"""Name of the marker file at the top of every folder auvnav writes."""

_TMP_TAG = "auvnav-tmp"
_OLD_TAG = "auvnav-old"
_MAX_MARKER_BYTES = 64 * 1024


class UnsafeOutputError(OutputError):
    """Writing the requested output would replace or damage something that is not auvnav's to replace."""


@dataclass(frozen=True)
class OutputMarker:
    """The content of a ``.auvnav-output`` marker.

    Attributes
    ----------
    kind : str
        What the folder holds (``"bundle"``, ``"run"``, ``"demo"``, ``"eval"``, ...); only an output of the same
        kind may replace it.
    command : str
        The command that wrote it (``"auvnav run"``).
    version : str
        auvnav's version when it was written.
    created_utc : str
        ISO 8601 time of writing.
    complete : bool
        False while the folder is being built (a temporary folder), true once it was moved into place.
    """

    kind: str
    command: str
    version: str
    created_utc: str
    complete: bool

    def to_json(self) -> str:
        """The marker file's text."""
        return json.dumps(
            {
                "auvnav_output": 1,
                "kind": self.kind,
                "command": self.command,
                "version": self.version,
                "created_utc": self.created_utc,
                "complete": self.complete,
            },
            indent=2,
        )


def _a(words: str) -> str:
    """``words`` with its indefinite article: "an eval", "an HTML file", "a run"."""
    first = words.split()[0] if words.split() else words
    vowel = first[:1].lower() in "aeiou" or (first.isupper() and first[:1] in "AEFHILMNORSX")
    return f"{'an' if vowel else 'a'} {words}"


def _version() -> str:
    from . import __version__

    return str(__version__)


def _new_marker(kind: str, command: str | None, *, complete: bool) -> OutputMarker:
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return OutputMarker(kind, command or f"auvnav ({kind})", _version(), now, complete)


def mark_output(folder: str | Path, *, kind: str, command: str | None = None) -> OutputMarker:
    """Write a complete marker into ``folder`` (for outputs built in place, e.g. a resumable campaign folder).

    Check the folder first with :func:`check_output_dir`; the marker is written atomically.
    """
    from .atomic import atomic_write_text

    marker = _new_marker(kind, command, complete=True)
    atomic_write_text(Path(folder) / MARKER, marker.to_json() + "\n")
    return marker


def read_marker(folder: str | Path) -> OutputMarker | None:
    """The marker of ``folder``, or None when it has none.

    Raises
    ------
    UnsafeOutputError
        The marker exists but is not a marker auvnav wrote (unreadable, not JSON, fields missing).
    """
    path = Path(folder) / MARKER
    try:
        st = path.lstat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise UnsafeOutputError(f"{path}: cannot read the output marker ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode) or st.st_size > _MAX_MARKER_BYTES:
        raise UnsafeOutputError(f"{path}: not an auvnav output marker (expected a small JSON file)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        kind, command, version = str(data["kind"]), str(data["command"]), str(data["version"])
        created, complete = str(data.get("created_utc", "")), bool(data.get("complete", True))
        if data.get("auvnav_output") != 1 or not kind:
            raise ValueError
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        raise UnsafeOutputError(
            f"{path}: not an auvnav output marker (expected JSON with auvnav_output, kind, command, version)"
        ) from None
    return OutputMarker(kind, command, version, created, complete)


def _resolve(p: str | Path) -> Path:
    try:
        return Path(os.path.abspath(p)).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise UnsafeOutputError(f"{p}: cannot resolve the path ({exc})") from None


def _check_inputs(out: Path, real: Path, inputs: Iterable[str | Path | None]) -> None:
    for item in inputs:
        if item is None:
            continue
        inp = _resolve(item)
        if real == inp:
            raise UnsafeOutputError(f"{out}: is the input {item}; choose another output folder")
        if real.is_relative_to(inp):
            raise UnsafeOutputError(f"{out}: is inside the input {item}; choose a folder outside it")
        if inp.is_relative_to(real):
            raise UnsafeOutputError(f"{out}: contains the input {item}; choose a folder that does not")


def _check_writable_parent(out: Path, real: Path) -> None:
    probe = real.parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise UnsafeOutputError(f"{out}: cannot write there ({probe} is not a folder)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UnsafeOutputError(f"{out}: cannot write there ({probe} is not writable)")


def check_output_dir(
    out: str | Path,
    *,
    kind: str,
    inputs: Iterable[str | Path | None] = (),
    overwrite: bool = False,
) -> OutputMarker | None:
    """Refuse an output folder auvnav must not write (see the module docstring for the rules).

    Parameters
    ----------
    out : str or Path
        The folder to write.
    kind : str
        What will be written there (``"run"``, ``"bundle"``, ...).
    inputs : iterable of path
        Every file or folder the command reads (None entries are ignored).
    overwrite : bool
        Allow replacing an earlier auvnav output of the same kind.

    Returns
    -------
    OutputMarker or None
        The marker of the output that will be replaced, None when there is none.

    Raises
    ------
    UnsafeOutputError
        One line naming ``out`` and the reason.
    """
    out = Path(out)
    if not str(out).strip():
        raise UnsafeOutputError("--out: empty path; name a new folder")
    real = _resolve(out)
    cwd = _resolve(Path.cwd())
    if real == cwd:
        raise UnsafeOutputError(f"{out}: is the current directory; name a new folder for the output")
    if cwd.is_relative_to(real):
        raise UnsafeOutputError(f"{out}: contains the current directory; name a new folder for the output")
    if out.is_symlink():
        raise UnsafeOutputError(f"{out}: is a symbolic link; name the folder itself or a new one")
    _check_inputs(out, real, inputs)
    if not out.exists():
        _check_writable_parent(out, real)
        return None
    if not out.is_dir():
        raise UnsafeOutputError(f"{out}: exists and is not a folder")
    marker = read_marker(out)
    if marker is None:
        try:
            empty = next(out.iterdir(), None) is None
        except OSError as exc:
            raise UnsafeOutputError(f"{out}: cannot list the folder ({exc.strerror or exc})") from None
        if not empty:
            raise UnsafeOutputError(
                f"{out}: is a non-empty folder that auvnav did not write (no {MARKER}); "
                "name a new or empty folder, auvnav never replaces your files"
            )
        _check_writable_parent(out, real)
        return None
    if marker.kind != kind:
        raise UnsafeOutputError(
            f"{out}: holds an auvnav {marker.kind} output, not {_a(kind)} output; name another folder"
        )
    if not overwrite:
        raise UnsafeOutputError(
            f"{out}: already exists (an earlier auvnav {kind} output); pass --overwrite to replace it"
        )
    _check_writable_parent(out, real)
    return marker


def check_output_file(
    path: str | Path,
    *,
    inputs: Iterable[str | Path | None] = (),
    overwrite: bool = False,
    what: str = "file",
    suffixes: Iterable[str] = (),
    signature: bytes | None = None,
) -> None:
    """Refuse a single output file that would replace an input, a folder, a special file or (without
    ``overwrite``, which the message offers only where it would replace the file) an existing file; with
    ``suffixes`` (e.g. ``(".html", ".htm")``), ``overwrite`` replaces only
    an existing file of that kind (a ``report --out BUNDLE/imu.csv --overwrite`` is refused), and with
    ``signature`` only one whose first 4 kB hold it, i.e. a file auvnav wrote (a user's own ``notes.html`` is
    refused even with ``overwrite``).

    Raises
    ------
    UnsafeOutputError
        One line naming ``path`` and the reason.
    """
    path = Path(path)
    real = _resolve(path)
    _check_inputs(path, real, inputs)
    if path.is_symlink() and not overwrite:
        raise UnsafeOutputError(f"{path}: is a symbolic link; pass --overwrite to replace the link with a {what}")
    if path.exists():
        if path.is_dir():
            raise UnsafeOutputError(f"{path}: is a folder, expected a {what} name")
        if not path.is_file():
            raise UnsafeOutputError(f"{path}: is a special file (device, FIFO or socket), expected a {what} name")
        # the file's kind first: --overwrite is offered only where it would replace the file (a user's
        # notes.txt was told to pass --overwrite, which then refused it)
        kinds = tuple(x.lower() for x in suffixes)
        if kinds and path.suffix.lower() not in kinds:
            raise UnsafeOutputError(
                f"{path}: already exists and is not {_a(what)} (expected a name ending {' or '.join(kinds)}); "
                "auvnav replaces only a file of the kind it writes"
            )
        if signature is not None:
            try:
                with path.open("rb") as fh:
                    head = fh.read(4096)
            except OSError as exc:
                raise UnsafeOutputError(f"{path}: cannot be read to check it ({exc.strerror or exc})") from None
            if signature not in head:
                raise UnsafeOutputError(
                    f"{path}: already exists and is not {_a(what)} auvnav wrote; auvnav never replaces your files "
                    "(name another file)"
                )
        if not overwrite:
            raise UnsafeOutputError(f"{path}: already exists; pass --overwrite to replace it")
    _check_writable_parent(path, real)


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stale(parent: Path, name: str, tag: str) -> Iterator[Path]:
    pattern = re.compile(rf"^\.{re.escape(name)}\.{tag}\.(\d+)\.[A-Za-z0-9_]+$")
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for p in entries:
        m = pattern.match(p.name)
        if m is None or int(m.group(1)) == os.getpid() or _pid_alive(int(m.group(1))):
            continue
        if p.is_dir() and not p.is_symlink() and (p / MARKER).is_file():
            yield p


def clean_stale(out: str | Path) -> list[Path]:
    """Remove the hidden temporary folders that killed runs left beside ``out``; returns those removed.

    Only folders named like auvnav's temporaries *and* holding a marker *and* whose process is gone are touched.
    When ``out`` is missing and a killed swap left the previous output aside, that output is moved back first.
    """
    out = Path(out)
    parent = out.parent
    removed: list[Path] = []
    for old in _stale(parent, out.name, _OLD_TAG):
        if not out.exists() and not out.is_symlink():
            with contextlib.suppress(OSError):
                os.replace(old, out)
                continue
        shutil.rmtree(old, ignore_errors=True)
        removed.append(old)
    for tmp in _stale(parent, out.name, _TMP_TAG):
        shutil.rmtree(tmp, ignore_errors=True)
        removed.append(tmp)
    return removed


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2``); False when the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(tmp: Path, out: Path) -> None:
    """Move the complete ``tmp`` to ``out``, replacing what is there only now; the old content is removed."""
    if not out.exists():
        os.replace(tmp, out)
        return
    if _exchange(tmp, out):
        shutil.rmtree(tmp, ignore_errors=True)  # now holds the previous output
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.{_OLD_TAG}.{os.getpid()}.", dir=out.parent))
    os.rmdir(old)
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def output_dir(
    out: str | Path,
    *,
    kind: str,
    command: str | None = None,
    inputs: Iterable[str | Path | None] = (),
    overwrite: bool = False,
) -> Iterator[Path]:
    """Build an auvnav output folder under a temporary name and swap it in only when the block succeeds.

    Parameters
    ----------
    out : str or Path
        The final folder.
    kind : str
        What the folder holds (recorded in the marker; only the same kind may replace it).
    command : str, optional
        The command writing it (recorded in the marker), e.g. ``"auvnav run"``.
    inputs : iterable of path
        Every file or folder the command reads; ``out`` may not be, be inside, or contain any of them.
    overwrite : bool
        Replace an earlier auvnav output of the same kind (the old one stays until the new one is complete).

    Yields
    ------
    Path
        The temporary folder to write into (its marker is already there; do not remove it).

    Raises
    ------
    UnsafeOutputError
        Before anything is written, when ``out`` must not be written (module docstring).
    OutputError
        The folder cannot be created or moved into place.
    """
    out = Path(out)
    inputs = tuple(inputs)
    clean_stale(out)
    check_output_dir(out, kind=kind, inputs=inputs, overwrite=overwrite)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.{_TMP_TAG}.{os.getpid()}.", dir=out.parent))
        (tmp / MARKER).write_text(_new_marker(kind, command, complete=False).to_json() + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output folder ({exc.strerror or exc})") from None
    try:
        yield tmp
        (tmp / MARKER).write_text(_new_marker(kind, command, complete=True).to_json() + "\n", encoding="utf-8")
        publish_tree(tmp)
        # re-check just before the swap: something may have appeared at ``out`` meanwhile
        check_output_dir(out, kind=kind, inputs=inputs, overwrite=overwrite)
        try:
            _swap_in(tmp, out)
        except OSError as exc:
            raise OutputError(f"{out}: cannot move the output into place ({exc.strerror or exc})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
