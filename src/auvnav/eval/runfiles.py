"""Trajectory files of a run folder and the evaluation of a whole run folder.

A run folder (written by ``auvnav run``) holds:

* ``trajectory.csv``: the main estimate. Columns (units in the names): ``t_s, north_m, east_m, down_m,
  roll_rad, pitch_rad, yaw_rad, vel_north_m_s, vel_east_m_s, vel_down_m_s``, the six position covariance entries
  ``cov_nn_m2 ... cov_dd_m2`` (same names as a bundle's ``truth.csv``, so either reads the other), and one-sigma
  columns ``sigma_north_m, sigma_east_m, sigma_down_m, sigma_vel_north_m_s, ..., sigma_att_n_rad,
  sigma_att_e_rad, sigma_att_d_rad`` (attitude error about the ``n`` axes), and, when the mission's geodetic
  origin is known, ``lat_deg, lon_deg, alt_m`` (WGS 84). Groups are present only when known.
* ``estimators/<name>.csv``: every estimator run, same columns (``fused``, ``smoothed``, ``ins_only``, ...).
* ``truth.csv``: the bundle's truth or reference, same columns.
* ``metrics.json``: ``{"reference": ..., "alignment": ..., "estimators": {name: Metrics.to_dict()}}``.

A scale-free run (a camera chain without an altimeter: its lengths are in units of the camera's floor distance,
not metres; ``run.json`` ``length_unit``) writes its estimates with ``_fd`` in place of ``_m`` in the names
(``north_fd, east_fd, down_fd``, ``vel_north_fd_s``, ``cov_nn_fd2``, ``sigma_north_fd``, ...; no geodetic
columns), :data:`FLOOR_UNIT`; :func:`read_trajectory_csv` reads either.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..io import Column, atomic_write_text, format_table, read_json_object, read_table
from ..io._files import run_folder_hint
from ..types import Trajectory
from ..types.georef import Georef
from .config import EvalConfig
from .metrics import Consistency, Metrics, consistency, evaluate
from .tum import read_tum

__all__ = [
    "selection_length_unit",
    "sim3_scale_note",
    "ESTIMATORS_DIR",
    "ESTIMATOR_ORDER",
    "METRICS_FILE",
    "PRIMARY_ORDER",
    "TRAJECTORY_FILE",
    "TRUTH_FILE",
    "RunEvaluation",
    "evaluate_run",
    "format_trajectory_csv",
    "resolve_alignment",
    "run_primary",
    "load_trajectory",
    "nis_summary",
    "primary_estimate",
    "read_trajectory_csv",
    "write_metrics_json",
    "write_trajectory_csv",
]

TRAJECTORY_FILE = "trajectory.csv"
TRUTH_FILE = "truth.csv"
METRICS_FILE = "metrics.json"
ESTIMATORS_DIR = "estimators"

_POS = ("north_m", "east_m", "down_m")
_RPY = ("roll_rad", "pitch_rad", "yaw_rad")
_VEL = ("vel_north_m_s", "vel_east_m_s", "vel_down_m_s")
_COV = ("cov_nn_m2", "cov_ne_m2", "cov_nd_m2", "cov_ee_m2", "cov_ed_m2", "cov_dd_m2")
_COV_IDX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_SIG_POS = ("sigma_north_m", "sigma_east_m", "sigma_down_m")
_SIG_VEL = ("sigma_vel_north_m_s", "sigma_vel_east_m_s", "sigma_vel_down_m_s")
_SIG_ATT = ("sigma_att_n_rad", "sigma_att_e_rad", "sigma_att_d_rad")
GEO_COLUMNS = ("lat_deg", "lon_deg", "alt_m")
"""Geodetic columns of a georeferenced run's trajectory CSV (WGS 84 latitude, longitude, ellipsoidal height)."""

SCHEMA = (
    Column("t_s"),
    *(Column(c) for c in _POS),
    *(Column(c, required=False) for c in _RPY + _VEL + _COV + _SIG_POS + _SIG_VEL + _SIG_ATT + GEO_COLUMNS),
)

FLOOR_UNIT = "fd"
"""The column-name unit of a scale-free run's lengths: the camera's floor distance (``north_fd`` ...)."""
LENGTH_UNITS = {"m": "m", FLOOR_UNIT: "unit floor distance (scale-free camera chain: not metres)"}
"""Column-name unit -> what it is (``run.json`` ``length_unit`` holds the value)."""


