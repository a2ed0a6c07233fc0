"""How good the run's maps are when placed with each track: the fused, the smoothed and (the planted truth) the
simulator's own trajectory, on a demo folder (``auvnav demo --out RUN``: its ``bundle/``, ``estimators/``,
``truth.csv`` and ``world.npz``).

* Sonar map (:func:`auvnav.sonar.build_sonar_map`, the pipeline's stage): the Pearson correlation of its mean
  intensity with the map stitched with the truth, over the cells both observed (each cell centre looked up in the
  truth-placed grid), and the RMS of their difference over the truth map's RMS.
* Camera mosaic (:func:`auvnav.pipeline.stages.camera_mosaic`, frames placed with the track's poses, resampled
  north-up by :func:`auvnav.export.mosaic_grid`): its correlation with the simulated floor texture at the same
  place (``world.npz`` ``texture_preview``), the truth-placed mosaic's being the ceiling.

It also says which track placed the folder's own ``maps/sonar_map.tif`` (the rebuilt map it equals).

Run: ``python benchmarks/bench_map_track.py RUN`` (a few seconds after the demo).
"""

from __future__ import annotations

import argparse
import json
import types
from pathlib import Path

import numpy as np


def _sonar_agreement(m, ref) -> tuple[float, float]:
    """Correlation and relative RMS difference of map ``m`` against ``ref`` over the cells both observed."""
    h, w = m.intensity.shape
    ii, jj = np.mgrid[0:h, 0:w]
    north = m.origin_n[0] + (ii + 0.5) * m.cell_m
    east = m.origin_n[1] + (jj + 0.5) * m.cell_m
    ri = np.floor((north - ref.origin_n[0]) / ref.cell_m).astype(int)
    rj = np.floor((east - ref.origin_n[1]) / ref.cell_m).astype(int)
    inside = (ri >= 0) & (ri < ref.intensity.shape[0]) & (rj >= 0) & (rj < ref.intensity.shape[1])
    ok = inside & (m.observed > 0)
    ok[ok] &= ref.observed[ri[ok], rj[ok]] > 0
    a = m.intensity[ok].astype(np.float64)
    b = ref.intensity[ri[ok], rj[ok]].astype(np.float64)
    return float(np.corrcoef(a, b)[0, 1]), float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


def _texture_correlation(grid, world: Path) -> float:
    """Correlation of a north-up mosaic grid with the simulated floor texture at the same place."""
    z = np.load(world)
    meta = json.loads(str(z["meta"]))
    tex = z["texture_preview"].astype(np.float64)
    tex = tex.mean(axis=2) if tex.ndim == 3 else tex
    n0, n1, e0, _ = meta["extent"]
    res = (n1 - n0) / tex.shape[0]
    g = np.asarray(grid.image, dtype=np.float64)
    g = g.mean(axis=2) if g.ndim == 3 else g
    rows, cols = np.mgrid[0 : g.shape[0], 0 : g.shape[1]]
    north = grid.north_max_m - (rows + 0.5) * grid.cell_m
    east = grid.east_min_m + (cols + 0.5) * grid.cell_m
    r = ((north - n0) / res).astype(int)
    c = ((east - e0) / res).astype(int)
    ok = grid.valid & (r >= 0) & (r < tex.shape[0]) & (c >= 0) & (c < tex.shape[1])
    return float(np.corrcoef(g[ok], tex[r[ok], c[ok]])[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a demo folder (auvnav demo --out RUN)")
    args = ap.parse_args()
    from auvnav.config import AuvnavConfig
    from auvnav.eval import load_trajectory
    from auvnav.export import mosaic_grid, read_geotiff, sonar_grid
    from auvnav.io import read_bundle
    from auvnav.pipeline import stages
    from auvnav.pipeline.frontends import camera_every
    from auvnav.sonar import build_sonar_map

    run = args.run
    info = json.loads((run / "run.json").read_text())
    cfg = AuvnavConfig.model_validate(info["config"])
    bundle = read_bundle(run / "bundle")
    tracks = {n: load_trajectory(run / "estimators" / f"{n}.csv", name=n) for n in ("fused", "smoothed")}
    tracks["truth"] = load_trajectory(run / "truth.csv", name="truth")
    maps = {n: build_sonar_map(bundle.sonar, bundle.meta.sonar, tr, cfg.sonar) for n, tr in tracks.items()}
    n_used = np.arange(0, len(bundle.camera), camera_every(bundle, cfg.run.camera_rate_hz)).size
    rep = types.SimpleNamespace(H_21=np.tile(np.eye(3), (n_used - 1, 1, 1)))  # a pose-placed mosaic reads none
    own = read_geotiff(run / "maps" / "sonar_map.tif")[0][0]
    print(f"{run}: run.json primary {info.get('primary')!r}, placed_with {info.get('placed_with')!r}")
    print(f"{'track':<9} {'sonar corr':>10} {'sonar rms':>9} {'mosaic corr':>11}  folder's sonar_map.tif")
    for name, tr in tracks.items():
        corr, rms = _sonar_agreement(maps[name], maps["truth"])
        placed = stages.camera_mosaic(bundle, cfg, rep, tr).placed
        mcorr = float("nan")
        if placed is not None and placed.kind == "pose":
            mcorr = _texture_correlation(mosaic_grid(placed.mosaic, placed.ne_from_canvas), run / "world.npz")
        grid = sonar_grid(maps[name]).image
        same = grid.shape == own.shape and np.array_equal(grid, own)
        print(f"{name:<9} {corr:>10.4f} {rms:>9.4f} {mcorr:>11.4f}  {'this track' if same else '-'}")


if __name__ == "__main__":
    main()
