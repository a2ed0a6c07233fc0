"""A camera image cut short inside a bundle (OpenCV decodes a cut JPEG without an error, grey below the cut): found by
``validate`` from its last bytes, naming camera.csv's line and the file; ``run`` and ``batch`` refuse it before they
start, with the same line."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from auvnav.cli import main
from auvnav.errors import DataError
from auvnav.io import write_bundle
from auvnav.io._files import image_truncation
from auvnav.io.summary import check_camera_images


def _camera_bundle(tmp_path: Path, suffix: str = ".jpg") -> Path:
    from auvnav.types import CameraFrames, CameraSpec, MissionBundle, MissionMeta

    src = tmp_path / "frames"
    src.mkdir()
    rng = np.random.default_rng(3)
    names = [f"f{i}{suffix}" for i in range(3)]
    for n in names:
        assert cv2.imwrite(str(src / n), rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8))
    frames = CameraFrames(np.array([0.0, 1.0, 2.0]), files=tuple(names), root=src)
    meta = MissionMeta(camera=CameraSpec(width=64, height=48))
    return write_bundle(MissionBundle(meta, camera=frames), tmp_path / "b")


def _cut(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_a_cut_jpeg_in_a_bundle_is_named_by_validate_and_run(tmp_path, capsys):
    b = _camera_bundle(tmp_path)
    assert main(["validate", str(b)]) == 0
    capsys.readouterr()
    frame = sorted((b / "camera").iterdir())[1]
    _cut(frame)
    assert cv2.imread(str(frame)) is not None  # what the run would have used: half grey
    assert main(["validate", str(b)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"camera.csv:3: {frame}: truncated JPEG (no end-of-image marker FF D9" in err
    out = tmp_path / "run"
    assert main(["run", str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{frame}: truncated JPEG" in err and not out.exists()


def test_a_cut_frame_is_a_failed_batch_row(tmp_path):
    from auvnav.campaign import run_batch

    b = _camera_bundle(tmp_path)
    _cut(sorted((b / "camera").iterdir())[0])
    (row,) = run_batch([b], tmp_path / "camp", workers=1).rows
    assert row.status == "failed" and "camera.csv:2" in row.error and "truncated JPEG" in row.error


def test_cut_png_and_a_jpeg_with_bytes_after_its_end(tmp_path):
    from auvnav.io import read_bundle

    b = _camera_bundle(tmp_path, ".png")
    check_camera_images(read_bundle(b))  # complete PNGs pass
    frame = sorted((b / "camera").iterdir())[2]
    _cut(frame)
    with pytest.raises(DataError, match=r"camera.csv:4: .*f2.png: truncated PNG \(no IEND chunk"):
        check_camera_images(read_bundle(b))
    jpg = tmp_path / "extra.jpg"
    assert cv2.imwrite(str(jpg), np.full((16, 16), 100, np.uint8))
    jpg.write_bytes(jpg.read_bytes() + b"vendor trailer" * 10)  # data after FF D9: decoded in full, complete
    assert image_truncation(jpg) is None
    _cut(jpg)
    assert image_truncation(jpg).startswith("truncated JPEG")
    tif = tmp_path / "x.tif"
    tif.write_bytes(b"II*\x00")  # other formats: left to the header check
    assert image_truncation(tif) is None


def test_run_to_folder_itself_refuses_a_cut_frame_before_writing(tmp_path):
    from auvnav.io import read_bundle
    from auvnav.report import run_to_folder

    b = _camera_bundle(tmp_path)
    frame = sorted((b / "camera").iterdir())[2]
    _cut(frame)
    out = tmp_path / "run"
    with pytest.raises(DataError, match=rf"camera.csv:4: {frame}: truncated JPEG"):
        run_to_folder(read_bundle(b), out)  # the library entry, not the CLI: the same check
    assert not out.exists() and not [p for p in tmp_path.iterdir() if "auvnav-tmp" in p.name]


def _jpeg_bytes(progressive: bool = False) -> bytes:
    img = np.random.default_rng(5).integers(0, 255, size=(40, 56, 3), dtype=np.uint8)
    params = [cv2.IMWRITE_JPEG_PROGRESSIVE, int(progressive), cv2.IMWRITE_JPEG_RST_INTERVAL, 2]
    ok, enc = cv2.imencode(".jpg", img, params)
    assert ok
    return enc.tobytes()


@pytest.mark.parametrize(("suffix", "progressive"), [(".jpg", False), (".jpg", True), (".png", False)])
def test_bytes_after_the_end_marker_are_found_without_a_decode(tmp_path, monkeypatch, suffix, progressive):
    from PIL import Image

    from auvnav.io._files import _jpeg_end, _png_end

    if suffix == ".png":
        ok, enc = cv2.imencode(".png", np.random.default_rng(6).integers(0, 255, size=(40, 56), dtype=np.uint8))
        data, end_of = enc.tobytes(), _png_end
    else:
        data, end_of = _jpeg_bytes(progressive), _jpeg_end
    trailer = b"\x00vendor\xff\xd8 trailer" * 40  # more than the 64 bytes looked at first, an FF D8 among them
    path = tmp_path / f"frame{suffix}"
    path.write_bytes(data + trailer)

    def no_decode(self):  # the end marker must be found by walking the segments, not by decoding the frame
        raise AssertionError("decoded")

    monkeypatch.setattr(Image.Image, "load", no_decode)
    assert image_truncation(path) is None
    assert end_of(data + trailer) == len(data)
    for cut in range(0, len(data), 7):  # every prefix of the file lacks its end marker
        assert end_of(data[:cut]) is None, cut


def test_an_end_marker_inside_a_segment_is_not_the_files(tmp_path):
    """An EXIF-like APP1 segment holding a whole thumbnail JPEG (its own FF D9): a file cut in its scan data is still
    cut, although FF D9 occurs in it and bytes follow that FF D9."""
    data = _jpeg_bytes()
    thumb = _jpeg_bytes()
    app1 = b"\xff\xe1" + (len(thumb) + 2 + 6).to_bytes(2, "big") + b"Exif\x00\x00" + thumb
    with_thumb = data[:2] + app1 + data[2:]
    path = tmp_path / "thumb.jpg"
    path.write_bytes(with_thumb)
    assert image_truncation(path) is None and cv2.imdecode(np.frombuffer(with_thumb, np.uint8), 1) is not None
    path.write_bytes(with_thumb[: len(with_thumb) - len(data) // 3])
    assert image_truncation(path).startswith("truncated JPEG")


def test_a_cut_jpeg_is_named_before_opencv_decodes_it(tmp_path, capfd):
    """libjpeg's own "Premature end of JPEG file" (written by OpenCV's decoder straight to file descriptor 2) must
    not follow or precede auvnav's line: `import images` and `homography` check the end marker before decoding."""
    src = tmp_path / "frames"
    src.mkdir()
    rng = np.random.default_rng(4)
    for i in range(3):
        assert cv2.imwrite(str(src / f"frame_00_00_0{i}.000.jpg"), rng.integers(0, 255, (48, 64), dtype=np.uint8))
    cut = src / "frame_00_00_01.000.jpg"
    _cut(cut)
    assert main(["import", "images", str(src), "--out", str(tmp_path / "b")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and f"{cut}: truncated JPEG" in err and "Premature" not in err, err
    assert not (tmp_path / "b").exists()
    assert main(["homography", str(cut), str(src / "frame_00_00_00.000.jpg")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and f"{cut}: truncated JPEG" in err and "Premature" not in err, err
