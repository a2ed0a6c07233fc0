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
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..types import Trajectory

__all__ = ["format_tum", "read_tum", "write_tum"]


def format_tum(traj: Trajectory) -> str:
    """The TUM text of a trajectory (what :func:`write_tum` writes)."""
    if traj.att is not None:
        quat_xyzw = traj.att.as_quat()
    else:
        quat_xyzw = np.tile([0.0, 0.0, 0.0, 1.0], (len(traj), 1))
    rows = np.column_stack([traj.t, traj.pos_n, quat_xyzw])
    lines = [f"# {traj.name}: t north east down qx qy qz qw (R_nb), auvnav"]
    lines += [" ".join(f"{v:.9f}" if k == 0 else f"{v:.9g}" for k, v in enumerate(r)) for r in rows]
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
