"""``auvnav merge A B --out C``: two bundles of one mission recorded apart, on A's clock (docs/importers.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command("merge")
def merge(
    a: Path = typer.Argument(..., help="bundle A (its clock is kept)"),
    b: Path = typer.Argument(..., help="bundle B (shifted onto A's clock)"),
    out: Path = typer.Option(..., "--out", "-o", help="bundle folder to create"),
    offset: float | None = typer.Option(None, "--offset", help="seconds B's clock runs behind A's"),
    estimate: bool = typer.Option(
        False, "--estimate-offset", help="estimate the offset from the yaw rate both see (around --offset, if given)"
    ),
    max_offset: float = typer.Option(60.0, "--max-offset", help="search range of the estimate, s"),
    prefer: list[str] = typer.Option([], "--prefer", help="STREAM=a|b: which bundle wins a stream both have"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print nothing on success"),
) -> None:
    """Merge two bundles of one mission (e.g. a Ping360 log and a ROS bag) with a given or estimated clock offset;
    streams of one kind in both are refused where they overlap unless --prefer says which wins."""
    from ..errors import DataError
    from ..io import read_bundle, write_bundle
    from ..io.merge import merge_bundles
    from ..outputs import check_output_dir

    check_output_dir(out, kind="bundle", inputs=(a, b), overwrite=overwrite)
    pref: dict[str, str] = {}
    for p in prefer:
        k, sep, v = p.partition("=")
        if not sep or v not in ("a", "b"):
            raise DataError(f"--prefer {p!r}: expected STREAM=a or STREAM=b")
        pref[k] = v
    bundle, report = merge_bundles(
        read_bundle(a),
        read_bundle(b),
        offset_s=offset,
        estimate=estimate,
        prefer=pref,  # type: ignore[arg-type]
        max_offset_s=max_offset,
    )
    write_bundle(bundle, out, overwrite=overwrite, command="auvnav merge", inputs=(a, b))
    if not quiet:
        typer.echo(report.summary())
        typer.echo(f"wrote {out}")
