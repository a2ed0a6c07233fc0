"""Per-stream summary of a mission bundle (what ``auvnav validate`` prints)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError
from ..sensors.registry import STREAMS, StreamSchema
from ..types import MissionBundle
from ._files import image_truncation

__all__ = ["MAX_IMAGE_PIXELS", "StreamSummary", "check_camera_images", "check_clocks", "summarize_bundle"]

MAX_IMAGE_PIXELS = 100_000_000
"""Largest camera image accepted (pixels), whatever [camera] says: decoding it would need gigabytes."""


@dataclass(frozen=True)
class StreamSummary:
    """Timing and validity figures of one stream.

    Attributes
    ----------
    name : str
        Stream name (``"imu"``, ``"dvl"``, ...).
    samples : int
        Number of samples (rows, pings or frames).
    rate_hz : float
        Median sample rate, Hz (1 / median interval; NaN for a single sample).
    start_s : float
        First time, s (vehicle clock).
    duration_s : float
        Last minus first time, s.
    largest_gap_s : float
        Largest interval between consecutive samples, s (0 for a single sample).
    invalid_fraction : float
        Fraction of samples its declaration marks invalid (:attr:`~auvnav.sensors.StreamSchema.invalid`: a flag at
        0 or a nan in any of those columns: DVL any axis, altimeter no bottom, attitude without yaw); 0 otherwise.
    """

    name: str
    samples: int
    rate_hz: float
    start_s: float
    duration_s: float
    largest_gap_s: float
    invalid_fraction: float


def _invalid(schema: StreamSchema, stream: object) -> float:
    n = len(stream)  # type: ignore[arg-type]
    if not schema.invalid or not n:
        return 0.0
    bad = np.zeros(n, dtype=bool)
    for name in schema.invalid:
        col = schema.column(name)
        v = np.asarray(getattr(stream, col.attr))
        if col.index is not None:
            v = v[:, col.index] if isinstance(col.index, int) else v[:, col.index[0], col.index[1]]
        bad |= ~v.astype(bool) if col.kind == "flag" else np.isnan(v)
    return float(bad.mean())


def _present(bundle: MissionBundle) -> dict[str, tuple[StreamSchema, object]]:
    """The streams present, in registry order, with their declarations."""
    out = {}
    for name, schema in STREAMS.items():
        s = bundle.stream(name)
        if s is not None:
            out[name] = (schema, s)
    return out


def summarize_bundle(bundle: MissionBundle) -> list[StreamSummary]:
    """Summarise every stream present in ``bundle``, in registry order (:data:`auvnav.sensors.STREAMS`)."""
    out = []
    for name, (schema, s) in _present(bundle).items():
        t = np.asarray(s.t)  # type: ignore[attr-defined]
        dt = np.diff(t)
        out.append(
            StreamSummary(
                name=name,
                samples=int(t.size),
                rate_hz=float(1.0 / np.median(dt)) if dt.size else float("nan"),
                start_s=float(t[0]) if t.size else float("nan"),
                duration_s=float(t[-1] - t[0]) if t.size else 0.0,
                largest_gap_s=float(dt.max()) if dt.size else 0.0,
                invalid_fraction=_invalid(schema, s),
            )
        )
    return out


def check_clocks(bundle: MissionBundle) -> None:
    """Every stream's time span must overlap the others' (streams on different clocks share no time at all).

    Raises
    ------
    DataError
        Naming the first stream whose span is disjoint from the span of all the others together, with both spans
        and the ``mission.toml`` key that usually fixes it.
    """
    spans = {k: (float(v.t[0]), float(v.t[-1])) for k, (_, v) in _present(bundle).items() if len(v)}  # type: ignore[attr-defined]
    if len(spans) < 2:
        return
    for name, (a, b) in spans.items():
        others = [v for k, v in spans.items() if k != name]
        lo, hi = min(v[0] for v in others), max(v[1] for v in others)
        if b < lo or a > hi:
            where = f"{bundle.root}: " if bundle.root is not None else ""
            raise DataError(
                f"{where}stream {name!r} spans {a:.6g} .. {b:.6g} s but the other streams span {lo:.6g} .. {hi:.6g} s: "
                f"no overlap; are they on different clocks? (set [{name}.mount] time_offset_s in mission.toml)",
                field=name,
            )


def check_camera_images(bundle: MissionBundle) -> None:
    """Decode the header of every camera image (not its pixels), check its size against ``[camera]``, and that a
    JPEG or PNG is not cut short (its end marker, :func:`auvnav.io._files.image_truncation`: one 64-byte read).

    Raises
    ------
    DataError
        ``camera.csv:<line>: <image>: 30000x30000 pixels, [camera] says 640x480`` (or beyond
        :data:`MAX_IMAGE_PIXELS`, not an image, or ``truncated JPEG (...)``), naming the first bad frame.
    """
    cam, spec = bundle.camera, bundle.meta.camera
    if cam is None or spec is None or not cam.files:
        return
    import warnings

    from PIL import Image, UnidentifiedImageError

    label = "camera.csv" if bundle.root is None else str(bundle.root / "camera.csv")
    for i in range(len(cam.files)):
        path = cam.path(i)
        where = f"{label}:{i + 2}: {path}"
        try:
            with warnings.catch_warnings():  # the size is judged below, against [camera]
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                im = Image.open(path)  # reads the header only: no pixel is decoded
                w, h = im.size
                im.close()
        except Image.DecompressionBombError as exc:
            raise DataError(f"{where}: {exc}", index=i) from None
        except (UnidentifiedImageError, OSError, ValueError) as exc:
            raise DataError(f"{where}: not an image auvnav can read ({exc})", index=i) from None
        if w * h > MAX_IMAGE_PIXELS:
            raise DataError(f"{where}: {w}x{h} pixels, more than the {MAX_IMAGE_PIXELS:.0e} auvnav decodes", index=i)
        if (w, h) != (spec.width, spec.height):
            raise DataError(f"{where}: {w}x{h} pixels, but [camera] says {spec.width}x{spec.height}", index=i)
        cut = image_truncation(path)
        if cut is not None:
            raise DataError(f"{where}: {cut}", index=i)
