"""Image-folder importer (SUBVO): times from names, ground truth, calibration judgement, overlay mask, bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.io import read_bundle
from auvnav.io.images import (
    apply_mask,
    frame_time_from_name,
    judge_calibration,
    read_calibration,
    read_ground_truth_cm,
    read_image_folder,
    write_image_bundle,
)
from conftest import shared_data

NAMES = ["frame_00_00_21.000.png", "frame_00_00_22.500.png", "frame_00_01_08.000.png"]


def _folder(tmp: Path, *, gt_rows: int = 3) -> Path:
    rng = np.random.default_rng(0)
    img_dir = tmp / "images"
    img_dir.mkdir(parents=True)
    for n in NAMES:
        img = rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8)
        img[2:10, 4:30] = 255  # a white "overlay"
        cv2.imwrite(str(img_dir / n), img)
    rows = ["X Position (cm),Z Position (cm)"] + [f"{0.5 * i},{-3.0 * (i + 1)}" for i in range(gt_rows)]
    (tmp / "ground_truth.csv").write_text("\n".join(rows))
    return tmp


def test_frame_time_from_name() -> None:
    assert frame_time_from_name("frame_00_01_08.000.jpg") == 68.0
    assert frame_time_from_name("frame_01_02_03.250.png") == 3723.25
    assert frame_time_from_name("frame_00_00_21.jpg") == 21.0
    assert frame_time_from_name("frame_00_61_00.000.jpg") is None
    assert frame_time_from_name("image12.jpg") is None


def test_judge_calibration() -> None:
    K = np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]])
    ok = judge_calibration(K, np.array([-0.1, 0.02, 0, 0, 0]), width=1280, height=720)
    assert ok and ok.reasons == ()
    assert ok.hfov_deg == pytest.approx(2 * np.degrees(np.arctan(640 / 900)))
    folds = judge_calibration(K, np.array([-2.0, 0, 0, 0, 0]), width=1280, height=720)
    assert not folds and "folds over" in folds.reasons[0]
    subvo = np.array([[12572.3, 0, 651.8], [0, 9841.8, 107.37], [0, 0, 1]])
    bad = judge_calibration(subvo, np.array([-5.07, -255.9, 0.717, -0.061, -4.58]), width=1280, height=720)
    assert not bad
    assert [r.split(" ")[0] for r in bad.reasons] == ["fx", "fx/fy", "principal"]


def test_apply_mask_removes_overlay() -> None:
    img = np.full((40, 60), 100, dtype=np.uint8)
    img[5:10, 5:25] = 255
    out = apply_mask(img, (4, 4, 22, 7))
    assert np.abs(out[5:10, 5:25].astype(int) - 100).max() <= 2
    np.testing.assert_array_equal(out[20:], img[20:])


def test_synthetic_folder(tmp_path: Path) -> None:
    bundle, report = read_image_folder(_folder(tmp_path), mask=(0, 0, 32, 12))
    np.testing.assert_array_equal(bundle.camera.t, [21.0, 22.5, 68.0])
    assert bundle.camera.files == tuple(NAMES)
    # north = -Z, east = +X, cm -> m
    np.testing.assert_allclose(bundle.reference.pos_n, [[0.03, 0, 0], [0.06, 0.005, 0], [0.09, 0.01, 0]])
    assert (bundle.meta.camera.width, bundle.meta.camera.height) == (64, 48)
    assert bundle.meta.camera.fx == pytest.approx(32 / np.tan(np.radians(35)))
    assert report.settings["mask"] == [0, 0, 32, 12]
    assert "0,0,32,12" in bundle.meta.mission.description
    out = write_image_bundle(bundle, tmp_path / "b", mask=(0, 0, 32, 12))
    back = read_bundle(out)
    assert back.camera.files == tuple(NAMES)
    img = cv2.imread(str(back.camera.path(0)))
    assert img[2:10, 4:30].min() < 250  # the white overlay is gone
    orig = cv2.imread(str(tmp_path / "images" / NAMES[0]))
    np.testing.assert_array_equal(img[20:], orig[20:])  # lossless outside the mask


def test_no_ground_truth_is_said(tmp_path: Path) -> None:
    # the images/ folder itself given: the ground truth beside it is not looked for, and the report says so
    bundle, report = read_image_folder(_folder(tmp_path) / "images")
    assert bundle.reference is None
    assert any(n.startswith("ground truth: none (no ground_truth.csv in") for n in report.notes)
    bundle, report = read_image_folder(tmp_path)
    assert bundle.reference is not None and not any(n.startswith("ground truth: none") for n in report.notes)


def test_truncated_jpeg_is_refused(tmp_path: Path) -> None:
    img_dir = tmp_path / "images"
    img_dir.mkdir()
    rng = np.random.default_rng(1)
    for n in ("frame_00_00_01.000.jpg", "frame_00_00_02.000.jpg"):
        assert cv2.imwrite(str(img_dir / n), rng.integers(0, 255, size=(64, 80, 3), dtype=np.uint8))
    read_image_folder(tmp_path)  # complete files are read
    cut = img_dir / "frame_00_00_02.000.jpg"
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) // 2])  # OpenCV still decodes this (grey below the cut)
    assert cv2.imread(str(cut)) is not None
    with pytest.raises(DataError, match=r"frame_00_00_02.000.jpg: truncated JPEG \(no end-of-image marker"):
        read_image_folder(tmp_path)


def test_bad_inputs(tmp_path: Path) -> None:
    folder = _folder(tmp_path, gt_rows=2)
    gt = folder / "ground_truth.csv"
    with pytest.raises(DataError, match=rf"^{gt}: 2 ground-truth rows for 3 images \(one row per frame\)$"):
        read_image_folder(folder)
    gt.write_text("X Position (cm),Z Position (cm)\n1,2\n1,abc\n")
    with pytest.raises(DataError, match=rf"^{gt}:3: \['1', 'abc'\] is not two numbers$"):
        read_ground_truth_cm(gt)
    gt.write_text("x,y\n1,2\n")
    with pytest.raises(DataError, match=rf"^{gt}:1: header"):
        read_ground_truth_cm(gt)
    bad = folder / "images" / NAMES[1]
    bad.write_bytes(bad.read_bytes()[:40])  # truncated image
    with pytest.raises(
        DataError, match=rf"^{bad}: truncated PNG \(no IEND chunk at the end of the file; cannot identify image file\)$"
    ):
        read_image_folder(folder, ground_truth=False)
    bad.unlink()
    (folder / "images" / "shot.png").write_bytes((folder / "images" / NAMES[0]).read_bytes())
    with pytest.raises(DataError, match=r"shot.png: no HH_MM_SS\[.mmm\] time in the file name"):
        read_image_folder(folder, ground_truth=False)
    times = folder / "times.txt"
    times.write_text("name,time\nframe_00_00_21.000.png,1.0\nframe_00_01_08.000.png,2.0\nshot.png,0.5\n")
    with pytest.raises(DataError, match=r"shot.png: frame time: camera.t: decreasing timestamp at sample 2"):
        read_image_folder(folder, ground_truth=False, times=times)
    times.write_text("name,time\nframe_00_00_21.000.png,1.0\nframe_00_01_08.000.png,2.0\nshot.png,3.5\n")
    b, _ = read_image_folder(folder, ground_truth=False, times=times)
    np.testing.assert_array_equal(b.camera.t, [1.0, 2.0, 3.5])
    with pytest.raises(DataError, match="mask 0,0,100,5: expected x,y,w,h"):
        read_image_folder(folder, ground_truth=False, times=times, mask=(0, 0, 100, 5))
    cal = folder / "cal.yaml"
    cal.write_text("not: [a, FileStorage\n")
    with pytest.raises(DataError, match=rf"^{cal}: not an OpenCV FileStorage file"):
        read_calibration(cal)


def test_cli_images(tmp_path: Path) -> None:
    folder = _folder(tmp_path / "src")
    out = tmp_path / "bundle"
    cmd = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    args = [sys.executable, "-c", cmd, "import", "images", str(folder), "--out", str(out), "--mask", "0,0,32,12", "-q"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert len(read_bundle(out).camera) == 3
    r = subprocess.run([*args[:-3], "--mask", "1,2"], capture_output=True, text=True, timeout=120, check=False)
    assert (
        r.returncode == 2 and r.stderr.strip() == "auvnav: error: --mask '1,2': expected four integers x,y,w,h (pixels)"
    )


# ---------------------------------------------------------------------------------------------------- real data


def test_real_subvo() -> None:
    folder = shared_data("subvo_pool")
    bundle, report = read_image_folder(folder, mask=(0, 0, 180, 16))
    assert len(bundle.camera) == 40
    assert bundle.camera.t[0] == 21.0 and bundle.camera.t[-1] == 70.0
    assert (bundle.meta.camera.width, bundle.meta.camera.height) == (1280, 720)
    # first and last ground-truth rows of the file, cm -> m, north = -Z, east = +X
    np.testing.assert_allclose(bundle.reference.pos_n[0], [0.03517495467336691, 0.0002179251546489952, 0])
    np.testing.assert_allclose(bundle.reference.pos_n[-1], [1.1809816458286316, 0.0045855269842381596, 0])
    K, dist = read_calibration(folder / "camera_calibration.yaml")
    assert K[0, 0] == pytest.approx(12572.304618814589) and dist[1] == pytest.approx(-255.94269577153807)
    assert report.settings["calibration"] == "implausible"
    assert report.settings["calibration_hfov_deg"] == pytest.approx(5.83, abs=0.01)
    # the rejection names the way to use the file anyway (a user whose odd calibration is right)
    (line,) = [n for n in report.notes if "rejected" in n]
    assert line.endswith("(--trust-calibration / trust_calibration=True uses it anyway)")


def test_pgm_and_ppm_frames(tmp_path: Path) -> None:
    """Netpbm frames (PGM grey, PPM colour), as some machine-vision cameras write them, are image frames."""
    rng = np.random.default_rng(1)
    img_dir = tmp_path / "images"
    img_dir.mkdir()
    grey = rng.integers(0, 255, size=(24, 32), dtype=np.uint8)
    colour = rng.integers(0, 255, size=(24, 32, 3), dtype=np.uint8)
    assert cv2.imwrite(str(img_dir / "frame_00_00_01.000.pgm"), grey)
    assert cv2.imwrite(str(img_dir / "frame_00_00_02.000.ppm"), colour)
    assert (img_dir / "frame_00_00_01.000.pgm").read_bytes()[:2] == b"P5"  # binary PGM
    bundle, _ = read_image_folder(tmp_path, ground_truth=False, calibration=False)
    np.testing.assert_array_equal(bundle.camera.t, [1.0, 2.0])
    assert (bundle.meta.camera.width, bundle.meta.camera.height) == (32, 24)
    back = read_bundle(write_image_bundle(bundle, tmp_path / "b"))
    np.testing.assert_array_equal(cv2.imread(str(back.camera.path(0)), cv2.IMREAD_UNCHANGED), grey)
    np.testing.assert_array_equal(cv2.imread(str(back.camera.path(1)), cv2.IMREAD_UNCHANGED), colour)
