"""The figure index of a run folder (``figures/figures.json``): what each figure shows and why some are absent.

The pipeline writes it next to the PNG files; the report reads it, so a report can be rebuilt from the folder
alone. A figure whose inputs were absent is listed under ``omitted`` with the reason (never drawn blank).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import DataError
from ..io.atomic import atomic_write_text

__all__ = ["FIGURES_DIR", "INDEX_FILE", "FigureEntry", "FigureIndex", "OmittedFigure"]

FIGURES_DIR = "figures"
INDEX_FILE = "figures.json"


@dataclass(frozen=True)
class FigureEntry:
    """One figure file.

    Attributes
    ----------
    file : str
        Path relative to the run folder (``figures/fig09_sonar_map.png``).
    title : str
        Short heading.
    caption : str
        What the figure shows, in a sentence or two.
    paper_fig : str
        The paper figure it corresponds to (``"9"``, ``"2-3"``) or ``""``.
    """

    file: str
    title: str
    caption: str
    paper_fig: str = ""


@dataclass(frozen=True)
class OmittedFigure:
    """A figure that was not drawn, and why."""

    title: str
    reason: str
    paper_fig: str = ""


@dataclass(frozen=True)
class FigureIndex:
    """All figures of a run, in reading order."""

    figures: tuple[FigureEntry, ...] = ()
    omitted: tuple[OmittedFigure, ...] = field(default=())

    def to_json(self) -> str:
        return (
            json.dumps(
                {"figures": [asdict(f) for f in self.figures], "omitted": [asdict(o) for o in self.omitted]},
                indent=2,
            )
            + "\n"
        )

    def write(self, run_dir: str | Path) -> Path:
        """Write ``run_dir/figures/figures.json`` atomically."""
        path = Path(run_dir) / FIGURES_DIR / INDEX_FILE
        atomic_write_text(path, self.to_json())
        return path

    @classmethod
    def read(cls, run_dir: str | Path) -> FigureIndex:
        """Read ``run_dir/figures/figures.json``; an empty index when the file is absent."""
        path = Path(run_dir) / FIGURES_DIR / INDEX_FILE
        if not path.exists():
            return cls()
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            return cls(
                tuple(FigureEntry(**f) for f in d.get("figures", [])),
                tuple(OmittedFigure(**o) for o in d.get("omitted", [])),
            )
        except (OSError, ValueError, TypeError, AttributeError, RecursionError) as exc:
            raise DataError(f"{path}: not a valid figure index ({type(exc).__name__}: {exc})") from None
