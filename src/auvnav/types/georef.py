"""Where the navigation frame ``n`` lies on the Earth: a local transverse Mercator, or a local engineering CRS.

Layer L2 (beside the streams), so that both :mod:`auvnav.eval` (the start time of a run folder) and
:mod:`auvnav.export` (the georeferenced outputs, which re-export it as ``auvnav.export.geo.Georef``) read
``georef.json`` through the one :meth:`Georef.read`.

With a geodetic origin (``mission.toml`` ``[mission] origin_lat_deg/origin_lon_deg/origin_alt_m``), ``n``'s
north/east are mapped by a transverse Mercator projection on WGS 84 centred on the origin (``lat_0``/``lon_0`` at
the origin, scale ``1 + origin_alt_m / R`` so that distances are those at the origin's height, no false
easting/northing). Its grid north is true north on the central meridian, and the projected ``(x, y)`` are the
``(east, north)`` of the origin's tangent plane to under a millimetre within 1.4 km at the origin's height; a
point ``D`` m deeper is placed along its own vertical, which converges by ``D / R`` (5 mm at 60 m depth, 1.4 km
out). Checked against pymap3d's exact NED in the tests. Heights: ``alt = origin_alt_m - down`` (the tangent
plane leaves the ellipsoid by ``d^2 / 2R``, 8 cm at 1 km). Without an origin, the same outputs are written in a
local engineering CRS (metres east/north of the mission origin, no geodetic meaning), and their metadata say so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DataError

if TYPE_CHECKING:
    from .mission import MissionMeta

__all__ = ["GEOREF_FILE", "LOCAL_CRS_WKT", "Georef"]

F64 = NDArray[np.float64]
_EARTH_RADIUS_M = 6371008.8  # mean radius: scales the projection to the origin's height
GEOREF_FILE = "georef.json"

LOCAL_CRS_WKT = (
    'ENGCRS["auvnav local NED frame (no geodetic origin known)",EDATUM["auvnav mission origin"],'
    'CS[Cartesian,2],AXIS["easting (E)",east,ORDER[1],LENGTHUNIT["metre",1]],'
    'AXIS["northing (N)",north,ORDER[2],LENGTHUNIT["metre",1]]]'
)
"""WKT2 of the local engineering CRS used when the mission has no geodetic origin."""


@dataclass(frozen=True)
class Georef:
    """The geodetic placement of the navigation frame (module docstring).

    Attributes
    ----------
    lat_deg, lon_deg : float or None
        Geodetic origin of ``n`` on WGS 84, deg (both None: not georeferenced).
    alt_m : float
        Ellipsoidal height of the origin, m.
    start_unix_s : float or None
        Unix time of mission time ``t = 0``, s, when known.
    source : str
        Where the origin came from (e.g. ``mission.toml``).
    """

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float = 0.0
    start_unix_s: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if (self.lat_deg is None) != (self.lon_deg is None):
            raise DataError("georef: give both origin_lat_deg and origin_lon_deg, or neither")
        if self.lat_deg is not None and not (-90.0 < self.lat_deg < 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise DataError(f"georef: origin ({self.lat_deg}, {self.lon_deg}) deg is not a valid latitude, longitude")

    @property
    def geodetic(self) -> bool:
        """True when the origin's latitude and longitude are known."""
        return self.lat_deg is not None

    @classmethod
    def from_mission(cls, meta: MissionMeta) -> Georef:
        """From a :class:`~auvnav.types.MissionMeta` (its ``[mission]`` section)."""
        m = meta.mission
        src = "mission.toml [mission] origin_lat_deg/origin_lon_deg" if m.origin_lat_deg is not None else ""
        return cls(m.origin_lat_deg, m.origin_lon_deg, float(m.origin_alt_m), m.start_unix_s, src)

    # --- the CRS -------------------------------------------------------------------------------------------------
    def proj_dict(self) -> dict[str, Any]:
        """PROJ parameters of the local transverse Mercator (geodetic origin required; module docstring)."""
        if not self.geodetic:
            raise DataError("georef: no geodetic origin (mission.toml has no origin_lat_deg/origin_lon_deg)")
        return {
            "proj": "tmerc",
            "lat_0": self.lat_deg,
            "lon_0": self.lon_deg,
            "k": 1.0 + self.alt_m / _EARTH_RADIUS_M,
            "x_0": 0.0,
            "y_0": 0.0,
            "datum": "WGS84",
            "units": "m",
        }

    def crs_wkt(self) -> str:
        """WKT2 of the map CRS: the local transverse Mercator, else :data:`LOCAL_CRS_WKT`."""
        if not self.geodetic:
            return LOCAL_CRS_WKT
        from pyproj import CRS

        return CRS.from_dict(self.proj_dict()).to_wkt()

    def _transformer(self, inverse: bool) -> Any:
        from pyproj import CRS, Transformer

        t = CRS.from_dict(self.proj_dict())
        g = CRS.from_epsg(4326)
        return Transformer.from_crs(t, g, always_xy=True) if inverse else Transformer.from_crs(g, t, always_xy=True)

    def ned_to_geodetic(self, pos_n: ArrayLike) -> tuple[F64, F64, F64]:
        """Latitude (deg), longitude (deg) and ellipsoidal height (m) of ``n``-frame positions (N, 3)."""
        p = np.atleast_2d(np.asarray(pos_n, dtype=np.float64))
        lon, lat = self._transformer(True).transform(p[:, 1], p[:, 0])
        return np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64), self.alt_m - p[:, 2]

    def geodetic_to_ned(self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike) -> F64:
        """``n``-frame positions (N, 3) of geodetic points (inverse of :meth:`ned_to_geodetic`)."""
        e, n = self._transformer(False).transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return np.column_stack([n, e, self.alt_m - np.asarray(alt_m, dtype=np.float64)])

    def unix_times(self, t: ArrayLike) -> F64 | None:
        """Unix times of mission times (None when the start time is unknown)."""
        if self.start_unix_s is None:
            return None
        return np.asarray(t, dtype=np.float64) + float(self.start_unix_s)

    # --- file ----------------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "georeferenced": self.geodetic,
            "origin_lat_deg": self.lat_deg,
            "origin_lon_deg": self.lon_deg,
            "origin_alt_m": self.alt_m,
            "start_unix_s": self.start_unix_s,
            "source": self.source,
            "crs": "local transverse Mercator on WGS 84 centred on the origin (x east, y north, m)"
            if self.geodetic
            else "local engineering CRS: metres east/north of the mission origin, no geodetic origin known",
            "crs_wkt": self.crs_wkt(),
        }

    @classmethod
    def read(cls, path: str | Path) -> Georef:
        """Read a run folder's ``georef.json`` (a missing file gives the ungeoreferenced default)."""
        path = Path(path)
        if path.is_dir():
            path = path / GEOREF_FILE
        if not path.exists():
            return cls()
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            lat, lon, start = (d.get(k) for k in ("origin_lat_deg", "origin_lon_deg", "start_unix_s"))
            for key, v in (("origin_lat_deg", lat), ("origin_lon_deg", lon), ("start_unix_s", start)):
                if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
                    raise ValueError(f"{key} = {v!r}, expected a number or null")
            return cls(
                lat,
                lon,
                float(d.get("origin_alt_m") or 0.0),
                None if start is None else float(start),
                str(d.get("source") or ""),
            )
        except (OSError, ValueError, TypeError, AttributeError, DataError) as exc:
            raise DataError(f"{path}: not a valid georef file ({exc})") from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"
