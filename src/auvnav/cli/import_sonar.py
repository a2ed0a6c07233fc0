"""``auvnav import ping360 FILE.bin --out BUNDLE``: a Ping Viewer Ping360 log into a mission bundle."""

from __future__ import annotations

from pathlib import Path

import typer

from .import_cmd import import_app


@import_app.command("ping360")
def ping360(
    src: Path = typer.Argument(
        ..., help="Ping Viewer log (*.bin) of a Blue Robotics Ping360, or a brping-script CSV (*.csv)"
    ),
    out: Path = typer.Option(..., "--out", "-o", help="bundle folder to create"),
    sound_speed: float = typer.Option(1500.0, "--sound-speed", help="sound speed for the sample ranges, m/s"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print nothing on success"),
) -> None:
    """Import a Ping360 sonar log: pings (with settings changes) plus a report of what was dropped. A .csv file
    is read as one row per ping, as scripts around brping write it (docs/importers.md)."""
    import json

    from .import_real import guard

    writer = guard(out, "ping360", (src,), overwrite)
    if src.suffix.lower() == ".csv":
        from ..io.ping360csv import read_ping360_csv
        from .import_real import _finish, _write

        bundle, rep = read_ping360_csv(src, sound_speed_m_s=sound_speed)
        _write(bundle, rep, out, **writer)
        _finish(rep, out, quiet)
        return

    import numpy as np

    from ..errors import DataError
    from ..io import BundleWriter, format_table
    from ..io.ping360 import ping360_spec, read_ping360
    from ..types import MissionInfo, MissionMeta
    from ._progress import progress_bar

    with progress_bar(quiet=quiet) as bar:
        task = bar.add_task("parsing log", total=None)
        try:
            pings, report = read_ping360(src, sound_speed_m_s=sound_speed)
        except DataError as exc:  # the parser's byte-level reason, and what the file likely is
            if src.suffix.lower() not in (".bag", ".mcap", ".db3"):
                raise
            raise DataError(f"{exc} ({src.name} is named like a ROS bag: auvnav import rosbag)") from None
        bar.update(task, total=1, completed=1)
    spec = ping360_spec(pings, report)
    meta = MissionMeta(
        mission=MissionInfo(
            name=src.stem,
            description="Ping360 sonar log imported by auvnav import ping360",
            start_unix_s=report.start_unix_s,
            source=str(src),
        ),
        sonar=spec,
    )
    st = report.settings
    with BundleWriter(out, **writer) as w:
        w.write_meta(meta)
        w.write("sonar", pings)
        extras = w.camera_dir.parent / "extras"
        extras.mkdir()
        cols = {
            "t": pings.t,
            "mode": st.mode,
            "gain": st.gain,
            "transmit_duration_us": st.transmit_duration_us,
            "sample_period_ticks": st.sample_period_ticks,
            "transmit_frequency_khz": st.transmit_frequency_khz,
            "n_samples": st.n_samples,
        }
        (extras / "ping360_settings.csv").write_text(
            format_table({k: np.asarray(v) for k, v in cols.items()}), encoding="utf-8"
        )
        summary = {
            k: getattr(report, k)
            for k in (
                "source",
                "start_unix_s",
                "n_records",
                "n_stream_bytes",
                "n_messages",
                "n_pings",
                "n_bytes_dropped",
                "n_messages_dropped",
                "n_bad_checksum",
                "n_bad_pings",
                "n_bad_timestamps",
                "truncated_tail_bytes",
                "n_resync_bytes",
                "n_time_adjusted",
                "sound_speed_m_s",
            )
        }
        summary["message_counts"] = {str(k): v for k, v in report.message_counts.items()}
        summary["header"] = report.header
        summary["settings_changes"] = int(st.change_points().size)
        (extras / "import_report.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if report.start_unix_s is None:  # printed even with -q: a merge with another log needs the start
        typer.echo(
            f"warning: {src.name}: start time unknown (the name is not Ping Viewer's YYYYMMDD-hhmmsszzz): times count "
            "from the log's start and mission.toml has no start_unix_s; auvnav merge needs --offset",
            err=True,
        )
    if not quiet:
        typer.echo(report.summary())
        if report.start_unix_s is not None:
            typer.echo(f"note: {_start_note(src.name, report.start_unix_s)}", err=True)
        typer.echo(f"wrote {out}")


def _start_note(name: str, start_unix_s: float) -> str:
    """The start time read from a Ping Viewer file name, and that its zone is an assumption."""
    from datetime import UTC, datetime

    iso = datetime.fromtimestamp(start_unix_s, tz=UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    return (
        f"{name}: start {iso} from the file name, taken as UTC (Ping Viewer names a log by the PC's clock, often "
        "local time): if it was not UTC, correct [mission] start_unix_s or give auvnav merge the zone's --offset"
    )
