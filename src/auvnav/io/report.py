"""The import report every importer returns, and the one builder that fills it.

Every importer (``stpere``, ``images``, ``roscsv``, ``rosbag``, ``ping360``) returns ``(MissionBundle,
ImportReport)``. It used to fill eight dicts by hand; :class:`ReportBuilder` keeps them instead: ``kept``,
``dropped`` (with reasons), ``notes``, ``warnings``, ``topics`` (one entry per source topic or file: used or
dropped, and why), ``extras`` (side tables) and ``settings``. ``build()`` gives the frozen report.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from ..errors import DataError
from ..types import SonarSpec

__all__ = ["ImportReport", "ReportBuilder", "TopicEntry", "mission_errors"]

F64 = NDArray[np.float64]
T = TypeVar("T")


@dataclass(frozen=True)
class TopicEntry:
    """What became of one source topic (or file).

    Attributes
    ----------
    name : str
        Topic name (or file name).
    msgtype : str
        Message type (``sensor_msgs/msg/Imu``) or file kind.
    status : str
        ``"used"``, ``"extras"`` (kept as a side table), ``"dropped"`` (a known sensor type not used: a warning)
        or ``"unknown"`` (a type no decoder reads).
    streams : tuple of str
        Streams (or side tables) it fed.
    reason : str
        Why it was dropped or what it became.
    messages : int
        Messages (records) on the topic.
    """

    name: str
    msgtype: str
    status: str
    streams: tuple[str, ...] = ()
    reason: str = ""
    messages: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain values for JSON."""
        return {
            "type": self.msgtype,
            "status": self.status,
            "streams": list(self.streams),
            "reason": self.reason,
            "messages": self.messages,
        }


