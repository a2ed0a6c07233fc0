"""A run folder's figures and their captions (layer L6): what ``auvnav run`` draws, and the index the report reads.

Public API
----------
``FigureInputs``
    What the figures are drawn from: the bundle, the estimates and their reference, the front ends' reports, the
    sonar map and track, the camera mosaic, the fusion result, the evaluation (built by
    :func:`auvnav.pipeline.write_outputs` from a run result).
``draw_run_figures(inputs, folder, *, background=None, pool=None, tick=None, after=None) -> FigureIndex``
    Paper Figs. 2-5 (a typical registered camera pair), 6 and 8 (sonar scans), 9-11 (sonar map with the sonar
    odometry, the baselines, the fused track), the camera mosaic, error against time with 3-sigma bounds, error of
    every estimator, NIS, metrics; each figure that cannot be drawn is listed with the reason. Drawn in a worker
    pool when one is given (same files).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataError
from ..eval import ESTIMATOR_ORDER, RunEvaluation, position_errors, primary_estimate
from ..executor import WorkerPool
from ..types import MissionBundle, Trajectory
from ._common import MapLayer
from .index import FIGURES_DIR, FigureEntry, FigureIndex, OmittedFigure
from .navigation import NisSeries

if TYPE_CHECKING:
    from ..fusion import FusionResult
    from ..sonar import Scan, ScanMatch, SonarMap, SonarOdometryReport
    from ..vision import CameraMotionReport, Mosaic, VisionConfig

__all__ = ["FigureInputs", "draw_run_figures"]


@dataclass(frozen=True, eq=False)
class FigureInputs:
    """What a run's figures are drawn from (the fields of :class:`auvnav.pipeline.RunResult` they need).

    Attributes
    ----------
    bundle : MissionBundle
    sensors : tuple of str
        The sensors that fed the fused estimate.
    estimates : mapping of str to Trajectory
        By estimator name (``fused``, ``smoothed``, baselines).
    reference : Trajectory or None
    reference_kind : str or None
        ``"truth"`` or ``"reference"``.
    camera_report : CameraMotionReport or None
    sonar_report : SonarOdometryReport or None
    mosaic : Mosaic or None
    mosaic_kind : str or None
        ``"pose"`` or ``"chain"`` (:class:`auvnav.vision.mosaic.PlacedMosaic`).
    sonar_map : SonarMap or None
    sonar_track : Trajectory or None
    fusion : FusionResult or None
    evaluation : RunEvaluation or None
    vision : VisionConfig
        The camera registration settings (the figure's pair is registered again with them).
    max_gap_s : float
        ``[eval] max_gap_s`` for the error figures.
    placed_with : mapping of str to str
        The estimate that placed each map (``sonar_map``, ``camera_mosaic``; ``RunResult.placed_with``), for the
        captions; unset, the primary estimate of ``estimates`` (:func:`auvnav.eval.primary_estimate`).
    """

    bundle: MissionBundle
    sensors: tuple[str, ...]
    estimates: Mapping[str, Trajectory]
    reference: Trajectory | None
    reference_kind: str | None
    camera_report: CameraMotionReport | None
    sonar_report: SonarOdometryReport | None
    mosaic: Mosaic | None
    mosaic_kind: str | None
    sonar_map: SonarMap | None
    sonar_track: Trajectory | None
    fusion: FusionResult | None
    evaluation: RunEvaluation | None
    vision: VisionConfig
    max_gap_s: float
    placed_with: Mapping[str, str] = field(default_factory=dict)

    def placed(self, stem: str) -> str:
        """The estimate that placed the map ``stem`` (``sonar_map``, ``camera_mosaic``)."""
        return self.placed_with.get(stem) or primary_estimate(self.estimates) or "fused"


def _map_layer(sonar_map: SonarMap) -> MapLayer:
    h, w = sonar_map.intensity.shape
    n0, e0 = (float(v) for v in sonar_map.origin_n)
    img = np.asarray(sonar_map.intensity, dtype=np.float64)
    pos = img[img > 0]
    vmax = float(np.percentile(pos, 99)) if pos.size else 1.0
    img = np.clip(img / max(vmax, 1e-12), 0.0, 1.0)
    return MapLayer(img, (n0, n0 + h * sonar_map.cell_m, e0, e0 + w * sonar_map.cell_m), label="sonar intensity")


def _nis_series(fres: FusionResult) -> dict[str, NisSeries]:
    out = {}
    for k, v in getattr(fres, "nis", {}).items():
        if len(v) == 0:
            continue
        dof = fres.nis_dof[k]
        d = int(np.max(dof)) if np.size(dof) else 1
        out[k] = NisSeries(fres.nis_t[k], v, d)
    return out


def _pick_pair(ok: np.ndarray, score: np.ndarray) -> int | None:
    """Index of the successful pair with the median score (a typical pair, not the best one)."""
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return None
    order = idx[np.argsort(score[idx], kind="stable")]
    return int(order[order.size // 2])


class _Drawer:
    """Draws figures in the worker pool when there is one (else at once); :meth:`wait` before using the files."""

    def __init__(self, pool: WorkerPool | None) -> None:
        self.pool = pool
        self.jobs: list[tuple[Callable[..., object], tuple[object, ...], dict[str, object], Future]] = []

    def __call__(self, fn: Callable[..., object], *args: object, **kwargs: object) -> None:
        if self.pool is not None:
            try:
                self.jobs.append((fn, args, kwargs, self.pool.submit(fn, *args, **kwargs)))
                return
            except RuntimeError:  # a broken or shut-down pool: draw here
                self.pool = None
        fn(*args, **kwargs)

    def wait(self) -> None:
        from concurrent.futures.process import BrokenProcessPool

        for fn, args, kwargs, fut in self.jobs:
            try:
                fut.result()
            except BrokenProcessPool:
                fn(*args, **kwargs)
        self.jobs.clear()


def _save_sonar_figure(path: Path, kind: str, a: Scan, b: Scan | None = None, match: ScanMatch | None = None) -> None:
    """Paper Fig. 6 (``kind="range_bin"``, scan ``a``) or Fig. 8 (``"consecutive"``, scans ``a``, ``b``)."""
    from .sonar import fig_consecutive_scans, fig_range_bin_map, save_figure

    fig = fig_range_bin_map(a) if kind == "range_bin" else fig_consecutive_scans(a, b, match=match)
    save_figure(fig, path)


def _camera_figures(
    result: FigureInputs,
    fdir: Path,
    figs: list[FigureEntry],
    omitted: list[OmittedFigure],
    folder: Path,
    draw: _Drawer,
) -> None:
    """Paper Figs. 2-5 on a typical registered pair, and the camera mosaic."""
    rep = result.camera_report
    titles = (("Corners, putative and inlier matches", "2-5"), ("Camera mosaic", ""))
    if rep is None:
        why = (
            "the run used no camera stream"
            if "camera" not in result.sensors
            else "the camera front end did not run (see the notes)"
        )
        omitted.extend(OmittedFigure(t, why, p) for t, p in titles)
        return
    from ..vision import read_image, register_images
    from .vision import plot_mosaic, plot_registration

    k = _pick_pair(np.asarray(rep.ok), np.asarray(rep.inliers, dtype=float))
    if k is None:
        omitted.append(OmittedFigure(titles[0][0], "no camera pair was registered", "2-5"))
    else:
        cam = result.bundle.camera
        i1 = int(np.argmin(np.abs(cam.t - rep.t0[k])))
        i2 = int(np.argmin(np.abs(cam.t - rep.t1[k])))

        def img(i: int) -> np.ndarray:
            return cam.images[i] if cam.images is not None else read_image(cam.path(i))

        im1, im2 = img(i1), img(i2)
        reg = register_images(im1, im2, result.vision)
        inl = reg.fit.inliers if reg.fit else np.zeros(len(reg.matches), bool)
        name = "fig02_05_camera_registration.png"
        draw(
            plot_registration,
            fdir / name,
            im1,
            im2,
            reg.features1.xy,
            reg.features2.xy,
            reg.matches.xy1,
            reg.matches.xy2,
            inl,
            title=f"frames at {cam.t[i1]:.1f} s and {cam.t[i2]:.1f} s",
        )
        figs.append(
            FigureEntry(
                f"{FIGURES_DIR}/{name}",
                "Corners, putative and inlier matches",
                f"Harris corners on two frames {cam.t[i2] - cam.t[i1]:.2f} s apart (Figs. 2-3), their "
                f"{len(reg.matches)} putative NCC matches (Fig. 4) and the {int(np.sum(inl))} RANSAC inliers of the "
                f"homography (Fig. 5); a typical pair (median inlier count of the {rep.n_ok} registered pairs).",
                "2-5",
            )
        )
    if result.mosaic is None:
        omitted.append(OmittedFigure("Camera mosaic", "the mosaic was not built (see the notes)"))
    else:
        spec = result.bundle.meta.camera
        cam = result.bundle.camera
        if spec is not None:
            h, w = spec.height, spec.width
        else:
            h, w = (cam.images[0] if cam.images is not None else read_image(cam.path(0))).shape[:2]
        draw(plot_mosaic, folder / "camera_mosaic.png", result.mosaic.image, centres=result.mosaic.centres((h, w)))
        figs.append(
            FigureEntry(
                "camera_mosaic.png",
                "Camera mosaic",
                (
                    f"{len(result.mosaic.frames)} consecutive odometry frames placed top-down on the floor, each with "
                    f"its own {result.placed('camera_mosaic')} pose, altimeter height "
                    "and the camera mounting (a metric map, forward up at the first frame)"
                    if result.mosaic_kind == "pose"
                    else f"{len(result.mosaic.frames)} frames warped by the chained pair homographies into one image"
                )
                + f" (scale {result.mosaic.scale:.2f}); the line is the image-centre track.",
                "",
            )
        )


def _sonar_figures(
    result: FigureInputs, fdir: Path, figs: list[FigureEntry], omitted: list[OmittedFigure], draw: _Drawer
) -> None:
    """Paper Fig. 6 (range-bin map) and Fig. 8 (consecutive scans) from the sonar odometry's scans."""
    rep = result.sonar_report
    if rep is None or not rep.scans:
        why = (
            "the bundle has no sonar pings"
            if result.bundle.sonar is None or len(result.bundle.sonar) == 0
            else "the sonar front end did not run or formed no scan"
        )
        omitted.append(OmittedFigure("Range-bin map", why, "6"))
        omitted.append(OmittedFigure("Consecutive sonar scans", why, "8"))
        return
    matches = list(rep.matches)
    k = _pick_pair(np.array([bool(m.ok) for m in matches]), np.array([float(m.psr) for m in matches]))
    i = matches[k].i if k is not None else len(rep.scans) // 2
    scan = rep.scans[i]
    draw(_save_sonar_figure, fdir / "fig06_range_bin_map.png", "range_bin", scan)
    figs.append(
        FigureEntry(
            f"{FIGURES_DIR}/fig06_range_bin_map.png",
            "Range-bin map",
            f"Scan {i} ({scan.kind}, {len(scan.pings)} pings at {scan.t_start:.1f} s): echo intensity of every "
            "bin against bearing and range, after the ping filter.",
            "6",
        )
    )
    if k is None:
        omitted.append(OmittedFigure("Consecutive sonar scans", "no scan pair was registered", "8"))
        return
    m = matches[k]
    draw(_save_sonar_figure, fdir / "fig08_consecutive_scans.png", "consecutive", rep.scans[m.i], rep.scans[m.j], m)
    figs.append(
        FigureEntry(
            f"{FIGURES_DIR}/fig08_consecutive_scans.png",
            "Consecutive sonar scans",
            f"Scans {m.i} and {m.j} in Cartesian form and their overlay after the estimated motion "
            f"(PSR {m.psr:.1f}); a typical accepted pair of {rep.n_accepted}/{rep.n_pairs}.",
            "8",
        )
    )


def draw_run_figures(
    result: FigureInputs,
    folder: Path,
    *,
    background: MapLayer | None = None,
    pool: WorkerPool | None = None,
    tick: Callable[[float], None] | None = None,
    after: Callable[[], None] | None = None,
) -> FigureIndex:
    """Draw a run's figures into ``folder`` (``figures/*.png``, ``camera_mosaic.png``, ``sonar_map.png``).

    Figures go to ``pool`` when there is one (the same files), else are drawn here; ``after()`` runs in this
    process while the pool draws (the run's tables); ``tick(fraction)`` reports progress. Returns the index of the
    figures drawn, with their captions, and of those left out with the reason; the camera figures come first (the
    report's order). The caller writes the index (:meth:`FigureIndex.write`).
    """
    from .navigation import plot_error_norms, plot_errors, plot_metrics, plot_nis, plot_trajectories

    figs: list[FigureEntry] = []
    omitted: list[OmittedFigure] = []
    fdir = folder / FIGURES_DIR
    draw = _Drawer(pool)

    def add(
        fname: str, title: str, caption: str, paper: str, fn: Callable[..., object], *args: object, **kw: object
    ) -> None:
        draw(fn, fdir / fname, *args, **kw)
        figs.append(FigureEntry(f"{FIGURES_DIR}/{fname}", title, caption, paper))

    est = result.estimates
    truth = result.reference
    # sonar drawings go to the pool first, while this process registers the camera figure's pair
    _sonar_figures(result, fdir, figs, omitted, draw)
    n_fig, n_omit = len(figs), len(omitted)
    _camera_figures(result, fdir, figs, omitted, folder, draw)
    figs[:] = figs[n_fig:] + figs[:n_fig]  # the report shows the camera figures first
    omitted[:] = omitted[n_omit:] + omitted[:n_omit]
    sonar_ok = result.bundle.sonar is not None and len(result.bundle.sonar) > 0
    reason_sonar = "the bundle has no sonar pings"
    layer = _map_layer(result.sonar_map) if result.sonar_map is not None else None
    if layer is not None and result.sonar_track is not None:
        add(
            "fig09_sonar_map_sonar_track.png",
            "Sonar map with the sonar-odometry trajectory",
            "Pings stitched into a map of the environment, with the trajectory obtained by chaining the "
            "scan-to-scan registrations alone (dashed: truth).",
            "9",
            plot_trajectories,
            [result.sonar_track],
            truth=truth,
            background=layer,
        )
    else:
        omitted.append(
            OmittedFigure(
                "Sonar map with the sonar-odometry trajectory",
                reason_sonar if not sonar_ok else "no sonar scan pair was registered",
                "9",
            )
        )
    base = [est[k] for k in ("ins_only", "constant_velocity") if k in est]
    if base:
        bg = layer if layer is not None else background
        add(
            "fig10_ins_vs_constant_velocity.png",
            "INS-only against the constant-velocity model",
            "Free inertial navigation and the paper's constant-velocity vehicle model (DVL and compass, no IMU) "
            + ("over the sonar map" if layer is not None else "over the scenario map" if bg is not None else "")
            + " (dashed: truth).",
            "10",
            plot_trajectories,
            base,
            truth=truth,
            background=bg,
        )
    else:
        omitted.append(OmittedFigure("INS-only against the constant-velocity model", "baselines were not run", "10"))
    main = [est[k] for k in ("fused", "smoothed") if k in est]
    if layer is not None:
        add(
            "fig11_sonar_map_fused.png",
            "Sonar map with the estimated trajectories",
            f"Map of the environment stitched with the {result.placed('sonar_map')} estimate (the run's primary, "
            "trajectory.csv), and the fused"
            + (" and smoothed estimates" if "smoothed" in est else " estimate")
            + " (dashed: truth).",
            "11",
            plot_trajectories,
            main,
            truth=truth,
            background=layer,
        )
    else:
        omitted.append(OmittedFigure("Sonar map with the estimated trajectories", reason_sonar, "11"))
        add(
            "trajectories.png",
            "Fused trajectory",
            "The fused estimate" + (" over the scenario map" if background is not None else "") + " (dashed: truth).",
            "",
            plot_trajectories,
            main,
            truth=truth,
            background=background,
        )
    if tick is not None:
        tick(0.5)
    if truth is not None:
        errs = {}
        for k in ESTIMATOR_ORDER:
            if k in est:
                try:
                    errs[k] = position_errors(est[k], truth, align="none", max_gap_s=result.max_gap_s)
                except DataError:
                    continue
        with_cov = {k: v for k, v in errs.items() if v.sigma_n is not None}
        if with_cov:
            add(
                "error_vs_time.png",
                "Error against time with 3-sigma bounds",
                "North, east, down and yaw error of the filtered estimates against the "
                + (result.reference_kind or "reference")
                + ", unaligned; shaded: the filter's own +-3 sigma bounds.",
                "",
                plot_errors,
                with_cov,
            )
        if errs:
            add(
                "error_norms.png",
                "Error of every estimator",
                "Horizontal position error magnitude of every estimator (log scale), unaligned.",
                "",
                plot_error_norms,
                errs,
            )
    else:
        omitted.append(OmittedFigure("Error against time", "no truth or reference trajectory"))
    nis = _nis_series(result.fusion) if result.fusion is not None else {}
    if nis:
        counts = {k: (int(result.fusion.accepted.get(k, 0)), int(result.fusion.rejected.get(k, 0))) for k in nis}
        add(
            "nis.png",
            "Innovation consistency",
            "Normalised innovation squared of each aiding sensor's updates with the 95 % chi-square interval, and "
            "the counts of accepted and gated updates.",
            "",
            plot_nis,
            nis,
            rejections=counts,
        )
    else:
        omitted.append(OmittedFigure("Innovation consistency", "the filter reported no NIS values"))
    if result.evaluation is not None and result.evaluation.metrics:
        add(
            "metrics.png",
            "Errors per estimator",
            f"ATE RMSE, final error and CEP95 after {result.evaluation.alignment} alignment.",
            "",
            plot_metrics,
            result.evaluation.metrics,
        )
    if layer is not None:
        draw(plot_trajectories, folder / "sonar_map.png", main, truth=truth, background=layer, title="sonar map")
    if after is not None:
        after()  # this process's own work while the pool draws
    draw.wait()
    return FigureIndex(tuple(figs), tuple(omitted))
