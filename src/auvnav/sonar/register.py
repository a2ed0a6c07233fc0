"""Scan registration, the former single module: re-exports of :mod:`.correlation` and :mod:`.scanmatch`.

The registration is split into plain-array correlation (:mod:`auvnav.sonar.correlation`: ``correlate``,
``find_peak``, ``register_translation``, ``register_grids``), correlation scan matching
(:mod:`auvnav.sonar.scanmatch`: ``register_scans``, ``register_polar``, ``ScanMatch``, ``head_to_body``) and point
matching (:mod:`auvnav.sonar.points`). This module keeps the old import paths working.
"""

from .correlation import (  # noqa: F401
    GridMatch,
    ShiftEstimate,
    _fft_len,
    _spectrum,
    _xcorr_window,
    correlate,
    find_peak,
    register_grids,
    register_translation,
)
from .scanmatch import ScanMatch, _prior_s, head_to_body, register_polar, register_scans  # noqa: F401

__all__ = [
    "GridMatch",
    "ScanMatch",
    "ShiftEstimate",
    "correlate",
    "find_peak",
    "head_to_body",
    "register_grids",
    "register_polar",
    "register_scans",
    "register_translation",
]
