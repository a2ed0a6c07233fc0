"""LoG, Harris, NCC and the whole pair pipeline on planted warps and on the real Skerki pair; the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.vision import (
    VisionConfig,
    apply_homography,
    harris_corners,
    harris_response,
    log_filter,
    log_kernel,
    match_ncc,
    read_image,
    register_images,
)
from conftest import shared_data

CORNERS = np.array([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])


def texture(seed: int = 1, shape=(600, 800), blur: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), blur)
    return (255 * (t - t.min()) / (t.max() - t.min())).astype(np.uint8)


def test_log_kernel_is_paper_equation_1_and_zero_mean():
    s = 2.0
    k = log_kernel(s)
    r = (k.shape[0] - 1) // 2
    y, x = np.mgrid[-r : r + 1, -r : r + 1].astype(float)
    rr = (x**2 + y**2) / (2 * s**2)
    eq1 = (1.0 / (np.pi * s**4)) * (1 - rr) * np.exp(-rr)
    assert abs(k.sum()) < 1e-6
    assert np.abs(k - eq1).max() < 0.02 * np.abs(eq1).max()
    # the separable filter applies exactly that kernel
    rng = np.random.default_rng(0)
    im = rng.random((64, 64)).astype(np.float32)
    ref = cv2.filter2D(im, cv2.CV_32F, k.astype(np.float32), borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_allclose(log_filter(im, sigma=s), ref, atol=1e-5)


def test_log_of_constant_image_is_zero_and_bad_sigma_rejected():
    assert np.abs(log_filter(np.full((40, 50), 123, np.uint8), sigma=1.5)).max() < 1e-3
    with pytest.raises(DataError, match="sigma must be a positive number of pixels, got -1"):
        log_filter(np.zeros((40, 40)), sigma=-1)


def test_harris_finds_the_four_corners_of_a_square_and_is_negative_on_edges():
    im = np.zeros((100, 100), np.float32)
    im[30:70, 30:70] = 100.0
    R = harris_response(im, k=0.04, window_sigma=1.5)
    assert R[50, 30] < 0 and R[30, 50] < 0  # edge midpoints
    xy, s = harris_corners(im, max_corners=4, subpixel=True, threshold_rel=0.1)
    got = sorted(map(tuple, np.round(xy).astype(int)))
    # the step lies between pixels 29 and 30 (and 69 and 70): the corners sit at the step, within a pixel
    want = [(29.5, 29.5), (29.5, 69.5), (69.5, 29.5), (69.5, 69.5)]
    for g, w in zip(got, want, strict=True):
        assert abs(g[0] - w[0]) <= 1.0 and abs(g[1] - w[1]) <= 1.0
    assert (s > 0).all()


def test_harris_corners_spread_over_the_grid_and_respect_the_mask():
    im = log_filter(texture(), sigma=1.5)
    xy, _ = harris_corners(im, max_corners=240, grid=(4, 3))
    assert len(xy) == 240
    cx = np.minimum((xy[:, 0] * 4 / im.shape[1]).astype(int), 3)
    cy = np.minimum((xy[:, 1] * 3 / im.shape[0]).astype(int), 2)
    counts = np.bincount(cy * 4 + cx, minlength=12)
    assert counts.min() >= 20  # quota 240 / 12 per cell
    mask = np.ones(im.shape, bool)
    mask[:200, :300] = False
    xy, _ = harris_corners(im, max_corners=300, mask=mask)
    assert not np.any((xy[:, 0] < 299.5) & (xy[:, 1] < 199.5))


def _harris_numpy(im, k, window_sigma):
    """harris_response's element-wise steps in numpy (the form the compiled passes replace)."""
    b = cv2.BORDER_REFLECT_101
    ix = cv2.Sobel(im, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=b)
    iy = cv2.Sobel(im, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=b)
    r = max(1, int(np.ceil(2.5 * window_sigma)))
    ks = (2 * r + 1, 2 * r + 1)
    sxx = cv2.GaussianBlur(ix * ix, ks, window_sigma, borderType=b)
    syy = cv2.GaussianBlur(iy * iy, ks, window_sigma, borderType=b)
    sxy = cv2.GaussianBlur(ix * iy, ks, window_sigma, borderType=b)
    tr = sxx + syy
    return (sxx * syy - sxy * sxy) - (tr * tr) * np.float32(k)


