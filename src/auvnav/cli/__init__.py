"""The ``auvnav`` command line (layer L7): thin commands that parse, build config and call one library function.

Exit codes: 0 success; 2 bad input or usage (:class:`~auvnav.errors.AuvnavError`, click usage errors: one line on
stderr); 1 an internal error (any other exception: one line naming it and a hint to rerun with ``--debug``, which
shows the traceback), or a command's own "not found" result (``auvnav homography`` without a homography); 130
interrupted (Ctrl-C: "interrupted; nothing written", the output folders being atomic). Heavy imports happen inside
the commands so ``auvnav --help`` stays fast.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import typer

from ..errors import AuvnavError

app = typer.Typer(
    name="auvnav",
    help="Terrain-aided navigation for AUVs: INS, DVL, imaging sonar and camera fusion.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

INTERRUPTED = "auvnav: interrupted; nothing written"
DEBUG_ENV = "AUVNAV_DEBUG"
"""Environment variable: set to 1 to show tracebacks of internal errors (as ``--debug``)."""


def _show_version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"auvnav {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_show_version, is_eager=True, help="print the version and exit"
    ),
    debug: bool = typer.Option(False, "--debug", help="show the traceback of an internal error (anywhere on the line)"),
) -> None:
    """Terrain-aided navigation for AUVs: INS, DVL, imaging sonar and camera fusion."""


# Each command module registers itself on ``app`` (or adds a sub-app) when imported.
from . import _commands  # noqa: E402,F401


def _is_click_exception(exc: BaseException) -> bool:
    """A usage error from click, whether typer uses the click package or its own vendored copy."""
    return any(c.__name__ == "ClickException" and "click" in c.__module__ for c in type(exc).__mro__)


def _one_line(exc: BaseException, limit: int = 400) -> str:
    """The message on one line, at most ``limit`` characters: a longer one loses its middle, not its end, where
    messages say what was expected or what to do."""
    text = " ".join(str(exc).split())
    if len(text) <= limit:
        return text
    tail = limit // 3
    return f"{text[: limit - tail - 5]} ... {text[-tail:]}"


def _usage_line(exc: Any) -> str:
    """A click usage error (bad option value, missing argument, unknown option) as one line that names the
    command's help."""
    text = _one_line(exc.format_message() if hasattr(exc, "format_message") else exc)
    ctx = getattr(exc, "ctx", None)
    path = getattr(ctx, "command_path", None) if ctx is not None else None
    return f"{text} (see '{path} --help')" if path else text


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI; known errors are one line and exit code 2, internal errors one line and exit 1.

    ``--debug`` (anywhere on the command line) or ``AUVNAV_DEBUG=1`` re-raises internal errors with their
    traceback instead. Run as the program (``argv`` None: the ``auvnav`` script, ``python -m auvnav``), it first
    keeps glibc's heap between calls, its own and its pool workers' (:func:`auvnav._malloc.tune_malloc`;
    ``AUVNAV_MALLOC_TUNE=0`` or the user's own ``MALLOC_*`` variables leave it alone); called with ``argv`` from a
    host program's process, it does not touch that process's allocator.
    """
    if argv is None:
        from .._malloc import tune_malloc

        tune_malloc()
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    args = [a for a in args if a != "--debug"]
    try:
        rc = app(args=args, standalone_mode=False, prog_name="auvnav")
    except AuvnavError as exc:
        print(f"auvnav: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except (typer.Abort, KeyboardInterrupt):
        print(INTERRUPTED, file=sys.stderr)
        return 130
    except Exception as exc:  # click usage errors (typer may vendor click) carry their own message
        if _is_click_exception(exc):
            if type(exc).__name__ == "NoArgsIsHelpError":  # a bare group (`auvnav import`): its help, as click does
                exc.show()  # type: ignore[attr-defined]
            else:
                print(f"auvnav: error: {_usage_line(exc)}", file=sys.stderr)
            return 2
        if debug:
            raise
        what = _one_line(exc)
        print(
            f"auvnav: internal error: {type(exc).__name__}{': ' + what if what else ''} "
            "(a bug: rerun with --debug for the traceback and report it)",
            file=sys.stderr,
        )
        return 1
    rc = int(rc) if isinstance(rc, int) else 0
    if rc == 130:  # typer/click turn a KeyboardInterrupt inside a command into this return code
        print(INTERRUPTED, file=sys.stderr)
    return rc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
