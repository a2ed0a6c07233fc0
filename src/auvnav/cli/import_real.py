"""``auvnav import stpere|images|roscsv|rosbag SRC --out BUNDLE``: real-data importers (docs/importers.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from .import_cmd import import_app


def guard(out: Path, command: str, inputs: tuple[Any, ...], overwrite: bool) -> dict[str, Any]:
    """Refuse a bad ``--out`` before reading anything; returns the BundleWriter keywords that check it again."""
    from ..outputs import check_output_dir

    check_output_dir(out, kind="bundle", inputs=inputs, overwrite=overwrite)
    return {"overwrite": overwrite, "command": f"auvnav import {command}", "inputs": inputs}


def _write(bundle: Any, report: Any, out: Path, **writer: Any) -> None:
    """Write the bundle and the report's side tables (``extras/<name>.csv``, ``extras/import_report.json``)."""
    from ..io import BundleWriter

    with BundleWriter(out, **writer) as w:
        _write_into(w, bundle, report)


def _write_into(w: Any, bundle: Any, report: Any) -> None:
    import json

    from ..io import format_table

    w.write_all(bundle)
    root = w.camera_dir.parent / "extras"
    root.mkdir()
    for name, table in report.extras.items():
        cols = report.extra_columns.get(name) or tuple(f"c{i}" for i in range(table.shape[1]))
        (root / f"{name}.csv").write_text(format_table({c: table[:, i] for i, c in enumerate(cols)}), encoding="utf-8")
    (root / "import_report.json").write_text(json.dumps(report.to_dict(), indent=2) + "\n", encoding="utf-8")


def _finish(report: Any, out: Path, quiet: bool) -> None:
    if not quiet:
        typer.echo(report.summary())
        typer.echo(f"wrote {out}")


