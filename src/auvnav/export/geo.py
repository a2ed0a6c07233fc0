"""Where the navigation frame ``n`` lies on the Earth (the former home of :class:`Georef`).

:class:`Georef` lives in :mod:`auvnav.types.georef` (layer L2), so that :mod:`auvnav.eval`, below this layer, reads
``georef.json`` through the same :meth:`Georef.read`; this module keeps the import path
``auvnav.export.geo.Georef`` working.
"""

from __future__ import annotations

from ..types.georef import GEOREF_FILE, LOCAL_CRS_WKT, Georef

__all__ = ["GEOREF_FILE", "LOCAL_CRS_WKT", "Georef"]
