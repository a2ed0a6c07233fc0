"""Tritech Micron MSIS ScanLine messages from ROS1 bags (``micron_driver_ros/ScanLine``) into SonarPings.

The bags carry their message definitions, so the ``rosbags`` package decodes them with no ROS installed.
A ScanLine holds a Header, ``float32 angle`` (degrees, wrapped to [-180, 180)), ``float32 bin_distance_step``
(m) and ``IntensityBin[] bins`` (``float32 distance = (i + 1) * step``, ``uint8 intensity``).

Conventions of the resulting pings
----------------------------------
* ``t``: the message header stamp (epoch seconds), minus ``time_origin`` when given (the importer of a whole
  bag passes the origin it uses for every topic). With ``use_header_stamp=False`` the bag receive time is used.
  Pings out of time order are sorted; exact duplicate stamps are dropped and counted.
* ``angle``: the ScanLine angle converted to radians, about +z of the head frame ``s``.
* ``bins``: bin ``k`` is the ``k``-th IntensityBin: ``range0 = distance of bin 0`` (= ``step``),
  ``bin_size = step``; a message whose distances do not follow ``(i + 1) * step`` is dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..types import SonarPings

__all__ = ["SCANLINE_TYPE", "MicronReport", "read_micron_bag"]

SCANLINE_TYPE = "micron_driver_ros/msg/ScanLine"
"""rosbags name of the Micron ScanLine message type."""


@dataclass(frozen=True, eq=False)
class MicronReport:
    """What :func:`read_micron_bag` read.

    Attributes
    ----------
    source : str
        The bag file.
    topic : str
        The ScanLine topic read.
    n_messages : int
        ScanLine messages in the topic.
    n_pings : int
        Pings returned.
    n_dropped : int
        Messages dropped (no bins, inconsistent distances, non-finite values, duplicate stamps).
    n_sorted : int
        Messages that were out of time order (sorted).
    t_first_unix_s : float
        Stamp of the first ping, epoch seconds.
    bin_size_m : float
        Most common bin step, m.
    n_bins : int
        Most common bin count.
    """

    source: str
    topic: str
    n_messages: int
    n_pings: int
    n_dropped: int
    n_sorted: int
    t_first_unix_s: float
    bin_size_m: float
    n_bins: int

    def summary(self) -> str:
        """One line for logs and the CLI."""
        return (
            f"{self.source}: {self.topic}: {self.n_pings} pings of {self.n_messages} ScanLine messages "
            f"({self.n_dropped} dropped), {self.n_bins} bins x {self.bin_size_m:g} m"
        )


def read_micron_bag(
    path: str | Path,
    *,
    topic: str | None = None,
    time_origin: float | None = None,
    use_header_stamp: bool = True,
) -> tuple[SonarPings, MicronReport]:
    """Read the Micron ScanLine pings of a ROS1 bag.

    Parameters
    ----------
    path : str or Path
        The ``.bag`` file.
    topic : str, optional
        ScanLine topic; default: the only topic of type ``micron_driver_ros/msg/ScanLine``.
    time_origin : float, optional
        Epoch seconds subtracted from every stamp (default: none; times stay epoch seconds).
    use_header_stamp : bool
        Use the message header stamp (default) rather than the bag receive time.

    Returns
    -------
    pings : SonarPings
    report : MicronReport

    Raises
    ------
    DataError
        Unreadable bag, no (or ambiguous) ScanLine topic, or no valid ping.
    """
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: bag file not found")
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:  # rosbags raises its own error family for corrupt or wrong files
        raise DataError(f"{path}: not a readable ROS bag ({type(exc).__name__}: {exc})".replace("\n", " ")) from None
    try:
        conns = [c for c in reader.connections if c.msgtype == SCANLINE_TYPE or c.msgtype.endswith("/ScanLine")]
        if topic is not None:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                topics = sorted({c.topic for c in reader.connections})
                raise DataError(f"{path}: no topic {topic!r} (topics: {', '.join(topics)})")
        topics = sorted({c.topic for c in conns})
        if not conns:
            have = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
            raise DataError(f"{path}: no ScanLine topic (expected type {SCANLINE_TYPE}; found {', '.join(have)})")
        if len(topics) > 1:
            raise DataError(f"{path}: several ScanLine topics ({', '.join(topics)}); choose one with topic=")
        times, angles, steps, rows = [], [], [], []
        n_msg = 0
        dropped = 0
        for conn, t_bag, raw in reader.messages(connections=conns):
            n_msg += 1
            try:
                m = reader.deserialize(raw, conn.msgtype)
                step = float(m.bin_distance_step)
                inten = np.fromiter((b.intensity for b in m.bins), dtype=np.float32, count=len(m.bins))
                dist = np.fromiter((b.distance for b in m.bins), dtype=np.float64, count=len(m.bins))
                stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec if use_header_stamp else 1e-9 * t_bag
                ang = float(m.angle)
            except Exception:  # a message that does not decode is dropped and counted
                dropped += 1
                continue
            ok = (
                inten.size > 0
                and np.isfinite(step)
                and 0 < step < 10
                and np.isfinite(ang)
                and abs(ang) <= 360.0
                and np.allclose(dist, step * np.arange(1, dist.size + 1), rtol=1e-4, atol=1e-4)
            )
            if not ok:
                dropped += 1
                continue
            times.append(stamp)
            angles.append(ang)
            steps.append(step)
            rows.append(inten)
    finally:
        reader.close()
    if not rows:
        raise DataError(f"{path}: {topics[0]}: no valid ScanLine ping in {n_msg} messages")
    t = np.array(times, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    n_sorted = int(np.count_nonzero(order != np.arange(order.size)))
    t = t[order]
    keep = np.r_[True, np.diff(t) > 0]
    dropped += int((~keep).sum())
    idx = order[keep]
    t = t[keep]
    nb = np.array([rows[i].size for i in idx], dtype=np.int64)
    width = int(nb.max())
    bins = np.zeros((idx.size, width), dtype=np.float32)
    for r, i in enumerate(idx):
        bins[r, : rows[i].size] = rows[i]
    step_arr = np.array(steps)[idx]
    t_first = float(t[0])
    if time_origin is not None:
        t = t - float(time_origin)
    pings = SonarPings(
        t=t,
        angle=np.radians(np.array(angles)[idx]),
        bins=bins,
        n_bins=nb,
        range0=step_arr,
        bin_size=step_arr,
    )
    vals, counts = np.unique(np.round(step_arr, 6), return_counts=True)
    report = MicronReport(
        source=str(path),
        topic=topics[0],
        n_messages=n_msg,
        n_pings=len(pings),
        n_dropped=dropped,
        n_sorted=n_sorted,
        t_first_unix_s=t_first,
        bin_size_m=float(vals[np.argmax(counts)]),
        n_bins=int(np.bincount(nb).argmax()),
    )
    return pings, report
