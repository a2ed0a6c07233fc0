"""The run's north-up camera mosaic lies where the simulated floor is (slow: a short demo mission end to end)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = pytest.mark.slow


def test_mosaic_geotiff_matches_the_simulated_floor_texture(tmp_path):
    from auvnav.export import read_geotiff
    from auvnav.report import demo_to_folder

    out = tmp_path / "demo"
    demo_to_folder(out, duration_s=60.0, seed=0)
    z = np.load(out / "world.npz")
    meta = json.loads(str(z["meta"]))
    tex = z["texture_preview"].astype(np.float64)
    tex = tex.mean(axis=2) if tex.ndim == 3 else tex
    n0, n1, e0, _ = meta["extent"]
    res = (n1 - n0) / tex.shape[0]
    bands, _, tr, tags = read_geotiff(out / "maps" / "camera_mosaic.tif")
    assert tags["AUVNAV_GEOREFERENCED"] == "no"  # the simulator sets no geodetic origin
    g = bands.astype(np.float64).mean(axis=0)
    rows, cols = np.mgrid[0 : g.shape[0] : 3, 0 : g.shape[1] : 3]
    east = tr.c + (cols + 0.5) * tr.a
    north = tr.f + (rows + 0.5) * tr.e
    val = g[rows, cols]
    seen = val > 0

    def corr(dn: float, de: float) -> float:
        r = ((north + dn - n0) / res).astype(int)
        c = ((east + de - e0) / res).astype(int)
        ok = seen & (r >= 0) & (r < tex.shape[0]) & (c >= 0) & (c < tex.shape[1])
        return float(np.corrcoef(val[ok], tex[r[ok], c[ok]])[0, 1])

    # the texture correlates with the mosaic at its own place, and less when shifted by 0.5 m or more, or mirrored
    at0 = max(corr(dn, 0.0) for dn in (-0.3, 0.0, 0.3))
    assert at0 > 0.15
    for de in (-1.0, -0.5, 0.5, 1.0):
        assert corr(0.0, de) < at0 - 0.05
    # north mirrored (a south-up raster would look like this)
    r = ((n1 - north) / res).astype(int).clip(0, tex.shape[0] - 1)
    c = ((east - e0) / res).astype(int).clip(0, tex.shape[1] - 1)
    assert np.corrcoef(val[seen], tex[r[seen], c[seen]])[0, 1] < at0
