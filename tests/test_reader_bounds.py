"""Nothing escapes the input, readers bound what they allocate: special files, bombs, links out, huge values."""

from __future__ import annotations

import io
import os
import shutil
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from auvnav.cli import main
from auvnav.errors import DataError
from auvnav.io import _files, read_bundle, write_bundle


@pytest.fixture
def bundle(example_bundle_copy: Path) -> Path:
    return example_bundle_copy


def _fifo(bundle: Path, name: str) -> None:
    (bundle / name).unlink()
    os.mkfifo(bundle / name)


def _dev_zero(bundle: Path, name: str) -> None:
    (bundle / name).unlink()
    (bundle / name).symlink_to("/dev/zero")


SPECIAL = {
    "mission.toml-fifo": (lambda b: _fifo(b, "mission.toml"), "mission.toml: is a FIFO"),
    "mission.toml-dev-zero": (lambda b: _dev_zero(b, "mission.toml"), "mission.toml: is a device"),
    "imu.csv-fifo": (lambda b: _fifo(b, "imu.csv"), "imu.csv: is a FIFO"),
    "imu.csv-dev-zero": (lambda b: _dev_zero(b, "imu.csv"), "imu.csv resolves to /dev/zero, outside"),
    "mission.toml-folder": (lambda b: ((b / "mission.toml").unlink(), (b / "mission.toml").mkdir()), "is a folder"),
    "mission.toml-huge": (
        lambda b: (b / "mission.toml").write_bytes(b"#" * (2 << 20)),
        "mission.toml: 2.1 MB, more than the 1.05 MB",
    ),
    "nested-toml": (lambda b: (b / "mission.toml").write_text("a = " + "[" * 50000 + "]" * 50000), "nested too deeply"),
    "1e300-timestamp": (
        lambda b: (b / "depth.csv").write_text("t_s,depth_m\n0.0,5.0\n1e300,5.0\n"),
        r"depth.csv:3: depth.t: time 1e\+300 s at sample 1 is beyond 1e\+10 s",
    ),
    "40-digit-timestamp": (
        lambda b: (b / "depth.csv").write_text("t_s,depth_m\n0.0,5.0\n" + "1" * 40 + ",5.0\n"),
        "depth.csv:3: depth.t: time 1.11111e\\+39 s",
    ),
    "ns-timestamps": (
        lambda b: (b / "depth.csv").write_text("t_s,depth_m\n1.7e18,5.0\n1.8e18,5.0\n"),
        r"milli- or nanoseconds\?",
    ),
}


@pytest.mark.parametrize("case", list(SPECIAL))
def test_special_and_unbounded_inputs_get_one_line(bundle, case, capsys):
    make, expected = SPECIAL[case]
    make(bundle)
    with pytest.raises(DataError, match=expected) as err:
        read_bundle(bundle)
    assert "\n" not in str(err.value)
    assert main(["validate", str(bundle)]) == 2
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and e.startswith("auvnav: error: ")
    if case == "imu.csv-dev-zero":  # allowed outside, the device is still refused
        with pytest.raises(DataError, match="imu.csv: is a device, not a regular file"):
            read_bundle(bundle, allow_outside=True)


def test_stream_files_and_images_may_not_lead_outside(bundle, tmp_path):
    outside = tmp_path / "elsewhere.csv"
    shutil.move(bundle / "depth.csv", outside)
    (bundle / "depth.csv").symlink_to(outside)
    with pytest.raises(
        DataError, match=r"depth.file: .*depth.csv resolves to .*elsewhere.csv, outside .*--allow-outside"
    ):
        read_bundle(bundle)
    assert len(read_bundle(bundle, allow_outside=True).depth) == 5
    assert main(["validate", str(bundle), "--allow-outside"]) == 0
    # a link inside the bundle is fine
    (bundle / "depth.csv").unlink()
    shutil.move(outside, bundle / "real_depth.csv")
    (bundle / "depth.csv").symlink_to(bundle / "real_depth.csv")
    assert len(read_bundle(bundle).depth) == 5


def _camera_bundle(tmp_path: Path) -> Path:
    from auvnav.types import CameraFrames, CameraSpec, MissionBundle, MissionMeta

    img = np.zeros((48, 64), np.uint8)
    frames = CameraFrames(np.array([0.0, 1.0]), images=(img, img))
    return write_bundle(
        MissionBundle(MissionMeta(camera=CameraSpec(width=64, height=48)), camera=frames), tmp_path / "c"
    )


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose header declares width x height (8-bit grey) with a token IDAT: no pixels needed to forge it."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00")) + chunk(b"IEND", b"")


