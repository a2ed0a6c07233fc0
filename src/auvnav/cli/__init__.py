"""The ``auvnav`` command line (layer L7): thin commands that parse, build config and call one library function.

Known errors (:class:`~auvnav.errors.AuvnavError`) print one line on stderr and exit with code 2; anything else
is a bug and shows its traceback. Heavy imports happen inside the commands so ``auvnav --help`` stays fast.
"""

from __future__ import annotations

import sys

import typer

from ..errors import AuvnavError

app = typer.Typer(
    name="auvnav",
    help="Terrain-aided navigation for AUVs: INS, DVL, imaging sonar and camera fusion.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Each command module registers itself on ``app`` (or adds a sub-app) when imported.
from . import _commands  # noqa: E402,F401


def _is_click_exception(exc: BaseException) -> bool:
    """A usage error from click, whether typer uses the click package or its own vendored copy."""
    return any(c.__name__ == "ClickException" and "click" in c.__module__ for c in type(exc).__mro__)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, turning known errors into one line and exit code 2."""
    try:
        app(args=argv, standalone_mode=False)
    except AuvnavError as exc:
        print(f"auvnav: error: {exc}", file=sys.stderr)
        return 2
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except (typer.Abort, KeyboardInterrupt):
        print("auvnav: aborted", file=sys.stderr)
        return 130
    except Exception as exc:  # click usage errors (typer may vendor click) carry their own message
        if _is_click_exception(exc):
            exc.show()  # type: ignore[attr-defined]
            return 2
        raise
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
