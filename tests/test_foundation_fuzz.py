"""Fuzz every bundle reader: garbage in never raises anything but DataError (and a valid parse is a real one)."""

from __future__ import annotations

import functools
import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvnav.errors import DataError
from auvnav.io import SCHEMAS, read_bundle, read_table, write_bundle
from auvnav.types import CameraFrames, CameraSpec, MissionBundle, MissionMeta, SonarSpec
from test_foundation_bundle import make_bundle

# AUVNAV_FUZZ_EXAMPLES=2000 pytest tests/test_foundation_fuzz.py fuzzes harder than the default run
FUZZ = settings(
    max_examples=int(os.environ.get("AUVNAV_FUZZ_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


@functools.cache
def _scratch() -> tempfile.TemporaryDirectory:
    # removed when the test process exits (weakref.finalize), unlike a bare mkdtemp
    return tempfile.TemporaryDirectory(prefix="auvnav-fuzz-")


@functools.cache
def _good() -> Path:
    return write_bundle(make_bundle(11, n=8), Path(_scratch().name) / "good")


CSV_FILES = ["imu.csv", "dvl.csv", "depth.csv", "heading.csv", "attitude.csv", "altimeter.csv", "truth.csv"]

# text that looks like CSV numbers, so the fuzzer reaches deep into the parsers
csv_alphabet = st.sampled_from(list("0123456789.,-+eE\n\r \tnaifNI_x\"'") + ["nan", "inf", "1e400", ",,", "\n\n"])
csv_text = st.lists(csv_alphabet, max_size=80).map("".join)


def _fresh(tmp: Path) -> Path:
    b = tmp / "b"
    if b.exists():
        shutil.rmtree(b)
    shutil.copytree(_good(), b)
    return b


def _check(b: Path) -> None:
    try:
        bundle = read_bundle(b)
    except DataError as exc:
        assert "\n" not in str(exc)
        assert str(exc).startswith(str(b)), str(exc)
        return
    assert isinstance(bundle, MissionBundle)


@FUZZ
@given(name=st.sampled_from(CSV_FILES), body=csv_text, keep_header=st.booleans())
def test_csv_garbage(tmp_path: Path, name: str, body: str, keep_header: bool) -> None:
    b = _fresh(tmp_path)
    header = (b / name).read_text().splitlines()[0]
    (b / name).write_text((header + "\n" if keep_header else "") + body)
    _check(b)


@FUZZ
@given(name=st.sampled_from(CSV_FILES), data=st.binary(max_size=200))
def test_csv_binary_garbage(tmp_path: Path, name: str, data: bytes) -> None:
    b = _fresh(tmp_path)
    (b / name).write_bytes(data)
    _check(b)


@FUZZ
@given(name=st.sampled_from(CSV_FILES), pos=st.integers(0, 10_000), junk=csv_text)
def test_csv_splice(tmp_path: Path, name: str, pos: int, junk: str) -> None:
    """Insert junk at a random place in a valid file."""
    b = _fresh(tmp_path)
    text = (b / name).read_text()
    pos %= len(text) + 1
    (b / name).write_text(text[:pos] + junk + text[pos:])
    _check(b)


@FUZZ
@given(body=st.text(max_size=300))
def test_mission_toml_garbage(tmp_path: Path, body: str) -> None:
    b = _fresh(tmp_path)
    (b / "mission.toml").write_bytes(body.encode("utf-8", "surrogatepass"))
    _check(b)


@FUZZ
@given(pos=st.integers(0, 10_000), junk=st.sampled_from(["=", "[", "]", '"', "x = 1\n", "[imu]\n", "\n", "-1", "nan"]))
def test_mission_toml_splice(tmp_path: Path, pos: int, junk: str) -> None:
    b = _fresh(tmp_path)
    text = (b / "mission.toml").read_text()
    pos %= len(text) + 1
    (b / "mission.toml").write_text(text[:pos] + junk + text[pos:])
    _check(b)


@FUZZ
@given(data=st.binary(max_size=300))
def test_sonar_garbage_bytes(tmp_path: Path, data: bytes) -> None:
    b = _fresh(tmp_path)
    (b / "sonar.npz").write_bytes(data)
    _check(b)


def _array(shape: tuple[int, ...], kind: str, fill: float) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        return np.full(shape, fill).astype(kind)


arrays = st.one_of(
    st.just(None),
    st.builds(
        _array,
        st.lists(st.integers(0, 9), max_size=3).map(tuple),
        st.sampled_from(["f8", "f4", "i8", "u1", "bool", "U3", "c16"]),
        st.sampled_from([0, 1, -1, 0.5, 1e9, np.nan, np.inf]),
    ),
)


@FUZZ
@given(change=st.dictionaries(st.sampled_from(["t", "angle", "bins", "n_bins", "range0", "bin_size", "x"]), arrays))
def test_sonar_wrong_arrays(tmp_path: Path, change: dict) -> None:
    b = _fresh(tmp_path)
    with np.load(b / "sonar.npz") as z:
        a = {k: z[k] for k in z.files}
    for k, v in change.items():
        if v is None:
            a.pop(k, None)
        else:
            a[k] = v
    buf = io.BytesIO()
    np.savez(buf, **a)
    (b / "sonar.npz").write_bytes(buf.getvalue())
    _check(b)


@FUZZ
@given(body=csv_text)
def test_camera_csv_garbage(tmp_path: Path, body: str) -> None:
    b = _fresh(tmp_path)
    (b / "camera.csv").write_text("t_s,file\n" + body)
    _check(b)


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    rows=st.lists(
        st.tuples(st.floats(allow_nan=False, allow_infinity=False), st.floats(allow_infinity=False)), max_size=20
    )
)
def test_read_table_exact(rows: list[tuple[float, float]]) -> None:
    """Any finite floats written with repr read back bit for bit; NaN where not allowed is rejected."""
    from auvnav.io.tables import Column

    schema = (Column("a_m"), Column("b_m", allow_nan=True))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.csv"
        p.write_text("a_m,b_m\n" + "".join(f"{a!r},{b!r}\n" for a, b in rows))
        if not rows:
            with pytest.raises(DataError, match="header only"):
                read_table(p, schema)
            return
        out = read_table(p, schema)
        np.testing.assert_array_equal(out["a_m"], [a for a, _ in rows])
        np.testing.assert_array_equal(out["b_m"], [b for _, b in rows])
        with pytest.raises(DataError, match=r"x\.csv:2: column 'a_m': expected a finite number, got nan"):
            p.write_text("a_m,b_m\nnan,1\n")
            read_table(p, schema)


def test_fast_and_slow_paths_agree(tmp_path: Path) -> None:
    """The pandas fast path and the exact scan give the same arrays (the scan forced by a CRLF/space mix)."""
    from auvnav.io import tables

    schema = SCHEMAS["imu"]
    rng = np.random.default_rng(3)
    x = rng.normal(size=(200, 7)) * 10.0 ** rng.integers(-300, 300, size=(200, 7))
    text = "t_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2\n" + "".join(
        ",".join(repr(float(v)) for v in row) + "\n" for row in x
    )
    p = tmp_path / "imu.csv"
    p.write_text(text)
    cols = tables._parse_header("x", text.splitlines()[0], schema)
    raw = p.read_bytes()
    fast = tables._fast(raw, len(raw.rstrip()), cols)
    assert fast is not None
    slow = tables._slow_scan("x", text.split("\n"), cols)
    for c in cols:
        np.testing.assert_array_equal(fast[c.name], slow[c.name])
        np.testing.assert_array_equal(fast[c.name], x[:, cols.index(c)])


def test_camera_images_in_memory_and_sonar_only(tmp_path: Path) -> None:
    """Small bundles with a single stream are fine; an empty camera.csv is not."""
    b = make_bundle(12, n=5)
    meta = MissionMeta(camera=CameraSpec(), sonar=SonarSpec())
    one = MissionBundle(meta, sonar=b.sonar, camera=CameraFrames(b.camera.t, images=b.camera.images))
    out = write_bundle(one, tmp_path / "one")
    assert set(read_bundle(out).streams()) == {"sonar", "camera"}
    (out / "camera.csv").write_text("t_s,file\n")
    with pytest.raises(DataError, match=r"camera\.csv: header only"):
        read_bundle(out)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), offsets=st.booleans())
def test_random_bundles_round_trip(tmp_path: Path, seed: int, n: int, offsets: bool) -> None:
    """Property: any valid bundle (random values, NaN where allowed, offsets or not) reads back as written."""
    from test_foundation_bundle import assert_same

    b = make_bundle(seed, n=n, offsets=offsets)
    out = write_bundle(b, tmp_path / "rt")
    assert_same(b, read_bundle(out), atol=1e-6 if offsets else 0.0)
