"""A small TOML writer for nested dicts of scalars and arrays (what ``mission.toml`` needs; no new dependency).

Writes TOML 1.0 that :mod:`tomllib` reads back to the same values: strings as basic strings with escapes, floats
in Python's shortest round-trip form (``inf``/``nan`` as TOML spells them), ints, booleans, arrays of those, and
nested tables as ``[a.b]`` headers. ``None`` values are left out (TOML has no null).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["dumps_toml"]

_BARE = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _key(k: str) -> str:
    return k if k and set(k) <= _BARE else _string(k)


def _string(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _table(d: Mapping[str, Any], prefix: str, out: list[str]) -> None:
    scalars = [(k, v) for k, v in d.items() if v is not None and not isinstance(v, Mapping)]
    subs = [(k, v) for k, v in d.items() if isinstance(v, Mapping)]
    if prefix and (scalars or not subs):
        out.append(f"[{prefix}]")
    for k, v in scalars:
        out.append(f"{_key(k)} = {_value(v)}")
    if scalars or (prefix and not subs):
        out.append("")
    for k, v in subs:
        _table(v, f"{prefix}.{_key(k)}" if prefix else _key(k), out)


def dumps_toml(data: Mapping[str, Any], *, header: str = "") -> str:
    """Serialise a nested mapping as TOML.

    Parameters
    ----------
    data : mapping
        Keys are strings; values are bool, int, float, str, lists/tuples of those, ``None`` (skipped) or nested
        mappings (tables).
    header : str
        Comment text put at the top, one ``#`` line per line.

    Returns
    -------
    str
        TOML text ending in a newline.
    """
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    if out:
        out.append("")
    _table(data, "", out)
    return "\n".join(out).rstrip() + "\n"
