"""Georeferenced outputs: CRS against pymap3d's exact NED, GeoJSON/KML round trips within 1 mm, GeoTIFF read back
(CRS, transform, a pixel at a known map point), TUM with absolute times, KITTI, the north-up mosaic."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.eval import read_tum
from auvnav.export import (
    LOCAL_CRS_WKT,
    Georef,
    NorthUpGrid,
    format_kitti,
    format_tum_absolute,
    mosaic_grid,
    read_geojson_tracks,
    read_geotiff,
    read_kml_tracks,
    write_geotiff,
    write_tracks,
)
from auvnav.types import Trajectory

GEO = Georef(42.1, 3.1, 12.0, 1.7e9, "test")


def _track(name: str = "fused", n: int = 200, scale: float = 300.0) -> Trajectory:
    t = np.linspace(0.0, 100.0, n)
    pos = np.column_stack([scale * np.sin(t / 30), scale * np.cos(t / 40) - scale, 5 + np.sin(t / 7)])
    att = Rotation.from_euler("ZYX", np.column_stack([t / 20, 0.02 * np.sin(t), 0.01 * np.cos(t)]))
    return Trajectory(t, pos, att, name=name)


@pytest.mark.parametrize("down", [0.0, 60.0])
def test_local_transverse_mercator_agrees_with_pymap3d_tangent_plane(down):
    pymap3d = pytest.importorskip("pymap3d")
    n, e = np.meshgrid(np.linspace(-1000, 1000, 5), np.linspace(-1000, 1000, 5))
    pos = np.column_stack([n.ravel(), e.ravel(), np.full(n.size, down)])
    lat, lon, alt = GEO.ned_to_geodetic(pos)
    R = 6.378e6
    for k in range(len(pos)):
        ref = pymap3d.geodetic2ned(lat[k], lon[k], alt[k], GEO.lat_deg, GEO.lon_deg, GEO.alt_m)
        d = np.hypot(*pos[k, :2])
        # horizontal: the projection is the origin's tangent plane to < 1 mm at 1.4 km on the surface; a point
        # below it is placed along its own normal, which converges by depth / R per metre (5 mm at 60 m, 1.4 km)
        assert np.hypot(ref[0] - pos[k, 0], ref[1] - pos[k, 1]) < 1e-3 + 1.1 * d * down / R
        # vertical: heights are along the local normal, the tangent plane drops by d^2 / 2R (< 0.2 m at 1.4 km)
        assert ref[2] - pos[k, 2] == pytest.approx(d**2 / (2 * R), abs=2e-3)


def test_geojson_and_kml_round_trip_within_a_millimetre(tmp_path):
    tracks = {"fused": _track(), "truth": _track("truth", 150)}
    files = write_tracks(tracks, GEO, tmp_path, formats=("geojson", "kml"))
    assert {f.name for f in files} == {"trajectory.geojson", "trajectory.kml"}
    for back in (
        read_geojson_tracks(tmp_path / "trajectory.geojson"),
        read_kml_tracks(tmp_path / "trajectory.kml", GEO),
    ):
        assert set(back) == {"fused", "truth"}
        for name, (t, pos) in back.items():
            np.testing.assert_allclose(t, tracks[name].t, atol=1e-6)
            assert np.abs(pos - tracks[name].pos_n).max() < 1e-3
    doc = json.loads((tmp_path / "trajectory.geojson").read_text())
    f = doc["features"][0]
    assert f["geometry"]["type"] == "LineString" and doc["georef"]["georeferenced"] is True
    lon, lat, _ = f["geometry"]["coordinates"][0]
    assert abs(lat - 42.1) < 0.01 and abs(lon - 3.1) < 0.01
    assert f["properties"]["times"][0] == "2023-11-14T22:13:20.000Z"  # 1.7e9 s
    kml = (tmp_path / "trajectory.kml").read_text()
    assert kml.count("<Folder>") == 2 and "<when>2023-11-14T22:13:20.000Z</when>" in kml


def test_without_an_origin_the_files_say_local_and_kml_is_refused(tmp_path):
    local = Georef()
    files = write_tracks({"fused": _track()}, local, tmp_path, formats=("geojson", "kml"))
    assert [f.name for f in files] == ["trajectory.geojson"]
    doc = json.loads(files[0].read_text())
    assert doc["georef"]["georeferenced"] is False and "ENGCRS" in doc["crs"]["properties"]["wkt"]
    (t, pos) = read_geojson_tracks(files[0])["fused"]
    assert np.abs(pos - _track().pos_n).max() < 1e-3
    with pytest.raises(DataError, match="geodetic origin"):
        local.ned_to_geodetic([[0.0, 0.0, 0.0]])


@pytest.mark.parametrize("georef", [GEO, Georef()], ids=["tmerc", "local"])
def test_geotiff_read_back_crs_transform_and_a_known_pixel(tmp_path, georef):
    from pyproj import CRS

    # a SonarMap-style grid: row 0 is the southern row; a bright cell at north 12.3, east -4.1
    cell, n0, e0 = 0.2, -10.0, -20.0
    grid = np.zeros((150, 200), dtype=np.float32)
    i, j = int((12.3 - n0) / cell), int((-4.1 - e0) / cell)
    grid[i, j] = 7.5
    g = NorthUpGrid.from_grid(grid, north_min_m=n0, east_min_m=e0, cell_m=cell)
    path = write_geotiff(tmp_path / "m.tif", g, georef)
    bands, crs, transform, tags = read_geotiff(path)
    assert CRS.from_wkt(crs.to_wkt()).equals(CRS.from_wkt(georef.crs_wkt())) or not georef.geodetic
    assert tags["AUVNAV_GEOREFERENCED"] == ("yes" if georef.geodetic else "no")
    assert (transform.a, transform.e, transform.c, transform.f) == pytest.approx((cell, -cell, e0, n0 + 150 * cell))
    # the pixel holding the map point, through the file's own transform (x = east, y = north)
    col, row = ~transform @ (-4.1, 12.3)
    assert bands[0, int(row), int(col)] == 7.5 and bands.sum() == 7.5
    if georef.geodetic:
        from pyproj import Transformer

        lon, lat = Transformer.from_crs(crs.to_wkt(), "EPSG:4326", always_xy=True).transform(-4.1, 12.3)
        lat2, lon2, _ = georef.ned_to_geodetic([[12.3, -4.1, 0.0]])
        assert (lat, lon) == pytest.approx((lat2[0], lon2[0]), abs=1e-10)
    else:
        assert "LOCAL_CS" in crs.to_wkt() or "ENGCRS" in crs.to_wkt()
        assert "no geodetic origin" in LOCAL_CRS_WKT


def test_tum_absolute_times_and_kitti_poses(tmp_path):
    tr = _track()
    (tmp_path / "a.tum").write_text(format_tum_absolute(tr, GEO))
    back = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(back.t, tr.t + 1.7e9, atol=1e-6)
    assert format_tum_absolute(tr, Georef()).splitlines()[1].startswith("0.000000000 ")
    poses, times = format_kitti(tr)
    M = np.array([r.split() for r in poses.splitlines()], dtype=float).reshape(-1, 3, 4)
    np.testing.assert_allclose(M[:, :, 3], tr.pos_n, rtol=1e-8)
    np.testing.assert_allclose(M[:, :, :3], tr.att.as_matrix(), atol=1e-8)
    np.testing.assert_allclose(np.array(times.split(), dtype=float), tr.t, atol=1e-9)


def test_mosaic_is_resampled_north_up_at_its_metric_place():
    # canvas pixels (x, y) -> (north, east): 5 cm pixels, canvas x along north-east at 30 deg
    class M:  # the two attributes mosaic_grid reads
        pass

    a, s = np.radians(30.0), 0.05
    ne_from_canvas = np.array([[s * np.cos(a), -s * np.sin(a), 100.0], [s * np.sin(a), s * np.cos(a), 50.0], [0, 0, 1]])
    img = np.zeros((200, 300), dtype=np.uint8)
    img[120, 80] = 255
    m = M()
    m.image, m.coverage = img, np.ones_like(img, dtype=bool)
    g = mosaic_grid(m, ne_from_canvas)
    assert g.cell_m == pytest.approx(s)
    north, east = (ne_from_canvas @ [80.0, 120.0, 1.0])[:2]
    r, c = g.pixel_of(north, east)
    assert g.image[r - 1 : r + 2, c - 1 : c + 2].max() > 100  # bilinear spreads the one bright pixel
    assert np.unravel_index(np.argmax(g.image), g.image.shape) in {
        (r + dr, c + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)
    }


def test_sonar_map_grid_is_flipped_north_up():
    from auvnav.export import sonar_grid
    from auvnav.sonar.mapping import SonarMap

    inten = np.zeros((40, 60), dtype=np.float32)
    inten[30, 10] = 2.0  # north -5 + 30 * 0.5 = 10 (cell's lower corner), east 3 + 10 * 0.5 = 8
    z = np.zeros((40, 60), dtype=np.int32)
    g = sonar_grid(SonarMap(inten, z, z, np.array([-5.0, 3.0]), 0.5))
    assert g.north_max_m == 15.0 and g.east_min_m == 3.0
    assert g.image[g.pixel_of(10.25, 8.25)] == 2.0 and g.pixel_of(10.25, 8.25) == (9, 10)


def test_kml_without_a_start_time_is_a_line_string_and_reads_back(tmp_path):
    g = Georef(42.1, 3.1, 12.0)
    write_tracks({"fused": _track()}, g, tmp_path, formats=("kml",))
    text = (tmp_path / "trajectory.kml").read_text()
    assert "<LineString>" in text and "<when>" not in text
    (_, pos) = read_kml_tracks(tmp_path / "trajectory.kml", g)["fused"]
    assert np.abs(pos - _track().pos_n).max() < 1e-3


def test_a_map_that_cannot_be_rastered_is_left_out_not_fatal(tmp_path):
    from auvnav.export import write_geo_outputs

    class M:
        image = np.zeros((10, 10), dtype=np.uint8)
        coverage = np.zeros((10, 10), dtype=bool)  # nothing covered: no footprint

    files = write_geo_outputs(tmp_path, {"fused": _track()}, GEO, mosaic=M(), mosaic_ne_from_canvas=np.eye(3))
    assert {f.name for f in files} == {"georef.json", "trajectory.geojson", "trajectory.kml", "fused.tum"}


def test_map_geotiffs_carry_what_was_seen_as_their_mask_band(tmp_path):
    """A QGIS user sees only the covered part of a mosaic (and the observed cells of a sonar map): the rest is the
    GeoTIFF's mask band (0), not black pixels drawn over the basemap."""
    import rasterio

    from auvnav.export import sonar_grid
    from auvnav.sonar.mapping import SonarMap

    class M:
        pass

    m = M()
    m.image = np.full((60, 80), 90, dtype=np.uint8)
    m.coverage = np.zeros((60, 80), dtype=bool)
    m.coverage[10:40, 20:70] = True  # 30 x 50 canvas pixels seen, 1:1 with the output grid below
    g = mosaic_grid(m, np.array([[0.0, -0.1, 5.0], [0.1, 0.0, 2.0], [0.0, 0.0, 1.0]]))  # north = 5 - y/10, east = ..
    path = write_geotiff(tmp_path / "mosaic.tif", g, Georef())
    with rasterio.open(path) as ds:
        mask, band = ds.read_masks(1), ds.read(1)
    assert mask.shape == band.shape
    assert set(np.unique(mask)) <= {0, 255} and (mask == 255).sum() == int(g.valid.sum()) > 0
    np.testing.assert_array_equal(mask == 255, band == 90)  # the mask is exactly the seen pixels

    inten = np.zeros((40, 60), dtype=np.float32)
    observed = np.zeros((40, 60), dtype=np.int32)
    observed[5:25, 10:30] = 3  # seen, with a mean intensity of 0 in part of it: still data
    inten[5:25, 10:20] = 1.5
    path = write_geotiff(
        tmp_path / "sonar.tif", sonar_grid(SonarMap(inten, observed, observed, np.zeros(2), 0.5)), Georef()
    )
    with rasterio.open(path) as ds:
        mask = ds.read_masks(1)[::-1]  # back to row 0 = south
    np.testing.assert_array_equal(mask == 255, observed > 0)