def test_camera_images_are_checked_from_their_headers(tmp_path, capsys):
    c = _camera_bundle(tmp_path)
    assert main(["validate", str(c)]) == 0
    capsys.readouterr()
    frame = sorted((c / "camera").iterdir())[1]
    frame.write_bytes(_png_header(30000, 30000))  # 900 Mpx declared, 80 bytes on disk
    assert main(["validate", str(c)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "camera.csv:3" in err and "(900000000 pixels)" in err
    frame.write_bytes(_png_header(640, 480))
    assert main(["validate", str(c)]) == 2
    assert "640x480 pixels, but [camera] says 64x48" in capsys.readouterr().err
    outside = tmp_path / "x.png"
    shutil.copy(sorted((c / "camera").iterdir())[0], outside)
    frame.unlink()
    frame.symlink_to(outside)
    with pytest.raises(DataError, match="camera.csv:3: .* outside"):
        read_bundle(c)


def _sonar_bundle(tmp_path: Path) -> Path:
    from auvnav.types import MissionBundle, MissionMeta, SonarPings, SonarSpec

    n = 50
    t = np.arange(n) * 0.1
    bins = np.tile(np.arange(24, dtype=np.float32), (n, 1))
    pings = SonarPings(t, np.linspace(-3, 3, n), bins, np.full(n, 24), np.zeros(n), np.full(n, 0.1))
    return write_bundle(MissionBundle(MissionMeta(sonar=SonarSpec(n_bins=24)), sonar=pings), tmp_path / "s")


def _npy_member(shape: tuple[int, ...], dtype: str, payload: bytes) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape})
    return buf.getvalue() + payload


@pytest.fixture(scope="module")
def sonar_bundle(tmp_path_factory) -> Path:
    return _sonar_bundle(tmp_path_factory.mktemp("sonar"))


