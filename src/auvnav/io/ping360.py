"""Blue Robotics Ping360 logs written by Ping Viewer (``*.bin``) into :class:`~auvnav.types.SonarPings`.

File layout (Qt ``QDataStream``, big-endian): a header (QString magic ``"PingViewer sensor log file"``, int32
version, QStrings git hash, build date, tag, OS name, OS version, int32 sensor family, int32 sensor type, 2 =
Ping360), then records to the end of the file, each a QString time stamp (elapsed time since the log started,
``hh:mm:ss.zzz`` in the recording PC's locale digits) and a QByteArray of raw serial bytes. A QString is a uint32
byte length (``0xFFFFFFFF`` = null) and UTF-16BE text; a QByteArray is a uint32 length and the bytes.

Records do not align with messages: the record bytes are joined into one stream and Ping-protocol messages
(little-endian ``"BR"``, u16 payload length, u16 id, u8 source, u8 destination, payload, u16 checksum = sum of
all preceding message bytes & 0xFFFF) are parsed from it, resynchronising on the next ``"BR"`` after any bad
byte. A message gets the time of the record in which its last byte arrives. Everything that is not a valid
message is dropped and counted in :class:`Ping360Report`; only a file that is not a Ping Viewer Ping360 log at
all (bad header, wrong sensor) raises :class:`~auvnav.errors.DataError`.

Conventions of the resulting pings
----------------------------------
* ``t``: seconds since the log started (the record time stamps); the wall-clock start is in the file name
  ``YYYYMMDD-hhmmsszzz`` and is returned as :attr:`Ping360Report.start_unix_s` (UTC assumed; ``None`` when the
  name does not carry it). Several messages can complete in one record (millisecond stamps), so equal or
  decreasing times are nudged forward by 1 microsecond to keep the stream strictly increasing; the count is in
  :attr:`Ping360Report.n_time_adjusted`.
* ``angle``: the head angle in gradians (0-399) converted to radians, ``angle = grad * pi / 200``, about +z of the
  sonar head frame ``s`` (clockwise seen from above). The head's zero angle points to its back; the front is
  200 grad, so :func:`ping360_spec` mounts ``s`` with a yaw of 180 deg in the body frame.
* ``bins``: sample ``k`` lies at range ``c * k * T / 2`` with ``T = sample_period * 25 ns`` and ``c`` the sound
  speed (not in the file; 1500 m/s is the viewer's default): ``range0 = 0``, ``bin_size = c * T / 2``.
  Samples per ping (1200 or 666 in the logs) and the range change mid-file; ``n_bins`` holds each ping's count.
* The settings the stream type has no field for (mode, gain, transmit duration and frequency) are in
  :attr:`Ping360Report.settings`, one row per ping, so scans can be split where they change.
"""

from __future__ import annotations

import calendar
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import Mount, SonarPings, SonarSpec
from ..units import SOUND_SPEED
from ._files import read_input_bytes

__all__ = [
    "PING360_DEVICE_DATA",
    "Ping360Report",
    "Ping360Settings",
    "parse_ping360_bytes",
    "ping360_spec",
    "read_ping360",
]

MAGIC = "PingViewer sensor log file"
PING360_DEVICE_DATA = 2300
"""Ping-protocol message id of one Ping360 ping (``device_data``)."""
DEVICE_INFORMATION = 4
SAMPLE_PERIOD_TICK_S = 25e-9
"""Unit of the Ping360 sample period field, s."""
_MAX_PAYLOAD = 4096  # the largest Ping360 message holds 1200 samples; anything far above is a false "BR"
_PING_HEADER = struct.Struct("<BBHHHHHH")
_MSG_HEADER = struct.Struct("<HH")
_TS_RE = re.compile(r"^(\d{1,3}):(\d{2}):(\d{2})(?:[.,](\d{1,6}))?$")
# Extended Arabic-Indic (U+06F0..), Arabic-Indic (U+0660..) and Devanagari digits map to 0-9.
_DIGITS = {ord(base) + k: ord("0") + k for base in ("\u06f0", "\u0660", "\u0966") for k in range(10)}
_NAME_RE = re.compile(r"(\d{4})(\d{2})(\d{2})-(\d{2})(\d{2})(\d{2})(\d{3})")
# A record starts with a 24-byte QString "hh:mm:ss.zzz" whose first character is a digit (ASCII or locale).
_RECORD_RE = re.compile(rb"\x00\x00\x00\x18(?:\x00[0-9]|\x06[\x60-\x69\xf0-\xf9]|\x09[\x66-\x6f])")