def selection_length_unit(selection: Mapping[str, Any]) -> str | None:
    """The unit of a run's estimates from its sensor selection (``RunResult.selection``, run.json's
    ``sensor_selection``): :data:`LENGTH_UNITS`' floor distance when the camera chain is scale-free
    (``camera_scale`` ``free ...``), else None (metres)."""
    scale = selection.get("camera_scale")
    return LENGTH_UNITS[FLOOR_UNIT] if isinstance(scale, str) and scale.startswith("free") else None


def sim3_scale_note(scales: Mapping[str, float]) -> str:
    """The metrics' line on the scale each estimate's ``sim3`` alignment took (``AlignmentResult.scale``), empty
    for none: ``sim3 scale, m per estimate unit: fused 1.01, ins_only 1.51e-05; ...``.

    The errors are of the track after the alignment, scale included, so sim3 can squeeze a metric track that
    diverged onto the reference (St Pere's ``ins_only``, 4,058 km out, reads 32.5 m ATE at 1.51e-05); its diverged
    mark is judged without the scale (:func:`auvnav.export.diverged_estimators`), so it is still marked. A
    scale-free chain's scale is its unit in metres. ``auvnav run`` / ``eval`` print the line under their table,
    the report under its metrics.

    Parameters
    ----------
    scales : mapping of str to float
        Estimator name -> its sim3 scale (reference metres per estimate unit), in the table's order.
    """
    if not scales:
        return ""
    return (
        f"sim3 scale, m per estimate unit: {', '.join(f'{k} {v:.3g}' for k, v in scales.items())}; a metric "
        "estimate far from 1 was rescaled onto the reference, so its errors are of the rescaled track (its "
        "diverged mark is judged without the scale)"
    )


def _fd_name(name: str) -> str:
    """A metre column's name in floor-distance units (``north_m`` -> ``north_fd``, ``cov_nn_m2`` -> ``cov_nn_fd2``)."""
    for old, new in (("_m_s", "_fd_s"), ("_m2", "_fd2")):
        if name.endswith(old):
            return name[: -len(old)] + new
    return name[:-2] + "_fd" if name.endswith("_m") else name


_LENGTH_COLUMNS = _POS + _VEL + _COV + _SIG_POS + _SIG_VEL
_TO_FD = {c: _fd_name(c) for c in _LENGTH_COLUMNS}
_FROM_FD = {v: k for k, v in _TO_FD.items()}
SCHEMA_FD = tuple(Column(_TO_FD.get(c.name, c.name), required=c.required) for c in SCHEMA if c.name not in GEO_COLUMNS)


def csv_length_unit(path: str | Path) -> str:
    """``"fd"`` when a trajectory CSV's header names floor-distance columns (``north_fd``), else ``"m"``.

    Only a regular file is sniffed, and only its first 64 KiB: a FIFO, ``/dev/zero`` or a file without line breaks
    is left to ``read_table``, which says what is wrong with it (an unbounded ``readline`` of ``/dev/zero`` filled
    the memory).
    """
    if not Path(path).is_file():
        return "m"
    try:
        with open(path, encoding="utf-8-sig") as fh:
            head = fh.readline(65536)
    except (OSError, UnicodeDecodeError):
        return "m"  # read_table says what is wrong with it
    return FLOOR_UNIT if "north_fd" in [h.strip() for h in head.split(",")] else "m"


def _diag(sigma: np.ndarray) -> np.ndarray:
    """(N, 3) one-sigma values -> (N, 3, 3) diagonal covariances."""
    return np.einsum("ni,ij->nij", sigma**2, np.eye(3))


def _sigma(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))


