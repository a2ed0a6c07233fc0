"""The run's result and its stage clock (part of :mod:`auvnav.pipeline`): ``RunResult``, ``STAGES``, ``Progress``."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ParamSpec, TypeAlias, TypeVar

import numpy as np

from ..config import AuvnavConfig
from ..eval import RunEvaluation, primary_estimate
from ..types import MissionBundle, RelativeMotions, Trajectory

if TYPE_CHECKING:
    from ..fusion import FusionResult
    from ..sonar import SonarMap, SonarOdometryReport
    from ..sonar.loops import LoopClosureReport
    from ..vision import CameraMotionReport, Mosaic

    FrontEndReport: TypeAlias = CameraMotionReport | SonarOdometryReport | LoopClosureReport

__all__ = ["COMPILE_STAGE", "STAGES", "Clock", "Progress", "RunResult"]

Progress = Callable[[str, float], None]
COMPILE_STAGE = "compiling (once)"
"""The progress stage shown while numba compiles the fusion kernels on a fresh install (cached afterwards)."""
STAGES = ("prior", "sonar", "camera", "loops", "fusion", "baselines", "sonar_map", "mosaic", "evaluate")
"""The stages of :func:`auvnav.pipeline.run_mission`, in order of completion (``progress(stage, fraction)``)."""

P = ParamSpec("P")
R = TypeVar("R")


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything :func:`run_mission` computed.

    Attributes
    ----------
    bundle : MissionBundle
    config : AuvnavConfig
    sensors : tuple of str
        Sensors that actually fed the fused estimate (requested and present).
    smooth : bool
        The smoother was asked for (``[run] smooth``, on by default; ``auvnav run --no-smooth`` turns it off).
    estimates : dict of str to Trajectory
        ``fused`` (always: the causal filter, or the estimator's own solution), ``smoothed`` (when smoothed; the
        primary output then, :attr:`main`), ``ins_only``, ``constant_velocity``, ``dead_reckoning`` (those run).
    reference : Trajectory or None
        The bundle's truth, else its reference (GPS), else None.
    reference_kind : str or None
        ``"truth"`` or ``"reference"``.
    fusion : FusionResult or None
        The fused filter's full result (NIS, accept/reject counts).
    relative : dict of str to RelativeMotions
        Relative motions by source (``sonar``, ``camera``).
    reports : dict of str to report
        Reports of the relative-motion front ends by source (``camera``, ``camera_loop``: CameraMotionReport;
        ``sonar``: SonarOdometryReport; ``sonar_loop``: LoopClosureReport).
    sonar_map : SonarMap or None
        The sonar map stitched with the primary estimate (:attr:`main`; ``placed_with``).
    sonar_track : Trajectory or None
        The trajectory of sonar odometry alone (paper Fig. 9).
    mosaic : Mosaic or None
        The camera mosaic.
    mosaic_kind : str or None
        How its frames were placed: ``"pose"`` (each frame on the floor with the primary estimate's pose, the
        altimeter height and the camera mounting) or ``"chain"`` (the odometry's pair homographies chained).
    mosaic_ne_from_canvas : ndarray, shape (3, 3), or None
        For a ``"pose"`` mosaic, the homography from its canvas pixels to floor (north, east) metres (what
        georeferences it, :func:`auvnav.export.mosaic_grid`).
    evaluation : RunEvaluation or None
        Metrics of every estimate against ``reference``.
    timings : dict of str to float
        Wall-clock seconds per stage, from its start to its end; ``prior``, ``sonar`` and ``camera`` overlap
        when they run in worker processes, so the sum can exceed ``wall_s``.
    notes : tuple of str
        What was skipped and why.
    wall_s : float
        Wall-clock seconds of the whole :func:`run_mission` call.
    selection : dict
        The sensor selection: ``requested``, ``used``, ``absent`` (asked for, no stream), ``unused`` (present,
        not asked for), ``idle`` (used but read by nothing: an altimeter without a camera); in run.json as
        ``sensor_selection``.
    estimator : str
        Which estimator made the fused estimate (backend and mode); in run.json.
    heading_reference : str
        ``"north"``, or ``"start"`` when nothing fixed an absolute heading (no compass, AHRS yaw or position fix):
        the run's frame is then the start-heading frame (:data:`auvnav.pipeline.stages.NO_HEADING_NOTE`); in
        run.json, and no output places the estimates on the Earth.
    baselines_not_run : dict of str to str
        The baselines (``ins_only``, ``constant_velocity``, ``dead_reckoning``) that could not run, each with its
        reason; in run.json (the notes say it in one line).
    placed_with : dict of str to str
        Which estimate placed each map (``sonar_map``, ``camera_mosaic`` when its frames were placed with poses):
        the primary one, :attr:`main_name`; in run.json, the GeoTIFF tags and the figure captions.
    parallel : dict
        How the front ends ran: ``workers`` (1: in this process), ``camera_chunks``, ``camera_chunk_pairs``, and
        ``busy_s``, the seconds of work inside each front end (the sum over its chunks).
    """

    bundle: MissionBundle
    config: AuvnavConfig
    sensors: tuple[str, ...]
    smooth: bool
    estimates: dict[str, Trajectory]
    reference: Trajectory | None = None
    reference_kind: str | None = None
    fusion: FusionResult | None = None
    relative: dict[str, RelativeMotions] = field(default_factory=dict)
    reports: dict[str, FrontEndReport] = field(default_factory=dict)
    sonar_map: SonarMap | None = None
    sonar_track: Trajectory | None = None
    mosaic: Mosaic | None = None
    mosaic_kind: str | None = None
    mosaic_ne_from_canvas: np.ndarray | None = None
    evaluation: RunEvaluation | None = None
    timings: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    wall_s: float = 0.0
    parallel: dict[str, int | dict[str, float]] = field(default_factory=dict)
    selection: dict[str, list[str] | str] = field(default_factory=dict)
    estimator: str = ""
    baselines_not_run: dict[str, str] = field(default_factory=dict)
    heading_reference: str = "north"
    placed_with: dict[str, str] = field(default_factory=dict)

    @property
    def main_name(self) -> str:
        """Which estimate is the run's primary output: ``smoothed`` when the run smoothed, else ``fused``
        (:func:`auvnav.eval.primary_estimate`, the rule the maps and the MCAP's ``/tf`` follow too)."""
        return primary_estimate(self.estimates) or "fused"

    @property
    def primary_note(self) -> str:
        """Which estimate :attr:`main` is and why, in a few words (``auvnav run``'s ``trajectory.csv:`` line, and
        ``run.json`` ``primary_note``)."""
        if self.main_name == "smoothed":
            if self.estimator.startswith("graph"):  # the graph is a smoother: fused and smoothed are its solution
                return "smoothed (the factor graph's solution over the whole mission; estimators/fused.csv is the same)"
            return "smoothed (the smoother's track; the causal filter's is estimators/fused.csv)"
        if self.smooth:
            return f"fused (the {self.estimator.split(':')[0] or 'chosen'} estimator has no smoother)"
        return "fused (no smoother run: --no-smooth or [run] smooth = false)"

    @property
    def main(self) -> Trajectory:
        """The primary estimate (:attr:`main_name`; written as ``trajectory.csv`` and ``trajectory.tum``)."""
        return self.estimates[self.main_name]


class Clock:
    """Wall-clock seconds per stage, from its start to its end, and the ``progress(stage, fraction)`` calls."""

    def __init__(self, progress: Progress | None) -> None:
        self.progress = progress
        self.timings: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the block as stage ``name`` (progress 0 at its start, 1 at its end)."""
        t0 = time.perf_counter()
        self.tick(name, 0.0)
        try:
            yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0
        self.tick(name, 1.0)

    def timed(self, name: str, fn: Callable[P, R], *args: P.args, **kwargs: P.kwargs) -> R:
        """``fn(*args, **kwargs)`` timed as stage ``name``."""
        with self.stage(name):
            return fn(*args, **kwargs)

    def tick(self, name: str, fraction: float) -> None:
        """Report ``fraction`` of stage ``name`` done."""
        if self.progress is not None:
            self.progress(name, fraction)