@dataclass(frozen=True, eq=False)
class Ping360Settings:
    """Per-ping instrument settings of a Ping360 log (one row per returned ping).

    Attributes
    ----------
    mode, gain : ndarray of int, shape (N,)
        Operating mode and gain setting (0 low, 1 normal, 2 high).
    transmit_duration_us : ndarray of int, shape (N,)
        Transmit pulse length, microseconds.
    sample_period_ticks : ndarray of int, shape (N,)
        Sample period in units of 25 ns.
    transmit_frequency_khz : ndarray of int, shape (N,)
        Transmit frequency, kHz.
    n_samples : ndarray of int, shape (N,)
        Samples in the ping.
    """

    mode: NDArray[np.int64]
    gain: NDArray[np.int64]
    transmit_duration_us: NDArray[np.int64]
    sample_period_ticks: NDArray[np.int64]
    transmit_frequency_khz: NDArray[np.int64]
    n_samples: NDArray[np.int64]

    def change_points(self) -> NDArray[np.int64]:
        """Indices ``i`` of the pings whose settings differ from ping ``i - 1`` (mode, gain, pulse, range, ...)."""
        cols = np.stack(
            [
                self.mode,
                self.gain,
                self.transmit_duration_us,
                self.sample_period_ticks,
                self.transmit_frequency_khz,
                self.n_samples,
            ],
            axis=1,
        )
        if cols.shape[0] < 2:
            return np.zeros(0, dtype=np.int64)
        return (np.flatnonzero(np.any(cols[1:] != cols[:-1], axis=1)) + 1).astype(np.int64)

    def settings_id(self) -> NDArray[np.int64]:
        """A run label per ping that increases by one at every settings change (for scan splitting)."""
        ids = np.zeros(self.mode.shape[0], dtype=np.int64)
        cp = self.change_points()
        if cp.size:
            ids[cp] = 1
        return np.cumsum(ids)