@import_app.command("stpere")
def stpere(
    src: Path = typer.Argument(..., help="folder of St Pere logs (*_MTI.log, *_DVL.log, *_DGPS.log, ...)"),
    out: Path = typer.Option(..., "--out", "-o", help="bundle folder to create"),
    lenient: bool = typer.Option(False, "--lenient", help="drop and count malformed lines instead of failing"),
    estimate_dvl_mount: bool = typer.Option(
        True,
        "--estimate-dvl-mount/--no-estimate-dvl-mount",
        help="set the DVL mounting yaw from DVL compass minus MTi yaw (on by default, as the logs do not state the "
        "mounting; --no-estimate-dvl-mount keeps yaw 0 and only reports the figure)",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print nothing on success"),
) -> None:
    """Import the Ictineu AUV St Pere Pescador marina logs (MTi, DVL, DGPS, PID, sonar beam times)."""
    from ..io.stpere import read_stpere

    writer = guard(out, "stpere", (src,), overwrite)
    bundle, report = read_stpere(src, strict=not lenient, estimate_dvl_mount=estimate_dvl_mount)
    _write(bundle, report, out, **writer)
    _finish(report, out, quiet)


def _parse_mask(text: str | None) -> tuple[int, int, int, int] | None:
    from ..errors import DataError

    if text is None:
        return None
    parts = text.split(",")
    try:
        vals = tuple(int(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise DataError(f"--mask {text!r}: expected four integers x,y,w,h (pixels)")
    return vals  # type: ignore[return-value]


@import_app.command("images")
def images(
    src: Path = typer.Argument(..., help="folder of images (or with an images/ subfolder), e.g. SUBVO"),
    out: Path = typer.Option(..., "--out", "-o", help="bundle folder to create"),
    times: Path | None = typer.Option(None, "--times", help="file of frame times (one per line, or name,time)"),
    mask: str | None = typer.Option(None, "--mask", help="overlay rectangle x,y,w,h in pixels to inpaint"),
    truth: Path | None = typer.Option(None, "--truth", help="ground-truth CSV (default: SRC/ground_truth.csv)"),
    calibration: Path | None = typer.Option(
        None, "--calibration", help="OpenCV FileStorage calibration (default: SRC/camera_calibration.yaml)"
    ),
    trust_calibration: bool = typer.Option(
        False, "--trust-calibration", help="use the calibration even if implausible"
    ),
    hfov: float = typer.Option(70.0, "--hfov-deg", help="field of view of the nominal camera when no calibration fits"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print nothing on success"),
) -> None:
    """Import a folder of camera images (times from frame_HH_MM_SS.mmm names) with optional ground truth."""
    from ..io.images import read_image_folder, write_image_bundle
    from ._progress import progress_bar

    m = _parse_mask(mask)
    if not 0.0 < hfov < 179.0:  # also refuses nan
        from ..errors import ConfigError

        raise ConfigError(f"--hfov-deg: {hfov:g} is not a field of view; expected degrees in (0, 179)")
    writer = guard(out, "images", (src, times, truth, calibration), overwrite)
    bundle, report = read_image_folder(
        src,
        times=times,
        mask=m,
        ground_truth=truth if truth is not None else True,
        calibration=calibration if calibration is not None else True,
        trust_calibration=trust_calibration,
        nominal_hfov_deg=hfov,
    )
    with progress_bar(quiet=quiet) as bar:
        task = bar.add_task("writing images", total=len(bundle.camera))
        write_image_bundle(bundle, out, mask=m, progress=lambda: bar.advance(task), **writer)
    _finish(report, out, quiet)


@import_app.command("roscsv")
def roscsv(
    src: Path = typer.Argument(..., help="folder of 'rostopic echo -p' CSV files"),
    map_: str = typer.Option(..., "--map", help="map TOML file, or a shipped map name (eva_auv)"),
    out: Path = typer.Option(..., "--out", "-o", help="bundle folder to create"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print nothing on success"),
    allow_outside: bool = typer.Option(False, "--allow-outside", help="allow map file names that lead outside SRC"),
) -> None:
    """Import ROS topics exported as CSV (rostopic echo -p), as a map file says."""
    from ..io.roscsv import read_roscsv

    writer = guard(out, "roscsv", (src, map_ if Path(map_).exists() else None), overwrite)
    bundle, report = read_roscsv(src, map_, allow_outside=allow_outside)
    _write(bundle, report, out, **writer)
    _finish(report, out, quiet)


@import_app.command("rosbag")
def rosbag(
    bag: Path = typer.Argument(..., help="ROS1 .bag file or ROS2 bag folder (sqlite3 or MCAP)"),
    out: Path | None = typer.Option(None, "--out", "-o", help="bundle folder to create"),
    map_: str | None = typer.Option(
        None, "--map", help="map TOML file, or a shipped map name (bluerov2, sparus2, girona500)"
    ),
    inspect: bool = typer.Option(False, "--inspect", help="list the topics and types, propose a map, write nothing"),
    strict: bool = typer.Option(False, "--strict", help="an unused topic of a known sensor type is an error"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print nothing on success but the warnings"),
) -> None:
    """Import a ROS bag: IMU, pressure, DVLs (Twist, A50, marine_acoustic_msgs, UUV), altimeter, heading,
    odometry, images, Ping360 and Micron sonar, /tf mountings; every unused sensor topic is a warning."""
    from ..errors import DataError
    from ..io import BundleWriter
    from ..io.rosbag import inspect_rosbag, read_rosbag
    from ._progress import progress_bar

    if inspect:
        typer.echo(inspect_rosbag(bag).summary())
        return
    if out is None:
        raise DataError("import rosbag: --out BUNDLE is required (or --inspect to list the topics)")
    writer = guard(out, "rosbag", (bag, map_ if map_ is not None and Path(map_).exists() else None), overwrite)
    with progress_bar(quiet=quiet) as bar, BundleWriter(out, **writer) as w:
        task = bar.add_task("reading bag", total=None)
        bundle, report = read_rosbag(
            bag,
            ros_map=map_,
            image_dir=w.camera_dir,
            strict=strict,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
        _write_into(w, bundle, report)
    if quiet:
        for line in report.warnings:
            typer.echo(f"warning: {line}", err=True)
    _finish(report, out, quiet)
