"""The estimation problem, built once from a bundle, a configuration and a sensor selection (any backend's input).

:func:`build_problem` decides which streams feed the estimate (the ``--sensors`` names of
:data:`auvnav.sensors.REGISTRY`), keeps only those in the problem's bundle, gathers the relative motions of the
selected front ends, and records what was asked for but is absent and what is present but unused, so that the
caller can say so. A backend (:mod:`auvnav.fusion.backends`) turns the frozen :class:`EstimationProblem` into a
:class:`~auvnav.fusion.FusionResult`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..errors import ConfigError
from ..sensors.registry import REGISTRY
from ..types import MissionBundle, RelativeMotions
from .config import FusionConfig
from .filter import InitialState
from .layout import StateLayout, eskf_layout

__all__ = ["EstimationProblem", "build_problem", "check_sensor_names", "present_sensors"]


@dataclass(frozen=True, eq=False)
class EstimationProblem:
    """Everything an estimator backend needs, fixed before it runs.

    Attributes
    ----------
    bundle : MissionBundle
        The mission with only the selected sensor streams (the others set to None; truth and reference kept).
    config : FusionConfig
        Filter/smoother settings; ``config.backend`` names the default backend.
    relative : tuple of RelativeMotions
        The relative motions of every selected source (``sonar``, ``camera`` and their ``*_loop`` closures).
    initial : InitialState or None
        The start state, or None for the backend's default (the truth's first sample, else the first sensors).
    sensors : tuple of str
        The registry names that feed the estimate, in registry order.
    requested : tuple of str
        The names asked for (all registry names when the caller gave none).
    absent : tuple of str
        Asked for, but the bundle has no such stream.
    unused : tuple of str
        Present in the bundle, but not asked for.
    smooth : bool
        Also smooth (RTS for the ESKF).
    name : str
        Name of the output trajectory.
    layout : StateLayout
        The ESKF error-state layout of this problem (named blocks instead of sentinel indices).
    """

    bundle: MissionBundle
    config: FusionConfig
    relative: tuple[RelativeMotions, ...]
    initial: InitialState | None
    sensors: tuple[str, ...]
    requested: tuple[str, ...]
    absent: tuple[str, ...]
    unused: tuple[str, ...]
    smooth: bool
    name: str
    layout: StateLayout

    @property
    def filter_sensors(self) -> frozenset[str]:
        """The ESKF's aiding-sensor names (``run_filter(sensors=...)``): the selected aiding sensors, the relative
        sources with their loop closures, and ``zupt`` when configured."""
        out = {s for s in self.sensors if REGISTRY[s].role == "aiding"}
        for s in self.sensors:
            if REGISTRY[s].role == "relative":
                out |= {s, f"{s}_loop"}
        if self.config.zupt and "imu" in self.sensors:
            out.add("zupt")
        return frozenset(out)


def check_sensor_names(names: Iterable[str], *, what: str = "--sensors") -> tuple[str, ...]:
    """The names in order without repeats; ConfigError naming the first unknown one and the known ones."""
    out = tuple(dict.fromkeys(names))
    bad = [s for s in out if s not in REGISTRY]
    if bad:
        raise ConfigError(f"{what}: unknown sensor {bad[0]!r}; expected some of {', '.join(REGISTRY)}")
    return out


def present_sensors(bundle: MissionBundle) -> tuple[str, ...]:
    """Registry names whose stream the bundle has (with data: sonar pings, at least two camera frames)."""
    out = []
    for name, kind in REGISTRY.items():
        s = bundle.stream(kind.stream)
        if s is None:
            continue
        if kind.stream == "camera" and len(s) < 2:
            continue
        if kind.stream != "camera" and len(s) < 1:
            continue
        out.append(name)
    return tuple(out)


def build_problem(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    sensors: Sequence[str] | None = None,
    relative: Iterable[RelativeMotions] = (),
    initial: InitialState | None = None,
    smooth: bool = False,
    name: str = "fusion",
) -> EstimationProblem:
    """Build the estimation problem (module docstring).

    Parameters
    ----------
    bundle : MissionBundle
    config : FusionConfig, optional
        Defaults when None.
    sensors : sequence of str, optional
        Registry names (:data:`auvnav.sensors.SENSORS`) to use; None uses every stream present.
    relative : iterable of RelativeMotions
        Relative motions from the front ends; a source ``s`` or ``s_loop`` is kept when ``s`` is selected.
    initial : InitialState, optional
    smooth : bool
    name : str

    Raises
    ------
    ConfigError
        An unknown sensor name.
    """
    cfg = config or FusionConfig()
    present = present_sensors(bundle)
    req = tuple(REGISTRY) if sensors is None else check_sensor_names(sensors)
    used = tuple(s for s in REGISTRY if s in req and s in present)
    absent = tuple(s for s in req if s not in present) if sensors is not None else ()
    unused = tuple(s for s in present if s not in req)
    drop = {REGISTRY[s].stream: None for s in REGISTRY if s not in used}
    sel = bundle.replace_streams(drop) if drop else bundle
    rel = tuple(
        r
        for r in relative
        if (r.source[: -len("_loop")] if r.source.endswith("_loop") else r.source) in used
        or (r.source not in REGISTRY and not r.source.endswith("_loop"))
    )
    srcs = sorted({r.source for r in rel if len(r)})
    layout = eskf_layout(
        bundle.meta,
        cfg,
        depth="depth" in used,
        heading="heading" in used,
        relative_sources=srcs,
        dvl="dvl" in used,
    )
    return EstimationProblem(
        bundle=sel,
        config=cfg,
        relative=rel,
        initial=initial,
        sensors=used,
        requested=req,
        absent=absent,
        unused=unused,
        smooth=bool(smooth),
        name=name,
        layout=layout,
    )