@dataclass(frozen=True, eq=False)
class Ping360Report:
    """What a Ping360 log held and what was dropped.

    Attributes
    ----------
    source : str
        File name (or ``"<bytes>"``).
    header : dict
        ``version``, ``git_hash``, ``build_date``, ``tag``, ``os_name``, ``os_version``, ``sensor_family``,
        ``sensor_type``.
    start_unix_s : float or None
        Wall-clock (UTC) time of ``t = 0`` from the file name, when it carries one.
    n_records : int
        Complete records read.
    n_stream_bytes : int
        Bytes in the joined record stream.
    n_messages : int
        Valid (checksum-verified) Ping-protocol messages, all ids.
    n_pings : int
        Pings returned.
    message_counts : dict of int to int
        Valid messages per message id (4 device information, 2300 ping, ...).
    n_bytes_dropped : int
        Stream bytes that belong to no valid message (corrupt bytes, bad-checksum and truncated messages).
    n_messages_dropped : int
        Message candidates (a ``"BR"`` with a plausible header) rejected for a bad checksum or cut off by the end
        of the stream, not counting candidates nested inside an earlier rejected one.
    n_bad_checksum : int
        Of those, how many failed the checksum.
    n_bad_pings : int
        Checksum-valid ping messages with an inconsistent payload (length, angle >= 400 grad, zero sample period).
    n_bad_timestamps : int
        Records whose time stamp could not be read (their bytes kept, time taken from the neighbouring record).
    truncated_tail_bytes : int
        File bytes after the last complete record (an unfinished last record).
    n_resync_bytes : int
        File bytes skipped to find the next record when the record framing was broken.
    n_time_adjusted : int
        Pings whose time was nudged forward to keep times strictly increasing.
    settings : Ping360Settings
        Per-ping settings of the returned pings.
    sound_speed_m_s : float
        Sound speed used for the bin size, m/s.
    """

    source: str
    header: dict[str, object]
    start_unix_s: float | None
    n_records: int
    n_stream_bytes: int
    n_messages: int
    n_pings: int
    message_counts: dict[int, int]
    n_bytes_dropped: int
    n_messages_dropped: int
    n_bad_checksum: int
    n_bad_pings: int
    n_bad_timestamps: int
    truncated_tail_bytes: int
    n_resync_bytes: int
    n_time_adjusted: int
    settings: Ping360Settings = field(repr=False)
    sound_speed_m_s: float = SOUND_SPEED

    def summary(self) -> str:
        """One line for logs and the CLI."""
        return (
            f"{self.source}: {self.n_pings} pings from {self.n_records} records "
            f"({self.n_messages} valid messages); dropped {self.n_bytes_dropped} stream bytes and "
            f"{self.n_messages_dropped} messages ({self.n_bad_checksum} bad checksums, "
            f"{self.n_messages_dropped - self.n_bad_checksum} cut off by the end of the stream) and "
            f"{self.n_bad_pings} bad pings (valid checksum, inconsistent payload); "
            f"truncated tail {self.truncated_tail_bytes} bytes"
        )


class _Cursor:
    """Big-endian QDataStream reader over a bytes object (header only: raises DataError)."""

    def __init__(self, data: bytes, source: str) -> None:
        self.data = data
        self.pos = 0
        self.source = source

    def _need(self, n: int, what: str) -> None:
        if self.pos + n > len(self.data):
            raise DataError(
                f"{self.source}: byte {self.pos}: file ends inside the header ({what}); "
                "expected a Ping Viewer sensor log"
            )

    def int32(self, what: str) -> int:
        self._need(4, what)
        (v,) = struct.unpack_from(">i", self.data, self.pos)
        self.pos += 4
        return int(v)

    def qstring(self, what: str, max_len: int = 4096) -> str | None:
        self._need(4, what)
        (n,) = struct.unpack_from(">I", self.data, self.pos)
        self.pos += 4
        if n == 0xFFFFFFFF:
            return None
        if n % 2 or n > max_len:
            raise DataError(
                f"{self.source}: byte {self.pos - 4}: {what}: QString length {n} is not an even byte count "
                f"<= {max_len}; expected a Ping Viewer sensor log"
            )
        self._need(n, what)
        raw = self.data[self.pos : self.pos + n]
        self.pos += n
        try:
            return raw.decode("utf-16-be")
        except UnicodeDecodeError:
            raise DataError(f"{self.source}: byte {self.pos - n}: {what}: invalid UTF-16 text") from None


def _parse_time(raw: bytes) -> float | None:
    """Seconds from an ``hh:mm:ss.zzz`` stamp in any supported digit set; None when unreadable."""
    try:
        text = raw.decode("utf-16-be")
    except UnicodeDecodeError:
        return None
    m = _TS_RE.match(text.translate(_DIGITS).strip())
    if m is None:
        return None
    h, mi, s, frac = m.groups()
    if int(mi) > 59 or int(s) > 59:
        return None
    f = int(frac) / 10 ** len(frac) if frac else 0.0
    return int(h) * 3600.0 + int(mi) * 60.0 + int(s) + f


def _start_from_name(name: str) -> float | None:
    m = _NAME_RE.search(name)
    if m is None:
        return None
    y, mo, d, h, mi, s, ms = (int(g) for g in m.groups())
    try:
        return calendar.timegm((y, mo, d, h, mi, s, 0, 0, 0)) + ms / 1000.0
    except (ValueError, OverflowError):
        return None