def _spread_lexsort(strength, xy, shape, n, grid):
    """The corner spread by one lexsort over (cell, -strength): the form _spread replaces."""
    m = strength.shape[0]
    if m <= n:
        return np.argsort(-strength, kind="stable")
    gx, gy = grid
    cell = np.minimum((xy[:, 1] * gy / shape[0]).astype(int), gy - 1) * gx + np.minimum(
        (xy[:, 0] * gx / shape[1]).astype(int), gx - 1
    )
    order = np.lexsort((-strength, cell))
    sc = cell[order]
    rank = np.empty(m, int)
    rank[order] = np.arange(m) - np.searchsorted(sc, sc, side="left")
    quota = max(1, n // (gx * gy))
    prim = np.flatnonzero(rank < quota)
    prim = prim[np.argsort(-strength[prim], kind="stable")][:n]
    if prim.size < n:
        rest = np.flatnonzero(rank >= quota)
        prim = np.concatenate([prim, rest[np.argsort(-strength[rest], kind="stable")][: n - prim.size]])
    return prim[np.argsort(-strength[prim], kind="stable")]


def test_harris_passes_and_spread_equal_their_numpy_forms_to_the_bit():
    from auvnav.vision.features import _spread

    rng = np.random.default_rng(4)
    im = texture(3, shape=(240, 320))
    for x, k, ws in ((log_filter(im), 0.04, 1.5), (im, 0.06, 2.0), (log_filter(im) * 1e3, 0.04, 1.0)):
        np.testing.assert_array_equal(harris_response(x, k=k, window_sigma=ws), _harris_numpy(x, k, ws))
    for t in range(60):
        m = int(rng.integers(1, 3000))
        s = rng.random(m)
        if t % 2:
            s = np.round(s * 10) / 10  # many ties
        xy = rng.random((m, 2)) * [640, 480] * ([0.2, 1.0] if t % 3 == 0 else [1.0, 1.0])
        n = int(rng.integers(1, 600))
        np.testing.assert_array_equal(
            _spread(s, xy, (480, 640), n, (8, 6)), _spread_lexsort(s, xy, (480, 640), n, (8, 6))
        )


def test_ncc_is_invariant_to_gain_and_offset():
    t = texture(2)[:240, :320]
    im1 = log_filter(t)
    xy, _ = harris_corners(im1, max_corners=100)
    m = match_ncc(t, xy, (0.5 * t.astype(np.float32) + 40.0), xy, max_disparity=30, min_score=0.9)
    assert len(m) == len(xy)
    np.testing.assert_array_equal(m.idx1, m.idx2)
    np.testing.assert_allclose(m.score, 1.0, atol=1e-4)


@pytest.mark.parametrize("bound", [20.0, 60.0])
def test_small_disparity_search_equals_the_full_correlation_matrix(bound, monkeypatch):
    import auvnav.vision.matching as mt

    rng = np.random.default_rng(11)
    im1 = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 1.2)
    im2 = np.roll(im1, (3, -5), axis=(0, 1)) + rng.normal(scale=2.0, size=im1.shape).astype(np.float32)
    xy1 = rng.uniform(10, [310, 230], (300, 2))
    xy2 = np.vstack([xy1[:200] + [-5, 3], rng.uniform(10, [310, 230], (100, 2))])
    sparse = mt.match_ncc(im1, xy1, im2, xy2, max_disparity=bound)
    monkeypatch.setattr(mt, "_SPARSE_AREA", 0.0)  # force the matrix product with the masked pairs
    dense = mt.match_ncc(im1, xy1, im2, xy2, max_disparity=bound)
    assert len(sparse) >= 150
    np.testing.assert_array_equal(sparse.idx1, dense.idx1)
    np.testing.assert_array_equal(sparse.idx2, dense.idx2)
    np.testing.assert_allclose(sparse.score, dense.score, atol=1e-5)