def format_trajectory_csv(
    traj: Trajectory,
    *,
    geo: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    length_unit: str = "m",
) -> str:
    """The CSV text of a trajectory in the run-folder format (module docstring).

    ``geo``: latitude, longitude (deg) and ellipsoidal height (m) of each sample, written as the last columns
    ``lat_deg, lon_deg, alt_m`` (a georeferenced run, :mod:`auvnav.export`); readers ignore them.
    ``length_unit``: ``"m"``, or :data:`FLOOR_UNIT` for a scale-free track (``north_fd`` ...; no ``geo``).
    """
    if length_unit not in LENGTH_UNITS:
        raise DataError(f"length_unit: expected one of {', '.join(LENGTH_UNITS)}, got {length_unit!r}")
    cols: dict[str, np.ndarray] = {"t_s": traj.t}
    cols.update(zip(_POS, traj.pos_n.T, strict=True))
    if traj.att is not None:
        cols.update(zip(_RPY, traj.rpy.T, strict=True))
    if traj.vel_n is not None:
        cols.update(zip(_VEL, traj.vel_n.T, strict=True))
    if traj.pos_cov_n is not None:
        cols.update({k: traj.pos_cov_n[:, i, j] for k, (i, j) in zip(_COV, _COV_IDX, strict=True)})
        cols.update(zip(_SIG_POS, _sigma(traj.pos_cov_n).T, strict=True))
    if traj.vel_cov_n is not None:
        cols.update(zip(_SIG_VEL, _sigma(traj.vel_cov_n).T, strict=True))
    if traj.att_cov is not None:
        cols.update(zip(_SIG_ATT, _sigma(traj.att_cov).T, strict=True))
    if length_unit == FLOOR_UNIT:
        if geo is not None:
            raise DataError("a scale-free track (floor-distance units) has no geodetic columns")
        cols = {_TO_FD.get(k, k): v for k, v in cols.items()}
    if geo is not None:
        cols.update(zip(GEO_COLUMNS, geo, strict=True))
    return format_table(cols)


def write_trajectory_csv(traj: Trajectory, path: str | Path) -> Path:
    """Write a trajectory CSV (run-folder format) atomically; returns the path."""
    path = Path(path)
    atomic_write_text(path, format_trajectory_csv(traj))
    return path


def _group(c: dict[str, np.ndarray], names: tuple[str, ...], label: str) -> np.ndarray | None:
    have = [n in c for n in names]
    if not any(have):
        return None
    if not all(have):
        missing = [n for n, h in zip(names, have, strict=True) if not h]
        raise DataError(f"{label}: columns {', '.join(missing)} missing (give all of {', '.join(names)} or none)")
    return np.column_stack([c[n] for n in names])


def read_trajectory_csv(path: str | Path, *, name: str | None = None) -> Trajectory:
    """Read a run-folder trajectory CSV (or a bundle's ``truth.csv``/``reference.csv``).

    A scale-free track's floor-distance columns (``north_fd`` ..., :func:`csv_length_unit`) are read as they are,
    into the same fields.

    Parameters
    ----------
    path : str or Path
    name : str, optional
        Trajectory name (default: the file stem).

    Returns
    -------
    Trajectory
        With attitudes, velocities and position covariances when the file has them; one-sigma velocity and
        attitude columns become diagonal covariances.
    """
    path = Path(path)
    label = str(path)
    if csv_length_unit(path) == FLOOR_UNIT:
        c = {_FROM_FD.get(k, k): v for k, v in read_table(path, SCHEMA_FD, label=label).items()}
    else:
        c = read_table(path, SCHEMA, label=label)
    pos = np.column_stack([c[k] for k in _POS])
    rpy = _group(c, _RPY, label)
    vel = _group(c, _VEL, label)
    cov6 = _group(c, _COV, label)
    cov = None
    if cov6 is not None:
        cov = np.empty((len(pos), 3, 3))
        for k, (i, j) in enumerate(_COV_IDX):
            cov[:, i, j] = cov6[:, k]
            cov[:, j, i] = cov6[:, k]
    sv, sa = _group(c, _SIG_VEL, label), _group(c, _SIG_ATT, label)
    try:
        return Trajectory(
            c["t_s"],
            pos,
            Rotation.from_euler("ZYX", rpy[:, ::-1]) if rpy is not None else None,
            vel_n=vel,
            pos_cov_n=cov,
            vel_cov_n=_diag(sv) if sv is not None else None,
            att_cov=_diag(sa) if sa is not None else None,
            name=name or path.stem,
        )
    except DataError as exc:
        line = f":{exc.index + 2}" if exc.index is not None else ""
        raise DataError(f"{label}{line}: {exc}", index=exc.index) from None


def load_trajectory(path: str | Path, *, name: str | None = None) -> Trajectory:
    """Read a trajectory from a TUM file (``.tum``/``.txt``), a trajectory CSV, or a bundle folder's truth.

    A folder is read as a mission bundle and its ``truth`` (else ``reference``) stream is returned; a run folder
    (no ``mission.toml`` but a ``truth.csv``) gives its ``truth.csv``.
    """
    path = Path(path)
    if path.is_dir() and not (path / "mission.toml").exists() and (path / TRUTH_FILE).exists():
        return read_trajectory_csv(path / TRUTH_FILE, name=name or "truth")
    if path.is_dir():
        from ..io import read_bundle

        if not (path / "mission.toml").exists():
            raise DataError(f"{path}: a folder given as a trajectory must be a mission bundle (no mission.toml)")
        b = read_bundle(path, streams=("truth", "reference"))
        tr = b.truth if b.truth is not None else b.reference
        if tr is None:
            raise DataError(f"{path}: the bundle has neither a truth nor a reference trajectory")
        return tr
    if not path.exists():
        raise DataError(f"{path}: trajectory file not found")
    if path.suffix.lower() in (".tum", ".txt"):
        return read_tum(path, name=name)
    return read_trajectory_csv(path, name=name)