def _read_header(cur: _Cursor) -> dict[str, object]:
    magic = cur.qstring("magic string", max_len=256)
    if magic != MAGIC:
        raise DataError(f"{cur.source}: not a Ping Viewer sensor log (first string {magic!r}, expected {MAGIC!r})")
    header: dict[str, object] = {"version": cur.int32("version")}
    for key in ("git_hash", "build_date", "tag", "os_name", "os_version"):
        header[key] = cur.qstring(key)
    header["sensor_family"] = cur.int32("sensor family")
    header["sensor_type"] = cur.int32("sensor type")
    if header["sensor_type"] != 2:
        raise DataError(
            f"{cur.source}: header: sensor type {header['sensor_type']} (family {header['sensor_family']}), "
            "expected 2 = Ping360"
        )
    return header


def _read_records(data: bytes, pos: int) -> tuple[list[bytes], list[float | None], int, int]:
    """Split the record part of the file; returns payloads, times, truncated tail bytes and resync bytes."""
    chunks: list[bytes] = []
    times: list[float | None] = []
    n = len(data)
    resync = 0
    unpack = struct.Struct(">I").unpack_from
    while pos < n:
        if pos + 4 > n:
            return chunks, times, n - pos, resync
        (lt,) = unpack(data, pos)
        ok = lt == 0xFFFFFFFF or (lt % 2 == 0 and lt <= 64)
        if ok:
            p = pos + 4 + (0 if lt == 0xFFFFFFFF else lt)
            if p + 4 > n:
                return chunks, times, n - pos, resync
            (ld,) = unpack(data, p)
            if ld == 0xFFFFFFFF:
                ld = 0
            if p + 4 + ld > n:
                # The length runs past the end: an unfinished last record, unless the framing is broken and
                # another record start follows.
                m = _RECORD_RE.search(data, pos + 1)
                if m is None:
                    return chunks, times, n - pos, resync
                resync += m.start() - pos
                pos = m.start()
                continue
            times.append(None if lt == 0xFFFFFFFF else _parse_time(data[pos + 4 : pos + 4 + lt]))
            chunks.append(data[p + 4 : p + 4 + ld])
            pos = p + 4 + ld
            continue
        m = _RECORD_RE.search(data, pos + 1)
        if m is None:
            resync += n - pos
            return chunks, times, 0, resync
        resync += m.start() - pos
        pos = m.start()
    return chunks, times, 0, resync


def _fill_times(times: list[float | None]) -> tuple[NDArray[np.float64], int]:
    t = np.array([np.nan if v is None else v for v in times], dtype=np.float64)
    bad = int(np.isnan(t).sum())
    if bad and bad < t.size:
        idx = np.arange(t.size)
        good = ~np.isnan(t)
        # forward fill, then back fill the leading gap
        last = np.maximum.accumulate(np.where(good, idx, -1))
        first_good = int(np.flatnonzero(good)[0])
        last[last < 0] = first_good
        t = t[last]
    return t, bad