@dataclass(frozen=True, eq=False)
class ImportReport:
    """What an importer read, kept, dropped (and why), and the side data that has no stream in a bundle.

    Attributes
    ----------
    source : str
        Format name (``"stpere"``, ``"roscsv"``, ...).
    files : dict of str to str
        Role -> path of every file read.
    kept : dict of str to int
        Stream name -> samples kept.
    dropped : dict of str to dict of str to int
        Stream or file name -> reason -> count (e.g. ``{"dvl": {"bottom status != 1": 45}}``).
    notes : tuple of str
        Conventions applied and findings (one sentence each).
    extras : dict of str to ndarray
        Side tables, each 2-D with its column names in ``extra_columns``.
    extra_columns : dict of str to tuple of str
        Column names (with units) of each side table.
    sonar_spec : SonarSpec or None
        Sonar geometry found in the log when there are no pings to carry it.
    settings : dict
        Importer choices and findings as plain values (e.g. ``{"mask": (x, y, w, h)}``), for JSON.
    warnings : tuple of str
        One line per source of a known sensor type that was not used, with the reason (printed by the CLI;
        ``--strict`` makes the first one an error).
    topics : tuple of TopicEntry
        Every topic (or file) of the source: used, kept as extras, dropped or of an unknown type.
    """

    source: str
    files: dict[str, str] = field(default_factory=dict)
    kept: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, dict[str, int]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    extras: dict[str, F64] = field(default_factory=dict)
    extra_columns: dict[str, tuple[str, ...]] = field(default_factory=dict)
    sonar_spec: SonarSpec | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    topics: tuple[TopicEntry, ...] = ()

    @property
    def n_dropped(self) -> int:
        """Total number of dropped items over all reasons."""
        return sum(sum(v.values()) for v in self.dropped.values())

    def summary(self) -> str:
        """A few human-readable lines: kept counts, dropped counts with reasons, warnings, notes."""
        lines = [f"{self.source}: kept " + ", ".join(f"{k} {v}" for k, v in self.kept.items())]
        for k, reasons in self.dropped.items():
            for why, n in reasons.items():
                if n:
                    lines.append(f"  dropped {n} from {k}: {why}")
        lines.extend(f"  warning: {w}" for w in self.warnings)
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (extras by shape and columns only)."""
        return {
            "source": self.source,
            "files": dict(self.files),
            "kept": dict(self.kept),
            "dropped": {k: dict(v) for k, v in self.dropped.items()},
            "warnings": list(self.warnings),
            "topics": {t.name: t.to_dict() for t in self.topics},
            "notes": list(self.notes),
            "extras": {
                k: {"shape": list(v.shape), "columns": list(self.extra_columns.get(k, ()))}
                for k, v in self.extras.items()
            },
            "sonar_spec": None if self.sonar_spec is None else self.sonar_spec.model_dump(),
            "settings": dict(self.settings),
        }


class ReportBuilder:
    """Collects what an importer keeps, drops, notes and finds; :meth:`build` gives the :class:`ImportReport`.

    Parameters
    ----------
    source : str
        Format name for the report.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.files: dict[str, str] = {}
        self.kept: dict[str, int] = {}
        self.dropped: dict[str, dict[str, int]] = {}
        self.notes: list[str] = []
        self.warnings: list[str] = []
        self.topics: dict[str, TopicEntry] = {}
        self.extras: dict[str, F64] = {}
        self.extra_columns: dict[str, tuple[str, ...]] = {}
        self.settings: dict[str, Any] = {}
        self.sonar_spec: SonarSpec | None = None

    def file(self, role: str, path: object) -> None:
        """Record a file read, by its role."""
        self.files[role] = str(path)

    def keep(self, stream: str, n: int) -> None:
        """Record ``n`` samples kept in ``stream`` (added to earlier counts)."""
        self.kept[stream] = self.kept.get(stream, 0) + int(n)

    def drop(self, what: str, why: str, n: int = 1) -> None:
        """Record ``n`` items of ``what`` dropped for reason ``why`` (zero counts are not listed)."""
        if n:
            d = self.dropped.setdefault(what, {})
            d[why] = d.get(why, 0) + int(n)

    def note(self, text: str) -> None:
        """Add one sentence on a convention applied or a finding."""
        self.notes.append(text)

    def warn(self, text: str) -> None:
        """Add one warning line (a source of a known sensor type left unused, with the reason)."""
        self.warnings.append(text)

    def extra(self, name: str, table: F64, columns: tuple[str, ...]) -> None:
        """Keep a side table (2-D, one column per name)."""
        arr = np.asarray(table, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != len(columns):
            raise ValueError(f"extra {name!r}: shape {arr.shape} does not match {len(columns)} columns")
        self.extras[name] = arr
        self.extra_columns[name] = tuple(columns)

    def topic(
        self,
        name: str,
        msgtype: str,
        status: str,
        *,
        streams: tuple[str, ...] = (),
        reason: str = "",
        messages: int = 0,
        warn: bool = True,
    ) -> None:
        """Record what became of one topic; a ``"dropped"`` topic also gets a warning line (unless ``warn`` is
        false: a drop the user asked for)."""
        if status not in ("used", "extras", "dropped", "unknown"):
            raise ValueError(f"topic status {status!r}")
        self.topics[name] = TopicEntry(name, msgtype, status, tuple(streams), reason, int(messages))
        if status == "dropped" and warn:
            self.warn(f"topic {name} ({msgtype}, {messages} messages) not used: {reason}")

    def build(self) -> ImportReport:
        """The frozen report."""
        return ImportReport(
            source=self.source,
            files=dict(self.files),
            kept=dict(self.kept),
            dropped={k: dict(v) for k, v in self.dropped.items() if any(v.values())},
            notes=tuple(self.notes),
            extras=dict(self.extras),
            extra_columns=dict(self.extra_columns),
            sonar_spec=self.sonar_spec,
            settings=dict(self.settings),
            warnings=tuple(self.warnings),
            topics=tuple(self.topics[k] for k in sorted(self.topics)),
        )


def mission_errors(func: Callable[..., T]) -> Callable[..., T]:
    """Decorator for importers: a mission-description value that fails validation becomes one DataError line.

    The importers build ``mission.toml`` sections from the data (rates, sizes, intrinsics); a value out of range
    there is a property of the input, so it is reported as :class:`~auvnav.errors.DataError` naming the source
    (the importer's first argument), the section and the field, never as a pydantic traceback.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> T:
        try:
            return func(*args, **kwargs)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(x) for x in err["loc"])
            src = args[0] if args else "import"
            raise DataError(f"{src}: mission description {exc.title}.{loc}: {err['msg']}") from None

    return wrapper
