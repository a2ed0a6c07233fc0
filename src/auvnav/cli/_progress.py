"""The progress bar of the import and simulate commands: on stderr, and only on a terminal."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.progress import Progress


def progress_bar(*columns: Any, quiet: bool = False) -> Progress:
    """A transient rich progress bar on stderr, off with ``quiet`` or when stderr is not a terminal.

    On stdout (rich's default) a transient bar left a blank first line in a piped or captured output, before the
    command's summary.
    """
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    return Progress(*columns, console=console, disable=quiet or not console.is_terminal, transient=True)
