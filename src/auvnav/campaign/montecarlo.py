"""``auvnav montecarlo``: simulate and run one mission per seed on an executor; consistency over the runs.

Consistency is judged as Bar-Shalom, Li & Kirubarajan (2001, Sec. 5.4.2) do for a Monte-Carlo study: at each epoch
the NEES of a state block (position 3 dof, velocity 3, roll/pitch 2, yaw 1) is averaged over the ``M`` runs, and
``M`` times that average is chi-square with ``M * dof`` degrees of freedom when the filter is consistent; the
share of epochs whose average lies inside the two-sided 95 % bounds ``chi2.ppf([0.025, 0.975], M dof) / M`` is
reported per state. ATE and final drift come as distributions over the runs, NIS as the mean per sensor.

A filter started exactly at the truth has no initial error to carry, so its early NEES sits below the bounds;
``start="perturbed"`` starts each run's fused estimate from the truth plus a draw of the filter's own initial
covariance (:func:`perturbed_start`, position, velocity, tilt and yaw), as the Monte-Carlo test of consistency
asks for. The draw has its own random stream per seed, apart from the simulation's.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..atomic import atomic_write_text
from ..config import AuvnavConfig
from ..errors import AuvnavError, ConfigError
from ..executor import Send, WorkerPool, open_pool, progress_channel
from ..outputs import output_dir
from .batch import csv_cell

if TYPE_CHECKING:
    from ..fusion import FusionConfig, InitialState
    from ..types import MissionBundle

__all__ = ["STARTS", "STATES", "MonteCarlo", "consistency_over_runs", "perturbed_start", "run_montecarlo"]

STATES = (("position", 3), ("velocity", 3), ("roll_pitch", 2), ("yaw", 1))
ESTIMATES = ("fused", "smoothed")
MC_JSON = "montecarlo.json"
MC_CSV = "montecarlo.csv"
RUNS_DIR = "runs"
STARTS = ("truth", "perturbed")
_START_STREAM = 0x5747  # second word of the start draw's seed: a stream apart from the simulator's ``seed``

McProgress = Callable[[int, dict[str, Any], int, int], None]
McStageProgress = Callable[[int, str, float], None]
"""``stage_progress(seed, stage, fraction)``: a running seed's stage (``simulate``, then the stages of
:func:`auvnav.pipeline.run_mission`) and the fraction of it done."""


@dataclass(frozen=True, eq=False)
class MonteCarlo:
    """What :func:`run_montecarlo` found.

    Attributes
    ----------
    out : Path
        The study folder.
    seeds : tuple of int
        Seeds that ran to the end, in order.
    failed : dict of int to str
        Seeds that failed, with the reason.
    runs : tuple of dict
        Per seed: ``seed``, ``metrics`` (estimator -> ``ate_m``, ``final_drift_pct``), ``nis_mean`` (sensor ->
        mean NIS), ``wall_s``.
    consistency : dict
        Estimate (``fused``, ``smoothed``) -> state -> ``{"dof", "mean", "bounds", "inside"}``
        (:func:`consistency_over_runs`).
    t : ndarray, shape (T,)
        Epochs of the NEES series, s from the mission start.
    nees : dict of str to ndarray, shape (M, T, 4)
        NEES per estimate, run, epoch and state.
    executor : dict
    wall_s : float
    start : str
        Where each run's fused estimate started (:data:`STARTS`).
    """

    out: Path
    seeds: tuple[int, ...]
    failed: dict[int, str]
    runs: tuple[dict[str, Any], ...]
    consistency: dict[str, dict[str, dict[str, Any]]]
    t: np.ndarray
    nees: dict[str, np.ndarray]
    executor: dict[str, Any]
    wall_s: float
    start: str = "truth"


def consistency_over_runs(nees: np.ndarray) -> dict[str, dict[str, Any]]:
    """Monte-Carlo NEES consistency per state (module docstring).

    Parameters
    ----------
    nees : ndarray, shape (M, T, 4)
        NEES of position, velocity, roll/pitch and yaw for ``M`` runs at ``T`` common epochs.

    Returns
    -------
    dict
        State name -> ``{"dof": int, "mean": float (over epochs of the run average), "bounds": [lo, hi] (95 %
        two-sided, of the run average), "inside": float (share of epochs inside)}``.
    """
    from scipy.stats import chi2

    nees = np.asarray(nees, dtype=np.float64)
    if nees.ndim != 3 or nees.shape[2] != len(STATES) or nees.shape[0] < 1:
        raise ConfigError(f"consistency_over_runs: expected NEES of shape (M, T, {len(STATES)}), got {nees.shape}")
    m = nees.shape[0]
    avg = nees.mean(axis=0)
    out: dict[str, dict[str, Any]] = {}
    for k, (name, dof) in enumerate(STATES):
        a = avg[:, k]
        a = a[np.isfinite(a)]
        lo, hi = (float(x) for x in chi2.ppf([0.025, 0.975], m * dof) / m)
        inside = float(((a >= lo) & (a <= hi)).mean()) if a.size else math.nan
        out[name] = {"dof": dof, "mean": float(a.mean()) if a.size else math.nan, "bounds": [lo, hi], "inside": inside}
    return out


def perturbed_start(bundle: MissionBundle, config: FusionConfig, seed: int) -> InitialState:
    """The filter's start at the truth's state at the first IMU time, plus a draw of its initial covariance.

    Position and velocity get ``N(0, sigma^2 I)`` of ``init_pos_sigma_m`` and ``init_vel_sigma_m_s``; the
    attitude is turned by ``Exp(d)``, ``d ~ N(0, diag(tilt, tilt, yaw)^2)`` in the navigation frame (the filter's
    attitude-error convention, :func:`auvnav.eval.state_nees`). The draw comes from the random stream
    ``(seed, _START_STREAM)``: the same for a seed on any executor, independent of the simulator's.

    Raises
    ------
    DataError
        The bundle has no truth with attitude.
    """
    from scipy.spatial.transform import Rotation

    from ..errors import DataError
    from ..fusion import InitialState, initial_state

    tr = bundle.truth
    if tr is None or tr.att is None or len(tr) < 2:
        raise DataError("montecarlo --start perturbed: the bundle has no truth trajectory with attitude")
    at = initial_state(bundle, use_truth=True)
    rng = np.random.default_rng([int(seed), _START_STREAM])
    deg = math.pi / 180.0
    sa = np.array([config.init_tilt_sigma_deg, config.init_tilt_sigma_deg, config.init_yaw_sigma_deg]) * deg
    return InitialState(
        at.t,
        at.pos_n + rng.normal(0.0, config.init_pos_sigma_m, 3),
        at.vel_n + rng.normal(0.0, config.init_vel_sigma_m_s, 3),
        Rotation.from_rotvec(rng.normal(0.0, 1.0, 3) * sa) * at.att,
        "truth perturbed by a draw of the initial covariance",
    )


_STEP = 0.25
"""The least rise of a stage's fraction that :class:`_StageReport` sends on (its start and end always go)."""


