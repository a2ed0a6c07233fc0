"""Ping360 log parser: real logs (counts from the data README), planted streams, corruption, fuzz."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvnav.errors import DataError
from auvnav.io.ping360 import parse_ping360_bytes, ping360_spec, read_ping360
from conftest import shared_data

EXT = "\u06f0"


def qstring(s: str | None) -> bytes:
    if s is None:
        return b"\xff\xff\xff\xff"
    raw = s.encode("utf-16-be")
    return struct.pack(">I", len(raw)) + raw


def qbytes(b: bytes) -> bytes:
    return struct.pack(">I", len(b)) + b


def header(sensor_type: int = 2) -> bytes:
    out = qstring("PingViewer sensor log file") + struct.pack(">i", 1)
    for s in ("6ec938b", "2020-02-25T19:01:23-05:00", "v2.1.0", "Windows 7 SP 1 (6.1)", "7sp1"):
        out += qstring(s)
    return out + struct.pack(">ii", 1, sensor_type)


def stamp(seconds: float, digits: str = "ext") -> str:
    ms = int(round(seconds * 1000))
    h, rem = divmod(ms, 3600_000)
    m, rem = divmod(rem, 60_000)
    s, z = divmod(rem, 1000)
    txt = f"{h:02d}:{m:02d}:{s:02d}.{z:03d}"
    if digits == "ext":
        txt = "".join(chr(ord(EXT) + int(c)) if c.isdigit() else c for c in txt)
    return txt


def message(mid: int, payload: bytes) -> bytes:
    body = b"BR" + struct.pack("<HHBB", len(payload), mid, 2, 0) + payload
    return body + struct.pack("<H", sum(body) & 0xFFFF)


def ping_msg(angle: int, data: bytes, *, period: int = 80, gain: int = 1) -> bytes:
    payload = struct.pack("<BBHHHHHH", 1, gain, angle, 32, period, 750, len(data), len(data)) + data
    return message(2300, payload)


def planted_log(n: int = 20, *, split: int = 7, n_samples: int = 50, digits: str = "ext"):
    """A log of n pings, each split over records of ``split`` bytes, with known angles and data."""
    rng = np.random.default_rng(3)
    stream = message(4, bytes(range(6)))
    datas, angles = [], []
    for i in range(n):
        d = rng.integers(0, 256, n_samples, dtype=np.uint8).tobytes()
        datas.append(d)
        angles.append((150 + 2 * i) % 400)
        stream += ping_msg(angles[-1], d, period=80 if i < n // 2 else 160)
    out = header()
    t = 1.0
    for k in range(0, len(stream), split):
        out += qstring(stamp(t, digits)) + qbytes(stream[k : k + split])
        t += 0.005
    return out, datas, angles


def test_planted_stream_split_across_records():
    raw, datas, angles = planted_log()
    pings, rep = parse_ping360_bytes(raw)
    assert rep.n_pings == 20 and rep.message_counts == {4: 1, 2300: 20}
    assert rep.n_bytes_dropped == 0 and rep.n_messages_dropped == 0 and rep.truncated_tail_bytes == 0
    np.testing.assert_allclose(pings.angle, np.array(angles) * np.pi / 200)
    for i, d in enumerate(datas):
        np.testing.assert_array_equal(pings.bins[i, : len(d)], np.frombuffer(d, dtype=np.uint8))
    # settings change mid-file: sample period 80 -> 160 ticks doubles the bin size (c T / 2)
    np.testing.assert_allclose(pings.bin_size[:10], 1500 * 80 * 25e-9 / 2)
    np.testing.assert_allclose(pings.bin_size[10:], 1500 * 160 * 25e-9 / 2)
    assert rep.settings.change_points().tolist() == [10]
    assert np.all(np.diff(pings.t) > 0)


@pytest.mark.parametrize("digits", ["ext", "ascii"])
def test_time_is_record_where_message_completes(digits):
    raw, _, _ = planted_log(n=3, split=1000, digits=digits)  # all in one record
    pings, rep = parse_ping360_bytes(raw)
    assert pings.t[0] == pytest.approx(1.0)
    assert rep.n_time_adjusted == 2  # three pings complete in the same millisecond record
    np.testing.assert_allclose(np.diff(pings.t), 1e-6, rtol=1e-6)


def test_corrupt_byte_and_truncated_tail_are_counted():
    raw, _, _ = planted_log(n=10, split=4096)
    body = bytearray(raw)
    hdr = len(header())
    # flip one payload byte of the 4th ping: checksum fails, that message is dropped, the rest survive
    msg_len = 10 + 14 + 50
    first = hdr + 4 + 24 + 4 + len(message(4, bytes(range(6))))
    body[first + 3 * msg_len + 30] ^= 0xFF
    # and cut the file inside a final record
    extra = qstring(stamp(9.0)) + qbytes(ping_msg(10, bytes(50)))
    data = bytes(body) + extra[:-20]
    pings, rep = parse_ping360_bytes(data)
    assert rep.n_pings == 9
    assert rep.n_bad_checksum == 1 and rep.n_messages_dropped == 1
    assert rep.n_bytes_dropped == msg_len
    assert rep.truncated_tail_bytes == len(extra) - 20


def test_wrong_files_raise_one_line_errors(tmp_path):
    with pytest.raises(DataError, match="not a Ping Viewer sensor log"):
        parse_ping360_bytes(b"\x00\x00\x00\x04\x00A\x00B" + b"\x00" * 40, source="x.bin")
    with pytest.raises(DataError, match=r"sensor type 1 .*expected 2 = Ping360"):
        parse_ping360_bytes(header(sensor_type=1), source="x.bin")
    with pytest.raises(DataError, match="file ends inside the header"):
        parse_ping360_bytes(header()[:30], source="x.bin")
    with pytest.raises(DataError, match=r"x.bin: no valid Ping360 ping"):
        parse_ping360_bytes(header() + qstring(stamp(1)) + qbytes(b"garbage"), source="x.bin")
    with pytest.raises(DataError, match="cannot read"):
        read_ping360(tmp_path / "missing.bin")
    for err in (DataError,):
        try:
            parse_ping360_bytes(b"", source="e.bin")
        except err as exc:
            assert "\n" not in str(exc) and "e.bin" in str(exc)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cut=st.integers(0, 3000),
    flips=st.lists(st.tuples(st.integers(0, 3000), st.integers(1, 255)), max_size=8),
    junk=st.binary(max_size=200),
)
def test_fuzz_garbage_only_raises_data_error(cut, flips, junk):
    raw, _, _ = planted_log(n=8, split=13)
    b = bytearray(raw[: max(cut, 0)] if cut < len(raw) else raw)
    for pos, x in flips:
        if pos < len(b):
            b[pos] ^= x
    b += junk
    try:
        pings, rep = parse_ping360_bytes(bytes(b))
    except DataError as exc:
        assert "\n" not in str(exc)
        return
    assert rep.n_pings == len(pings) >= 1
    assert np.all(np.diff(pings.t) > 0)


@given(st.binary(max_size=400))
@settings(max_examples=200, deadline=None)
def test_fuzz_random_bytes(data):
    for prefix in (b"", header()):
        try:
            parse_ping360_bytes(prefix + data)
        except DataError:
            pass


# --- real logs (counts from ../shared/data/README.md) ---


def test_real_smallest_log_is_one_sweep():
    path = shared_data("ping360") / "20240814-094253162.bin"
    pings, rep = read_ping360(path)
    assert rep.n_pings == 145 == len(pings)
    assert rep.header["sensor_type"] == 2 and rep.header["tag"] == "v2.1.0"
    assert rep.start_unix_s == pytest.approx(1723628573.162)  # 2024-08-14 09:42:53.162 UTC
    assert rep.n_bad_checksum == 0
    assert np.all(pings.n_bins == 1200)
    spec = ping360_spec(pings, rep)
    assert spec.frequency_hz == 750e3 and spec.step_deg == pytest.approx(0.9)
    # one sweep: the head steps 1 grad at a time from 201 to 345 grad without turning
    grad = np.round(pings.angle * 200 / np.pi).astype(int)
    assert grad.tolist() == list(range(201, 346))


def test_real_truncated_and_one_byte_records():
    d = shared_data("ping360")
    _, rep = read_ping360(d / "20240814-103707755.bin")
    assert rep.truncated_tail_bytes > 0
    assert sorted(set(rep.settings.n_samples.tolist())) == [666, 1200]  # settings change inside the file
    assert rep.settings.change_points().size >= 1
    _, rep2 = read_ping360(d / "20200926-110158491.bin")
    assert rep2.n_pings == 1207 and rep2.n_bytes_dropped >= 1 and rep2.truncated_tail_bytes == 0


def test_real_all_logs_import_and_big_one_is_not_pathologically_slow():
    d = shared_data("ping360")
    total = 0
    for f in sorted(d.glob("*.bin")):
        pings, rep = read_ping360(f)
        assert rep.n_pings == len(pings) > 100
        assert rep.message_counts.get(2300) == rep.n_pings + rep.n_bad_pings
        assert np.all(np.diff(pings.t) > 0)
        total += rep.n_pings
    big = d / "dakhel_inside-base.bin"
    assert big.stat().st_size > 3.5e6
    # CPU time, not wall time (a loaded machine must not fail this); the speed itself is measured in
    # benchmarks/bench_sonar.py. The bound only catches a pathological slowdown (it reads in ~0.3 s idle).
    t0 = time.process_time()
    pings, rep = read_ping360(big)
    assert time.process_time() - t0 < 3.0
    assert rep.n_pings == 3035 and rep.start_unix_s is None


def test_summary_names_a_message_cut_off_by_the_end_of_the_stream():
    """A message the stream ends inside is dropped; the summary says so, not "0 bad checksums, 0 bad pings" alone."""
    raw, _, _ = planted_log(n=5, split=4096)
    cut = ping_msg(10, bytes(50))[:-20]  # a complete record whose bytes end inside a message
    pings, rep = parse_ping360_bytes(raw + qstring(stamp(9.0)) + qbytes(cut))
    assert rep.n_pings == 5 and rep.n_messages_dropped == 1 and rep.n_bad_checksum == 0
    assert rep.n_bytes_dropped == len(cut) and rep.truncated_tail_bytes == 0
    assert "1 messages (0 bad checksums, 1 cut off by the end of the stream) and 0 bad pings" in rep.summary()
