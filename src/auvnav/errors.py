"""The auvnav error family.

Every anticipated failure raises a subclass of :class:`AuvnavError` whose message is one line naming the file,
line or field and what was expected. The command line turns these into that one line and exit code 2; anything
else is a bug and shows a traceback.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "AuvnavError",
    "ConfigError",
    "DataError",
    "EstimationError",
    "OutputError",
    "where",
]


class AuvnavError(Exception):
    """Base of every error auvnav raises on purpose."""


class DataError(AuvnavError, ValueError):
    """Input data (a file, an array, a stream) is missing, malformed or physically implausible.

    Parameters
    ----------
    message : str
        One line: where, what was found, what was expected.
    index : int, optional
        0-based sample index of the offending row, when known; readers turn it into a file line number.
    field : str, optional
        Name of the offending array or column.
    """

    def __init__(self, message: str, *, index: int | None = None, field: str | None = None) -> None:
        super().__init__(message)
        self.index = index
        self.field = field


class ConfigError(AuvnavError, ValueError):
    """A configuration value (config file, override, command-line option) is invalid.

    A bad ``mission.toml`` is part of a bundle's data and raises :class:`DataError`, like every other bundle file.
    """


class EstimationError(AuvnavError, RuntimeError):
    """An estimator cannot proceed (diverged, lost positive definiteness, nothing to estimate from)."""


class OutputError(AuvnavError, OSError):
    """An output cannot be written (unwritable folder, disk full)."""


def where(path: str | Path | None = None, line: int | None = None, field: str | None = None) -> str:
    """Format a location prefix for an error message.

    Parameters
    ----------
    path : str or Path, optional
        The file concerned.
    line : int, optional
        1-based line number in that file.
    field : str, optional
        Column, key or argument name.

    Returns
    -------
    str
        ``"imu.csv:12: column 'gx': "`` style prefix (empty string when nothing is given).
    """
    parts = []
    if path is not None:
        parts.append(f"{path}" + (f":{line}" if line is not None else ""))
    elif line is not None:
        parts.append(f"line {line}")
    if field is not None:
        parts.append(f"{field}")
    return (": ".join(parts) + ": ") if parts else ""
