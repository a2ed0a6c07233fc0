"""Fuzz the text importers: any truncation or byte corruption gives a bundle or one DataError line, nothing else."""

from __future__ import annotations

import shutil
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from auvnav.errors import DataError
from auvnav.io.roscsv import read_roscsv
from auvnav.io.stpere import read_stpere

HERE = Path(__file__).resolve().parent

_FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _mutate(data: bytes, cut: int, pos: int, junk: bytes) -> bytes:
    data = data[: max(1, cut % (len(data) + 1))]
    p = pos % (len(data) + 1)
    return data[:p] + junk + data[p + len(junk) :]


def _check_one_line(exc: DataError) -> None:
    msg = str(exc)
    assert msg and "\n" not in msg


@_FUZZ
@given(
    which=st.sampled_from(["MTI", "DVL", "DGPS"]),
    cut=st.integers(0, 10_000),
    pos=st.integers(0, 10_000),
    junk=st.binary(min_size=0, max_size=6),
)
@example(which="MTI", cut=1938, pos=81, junk=b"\t")  # once made a sample rate round to 0 Hz (pydantic error)
def test_stpere_fuzz(tmp_path_factory, which: str, cut: int, pos: int, junk: bytes) -> None:
    from test_import_stpere import PREFIX, _mini

    folder = _mini(tmp_path_factory.mktemp("sp"))
    f = folder / f"{PREFIX}_{which}.log"
    f.write_bytes(_mutate(f.read_bytes(), cut, pos, junk))
    for strict in (True, False):
        try:
            bundle, report = read_stpere(folder, strict=strict)
        except DataError as exc:
            _check_one_line(exc)
        else:
            assert len(bundle.imu) >= 2
            assert report.source == "stpere"
    shutil.rmtree(folder, ignore_errors=True)


@_FUZZ
@given(cut=st.integers(0, 4000), pos=st.integers(0, 4000), junk=st.binary(min_size=0, max_size=6))
def test_roscsv_fuzz(tmp_path_factory, cut: int, pos: int, junk: bytes) -> None:
    from test_import_roscsv import _folder

    folder = _folder(tmp_path_factory.mktemp("rc"))
    f = folder / "imu.csv"
    f.write_bytes(_mutate(f.read_bytes(), cut, pos, junk))
    try:
        bundle, _ = read_roscsv(folder, folder / "tiny.toml")
    except DataError as exc:
        _check_one_line(exc)
    else:
        assert bundle.imu is not None
    shutil.rmtree(folder, ignore_errors=True)