@dataclass(frozen=True)
class RunEvaluation:
    """Metrics of every estimator of a run folder against one reference.

    Attributes
    ----------
    reference : str
        Where the reference came from (file path or name).
    alignment : str
    metrics : tuple of Metrics
        One per estimator, in file order (the main ``trajectory.csv`` as ``trajectory`` when no
        ``estimators/`` folder exists).
    nis : dict of str to Consistency
        Chi-square summary of the fused filter's normalised innovations per sensor (empty when unknown).
    pairs : tuple of (Trajectory, Trajectory)
        What :func:`evaluate_run` read and evaluated, one ``(estimate, reference)`` pair per entry of ``metrics``,
        the reference on the estimate's clock (:func:`_on_clock`), so that a caller (``auvnav eval --save``) need
        not read the files again; empty when the evaluation was built elsewhere (a run's own scores). Not in
        :meth:`to_dict`.
    diverged : dict of str to str
        The estimators that diverged, with where (``{name: reason}``: :func:`auvnav.export.diverged_estimators`,
        the rule the map exports leave tracks out by, on each estimate as its metrics' alignment puts it; the
        layers above fill it in): their metrics measure the divergence, not a position error. :meth:`to_dict`
        gives each such estimator a ``diverged`` entry.
    """

    reference: str
    alignment: str
    metrics: tuple[Metrics, ...]
    nis: dict[str, Consistency] = field(default_factory=dict)
    pairs: tuple[tuple[Trajectory, Trajectory], ...] = field(default=(), repr=False, compare=False)
    diverged: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        estimators = {m.name: m.to_dict() for m in self.metrics}
        for name, why in self.diverged.items():
            if name in estimators:
                estimators[name]["diverged"] = why
        out: dict[str, object] = {
            "reference": self.reference,
            "alignment": self.alignment,
            "estimators": estimators,
        }
        if self.nis:
            out["nis"] = {k: v.to_dict() for k, v in self.nis.items()}
        return out


def nis_summary(nis: dict[str, np.ndarray], dof: dict[str, np.ndarray]) -> dict[str, Consistency]:
    """Per-sensor chi-square summary of NIS samples; a sensor with mixed dimensions is split as ``name/dofN``."""
    out: dict[str, Consistency] = {}
    for k, v in nis.items():
        v = np.asarray(v, dtype=np.float64)
        d = np.broadcast_to(np.asarray(dof.get(k, 1)), v.shape)
        kinds = np.unique(d)
        for n in kinds:
            c = consistency(v[d == n], int(n))
            if c is not None:
                out[k if kinds.size == 1 else f"{k}/dof{int(n)}"] = c
    return out


def write_metrics_json(evaluation: RunEvaluation, path: str | Path) -> Path:
    """Write ``metrics.json`` atomically; returns the path."""
    path = Path(path)
    atomic_write_text(path, json.dumps(evaluation.to_dict(), indent=2, allow_nan=False) + "\n")
    return path


ESTIMATOR_ORDER = ("fused", "smoothed", "ins_only", "constant_velocity", "dead_reckoning")
"""Reading order of the estimators of a run (others follow alphabetically)."""

PRIMARY_ORDER = ("smoothed", "fused")
"""The run's primary estimate is the first of these it has (:func:`primary_estimate`)."""


def primary_estimate(names: Iterable[str]) -> str | None:
    """The run's primary estimate among the estimator ``names``: ``smoothed`` when the run smoothed, else ``fused``
    (None with neither).

    The one rule for which track a run's products follow: ``trajectory.csv`` / ``.tum`` hold it (``run.json``
    ``primary``), the sonar map and the camera mosaic are placed with it, and the MCAP's ``/tf`` carries its poses
    (:func:`run_primary` for a finished run folder). With the graph backend both names are the factor graph's
    solution.
    """
    have = set(names)
    return next((n for n in PRIMARY_ORDER if n in have), None)