class _StageReport:
    """A seed's ``progress(stage, fraction)`` for simulate and the pipeline, sent as ``[seed, stage, fraction]``
    through a :func:`auvnav.executor.progress_channel`: a stage's start, its end, and each rise of :data:`_STEP`
    between, so that a channel carries a few messages per stage, not one per chunk."""

    def __init__(self, seed: int, send: Send) -> None:
        self.seed, self.send = int(seed), send
        self.stage, self.sent = "", -1.0

    def __call__(self, stage: str, fraction: float) -> None:
        f = float(fraction)
        if stage == self.stage and (f <= self.sent or (f < 1.0 and f < self.sent + _STEP)):
            return  # a small step, or a repeat (a stage's end said twice)
        self.stage, self.sent = stage, f
        self.send([self.seed, stage, f])


def _mc_task(
    seed: int,
    run_dir: str,
    config: dict[str, Any],
    sensors: list[str] | None,
    step_s: float,
    start: str = "truth",
    send: Send | None = None,
) -> dict:
    """Simulate seed ``seed`` into ``run_dir/bundle``, run it into ``run_dir/run`` (the fused estimate started as
    ``start`` says); NEES on a common grid. ``send`` (a :func:`auvnav.executor.progress_channel`'s) gets the
    seed's stages as they go (:class:`_StageReport`)."""
    from ..eval import state_nees
    from ..io import BundleWriter, read_bundle
    from ..report import run_to_folder
    from ..sim import simulate

    t0 = time.perf_counter()
    report = _StageReport(seed, send) if send is not None else None
    try:
        cfg = AuvnavConfig.model_validate(config)
        root = Path(run_dir)
        with BundleWriter(root / "bundle") as w:
            sim_progress = (lambda _stage, f: report("simulate", f)) if report is not None else None
            sim = simulate(cfg.sim, seed=int(seed), camera_dir=w.camera_dir, progress=sim_progress)
            w.write_all(sim.bundle)
        if report is not None:
            report("simulate", 1.0)
        bundle = read_bundle(root / "bundle")
        init = perturbed_start(bundle, cfg.fusion, seed) if start == "perturbed" else None
        res = run_to_folder(
            bundle,
            root / "run",
            config=cfg,
            sensors=tuple(sensors) if sensors else None,
            initial=init,
            progress=report,
        )
    except AuvnavError as exc:
        return {"seed": int(seed), "error": str(exc).splitlines()[0]}
    except Exception as exc:  # one broken run must not stop the study: reported with its seed
        return {"seed": int(seed), "error": f"internal error: {type(exc).__name__}: {str(exc)[:200]}"}
    truth = bundle.truth
    ts, te = float(truth.t[0]), float(truth.t[-1])
    tq = ts + np.arange(1.0, te - ts - 1.0 + 1e-9, step_s)
    nees: dict[str, list] = {}
    fres = res.fusion
    for est in ESTIMATES:
        if est == "smoothed" and fres.smoothed is None:
            continue
        traj = fres.at(tq, smoothed=est == "smoothed")
        nees[est] = state_nees(traj, truth).tolist()
    metrics = {}
    if res.evaluation is not None:
        for m in res.evaluation.metrics:
            metrics[m.name] = {"ate_m": m.ate_m, "final_drift_pct": m.final_drift_pct}
    nis_mean = {k: float(np.mean(v)) for k, v in fres.nis.items() if len(v)}
    return {
        "seed": int(seed),
        "metrics": metrics,
        "nis_mean": nis_mean,
        "t": (tq - ts).tolist(),
        "nees": nees,
        "wall_s": time.perf_counter() - t0,
    }