def parse_ping360_bytes(
    data: bytes,
    *,
    source: str = "<bytes>",
    sound_speed_m_s: float = SOUND_SPEED,
    start_unix_s: float | None = None,
) -> tuple[SonarPings, Ping360Report]:
    """Parse the bytes of a Ping Viewer Ping360 log.

    Parameters
    ----------
    data : bytes
        The whole file.
    source : str
        Name used in messages and the report.
    sound_speed_m_s : float
        Sound speed for the range of each sample, m/s.
    start_unix_s : float, optional
        Wall-clock start for the report (:func:`read_ping360` takes it from the file name).

    Returns
    -------
    pings : SonarPings
        One row per valid ping (conventions in the module docstring).
    report : Ping360Report
        Counts of what was read and dropped.

    Raises
    ------
    DataError
        Not a Ping Viewer log, not a Ping360 log, or no valid ping at all.
    """
    if not 1300.0 < sound_speed_m_s < 1700.0:
        raise DataError(f"sound_speed_m_s: {sound_speed_m_s} m/s, expected 1300-1700 m/s")
    data = bytes(data)
    cur = _Cursor(data, source)
    header = _read_header(cur)
    chunks, rec_times, tail, resync = _read_records(data, cur.pos)
    t_rec, n_bad_ts = _fill_times(rec_times)
    buf = b"".join(chunks)
    ends = np.cumsum([len(c) for c in chunks], dtype=np.int64)

    n = len(buf)
    pos = 0
    good_bytes = 0
    counts: dict[int, int] = {}
    n_dropped_msgs = 0
    n_bad_ck = 0
    bad_until = -1
    ping_rows: list[tuple[int, int, int, int, int, int, int, int]] = []  # msg end, 6 settings, angle
    ping_data: list[bytes] = []
    n_bad_pings = 0
    find = buf.find
    # prefix sums make each candidate's checksum O(1): sum(buf[i:j]) = csum[j] - csum[i]
    csum = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.frombuffer(buf, dtype=np.uint8), out=csum[1:])
    unpack_msg = _MSG_HEADER.unpack_from
    unpack_ping = _PING_HEADER.unpack_from
    while True:
        i = find(b"BR", pos)
        if i < 0 or i + 8 > n:
            break
        plen, mid = unpack_msg(buf, i + 2)
        end = i + 10 + plen
        if plen > _MAX_PAYLOAD:
            pos = i + 1
            continue
        if end > n:
            if i >= bad_until:
                n_dropped_msgs += 1
                bad_until = end
            pos = i + 1
            continue
        (ck,) = struct.unpack_from("<H", buf, end - 2)
        if (int(csum[end - 2] - csum[i]) & 0xFFFF) != ck:
            if i >= bad_until:
                n_dropped_msgs += 1
                n_bad_ck += 1
                bad_until = end
            pos = i + 1
            continue
        good_bytes += end - i
        counts[mid] = counts.get(mid, 0) + 1
        if mid == PING360_DEVICE_DATA:
            if plen < _PING_HEADER.size:
                n_bad_pings += 1
            else:
                mode, gain, angle, tx, period, freq, nsamp, dlen = unpack_ping(buf, i + 8)
                if dlen != plen - _PING_HEADER.size or dlen == 0 or angle >= 400 or period == 0:
                    n_bad_pings += 1
                else:
                    ping_rows.append((end, mode, gain, tx, period, freq, nsamp, angle))
                    ping_data.append(buf[i + 8 + _PING_HEADER.size : end - 2])
        pos = end

    if not ping_rows:
        raise DataError(
            f"{source}: no valid Ping360 ping (message id {PING360_DEVICE_DATA}) in {len(chunks)} records "
            f"({n} stream bytes, {sum(counts.values())} valid messages)"
        )
    rows = np.array(ping_rows, dtype=np.int64)
    rec_idx = np.searchsorted(ends, rows[:, 0] - 1, side="right")
    t = t_rec[rec_idx]
    if np.isnan(t).any():
        raise DataError(f"{source}: no record carries a readable time stamp (expected hh:mm:ss.zzz)")
    t_adj = t.copy()
    n_adj = 0
    for k in range(1, t_adj.size):  # strictly increasing: nudge equal / earlier stamps by 1 us
        if t_adj[k] <= t_adj[k - 1]:
            t_adj[k] = t_adj[k - 1] + 1e-6
            n_adj += 1
    lens = np.array([len(d) for d in ping_data], dtype=np.int64)
    width = int(lens.max())
    bins = np.zeros((len(ping_data), width), dtype=np.float32)
    flat = np.frombuffer(b"".join(ping_data), dtype=np.uint8)
    row_of = np.repeat(np.arange(len(ping_data)), lens)
    col_of = np.arange(flat.size) - np.repeat(np.cumsum(lens) - lens, lens)
    bins[row_of, col_of] = flat
    period_s = rows[:, 4] * SAMPLE_PERIOD_TICK_S
    pings = SonarPings(
        t=t_adj,
        angle=rows[:, 7] * (np.pi / 200.0),
        bins=bins,
        n_bins=lens,
        range0=np.zeros(lens.size),
        bin_size=sound_speed_m_s * period_s / 2.0,
    )
    settings = Ping360Settings(
        mode=rows[:, 1],
        gain=rows[:, 2],
        transmit_duration_us=rows[:, 3],
        sample_period_ticks=rows[:, 4],
        transmit_frequency_khz=rows[:, 5],
        n_samples=rows[:, 6],
    )
    report = Ping360Report(
        source=source,
        header=header,
        start_unix_s=start_unix_s,
        n_records=len(chunks),
        n_stream_bytes=n,
        n_messages=sum(counts.values()),
        n_pings=len(pings),
        message_counts=dict(sorted(counts.items())),
        n_bytes_dropped=n - good_bytes,
        n_messages_dropped=n_dropped_msgs,
        n_bad_checksum=n_bad_ck,
        n_bad_pings=n_bad_pings,
        n_bad_timestamps=n_bad_ts,
        truncated_tail_bytes=tail,
        n_resync_bytes=resync,
        n_time_adjusted=n_adj,
        settings=settings,
        sound_speed_m_s=float(sound_speed_m_s),
    )
    return pings, report