def run_primary(info: Mapping[str, Any], names: Iterable[str]) -> str | None:
    """The primary estimate of a finished run folder, among the estimator ``names`` read from it.

    ``info`` is its ``run.json``: the ``primary`` it names, when one of ``names``. A folder written before run.json
    had ``primary`` held the fused track in ``trajectory.csv`` and placed its sonar map with it: ``fused`` there
    (then :func:`primary_estimate`). A folder with ``trajectory.csv`` alone (no ``estimators/``, read under the
    name ``trajectory``) has that. None when none of these is among ``names``.
    """
    have = list(names)
    named = info.get("primary")
    if isinstance(named, str) and named in have:
        return named
    if "primary" not in info and "fused" in have:
        return "fused"
    return primary_estimate(have) or ("trajectory" if "trajectory" in have else None)


def _estimator_files(run_dir: Path) -> list[Path]:
    est_dir = run_dir / ESTIMATORS_DIR
    rank = {k: i for i, k in enumerate(ESTIMATOR_ORDER)}
    files = (
        sorted(est_dir.glob("*.csv"), key=lambda f: (rank.get(f.stem, len(rank)), f.stem)) if est_dir.is_dir() else []
    )
    if not files and (run_dir / TRAJECTORY_FILE).exists():
        files = [run_dir / TRAJECTORY_FILE]
    return files


def _start_unix_s(path: Path) -> float | None:
    """``start_unix_s`` of a mission bundle (``mission.toml``) or a run folder (``georef.json``), else None."""
    if not path.is_dir():
        return None
    if (path / "mission.toml").exists():
        from ..io import read_bundle

        return read_bundle(path, streams=()).meta.mission.start_unix_s
    return Georef.read(path).start_unix_s  # None without a georef.json


def _run_alignment(run_dir: Path) -> str | None:
    """The alignment a run folder's own ``metrics.json`` used (``sim3`` for a scale-free camera chain), if any."""
    if not run_dir.is_dir():
        return None
    try:
        metrics = read_json_object(run_dir / METRICS_FILE)
    except DataError:  # an unreadable metrics.json: the configured alignment
        return None
    mode = (metrics or {}).get("alignment")
    return mode if isinstance(mode, str) else None


def resolve_alignment(run_dir: str | Path, *, config: EvalConfig = EvalConfig(), align: str | None = None) -> str:
    """The alignment :func:`evaluate_run` uses: ``align``, else the one a run folder's own ``metrics.json`` used
    (``sim3`` for a scale-free camera chain), else ``config.align``."""
    if align is not None:
        return align
    return _run_alignment(Path(run_dir)) or config.align


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    return a.size > 0 and b.size > 0 and a[0] <= b[-1] and b[0] <= a[-1]


def _on_clock(est: Trajectory, ref: Trajectory, start_unix_s: float | None) -> Trajectory:
    """``ref`` on the clock of ``est``: shifted by ``start_unix_s`` when one is in Unix time (a TUM file of a
    run with a known start) and the other in mission time (a bundle's or run folder's ``t``), and only then
    (neither overlaps as given, and they overlap once shifted)."""
    if start_unix_s is None or _overlaps(est.t, ref.t):
        return ref
    for shift in (start_unix_s, -start_unix_s):
        if _overlaps(est.t, ref.t + shift):
            return dataclasses.replace(ref, t=ref.t + shift)
    return ref