def test_integer_shift_is_recovered_exactly():
    t = texture(3)
    im1 = t[50:530, 60:700]
    im2 = t[50 + 4 : 530 + 4, 60 - 7 : 700 - 7]  # scene moves by (+7, -4) px
    reg = register_images(im1, im2, VisionConfig(polish=False))  # the paper path alone: corners match exactly
    assert reg
    H = reg.H_21 / reg.H_21[2, 2]
    np.testing.assert_allclose(H, [[1, 0, 7], [0, 1, -4], [0, 0, 1]], atol=1e-6)
    # the Lucas-Kanade polish stops within its 0.003 px tolerance of the same answer
    reg = register_images(im1, im2, VisionConfig())
    assert reg.polish == "lk"
    np.testing.assert_allclose(reg.H_21 / reg.H_21[2, 2], [[1, 0, 7], [0, 1, -4], [0, 0, 1]], atol=1e-3)


@pytest.mark.parametrize("ncc_subpixel", [False, True])
def test_planted_warp_corner_error_below_a_tenth_of_a_pixel(ncc_subpixel):
    t = texture(4)
    im1 = t[60:540, 80:720].copy()
    c, s = np.cos(0.05), np.sin(0.05)
    H = np.array([[1.02 * c, -s, 12.3], [s, 0.98 * c, -7.6], [1e-5, -2e-5, 1.0]])
    im2 = cv2.warpPerspective(im1, H, (640, 480), flags=cv2.INTER_CUBIC)
    reg = register_images(im1, im2, VisionConfig(ncc_subpixel=ncc_subpixel))
    assert reg and reg.n_inliers > 100
    err = np.abs(apply_homography(reg.H_21, CORNERS) - apply_homography(H, CORNERS)).max()
    assert err < 0.1


@pytest.mark.parametrize(("angle_deg", "scale"), [(20.0, 1.0), (0.0, 1.3), (10.0, 1.15)])
def test_rotation_and_scale_within_the_documented_range_register(angle_deg, scale):
    t = texture(6)
    im1 = t[60:540, 80:720].copy()
    H = np.vstack([cv2.getRotationMatrix2D((320.0, 240.0), angle_deg, scale), [0.0, 0.0, 1.0]])
    im2 = cv2.warpPerspective(im1, H, (640, 480), flags=cv2.INTER_CUBIC)
    reg = register_images(im1, im2, VisionConfig())
    assert reg and reg.n_inliers >= 40
    assert np.abs(apply_homography(reg.H_21, CORNERS) - apply_homography(H, CORNERS)).max() < 0.5


