"""TUM trajectory text files: one pose per line, ``t x y z qx qy qz qw`` (Sturm et al. 2012).

auvnav writes its ``n``-frame positions (north, east, down, m) as ``x y z`` and the attitude ``R_nb`` as the unit
quaternion ``qx qy qz qw`` (scalar last). A trajectory without attitudes is written with the identity quaternion
(so tools comparing positions only, e.g. ``evo_ape`` with its default translation part, read it correctly), and a
file whose every quaternion is exactly the identity is read back as a trajectory without attitudes (a GPS
reference), so that no yaw error is computed against it.
Lines starting with ``#`` are comments.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..types import Trajectory
from ..units import decimal_ns

__all__ = ["epoch_ns", "format_tum", "format_tum_times", "read_tum", "write_tum"]


def epoch_ns(t: ArrayLike, offset_s: float = 0.0) -> NDArray[np.int64]:
    """Integer nanoseconds of ``t + offset_s`` (s), without the float64 rounding of the sum.

    A Unix time near 1.1e9 s held in a float64 has a step of 0.24 us, so ``t + start_unix_s`` printed to the
    nanosecond shows noise (``1093455407.042000055``), and so does a fractional start time itself (a Ping360
    log's ``1601118118.491`` is the float ``1601118118.49099993...``). Each time and the offset are read as the
    decimals they were written as (:func:`auvnav.units.decimal_ns`) and added as integers, so each result is the
    decimal sum, exact to the nanosecond.
    """
    return decimal_ns(t) + decimal_ns(float(offset_s))


def format_tum_times(t: ArrayLike, offset_s: float = 0.0) -> list[str]:
    """``t + offset_s`` as decimal text with 9 fractional digits (the TUM time column), see :func:`epoch_ns`."""
    out = []
    for v in epoch_ns(t, offset_s).tolist():
        sec, sub = divmod(abs(v), 1_000_000_000)
        out.append(f"{'-' if v < 0 else ''}{sec}.{sub:09d}")
    return out


def format_tum(traj: Trajectory, *, time_offset_s: float | None = None, length_unit: str | None = None) -> str:
    """The TUM text of a trajectory (what :func:`write_tum` writes).

    With ``time_offset_s`` (a mission's ``start_unix_s``) the times are ``t + time_offset_s``, exact to the
    nanosecond (:func:`epoch_ns`), and the header names the column ``unix_time``. ``length_unit`` (a scale-free
    track's, e.g. ``"unit floor distance ..."``) is said in a second comment line (evo and :func:`read_tum` skip
    ``#`` lines); metres need none.
    """
    if traj.att is not None:
        quat_xyzw = traj.att.as_quat()
    else:
        quat_xyzw = np.tile([0.0, 0.0, 0.0, 1.0], (len(traj), 1))
    values = np.column_stack([traj.pos_n, quat_xyzw]) + 0.0  # + 0.0 turns -0.0 into 0
    times = format_tum_times(traj.t, 0.0 if time_offset_s is None else time_offset_s)
    col = "t" if time_offset_s is None else "unix_time"
    lines = [f"# {traj.name}: {col} north east down qx qy qz qw (R_nb), auvnav"]
    if length_unit is not None:
        lines.append(f"# length unit: {length_unit}")
    lines += [" ".join([tt, *(f"{v:.9g}" for v in r)]) for tt, r in zip(times, values, strict=True)]
    return "\n".join(lines) + "\n"


def write_tum(traj: Trajectory, path: str | Path) -> Path:
    """Write a trajectory as a TUM file, atomically; returns the path."""
    from ..io.atomic import atomic_write_text

    path = Path(path)
    atomic_write_text(path, format_tum(traj))
    return path


def read_tum(path: str | Path, *, name: str | None = None) -> Trajectory:
    """Read a TUM trajectory file.

    Parameters
    ----------
    path : str or Path
        The file.
    name : str, optional
        Trajectory name (default: the file stem).

    Returns
    -------
    Trajectory
        With positions and attitudes; quaternions are normalised. Without attitudes (``att`` None) when every
        quaternion is exactly ``0 0 0 1``, as auvnav writes a trajectory that has none.

    Raises
    ------
    DataError
        Missing file, a line without 8 numbers, a zero quaternion, or non-increasing times (naming the line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"{path}: TUM file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from None
    rows, lines = [], []
    for k, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise DataError(f"{path}:{k}: expected 8 numbers 't x y z qx qy qz qw', got {len(parts)}")
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise DataError(f"{path}:{k}: not a number in {s!r}") from None
        if not np.all(np.isfinite(vals)):
            raise DataError(f"{path}:{k}: NaN or infinite value")
        q = np.asarray(vals[4:])
        scale = float(np.abs(q).max())
        if scale == 0.0 or np.linalg.norm(q / scale) * scale < 1e-9:
            raise DataError(f"{path}:{k}: zero quaternion")
        if scale > 1e100:  # normalised below; scaled first so that the norm does not overflow
            vals[4:] = list(q / scale)
        rows.append(vals)
        lines.append(k)
    if len(rows) < 2:
        raise DataError(f"{path}: needs at least 2 poses, found {len(rows)}")
    a = np.array(rows)
    d = np.diff(a[:, 0])
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        raise DataError(f"{path}:{lines[i]}: time {float(a[i, 0])!r} s is not after {float(a[i - 1, 0])!r} s")
    no_attitude = bool(np.all(a[:, 4:8] == [0.0, 0.0, 0.0, 1.0]))
    att = None if no_attitude else Rotation.from_quat(a[:, 4:8])
    return Trajectory(a[:, 0], a[:, 1:4], att, name=name or path.stem)