def read_ping360(path: str | Path, *, sound_speed_m_s: float = SOUND_SPEED) -> tuple[SonarPings, Ping360Report]:
    """Read a Ping Viewer Ping360 log (``*.bin``).

    Parameters
    ----------
    path : str or Path
        The log file; its name ``YYYYMMDD-hhmmsszzz.bin`` gives the wall-clock start (UTC assumed).
    sound_speed_m_s : float
        Sound speed for the range of each sample, m/s (1500 is Ping Viewer's default).

    Returns
    -------
    pings : SonarPings
        One row per valid ping; conventions in the module docstring.
    report : Ping360Report
        Counts of records, messages, drops and the per-ping settings.

    Raises
    ------
    DataError
        Unreadable file, not a Ping Viewer Ping360 log, or no valid ping.
    """
    path = Path(path)
    data = read_input_bytes(path)
    return parse_ping360_bytes(
        data, source=str(path), sound_speed_m_s=sound_speed_m_s, start_unix_s=_start_from_name(path.name)
    )


def ping360_spec(pings: SonarPings, report: Ping360Report, *, mount: Mount | None = None) -> SonarSpec:
    """A :class:`~auvnav.types.SonarSpec` for ``mission.toml`` from the most common settings of a log.

    The Ping360's beam is 2 deg wide horizontally and 25 deg vertically (Blue Robotics datasheet); it has no
    tilt of its own. The default mount turns the head frame by 180 deg in yaw so that 200 grad (the front of
    the head) points along the body's x axis.
    """
    freq = int(np.bincount(report.settings.transmit_frequency_khz).argmax())
    nb = int(np.bincount(pings.n_bins).argmax())
    d = np.abs(np.diff(np.unwrap(pings.angle)))
    d = d[d > 1e-9]
    step = float(np.median(d)) if d.size else 2 * np.pi / 400
    ang = np.mod(pings.angle, 2 * np.pi)
    occupied = np.unique(np.round(ang / step).astype(np.int64))
    sector = float(min(360.0, max(occupied.size * np.degrees(step), np.degrees(step))))
    return SonarSpec(
        mount=mount if mount is not None else Mount(rotation_rpy_deg=(0.0, 0.0, 180.0)),
        frequency_hz=freq * 1e3 if freq > 0 else 750e3,
        beam_width_h_deg=2.0,
        beam_width_v_deg=25.0,
        tilt_deg=0.0,
        max_range_m=round(float(np.median(pings.max_range)), 4),
        n_bins=nb,
        sector_deg=round(sector, 4),
        step_deg=round(float(np.degrees(step)), 6),
        sound_speed_m_s=report.sound_speed_m_s,
    )
