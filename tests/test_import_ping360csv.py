"""Ping360 CSV from brping scripts: list, bytes-literal, hex and per-column samples; settings per ping; the
range of each sample from sample_period; drops counted; bad cells named by file, line and column; the CLI."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.io import read_bundle
from auvnav.io.ping360csv import parse_samples, read_ping360_csv

T0 = 1_700_000_000.0


def _samples(k: int, n: int = 50) -> np.ndarray:
    return ((np.arange(n) * (k + 3)) % 256).astype(np.uint8)


def _csv(path: Path, fmt: str, *, rows: int = 6, bad: str | None = None) -> Path:
    head = "timestamp,mode,gain_setting,angle,transmit_duration,sample_period,transmit_frequency,number_of_samples"
    lines = []
    for k in range(rows):
        s = _samples(k)
        n = s.size if not (bad == "count" and k == 2) else 49
        ang = 190 + k if not (bad == "angle" and k == 3) else 401
        pre = f"{T0 + 0.1 * k + 0.25:.3f},1,1,{ang},11,80,750,{n}"
        if fmt == "list":
            cell = '"' + str(s.tolist()) + '"'
        elif fmt == "bytes":
            cell = '"' + repr(bytes(s)).replace('"', '""') + '"'
        elif fmt == "hex":
            cell = bytes(s).hex()
        else:
            cell = ",".join(str(v) for v in s)
        if bad == "cell" and k == 4:
            cell = '"[1, 2, x]"'
        lines.append(f"{pre},{cell}")
    if fmt == "columns":
        head += "," + ",".join(f"data_{i}" for i in range(50))
    else:
        head += ",data"
    path.write_text(head + "\n" + "\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("fmt", ["list", "bytes", "hex", "columns"])
def test_formats_planted_values(tmp_path: Path, fmt: str) -> None:
    bundle, report = read_ping360_csv(_csv(tmp_path / "p.csv", fmt))
    s = bundle.sonar
    assert len(s) == 6 and bundle.meta.mission.start_unix_s == T0
    np.testing.assert_allclose(s.t, 0.25 + 0.1 * np.arange(6), atol=1e-9)
    np.testing.assert_allclose(s.angle, (190 + np.arange(6)) * math.pi / 200)
    for k in range(6):
        np.testing.assert_array_equal(s.bins[k], _samples(k))
    # sample k at c * k * T / 2, T = 80 * 25 ns: 1.5 mm per sample at 1500 m/s
    np.testing.assert_allclose(s.bin_size, 1500.0 * 80 * 25e-9 / 2)
    assert bundle.meta.sonar.frequency_hz == 750e3 and bundle.meta.sonar.mount.rotation_rpy_deg[2] == 180.0
    st = report.extras["ping360_settings"]
    assert report.extra_columns["ping360_settings"][4] == "sample_period"
    np.testing.assert_array_equal(st[:, 4], 80)


def test_drops_and_bad_lines(tmp_path: Path) -> None:
    _, report = read_ping360_csv(_csv(tmp_path / "c.csv", "list", bad="count"))
    assert report.dropped["sonar"] == {"sample count differs from number_of_samples": 1}
    _, report = read_ping360_csv(_csv(tmp_path / "a.csv", "list", bad="angle"))
    assert report.dropped["sonar"] == {"angle outside 0-399 gradians": 1}
    with pytest.raises(DataError, match=r"x.csv:6: column 'data': '\[1, 2, x\]' is not a list of samples"):
        read_ping360_csv(_csv(tmp_path / "x.csv", "list", bad="cell"))
    p = tmp_path / "h.csv"
    p.write_text("timestamp,angle,data\n1,2,[1]\n")
    with pytest.raises(DataError, match=r"h.csv:1: no sample_period column"):
        read_ping360_csv(p)
    p.write_text("timestamp,angle,sample_period,data\n1,2,80,[1]\n5,xx,80,[2]\n")
    with pytest.raises(DataError, match=r"h.csv:3: column 'angle': 'xx' is not a number"):
        read_ping360_csv(p)
    with pytest.raises(ValueError, match="0-255"):
        parse_samples("[1, 300]")


def test_cli_ping360_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from auvnav.cli import main

    src = _csv(tmp_path / "scan.csv", "bytes")
    rc = main(["import", "ping360", str(src), "--out", str(tmp_path / "b"), "-q"])
    assert rc == 0, capsys.readouterr().err
    back = read_bundle(tmp_path / "b")
    assert len(back.sonar) == 6 and (tmp_path / "b" / "extras" / "ping360_settings.csv").is_file()