def _copy(src: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "s"
    shutil.copytree(src, dest)
    return dest


def test_npz_claiming_643_gb_is_refused_from_its_header(sonar_bundle, tmp_path):
    b = _copy(sonar_bundle, tmp_path)
    with zipfile.ZipFile(b / "sonar.npz", "w", zipfile.ZIP_DEFLATED) as z:
        with np.load(sonar_bundle / "sonar.npz") as old:
            for k in old.files:
                if k != "bins":
                    buf = io.BytesIO()
                    np.save(buf, old[k])
                    z.writestr(f"{k}.npy", buf.getvalue())
        z.writestr("bins.npy", _npy_member((200_000, 803_750), "<f4", b"\x00" * 64))
    assert (b / "sonar.npz").stat().st_size < 100_000
    with pytest.raises(DataError, match=r"sonar.npz: array 'bins' of shape \(200000, 803750\) declares 643 GB"):
        read_bundle(b)


def test_a_real_decompression_bomb_is_refused_before_inflating(sonar_bundle, tmp_path, monkeypatch):
    """A 2.5 MB-style bomb at a smaller scale: 64 MB of zeros deflate to ~60 kB; the limit is lowered to 16 MB."""
    b = _copy(sonar_bundle, tmp_path)
    monkeypatch.setattr(_files, "MAX_ARRAY_BYTES", 16 << 20)
    with np.load(sonar_bundle / "sonar.npz") as old:
        arrays = {k: old[k] for k in old.files}
    n_pings = arrays["t"].shape[0]
    cols = (64 << 20) // (4 * n_pings)
    arrays["bins"] = np.zeros((n_pings, cols), np.float32)
    arrays["n_bins"] = np.full(n_pings, cols, arrays["n_bins"].dtype)
    np.savez_compressed(b / "sonar.npz", **arrays)
    assert (b / "sonar.npz").stat().st_size < 1_000_000
    del arrays
    with pytest.raises(DataError, match=r"sonar.npz: array 'bins' .* declares 6\d.\d MB; the archive may hold at most"):
        read_bundle(b)


def test_npz_forged_sizes_and_npy_named_npz(sonar_bundle, tmp_path):
    b = _copy(sonar_bundle, tmp_path)
    np.save(b / "x.npy", np.zeros(3))
    shutil.move(b / "x.npy", b / "sonar.npz")
    with pytest.raises(DataError, match="sonar.npz: is a single .npy array, not a .npz archive"):
        read_bundle(b)
    with zipfile.ZipFile(b / "sonar.npz", "w") as z:
        z.writestr("t.npy", _npy_member((1000,), "<f8", b"\x00" * 80))
    with pytest.raises(DataError, match=r"declares shape \(1000,\) \(8 kB\) but the archive stores 80 bytes"):
        read_bundle(b)
    with zipfile.ZipFile(b / "sonar.npz", "w") as z:
        z.writestr("t.npy", _npy_member((2,), "|O", b"\x00" * 16))
    with pytest.raises(DataError, match="holds Python objects"):
        read_bundle(b)


@pytest.fixture(scope="module")
def report_run(tmp_path_factory) -> Path:
    """A run folder with the two JSON files the report reads (no figures: the report says so)."""
    run = tmp_path_factory.mktemp("report") / "run"
    run.mkdir()
    (run / "run.json").write_text('{"mission": "m", "notes": []}')
    (run / "metrics.json").write_text('{"estimators": {}}')
    assert main(["report", str(run)]) == 0
    return run


@pytest.mark.parametrize("what", ["metrics.json", "run.json"])
@pytest.mark.parametrize(
    "content", ['{"estimators": 5}', "[1, 2]", "[" * 100_000 + "]" * 100_000, '{"estimators": {"a": 3}}']
)
def test_report_on_malformed_json_is_one_line(report_run, tmp_path, what, content, capsys):
    run = tmp_path / "run"
    shutil.copytree(report_run, run)
    (run / what).write_text(content)
    code = main(["report", str(run)])
    err = capsys.readouterr().err
    assert code in (0, 2) and "Traceback" not in err  # a run.json key auvnav does not use is no error
    if what == "metrics.json":
        assert code == 2 and err.count("\n") == 1 and err.startswith("auvnav: error: ") and what in err


def test_config_that_is_a_fifo_or_nested(tmp_path, capsys):
    os.mkfifo(tmp_path / "cfg.toml")
    assert main(["config", "dump", "--out", str(tmp_path / "o.toml")]) == 0
    assert main(["run", "examples/none", "--out", str(tmp_path / "r"), "--config", str(tmp_path / "cfg.toml")]) == 2
    assert "not a regular file" in capsys.readouterr().err
    (tmp_path / "deep.toml").write_text("a = " + "[" * 50000 + "]" * 50000)
    assert main(["run", "examples/none", "--out", str(tmp_path / "r"), "--config", str(tmp_path / "deep.toml")]) == 2
    assert "nested too deeply" in capsys.readouterr().err


def test_import_map_paths_stay_inside_the_input_folder(tmp_path):
    from auvnav.errors import ConfigError
    from auvnav.io.rosbag import load_rosbag_map
    from auvnav.io.roscsv import read_roscsv
    from test_import_roscsv import MAP, _folder

    (tmp_path / "src").mkdir()
    folder = _folder(tmp_path / "src")
    shutil.move(folder / "p.csv", tmp_path / "p.csv")
    (folder / "out.toml").write_text(MAP.replace('file = "p.csv"', 'file = "../p.csv"'))
    with pytest.raises(DataError, match=r"map \[depth\] file: .*p.csv resolves to .*, outside .*--allow-outside"):
        read_roscsv(folder, folder / "out.toml")
    bundle, _ = read_roscsv(folder, folder / "out.toml", allow_outside=True)
    assert len(bundle.depth) == 5
    # NaN/inf in a map are refused like in mission.toml
    (folder / "nan.toml").write_text(MAP + "[imu.mount]\ntime_offset_s = nan\n")
    with pytest.raises(ConfigError, match="finite"):
        read_roscsv(folder, folder / "nan.toml")
    (tmp_path / "bag.toml").write_text('kind = "rosbag"\n[topic_time_offsets_s]\n"/imu" = inf\n')
    with pytest.raises(ConfigError, match="finite"):
        load_rosbag_map(tmp_path / "bag.toml")


@pytest.mark.parametrize("hfov", ["0", "-5", "nan", "180"])
def test_a_zero_or_absurd_field_of_view_is_one_line(tmp_path, hfov, capsys):
    import cv2

    (tmp_path / "src").mkdir()
    for i in range(2):
        cv2.imwrite(str(tmp_path / "src" / f"frame_10_00_0{i}.000.png"), np.full((48, 64), 100 + i, np.uint8))
    assert main(["import", "images", str(tmp_path / "src"), "--out", str(tmp_path / "o"), "--hfov-deg", hfov]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--hfov-deg" in err and not (tmp_path / "o").exists()