def _study_config(cfg: AuvnavConfig, scenario: str, duration_s: float | None) -> AuvnavConfig:
    if scenario not in ("pool", "survey"):
        raise ConfigError(f"--scenario: expected pool or survey, got {scenario!r}")
    data = cfg.model_dump()
    data["sim"]["scenario"] = scenario
    if duration_s is not None:
        if not duration_s > 2.0:
            raise ConfigError(f"--duration: expected more than 2 s, got {duration_s}")
        data["sim"]["duration_s"] = float(duration_s)
    data["run"]["workers"] = 1  # each run in its own task: no nested pools
    data["run"]["scheduler"] = None
    data["run"]["smooth"] = True
    try:
        return AuvnavConfig.model_validate(data)
    except Exception as exc:  # pydantic ValidationError: the first problem on one line
        raise ConfigError(f"montecarlo configuration: {str(exc).splitlines()[0]}") from None


def _csv_text(runs: Sequence[dict[str, Any]]) -> str:
    """``montecarlo.csv``: one row per seed, its floats as ``campaign.csv``'s (:data:`~.batch.CSV_DECIMALS`: the
    wall time to the ms, ATE to the mm, drift in percent; ATE read ``0.0782051127535891``); ``montecarlo.json``
    keeps the full values; empty where not finite or not run."""
    names = sorted({k for r in runs for k in r.get("metrics", {})})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["seed", "wall_s", *[f"{n}_{q}" for n in names for q in ("ate_m", "final_drift_pct")]])
    for r in runs:
        row: list[Any] = [r["seed"], csv_cell(float(r["wall_s"]))]
        for n in names:
            m = r["metrics"].get(n, {})
            row += [csv_cell(m.get("ate_m", "")), csv_cell(m.get("final_drift_pct", ""))]
        w.writerow(row)
    return buf.getvalue()


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def run_montecarlo(
    runs: int,
    out: str | Path,
    *,
    scenario: str = "pool",
    seeds: Sequence[int] | None = None,
    duration_s: float | None = None,
    config: AuvnavConfig | None = None,
    sensors: Sequence[str] | None = None,
    scheduler: str | None = None,
    workers: int = 0,
    step_s: float = 1.0,
    progress: McProgress | None = None,
    pool: WorkerPool | None = None,
    overwrite: bool = False,
    start: str = "truth",
    stage_progress: McStageProgress | None = None,
) -> MonteCarlo:
    """Simulate and run ``runs`` missions (one per seed) on an executor; write the study into ``out``.

    Parameters
    ----------
    runs : int
        Number of runs (seeds ``0 .. runs-1`` unless ``seeds`` is given).
    out : str or Path
        The study folder (must be absent or empty): ``runs/seed-NNNN/{bundle,run}``, ``montecarlo.csv``,
        ``montecarlo.json``, ``nees.png``, ``ate.png``; built under a temporary name and moved into place when
        complete (:func:`auvnav.outputs.output_dir`).
    scenario : str
        ``"pool"`` or ``"survey"``.
    seeds : sequence of int, optional
        The seeds (their number must equal ``runs``).
    duration_s : float, optional
        Mission length (default ``config.sim.duration_s``).
    config : AuvnavConfig, optional
        Base configuration (``--set`` overrides included); ``[sim]`` describes the missions.
    sensors : sequence of str, optional
        Sensor subset of the fused estimate (``auvnav run --sensors``).
    scheduler, workers, pool
        As :func:`auvnav.campaign.run_batch`.
    step_s : float
        Spacing of the NEES epochs, s.
    progress : callable, optional
        ``progress(seed, run_result, done, total)`` after each run.
    overwrite : bool
        Replace an earlier study at ``out`` (kept until the new one is complete).
    start : str
        ``"truth"``: each run's filter starts where the configuration says (the truth's state for a simulated
        mission); ``"perturbed"``: from the truth plus a draw of the filter's initial covariance
        (:func:`perturbed_start`; module docstring).
    stage_progress : callable, optional
        ``stage_progress(seed, stage, fraction)`` while a seed runs, on any executor, as its stages go (a few
        calls per stage: its start, its end, each quarter), from a thread of this process when a pool runs the
        seeds (:func:`auvnav.executor.progress_channel`; so a seed's last stage may be told just after its
        ``progress``, which comes from this thread).

    Returns
    -------
    MonteCarlo
    """
    if runs < 1:
        raise ConfigError(f"--runs: expected at least 1, got {runs}")
    if start not in STARTS:
        raise ConfigError(f"--start: expected {' or '.join(STARTS)}, got {start!r}")
    seed_list = [int(s) for s in (seeds if seeds is not None else range(runs))]
    if len(seed_list) != runs or len(set(seed_list)) != runs or min(seed_list) < 0:
        raise ConfigError(f"--seeds: expected {runs} distinct seeds >= 0, got {seed_list}")
    cfg = _study_config(config or AuvnavConfig(), scenario, duration_s)
    final = Path(out)
    with output_dir(final, kind="montecarlo", command="auvnav montecarlo", overwrite=overwrite) as tmp:
        mc = _study(
            tmp,
            runs,
            seed_list,
            scenario,
            cfg,
            sensors,
            step_s,
            progress,
            pool,
            workers,
            scheduler,
            config,
            start,
            stage_progress,
        )
    return dataclasses.replace(mc, out=final)


