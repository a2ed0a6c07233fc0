"""The named error-state layout of the ESKF backend (which block of the state vector is which quantity).

A layout is a sequence of named blocks; :meth:`StateLayout.start` gives the first index of a block, or -1 when the
block is not in this problem's state (the compiled kernel takes these starts as plain integers). The base blocks
``p``, ``v``, ``att``, ``ba``, ``bg`` are always present at 0..15; the optional blocks follow in a fixed order
(:data:`OPTIONAL_BLOCKS`), then one ``<source>_scale`` per relative-motion source.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from ..types import MissionMeta
from .config import FusionConfig

__all__ = [
    "BASE_BLOCKS",
    "OPTIONAL_BLOCKS",
    "StateLayout",
    "dvl_scale_prior",
    "eskf_layout",
    "state_layout",
    "wants_dvl_scale",
]

BASE_BLOCKS: tuple[tuple[str, int], ...] = (("p", 3), ("v", 3), ("att", 3), ("ba", 3), ("bg", 3))
"""Always present: position, velocity, attitude errors, accelerometer and gyro bias errors."""
OPTIONAL_BLOCKS: tuple[tuple[str, int], ...] = (
    ("dvl_scale", 1),
    ("dvl_misalignment", 3),
    ("heading_offset", 1),
    ("depth_bias", 1),
    ("compass_deviation", 4),
    ("gyro_scale", 3),
)
"""Optional states, in their order in the state vector, with their sizes."""


@dataclass(frozen=True)
class StateLayout:
    """Named blocks of the error state.

    Attributes
    ----------
    blocks : tuple of (str, int)
        ``(name, size)`` in state order.
    """

    blocks: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        """Length of the error state (without clones)."""
        return sum(n for _, n in self.blocks)

    @property
    def names(self) -> tuple[str, ...]:
        """Block names in state order."""
        return tuple(b for b, _ in self.blocks)

    def __contains__(self, name: object) -> bool:
        return any(b == name for b, _ in self.blocks)

    def start(self, name: str) -> int:
        """First index of block ``name``, or -1 when the state has no such block."""
        i = 0
        for b, n in self.blocks:
            if b == name:
                return i
            i += n
        return -1

    def slice(self, name: str) -> slice:
        """Index slice of block ``name`` (KeyError when absent)."""
        i = self.start(name)
        if i < 0:
            raise KeyError(name)
        return slice(i, i + dict(self.blocks)[name])

    def relative_sources(self) -> tuple[str, ...]:
        """Sources with a scale-factor state (blocks named ``<source>_scale`` beyond the fixed ones)."""
        fixed = {b for b, _ in BASE_BLOCKS + OPTIONAL_BLOCKS}
        return tuple(b[: -len("_scale")] for b, _ in self.blocks if b not in fixed and b.endswith("_scale"))


def state_layout(optional: Iterable[str], relative_scale_sources: Iterable[str] = ()) -> StateLayout:
    """The layout with the base blocks, the ``optional`` blocks wanted (any order in, fixed order out) and one
    scale state per relative source (sorted).

    Raises
    ------
    KeyError
        An optional block name that is not in :data:`OPTIONAL_BLOCKS`.
    """
    want = set(optional)
    unknown = want - {b for b, _ in OPTIONAL_BLOCKS}
    if unknown:
        raise KeyError(sorted(unknown)[0])
    blocks = list(BASE_BLOCKS) + [(b, n) for b, n in OPTIONAL_BLOCKS if b in want]
    blocks += [(f"{s}_scale", 1) for s in sorted(set(relative_scale_sources))]
    return StateLayout(tuple(blocks))


def wants_dvl_scale(meta: MissionMeta, config: FusionConfig, *, dvl: bool = True) -> bool:
    """Whether the estimator carries a DVL scale-factor state: ``[fusion] estimate_dvl_scale`` when set, else
    whether mission.toml declares ``dvl.scale_sigma > 0`` and a DVL feeds the estimator (``dvl``)."""
    if config.estimate_dvl_scale is not None:
        return bool(config.estimate_dvl_scale)
    return dvl and meta.dvl is not None and meta.dvl.scale_sigma > 0


def dvl_scale_prior(meta: MissionMeta, config: FusionConfig) -> float:
    """Prior one-sigma of the DVL scale factor (fraction): ``[fusion] dvl_scale_sigma`` when set, else the
    mission's declared ``dvl.scale_sigma``, else 0.01."""
    if config.dvl_scale_sigma is not None:
        return float(config.dvl_scale_sigma)
    decl = meta.dvl.scale_sigma if meta.dvl is not None else 0.0
    return float(decl) if decl > 0 else 0.01


def relative_scale_prior(source: str, config: FusionConfig) -> float:
    """Prior one-sigma of a relative-motion source's scale state (fraction): ``[fusion] camera_scale_sigma`` for
    the camera sources (names starting with ``camera``) when it is set, else ``[fusion] relative_scale_sigma``.
    The ESKF and the graph both read it (``GraphConfig.camera_scale_sigma``, when set, overrides the camera's
    figure for the graph alone)."""
    if config.camera_scale_sigma is not None and source.startswith("camera"):
        return float(config.camera_scale_sigma)
    return float(config.relative_scale_sigma)


def eskf_layout(
    meta: MissionMeta,
    config: FusionConfig,
    *,
    depth: bool,
    heading: bool,
    relative_sources: Iterable[str] = (),
    dvl: bool = True,
) -> StateLayout:
    """The ESKF's state for a mission: which optional states the configuration (and ``mission.toml``) asks for.

    Parameters
    ----------
    meta : MissionMeta
        Declares compass deviation (``heading.deviation_sigma_deg``), a wandering compass offset
        (``heading.offset_rw_deg_sqrt_h``), gyro scale (``imu.gyro_scale_ppm``) and DVL scale
        (``dvl.scale_sigma``).
    config : FusionConfig
        The ``estimate_*`` switches.
    depth, heading : bool
        Whether a depth / compass heading stream feeds the filter (the depth bias and compass deviation states
        exist only then).
    relative_sources : iterable of str
        Relative-motion sources feeding the filter (one scale state each when ``estimate_relative_scale``).
    dvl : bool
        Whether a DVL stream feeds the filter (a declared DVL scale gets its state only then).
    """
    opt = []
    if wants_dvl_scale(meta, config, dvl=dvl):
        opt.append("dvl_scale")
    if config.estimate_dvl_misalignment:
        opt.append("dvl_misalignment")
    rw_decl = meta.heading.offset_rw_deg_sqrt_h if meta.heading is not None else 0.0
    if config.estimate_heading_offset or (rw_decl > 0 and heading):
        opt.append("heading_offset")
    if config.estimate_depth_bias and depth:
        opt.append("depth_bias")
    dev_decl = meta.heading.deviation_sigma_deg if meta.heading is not None else 0.0
    want_dev = config.estimate_compass_deviation if config.estimate_compass_deviation is not None else dev_decl > 0
    if want_dev and heading:
        opt.append("compass_deviation")
    gs_decl = meta.imu.gyro_scale_ppm if meta.imu is not None else 0.0
    if config.estimate_gyro_scale if config.estimate_gyro_scale is not None else gs_decl > 0:
        opt.append("gyro_scale")
    rs = relative_sources if config.estimate_relative_scale else ()
    return state_layout(opt, rs)
