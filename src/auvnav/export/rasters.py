"""North-up map rasters: GeoTIFF (rasterio, CRS and affine transform in the file) and a plain PNG beside it.

A map grid in ``n`` has row ``i`` at north ``n0 + i * cell`` (north grows with the row, as
:class:`auvnav.sonar.SonarMap` stores it); a north-up raster has its first row at the northern edge, so the grid
is flipped and the GeoTIFF's transform is ``x = e0 + (col) * cell``, ``y = n1 - (row) * cell`` at the pixel
corner, with ``(x, y) = (east, north)`` of the CRS of :class:`~auvnav.types.georef.Georef`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_write_bytes
from ..errors import DataError, OutputError
from ..types.georef import Georef

__all__ = ["NorthUpGrid", "read_geotiff", "write_geotiff", "write_png"]


@dataclass(frozen=True, eq=False)
class NorthUpGrid:
    """A raster already north-up: ``image[0]`` is the northern row.

    Attributes
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Pixel values (float32 intensities, or uint8 grey/RGB).
    north_max_m : float
        North of the top edge, m.
    east_min_m : float
        East of the left edge, m.
    cell_m : float
        Pixel size, m.
    nodata : float or None
        Value of pixels with no data.
    valid : ndarray of bool, shape (H, W), optional
        Pixels that hold data (north-up like ``image``): written as the GeoTIFF's mask band, so that GIS tools
        (QGIS, GDAL) show the rest as transparent instead of black; None when every pixel holds data.
    """

    image: NDArray
    north_max_m: float
    east_min_m: float
    cell_m: float
    nodata: float | None = None
    valid: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        if self.valid is not None and np.shape(self.valid) != np.shape(self.image)[:2]:
            raise DataError(f"map grid: valid mask {np.shape(self.valid)} for an image {np.shape(self.image)}")

    @classmethod
    def from_grid(
        cls,
        grid: NDArray,
        *,
        north_min_m: float,
        east_min_m: float,
        cell_m: float,
        nodata: float | None = None,
        valid: NDArray[np.bool_] | None = None,
    ) -> NorthUpGrid:
        """From a grid (and its ``valid`` mask) whose row 0 is the southern row (north grows with the row index)."""
        g = np.asarray(grid)
        if g.ndim not in (2, 3) or g.shape[0] < 1 or g.shape[1] < 1 or not cell_m > 0:
            raise DataError(f"map grid: shape {g.shape} and cell {cell_m} m are not a raster")
        v = None if valid is None else np.asarray(valid, dtype=bool)[::-1].copy()
        n1 = float(north_min_m + g.shape[0] * cell_m)
        return cls(g[::-1].copy(), n1, float(east_min_m), float(cell_m), nodata, v)

    def pixel_of(self, north_m: float, east_m: float) -> tuple[int, int]:
        """Row and column of the pixel holding the point (north, east), m."""
        return int(np.floor((self.north_max_m - north_m) / self.cell_m)), int(
            np.floor((east_m - self.east_min_m) / self.cell_m)
        )


def write_geotiff(
    path: str | Path,
    grid: NorthUpGrid,
    georef: Georef,
    *,
    description: str = "",
    length_unit: str | None = None,
    start_heading: bool = False,
    track: str | None = None,
) -> Path:
    """Write ``grid`` as a GeoTIFF (deflate) with its CRS and transform, atomically.

    The tags ``AUVNAV_GEOREFERENCED`` (``yes``/``no``) and ``AUVNAV_CRS`` say which CRS it is in, and
    ``AUVNAV_LENGTH_UNIT`` the unit of its cells and transform: ``m``, or a scale-free run's ``length_unit``
    (then also in the description; such a grid is refused with a geodetic ``georef``: its units are not metres
    on the Earth). A grid's ``valid`` pixels become the file's internal mask band (GDAL's per-dataset mask: 255
    data, 0 none).

    ``start_heading`` (the run's north is its start heading: no compass, AHRS yaw or position fix was fused) adds
    the tag ``AUVNAV_HEADING_REFERENCE`` ``start`` (``north`` otherwise) and says it in ``AUVNAV_CRS``; such a grid
    is refused with a geodetic ``georef`` too (it would lie on the map rotated by that unknown heading).

    ``track`` names the estimate whose poses placed the map (a run's primary one, ``smoothed`` or ``fused``): the
    tag ``AUVNAV_TRACK``, and ``placed with the <track> track`` in the description.
    """
    if track:
        placed = f"placed with the {track} track"
        description = f"{description}, {placed}" if description else placed
    if length_unit is not None and georef.geodetic:
        raise OutputError(f"{path}: a grid in {length_unit} cannot be georeferenced; write it without the origin")
    if start_heading and georef.geodetic:
        raise OutputError(
            f"{path}: a grid whose north is the start heading cannot be georeferenced; write it without the origin"
        )
    if length_unit is not None:
        description = f"{description} ({length_unit})" if description else length_unit
    import rasterio
    from affine import Affine
    from rasterio.crs import CRS
    from rasterio.io import MemoryFile

    img = np.asarray(grid.image)
    bands = img[None] if img.ndim == 2 else np.moveaxis(img, 2, 0)
    profile = {
        "driver": "GTiff",
        "width": int(img.shape[1]),
        "height": int(img.shape[0]),
        "count": int(bands.shape[0]),
        "dtype": bands.dtype.name,
        "crs": CRS.from_wkt(georef.crs_wkt()),
        "transform": Affine(grid.cell_m, 0.0, grid.east_min_m, 0.0, -grid.cell_m, grid.north_max_m),
        "compress": "deflate",
    }
    if grid.nodata is not None:
        profile["nodata"] = grid.nodata
    try:
        with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), MemoryFile() as mem:
            with mem.open(**profile) as ds:
                ds.write(bands)
                if grid.valid is not None:
                    ds.write_mask(np.where(grid.valid, 255, 0).astype(np.uint8))
                crs = (
                    georef.to_dict()["crs"]
                    if length_unit is None
                    else f"local engineering CRS: {length_unit} east/north of the mission origin (its 'metre')"
                )
                if start_heading:
                    crs += "; its north is the vehicle's heading at the start, not geographic"
                ds.update_tags(
                    AUVNAV_GEOREFERENCED="yes" if georef.geodetic else "no",
                    AUVNAV_CRS=crs,
                    AUVNAV_DESCRIPTION=description,
                    AUVNAV_LENGTH_UNIT=length_unit or "m",
                    AUVNAV_HEADING_REFERENCE="start" if start_heading else "north",
                    **({"AUVNAV_TRACK": track} if track else {}),
                )
                if bands.shape[0] == 3:
                    ds.colorinterp = [rasterio.enums.ColorInterp.red, rasterio.enums.ColorInterp.green,
                                      rasterio.enums.ColorInterp.blue]  # fmt: skip
            data = mem.read()
    except rasterio.errors.RasterioError as exc:
        raise OutputError(f"{path}: cannot write the GeoTIFF ({exc})") from None
    path = Path(path)
    atomic_write_bytes(path, data)
    return path


def read_geotiff(path: str | Path) -> tuple[NDArray, object, object, dict[str, str]]:
    """Read a GeoTIFF: (bands (C, H, W), rasterio CRS, affine transform, tags)."""
    import rasterio

    try:
        with rasterio.open(path) as ds:
            return ds.read(), ds.crs, ds.transform, ds.tags()
    except rasterio.errors.RasterioError as exc:
        raise DataError(f"{path}: not a readable GeoTIFF ({exc})") from None


def write_png(path: str | Path, grid: NorthUpGrid) -> Path:
    """The plain north-up PNG of a grid (float intensities scaled by their 99th percentile into 0-255)."""
    import cv2

    img = np.asarray(grid.image)
    if img.dtype != np.uint8:
        v = np.nan_to_num(img.astype(np.float64), nan=0.0)
        pos = v[v > 0]
        top = float(np.percentile(pos, 99)) if pos.size else 1.0
        img = np.clip(255.0 * v / max(top, 1e-12), 0, 255).astype(np.uint8)
    if img.ndim == 3:
        img = img[..., ::-1]  # RGB -> OpenCV's BGR
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OutputError(f"{path}: PNG encoding failed")
    path = Path(path)
    atomic_write_bytes(path, buf.tobytes())
    return path