def _study(
    out: Path,
    runs: int,
    seed_list: list[int],
    scenario: str,
    cfg: AuvnavConfig,
    sensors: Sequence[str] | None,
    step_s: float,
    progress: McProgress | None,
    pool: WorkerPool | None,
    workers: int,
    scheduler: str | None,
    config: AuvnavConfig | None,
    start: str,
    stage_progress: McStageProgress | None = None,
) -> MonteCarlo:
    """The study, written into ``out`` (the guarded temporary folder of :func:`run_montecarlo`)."""
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    cfg_json = cfg.model_dump(mode="json")
    sens = list(sensors) if sensors else None
    t0 = time.perf_counter()
    results: dict[int, dict[str, Any]] = {}

    def finish(r: dict[str, Any]) -> None:
        results[r["seed"]] = r
        if progress is not None:
            progress(r["seed"], r, len(results), runs)

    def staged(message: list[Any]) -> None:
        if stage_progress is not None:
            seed, stage, fraction = message
            stage_progress(int(seed), str(stage), float(fraction))

    def go(p: WorkerPool | None) -> dict[str, Any]:
        dirs = {s: str(out / RUNS_DIR / f"seed-{s:04d}") for s in seed_list}
        with contextlib.ExitStack() as stack:
            send = stack.enter_context(progress_channel(p, staged)) if stage_progress is not None else None
            if p is None:
                for s in seed_list:
                    finish(_mc_task(s, dirs[s], cfg_json, sens, step_s, start, send))
                return {"kind": "local", "workers": 1, "address": None, "dashboard": None}
            futures = [p.submit(_mc_task, s, dirs[s], cfg_json, sens, step_s, start, send) for s in seed_list]
            for f in as_completed(futures):
                finish(f.result())
        return p.describe()

    if pool is not None:
        executor = go(pool)
    else:
        with open_pool(workers=workers, scheduler=scheduler or (config.run.scheduler if config else None)) as p:
            executor = go(p)

    ok = [results[s] for s in seed_list if "error" not in results[s]]
    failed = {s: results[s]["error"] for s in seed_list if "error" in results[s]}
    t_len = min((len(r["t"]) for r in ok), default=0)
    t = np.asarray(ok[0]["t"][:t_len]) if ok else np.zeros(0)
    nees: dict[str, np.ndarray] = {}
    cons: dict[str, dict[str, dict[str, Any]]] = {}
    for est in ESTIMATES:
        have = [r["nees"][est][:t_len] for r in ok if est in r["nees"]]
        if have and t_len:
            nees[est] = np.asarray(have, dtype=np.float64)
            cons[est] = consistency_over_runs(nees[est])
    wall = time.perf_counter() - t0
    summary = {
        "scenario": scenario,
        "duration_s": cfg.sim.duration_s,
        "start": start,
        "seeds": [r["seed"] for r in ok],
        "failed": {str(k): v for k, v in failed.items()},
        "consistency": cons,
        "runs": [{k: r[k] for k in ("seed", "metrics", "nis_mean", "wall_s")} for r in ok],
        "executor": executor,
        "wall_s": wall,
    }
    atomic_write_text(out / MC_JSON, json.dumps(_clean(summary), indent=2) + "\n")
    atomic_write_text(out / MC_CSV, _csv_text(ok))
    if nees:
        from ..plot.campaign import save_ate_figure, save_nees_figure

        save_nees_figure(out / "nees.png", t, nees, cons)
        save_ate_figure(out / "ate.png", [r["metrics"] for r in ok])
    return MonteCarlo(
        out=out,
        seeds=tuple(r["seed"] for r in ok),
        failed=failed,
        runs=tuple({k: r[k] for k in ("seed", "metrics", "nis_mean", "wall_s")} for r in ok),
        consistency=cons,
        t=t,
        nees=nees,
        executor=executor,
        wall_s=wall,
        start=start,
    )
