"""Writing TOML (``mission.toml``, proposed import maps) with the maintained ``tomli-w`` writer.

:func:`dumps_toml` adds what auvnav needs around :func:`tomli_w.dumps`: a comment header, and a clear policy for
``None``, which TOML cannot spell: a ``None`` value of a table key means "absent" and the key is left out; a
``None`` inside an array has no such meaning and is refused (:class:`~auvnav.errors.DataError` naming the key),
never silently dropped. Floats are written in Python's shortest round-trip form (``inf``/``nan`` as TOML spells
them), so :mod:`tomllib` reads back exactly the values written.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
import tomli_w

from ..errors import DataError

__all__ = ["dumps_toml"]


def _clean(value: Any, where: str) -> Any:
    """``value`` with None-valued table keys removed; DataError for None in an array or an unwritable type."""
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise DataError(f"TOML {where or 'top level'}: key {k!r} is not a string")
            if v is not None:
                out[k] = _clean(v, f"{where}.{k}" if where else k)
        return out
    if isinstance(value, (list, tuple)):
        items = []
        for i, v in enumerate(value):
            if v is None:
                raise DataError(f"TOML {where}[{i}]: None inside an array cannot be written (TOML has no null)")
            items.append(_clean(v, f"{where}[{i}]"))
        return items
    if isinstance(value, np.bool_):
        return bool(value)
    for base in (bool, numbers.Integral, numbers.Real, str):  # numpy scalars become plain Python ones
        if isinstance(value, base):
            return {numbers.Integral: int, numbers.Real: float}.get(base, base)(value)  # type: ignore[call-overload]
    raise DataError(f"TOML {where}: cannot write a {type(value).__name__} (expected bool, int, float, str, array)")


def dumps_toml(data: Mapping[str, Any], *, header: str = "") -> str:
    """Serialise a nested mapping as TOML.

    Parameters
    ----------
    data : mapping
        Keys are strings; values are bool, int, float, str, lists/tuples of those (or of mappings: arrays of
        tables), nested mappings (tables), or ``None`` for an absent key.
    header : str
        Comment text put at the top, one ``#`` line per line.

    Returns
    -------
    str
        TOML text ending in a newline.

    Raises
    ------
    DataError
        ``None`` inside an array, a non-string key or a value of another type, naming its dotted key.
    """
    text = tomli_w.dumps(_clean(data, ""))
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    if lines:
        lines.append("")
    return ("\n".join(lines) + "\n" if lines else "") + text.rstrip() + "\n"
