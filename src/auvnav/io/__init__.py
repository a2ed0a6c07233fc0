"""Reading and writing mission bundles and run outputs (layer L4).

Public API
----------
``read_bundle(path, *, streams=None) -> MissionBundle``
    Read and validate a bundle folder; one-line :class:`~auvnav.errors.DataError` naming file and line on any
    problem. Sensor time offsets (``mount.time_offset_s``) are added on reading.
``write_bundle(bundle, path, *, overwrite=True) -> Path``
    Write a bundle atomically (temporary folder, then rename).
``BundleWriter(path, *, overwrite=True)``
    Streaming, atomic writer (context manager): ``write_meta(meta)``, ``write(name, stream)``, ``write_all(bundle)``
    (the meta, then every stream: ``write_bundle`` for a producer inside the writer), and ``camera_dir`` into which
    a producer writes images directly before registering them with
    ``write("camera", CameraFrames(t, files=names relative to camera_dir))``.
``read_meta(path) -> MissionMeta``
    Only the ``mission.toml`` of a bundle.
``summarize_bundle(bundle) -> list[StreamSummary]``, ``check_clocks(bundle)``
    What ``auvnav validate`` prints (samples, rate, start, duration, largest gap, invalid fraction per stream) and
    its cross-stream clock check.
``read_table(path, schema)`` / ``format_table(columns)``
    The strict CSV reader and exact writer underneath, for other table files.
``atomic_write_bytes``, ``atomic_write_text``, ``atomic_dir``
    Atomic output helpers.
``read_json_object(path) -> dict | None``
    A small JSON file that must hold an object (``run.json``, ``metrics.json``); None when absent, else a one-line
    :class:`~auvnav.errors.DataError` for invalid JSON or another JSON type.

The on-disk format is documented field by field in ``docs/mission-format.md``.
"""

from ._files import read_json_object
from .atomic import atomic_dir, atomic_write_bytes, atomic_write_text
from .bundle import (
    CAMERA_DIR,
    DEFAULT_FILES,
    MISSION_FILE,
    SCHEMAS,
    BundleWriter,
    read_bundle,
    read_meta,
    stream_file,
    write_bundle,
)
from .summary import StreamSummary, check_clocks, summarize_bundle
from .tables import Column, format_table, read_table
from .tomlw import dumps_toml

__all__ = [
    "CAMERA_DIR",
    "DEFAULT_FILES",
    "MISSION_FILE",
    "SCHEMAS",
    "BundleWriter",
    "StreamSummary",
    "Column",
    "atomic_dir",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_clocks",
    "dumps_toml",
    "format_table",
    "read_bundle",
    "read_json_object",
    "read_meta",
    "read_table",
    "stream_file",
    "summarize_bundle",
    "write_bundle",
]
