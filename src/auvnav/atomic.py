"""Atomic output: write to a temporary name beside the target, then rename, so nothing is left half-written.

A foundation utility (below every subsystem) so that any layer, the simulator included, writes its outputs the same
way. Temporary files and folders are created private (``mkstemp``/``mkdtemp`` use 0600/0700) and given the usual
permissions of a new file or folder under the process umask just before they are renamed into place.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError

__all__ = ["atomic_dir", "atomic_write_bytes", "atomic_write_text", "publish_tree"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _publish_mode(path: str | Path, *, folder: bool) -> None:
    """Give a private temporary file/folder the mode an ordinary ``open``/``mkdir`` would (0666/0777 & ~umask)."""
    os.chmod(path, (0o777 if folder else 0o666) & ~_umask())


def publish_tree(folder: str | Path) -> None:
    """Give a private temporary folder, and the private folders inside it, the usual permissions of a new folder."""
    folder = Path(folder)
    _publish_mode(folder, folder=True)
    for sub in folder.rglob("*"):
        if sub.is_dir() and not sub.is_symlink() and sub.stat().st_mode & 0o777 == 0o700:
            _publish_mode(sub, folder=True)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + ``os.replace``)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        _publish_mode(tmp, folder=False)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_dir(path: str | Path, *, overwrite: bool = True) -> Iterator[Path]:
    """Build a folder under a temporary name and move it into place only when the block succeeds.

    On any exception the temporary folder is removed and ``path`` is left as it was. This is the bare mechanism:
    commands write their folders through :func:`auvnav.outputs.output_dir`, which adds the marker file and the
    checks that keep auvnav from replacing the user's files or its own inputs.

    Parameters
    ----------
    path : str or Path
        Final folder.
    overwrite : bool
        Replace an existing folder at ``path`` (only after the new one is complete).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: exists and is not a folder")
    if path.exists() and not overwrite:
        raise OutputError(f"{path}: already exists")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as exc:
        raise OutputError(f"{path}: cannot create output folder ({exc.strerror or exc})") from None
    try:
        yield tmp
        publish_tree(tmp)
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
