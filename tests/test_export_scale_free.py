"""Scale-free (floor-distance) outputs: the GeoTIFF and the TUM files say their unit; no geodetic placement."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError, OutputError
from auvnav.eval import format_tum
from auvnav.export import Georef, NorthUpGrid, format_geojson, read_geotiff, write_geotiff
from auvnav.types import Trajectory

UNIT = "unit floor distance (scale-free camera chain: not metres)"
GEO = Georef(42.2, 3.1, 0.0, 1.7e9, "test")


def test_a_scale_free_grid_is_tagged_and_never_georeferenced(tmp_path):
    pytest.importorskip("rasterio")
    grid = NorthUpGrid(np.ones((4, 5), dtype=np.float32), 2.0, -1.0, 0.5, nodata=None, valid=None)
    with pytest.raises(OutputError, match="cannot be georeferenced"):
        write_geotiff(tmp_path / "a.tif", grid, GEO, description="camera mosaic", length_unit=UNIT)
    local = Georef(None, None, 0.0, 1.7e9, "test")
    write_geotiff(tmp_path / "b.tif", grid, local, description="camera mosaic", length_unit=UNIT)
    _, crs, transform, tags = read_geotiff(tmp_path / "b.tif")
    assert tags["AUVNAV_LENGTH_UNIT"] == UNIT and UNIT in tags["AUVNAV_DESCRIPTION"]
    assert tags["AUVNAV_GEOREFERENCED"] == "no" and tags["AUVNAV_CRS"].startswith(f"local engineering CRS: {UNIT}")
    assert transform.a == 0.5
    write_geotiff(tmp_path / "c.tif", grid, GEO)  # metres: unchanged, with the unit said
    assert read_geotiff(tmp_path / "c.tif")[3]["AUVNAV_LENGTH_UNIT"] == "m"


def test_scale_free_tracks_are_refused_on_the_earth():
    tr = Trajectory(t=np.arange(3.0), pos_n=np.zeros((3, 3)), name="fused")
    with pytest.raises(DataError, match="cannot be placed on a map"):
        format_geojson({"fused": tr}, GEO, length_unit=UNIT)


def test_evo_reads_a_tum_file_with_the_unit_comment(tmp_path):
    """The unit's comment line keeps the TUM format: evo (run as a subprocess; GPL, never imported) reads it."""
    evo = shutil.which("evo_traj") or str(Path("/work/venv/bin/evo_traj"))
    if not Path(evo).exists():
        pytest.skip("evo_traj not installed")
    t = np.arange(0.0, 5.0)
    tr = Trajectory(t=t, pos_n=np.c_[t, 0 * t, 0 * t], name="fused")
    (tmp_path / "fused.tum").write_text(format_tum(tr, length_unit=UNIT))
    r = subprocess.run([evo, "tum", str(tmp_path / "fused.tum")], capture_output=True, text=True, timeout=60, env={
        "MPLBACKEND": "Agg", "HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "5 poses, 4.000m path length" in r.stdout


def test_the_unit_sniff_leaves_devices_and_fifos_to_the_reader(tmp_path):
    """``/dev/zero`` and a FIFO as a trajectory CSV: the one-line refusal, not an unbounded header read."""
    from auvnav.eval import read_trajectory_csv

    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    for bad in (Path("/dev/zero"), fifo):
        with pytest.raises(DataError, match="not a regular file"):
            read_trajectory_csv(bad)
