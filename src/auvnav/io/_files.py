"""Reading a whole input file for the importers, with the one-line errors they share."""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError


def read_input_bytes(path: Path, *, text: str | None = None) -> bytes:
    """Return the bytes of ``path``; ``text`` names the expected text format and rejects binary data.

    Raises
    ------
    DataError
        ``"<path>: cannot read (...)"`` for an unreadable file; ``"<path>: binary data, expected <text>"`` when
        ``text`` is given and a NUL byte occurs in the first 4 KiB.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if text is not None and b"\x00" in raw[:4096]:
        raise DataError(f"{path}: binary data, expected {text}")
    return raw