def test_subpixel_shift_is_recovered_by_ncc_refinement():
    t = texture(7)[:480, :640]
    shift = (2.3, -1.6)
    M = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    im2 = cv2.warpAffine(t, M, (640, 480), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    for sub in (False, True):
        reg = register_images(t, im2, VisionConfig(ncc_subpixel=sub))
        assert reg
        np.testing.assert_allclose(reg.H_21[:2, 2], shift, atol=0.05)
        np.testing.assert_allclose(reg.H_21[:2, :2], np.eye(2), atol=2e-4)


def test_blank_image_gives_the_failure_object():
    blank = np.full((480, 640), 90, np.uint8)
    reg = register_images(blank, texture()[:480, :640], VisionConfig())
    assert not reg
    assert reg.H_21 is None
    assert reg.fit.reason.startswith("no putative matches")
    assert reg.summary()["inliers"] == 0


def test_bad_image_arrays_raise_one_line_errors():
    with pytest.raises(DataError, match=r"image: shape \(5, 5\) is smaller than 8 x 8 pixels"):
        register_images(np.zeros((5, 5), np.uint8), np.zeros((5, 5), np.uint8))
    nan = np.full((64, 64), np.nan, np.float32)
    with pytest.raises(DataError, match="image: NaN or infinite pixel values"):
        register_images(nan, nan)
    with pytest.raises(DataError, match=r"image: shape \(4, 64, 64\), expected \(H, W\) or \(H, W, 3\)"):
        register_images(np.zeros((4, 64, 64)), np.zeros((64, 64)))


@pytest.mark.parametrize("n", [8, 29, 30])
def test_tiny_images_give_the_failure_object(n):
    # 29 x 29 left a 1 x 1 interior inside the filters' border, where a scalar cv2.compare broke (found by the fuzz)
    im = (np.random.default_rng(n).random((n, n)) * 255).astype(np.uint8)
    reg = register_images(im, im, VisionConfig())
    assert not reg and reg.fit.reason.startswith("no putative matches")


def test_read_image_errors(tmp_path):
    with pytest.raises(DataError, match=r"nope\.png: image file not found"):
        read_image(tmp_path / "nope.png")
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    with pytest.raises(DataError, match=r"bad\.png: not an image OpenCV can decode \(12 bytes\)"):
        read_image(bad)
    with pytest.raises(DataError, match="not a file"):
        read_image(tmp_path)


def test_real_skerki_pair_gives_a_consistent_homography():
    root = shared_data("skerki_pair")
    a = read_image(root / "skerki_test_image_0.tif")
    b = read_image(root / "skerki_test_image_1.tif")
    cfg = VisionConfig(max_disparity_px=300.0)
    fwd = register_images(a, b, cfg)
    bwd = register_images(b, a, cfg)
    assert fwd and bwd
    assert fwd.n_inliers >= 20 and fwd.fit.report.rms_px < 1.5
    # forward and backward registrations agree: H_12 ~ inv(H_21), checked on the overlap's centre
    h, w = a.shape
    pts = np.array([[w * 0.5, h * 0.25], [w * 0.25, h * 0.1], [w * 0.75, h * 0.1]])
    round_trip = apply_homography(bwd.H_21, apply_homography(fwd.H_21, pts))
    assert np.abs(round_trip - pts).max() < 3.0
    # mostly a translation of about 130 px down the image (the rock seen in both)
    assert abs(fwd.H_21[1, 2] - 131) < 10 and abs(fwd.H_21[0, 2] + 10) < 10


def _cli(*args: str) -> subprocess.CompletedProcess:
    code = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120, check=False)


def _pair(tmp_path):
    t = texture(5)
    p1, p2 = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(p1), t[50:530, 60:700])
    cv2.imwrite(str(p2), t[50 + 4 : 530 + 4, 60 - 7 : 700 - 7])
    return p1, p2


def test_cli_homography_plot(tmp_path):
    p1, p2 = _pair(tmp_path)
    r = _cli("homography", str(p1), str(p2), "--plot", str(tmp_path / "fig.png"))
    assert r.returncode == 0, r.stderr
    assert "inliers" in r.stdout
    assert (tmp_path / "fig.png").stat().st_size > 10_000


def test_cli_homography_config_error(tmp_path):
    p1, p2 = _pair(tmp_path)
    r = _cli("homography", str(p1), str(p2), "--set", "vision.bogus=1")
    assert r.returncode == 2
    assert r.stderr.strip() == "auvnav: error: config: vision.bogus: unknown key"


def test_cli_homography_mask(tmp_path):
    p1, p2 = _pair(tmp_path)
    r = _cli("homography", str(p1), str(p2), "--mask", "1,2,3")
    assert r.returncode == 2
    assert r.stderr.strip() == "auvnav: error: --mask '1,2,3': expected x,y,w,h in integer pixels"
    r = _cli("homography", str(p1), str(p2), "--mask", "0,0,320,480", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["inliers"] > 20  # the right half alone still registers


def test_cli_homography_json_and_bad_files(tmp_path):
    p1, p2 = _pair(tmp_path)
    r = _cli("homography", str(p1), str(p2), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= {"H", "putative", "inliers", "ms", "path"} and out["path"] == "paper"
    np.testing.assert_allclose(np.array(out["H"]), [[1, 0, 7], [0, 1, -4], [0, 0, 1]], atol=1e-3)  # LK polish
    assert out["inliers"] > 50 and out["putative"] >= out["inliers"]
    r = _cli("homography", str(tmp_path / "missing.png"), str(p2))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"auvnav: error: {tmp_path / 'missing.png'}: image file not found"]
    (tmp_path / "x.txt").write_text("hello")
    r = _cli("homography", str(p1), str(tmp_path / "x.txt"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