def _iso_utc(unix_s: float) -> str:
    from datetime import UTC, datetime

    return datetime.fromtimestamp(unix_s, tz=UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _on_mission_clock(
    est: Path, truth: str | Path | Trajectory | None, ref: Trajectory, est_t: np.ndarray
) -> tuple[Trajectory, float | None]:
    """The reference on the mission clock of the estimate (``est``, its times ``est_t``), and the ``start_unix_s``
    for :func:`_on_clock`.

    When the estimate's run folder and the reference's bundle or run folder both know their mission's start and the
    two differ, the reference's mission times are moved by the difference (so a reference bundle of the same dive
    imported with another start lines up), and a reference that then does not overlap the estimate is refused:
    it is another mission's (evaluated as given, the two mission clocks both start near 0 and overlap).
    """
    ref_start = _start_unix_s(Path(truth)) if isinstance(truth, str | Path) else None
    est_start = _start_unix_s(est if est.is_dir() else est.parent)
    if ref_start is None or est_start is None or abs(ref_start - est_start) < 1e-6:
        return ref, ref_start if ref_start is not None else est_start
    moved = dataclasses.replace(ref, t=ref.t + (ref_start - est_start))
    if not (_overlaps(est_t, moved.t) or _overlaps(est_t, moved.t + est_start)):
        raise DataError(
            f"{truth}: its mission starts at {_iso_utc(ref_start)} (start_unix_s {ref_start:.3f}), {est}'s at "
            f"{_iso_utc(est_start)} ({est_start:.3f}): the reference does not cover the run (another mission's?)"
        )
    return moved, est_start


def _reference(truth: str | Path | Trajectory | None, est: Path) -> tuple[Trajectory, str]:
    if isinstance(truth, Trajectory):
        return truth, truth.name
    if truth is None:
        tpath = est / TRUTH_FILE if est.is_dir() else None
        if tpath is None or not tpath.exists():
            where = f"no {TRUTH_FILE} in the run folder" if est.is_dir() else "a single trajectory file has no truth"
            raise DataError(f"{est}: {where}; give the reference with --ref FILE")
        if _run_reference_kind(est) == "reference":  # St Pere's GPS: truth.csv holds the bundle's reference
            return load_trajectory(tpath, name="truth"), f"{tpath} (the bundle's reference.csv, not a ground truth)"
    else:
        tpath = Path(truth)
    return load_trajectory(tpath, name="truth"), str(tpath)


def _run_reference_kind(run_dir: Path) -> str | None:
    """``run.json`` ``reference`` of a run folder (``truth`` or ``reference``: what its truth.csv holds), or None."""
    try:
        kind = (read_json_object(run_dir / "run.json") or {}).get("reference")
    except DataError:
        return None
    return kind if isinstance(kind, str) else None


def evaluate_run(
    run_dir: str | Path,
    *,
    truth: str | Path | Trajectory | None = None,
    config: EvalConfig = EvalConfig(),
    align: str | None = None,
    rpe_delta: float | None = None,
    rpe_unit: str = "frames",
    rpe_all_pairs: bool = False,
) -> RunEvaluation:
    """Evaluate every estimator trajectory of a run folder, or one trajectory file.

    Reads only: nothing in ``run_dir`` is written (:func:`write_metrics_json` or ``auvnav eval --save DIR``
    write the results elsewhere).

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``auvnav run`` (or any folder with a ``trajectory.csv``), or one trajectory file
        (TUM ``.tum``/``.txt`` or a trajectory CSV).
    truth : path or Trajectory, optional
        The reference: a TUM file, a trajectory CSV, a bundle folder (its truth, else its reference) or a run
        folder (its ``truth.csv``); default ``run_dir/truth.csv``.
    config : EvalConfig
        Segment lengths, gap limit, default alignment.
    align : str, optional
        Overrides ``config.align``; by default a run folder is evaluated with the alignment its own
        ``metrics.json`` records (``sim3`` for a scale-free camera chain), else ``config.align``.
    rpe_delta, rpe_unit, rpe_all_pairs
        Also the ``evo_rpe``-style relative pose error (see :func:`~auvnav.eval.evaluate`).

    Returns
    -------
    RunEvaluation
        With ``pairs``: each estimate read and the reference on its clock.

    Raises
    ------
    DataError
        Not a run folder or trajectory file, no reference, unreadable files, no overlap with the reference.
    """
    run_dir = Path(run_dir)
    if run_dir.is_dir():
        files = _estimator_files(run_dir)
        if not files:
            raise DataError(f"{run_dir}: no {TRAJECTORY_FILE} or {ESTIMATORS_DIR}/*.csv ({run_folder_hint(run_dir)})")
    elif run_dir.exists():
        files = [run_dir]
    else:
        raise DataError(f"{run_dir}: run folder not found")
    ref, ref_name = _reference(truth, run_dir)
    ests = [load_trajectory(f, name=f.stem) for f in files]
    ref, start = _on_mission_clock(run_dir, truth, ref, ests[0].t)
    mode = resolve_alignment(run_dir, config=config, align=align)
    pairs = tuple((est, _on_clock(est, ref, start)) for est in ests)
    out = [
        evaluate(
            est,
            ref_t,
            align=mode,
            rpe_lengths_m=config.rpe_lengths_m,
            max_gap_s=config.max_gap_s,
            rpe_delta=rpe_delta,
            rpe_unit=rpe_unit,
            rpe_all_pairs=rpe_all_pairs,
        )
        for est, ref_t in pairs
    ]
    return RunEvaluation(ref_name, mode, tuple(out), pairs=pairs)
