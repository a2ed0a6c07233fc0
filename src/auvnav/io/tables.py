"""Strict, fast reading and exact writing of the bundle's CSV tables.

A table is UTF-8 text: one header line of comma-separated, unit-suffixed column names, then one line per sample
with exactly as many comma-separated values. Numbers are decimal floats (``nan`` where a column allows a missing
value, never ``inf``). Lines may end in LF or CRLF; blank lines are allowed only at the end of the file.

Reading takes a fast path (the pandas C parser on the whole file, plus byte counts of commas and newlines that
prove every line had the right number of fields) and, when that fails, an exact line-by-line scan whose only job
is to find the first bad line and say what is wrong with it: ``imu.csv:12: column 'gyro_x_rad_s': expected a
number, got 'abc'``. Whatever the fast path accepts, the scan accepts too; the scan is the specification.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ._files import read_input_bytes

__all__ = ["Column", "read_table", "format_table"]


@dataclass(frozen=True)
class Column:
    """One column of a table schema.

    Attributes
    ----------
    name : str
        Header name, unit-suffixed (``gyro_x_rad_s``).
    required : bool
        Whether the header must contain it.
    allow_nan : bool
        Whether ``nan`` (a missing value) may appear; infinities never may.
    text : bool
        A text column (file names); all others are float64.
    """

    name: str
    required: bool = True
    allow_nan: bool = False
    text: bool = False


def _fail(path: Path | str, line: int | None, msg: str) -> DataError:
    loc = f"{path}:{line}" if line is not None else f"{path}"
    return DataError(f"{loc}: {msg}", index=None if line is None else line - 2)


def _parse_header(path: Path | str, first: str, schema: Sequence[Column]) -> list[Column]:
    names = [h.strip() for h in first.rstrip("\r").split(",")]
    known = {c.name: c for c in schema}
    cols: list[Column] = []
    seen: set[str] = set()
    expected = ",".join(c.name for c in schema if c.required)
    for h in names:
        if h not in known:
            raise _fail(path, 1, f"unknown column {h!r}; expected the header {expected!r} (see docs/mission-format.md)")
        if h in seen:
            raise _fail(path, 1, f"column {h!r} appears twice in the header")
        seen.add(h)
        cols.append(known[h])
    for c in schema:
        if c.required and c.name not in seen:
            raise _fail(path, 1, f"missing column {c.name!r}; expected the header {expected!r}")
    return cols


def _to_float(s: str) -> float | None:
    """Python float parsing, minus the spellings a CSV number should not have."""
    t = s.strip()
    if not t or "_" in t:
        return None
    try:
        return float(t)
    except ValueError:
        return None


def _slow_scan(path: Path | str, lines: list[str], cols: list[Column]) -> dict[str, np.ndarray]:
    """Parse line by line; raise at the first bad line. ``lines[0]`` is the header."""
    n = len(cols)
    data: list[list[object]] = [[] for _ in cols]
    last = len(lines)
    while last > 1 and not lines[last - 1].strip():
        last -= 1
    for ln in range(1, last):
        line = lines[ln].rstrip("\r")
        lineno = ln + 1
        if not line.strip():
            raise _fail(path, lineno, f"blank line; expected {n} comma-separated values")
        fields = line.split(",")
        if len(fields) != n:
            what = "truncated line" if len(fields) < n else "too many values"
            raise _fail(
                path,
                lineno,
                f"{what}: expected {n} comma-separated values ({','.join(c.name for c in cols)}), got {len(fields)}",
            )
        for j, (c, f) in enumerate(zip(cols, fields, strict=True)):
            if c.text:
                data[j].append(f.strip())
                continue
            v = _to_float(f)
            if v is None:
                raise _fail(path, lineno, f"column {c.name!r}: expected a number, got {f.strip()!r}")
            data[j].append(v)
    out: dict[str, np.ndarray] = {}
    for c, d in zip(cols, data, strict=True):
        out[c.name] = np.array(d, dtype=object) if c.text else np.array(d, dtype=np.float64)
    return out


def _content_end(raw: bytes) -> int:
    """Length of ``raw`` without its trailing whitespace (no copy)."""
    i = len(raw)
    while i > 0 and raw[i - 1] in b" \t\r\n":
        i -= 1
    return i


def _fast(raw: bytes, end: int, cols: list[Column]) -> dict[str, np.ndarray] | None:
    """The pandas C parser plus field-count proofs; None when anything looks off."""
    if any(c.text for c in cols):
        return None
    n_cr = raw.count(b"\r", 0, end)
    if n_cr and n_cr != raw.count(b"\r\n", 0, end):
        return None  # a bare CR: let the scan decide
    n_lines = raw.count(b"\n", 0, end) + 1  # header included
    if raw.count(b",", 0, end) != (len(cols) - 1) * n_lines:
        return None
    import pandas as pd

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            df = pd.read_csv(
                io.BytesIO(raw),
                dtype=np.float64,
                keep_default_na=False,
                na_values=["nan", "NaN"],
                quoting=csv.QUOTE_NONE,
                index_col=False,
                header=0,
                engine="c",
            )
    except Exception:  # any parser complaint: the exact scan will find and name it
        return None
    if len(df) != n_lines - 1 or df.shape[1] != len(cols):
        return None  # blank or whitespace-only lines were skipped
    arr = df.to_numpy(dtype=np.float64)
    return {c.name: np.ascontiguousarray(arr[:, j]) for j, c in enumerate(cols)}


def _decode(name: str, raw: bytes) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise _fail(name, line, f"not UTF-8 text (byte {raw[exc.start]:#04x})") from None


def read_table(path: Path, schema: Sequence[Column], *, label: str | None = None) -> dict[str, np.ndarray]:
    """Read a CSV table strictly.

    Parameters
    ----------
    path : Path
        The file.
    schema : sequence of Column
        Known columns; the header may list them in any order but must hold every required one and no other.
    label : str, optional
        How the file is named in messages (default: ``path``).

    Returns
    -------
    dict of str to ndarray
        Column name to a float64 array of shape (N,) (object array of str for text columns); only the columns
        present in the header.

    Raises
    ------
    DataError
        Missing or unreadable file, not UTF-8, empty file, header only, bad header, blank line, wrong number of
        values, text in a number, NaN where not allowed or any infinity; the message names the file and line.
    """
    name = label if label is not None else str(path)
    try:
        raw = read_input_bytes(Path(path), what="CSV table")
    except DataError as exc:  # name the file as the caller does
        msg = str(exc)
        raise DataError(name + msg[len(str(path)) :] if msg.startswith(str(path)) else msg) from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    end = _content_end(raw)
    if end == 0:
        raise DataError(f"{name}: empty file; expected a header line {','.join(c.name for c in schema)!r}")
    nul = raw.find(b"\x00", 0, end)
    if nul >= 0:
        raise _fail(name, raw.count(b"\n", 0, nul) + 1, "NUL byte; expected comma-separated text")
    nl = raw.find(b"\n", 0, end)
    first = _decode(name, raw[: nl if nl >= 0 else end])
    cols = _parse_header(name, first, schema)
    out = _fast(raw, end, cols)
    if out is None:
        out = _slow_scan(name, _decode(name, raw).split("\n"), cols)
    n = len(next(iter(out.values())))
    if n == 0:
        raise _fail(name, None, "header only, no data rows; expected at least one sample")
    for c in cols:
        if c.text:
            continue
        a = out[c.name]
        bad = np.isinf(a) if c.allow_nan else ~np.isfinite(a)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            allowed = "a finite number or nan" if c.allow_nan else "a finite number"
            raise _fail(name, i + 2, f"column {c.name!r}: expected {allowed}, got {float(a[i])!r}")
    return out


def _fmt_col(a: NDArray, text: bool) -> list[str]:
    if text:
        return [str(x) for x in a]
    a = np.asarray(a, dtype=np.float64)
    return [repr(float(x)) if math.isfinite(x) else "nan" for x in a.tolist()]


def format_table(columns: dict[str, NDArray], *, text: Sequence[str] = ()) -> str:
    """Format columns as a CSV table that reads back exactly (shortest round-trip float repr).

    Parameters
    ----------
    columns : dict of str to ndarray
        Column name to values, each shape (N,). Non-finite floats are written ``nan``.
    text : sequence of str
        Names of text columns (written as given; they must not contain commas or newlines).

    Returns
    -------
    str
        Header line plus N data lines, each LF-terminated.
    """
    names = list(columns)
    lines = [",".join(names)]
    if not text:
        # one float64 block, Python's shortest round-trip repr per value (``nan`` for NaN)
        block = np.column_stack([np.asarray(columns[k], dtype=np.float64) for k in names])
        fmt = ",".join(["%r"] * len(names))
        lines.extend(fmt % tuple(row) for row in block.tolist())
    else:
        cols = [_fmt_col(columns[k], k in text) for k in names]
        lines.extend(",".join(row) for row in zip(*cols, strict=True))
    return "\n".join(lines) + "\n"
