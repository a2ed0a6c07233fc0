"""The invariant matching path and the matcher rule, on planted viewpoint changes with exact ground truth.

Real images (SUBVO pool, Skerki Bank) and a simulated seabed are laid on a floor plane and seen by a pinhole
camera from two poses (``vision.synthetic.planted_pair``): in-plane rotation, scale and perspective tilt, the
homography exact from the two poses. The corner error is the mean distance of the four image corners mapped by the
estimated and by the true homography.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from auvnav.vision import (
    VisionConfig,
    apply_homography,
    detect_features,
    homography_rotation_scale,
    lk_refine,
    match_descriptors,
    read_image,
    register_images,
    register_pair,
)
from auvnav.vision.invariant import _u8_bandpass
from auvnav.vision.synthetic import FloorTexture, make_texture, planted_pair
from conftest import shared_data

BOX = np.array([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])


def corner_error(H, Ht) -> float:
    if H is None:
        return math.inf
    return float(np.linalg.norm(apply_homography(H, BOX) - apply_homography(Ht, BOX), axis=1).mean())


@pytest.fixture(scope="module")
def seabed():
    return make_texture((1400, 1400), res_m=0.004, floor_down_m=10.0, rng=3)


@pytest.fixture(scope="module")
def subvo():
    root = shared_data("subvo_pool") / "images"
    im = read_image(sorted(root.glob("*.jpg"))[5])
    return FloorTexture(cv2.resize(im, (960, 540), interpolation=cv2.INTER_AREA), 0.002, 0.0, 0.0, 5.0)


@pytest.fixture(scope="module")
def skerki():
    im = read_image(shared_data("skerki_pair") / "skerki_test_image_0.tif")
    return FloorTexture(cv2.resize(im, (864, 576), interpolation=cv2.INTER_CUBIC), 0.002, 0.0, 0.0, 5.0)


def _register(P, cfg=None, **kw):
    cfg = cfg or VisionConfig()
    f1 = detect_features(P.image1, cfg, mask=P.mask1)
    f2 = detect_features(P.image2, cfg, mask=P.mask2)
    return register_pair(f1, f2, cfg, **kw)


# rotation deg, scale, tilt deg: the ranges (0-180 deg, 0.6-1.6, tilts to 40 deg) and a combination
CHANGES = [(0, 1.0, 0), (45, 1.0, 0), (90, 1.0, 0), (180, 1.0, 0), (0, 0.6, 0), (0, 1.6, 0), (0, 1.0, 40),
           (135, 1.3, 30)]  # fmt: skip


@pytest.mark.parametrize("rot,scale,tilt", CHANGES)
def test_auto_registers_planted_viewpoint_changes_of_the_seabed(seabed, rot, scale, tilt):
    P = planted_pair(seabed, rotation_deg=rot, scale=scale, tilt_deg=tilt, rng=rot + int(10 * scale) + tilt)
    reg = _register(P)
    assert reg, reg.fit.reason
    e = corner_error(reg.H_21, P.H_21)
    assert e < 0.15, (rot, scale, tilt, e)
    # the paper path serves what it can reach, the invariant path the rest
    assert reg.path == ("paper" if rot == 0 and scale == 1.0 else "invariant")


@pytest.mark.parametrize("rot,scale,tilt", [(90, 1.0, 0), (180, 0.6, 0), (60, 1.6, 20)])
def test_auto_registers_planted_viewpoint_changes_of_the_real_pool(subvo, rot, scale, tilt):
    P = planted_pair(subvo, rotation_deg=rot, scale=scale, tilt_deg=tilt, rng=1)
    reg = _register(P)
    assert reg and reg.path == "invariant"
    assert corner_error(reg.H_21, P.H_21) < 0.2


@pytest.mark.parametrize("rot,scale,tilt", [(180, 1.0, 0), (30, 1.25, 30)])
def test_auto_registers_planted_viewpoint_changes_of_the_low_contrast_skerki_seabed(skerki, rot, scale, tilt):
    P = planted_pair(skerki, rotation_deg=rot, scale=scale, tilt_deg=tilt, rng=2)
    reg = _register(P)
    assert reg and reg.path == "invariant"
    assert corner_error(reg.H_21, P.H_21) < 0.3


def test_paper_path_alone_declines_a_half_turn_and_the_prior_skips_it(seabed):
    P = planted_pair(seabed, rotation_deg=180, rng=5)
    paper = _register(P, VisionConfig(matcher="paper"))
    assert not paper and paper.path == "paper"
    auto = _register(P)
    assert auto and auto.tried == ("paper", "invariant")
    # a prior heading change beyond the paper path's reach sends the pair to the invariant path directly
    direct = _register(P, predicted_rotation_rad=math.pi)
    assert direct and direct.tried == ("invariant",)
    assert corner_error(direct.H_21, P.H_21) < 0.15


def test_polish_lowers_the_corner_error_of_the_paper_path(seabed):
    errs = {}
    for polish in (False, True):
        e = []
        for seed in range(3):
            P = planted_pair(seabed, rotation_deg=3.0, tilt_deg=10.0, rng=seed)
            reg = _register(P, VisionConfig(polish=polish))
            assert reg.path == "paper"
            e.append(corner_error(reg.H_21, P.H_21))
        errs[polish] = float(np.median(e))
    assert errs[True] < 0.6 * errs[False], errs


def test_ratio_and_mutual_tests_on_planted_descriptors():
    rng = np.random.default_rng(0)
    d2 = rng.integers(0, 256, size=(40, 32), dtype=np.uint8)
    d1 = d2[:10].copy()
    d1[:, 0] ^= 1  # one bit from its true match: distance 1
    amb = d2[10].copy()  # a query one bit from two image-2 descriptors: the ratio test refuses it
    d2[10, 0] = amb[0] ^ 1
    d2[11] = amb
    d2[11, 0] = amb[0] ^ 2
    d1 = np.vstack([d1, amb[None]])
    i1, i2, dist = match_descriptors(d1, d2, ratio=0.8, mutual=True)
    assert i1.tolist() == list(range(10)) and i2.tolist() == list(range(10))
    assert np.all(dist == 1)
    # mutual: two image-1 descriptors whose nearest is the same image-2 one keep only the closer
    d1b = np.vstack([d2[20], d2[20]])
    d1b[1, :2] ^= 3
    j1, j2, _ = match_descriptors(d1b, d2, ratio=1.0, mutual=True)
    assert j1.tolist() == [0] and j2.tolist() == [20]


def test_rotation_scale_of_a_planted_similarity():
    a, s = math.radians(123.0), 1.37
    c = np.array([319.5, 239.5])
    R = s * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    H = np.eye(3)
    H[:2, :2] = R
    H[:2, 2] = c - R @ c + [12.0, -7.0]
    rot, sc = homography_rotation_scale(H, (480, 640))
    assert rot == pytest.approx(a, abs=1e-12) and sc == pytest.approx(s, rel=1e-12)


def test_lk_refine_recovers_a_planted_subpixel_shift(seabed):
    P = planted_pair(seabed, rng=0, noise_sigma=0.0)
    shift = np.array([0.37, -0.61])
    M = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    im2 = cv2.warpAffine(P.image1, M, (640, 480), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    cfg = VisionConfig()
    f1, f2 = detect_features(P.image1, cfg), detect_features(im2, cfg)
    xy1 = f1.xy[:200]
    xy2, ok = lk_refine(_u8_bandpass(f1.image), _u8_bandpass(f2.image), xy1, np.round(xy1 + shift))
    assert ok.mean() > 0.9
    assert np.median(np.abs(xy2[ok] - xy1[ok] - shift)) < 0.03


def test_invariant_matcher_and_cli_say_which_path_served(seabed, tmp_path):
    from typer.testing import CliRunner

    from auvnav.cli import app

    P = planted_pair(seabed, rotation_deg=90, rng=4)
    reg = register_images(P.image1, P.image2, VisionConfig(matcher="invariant"))
    assert reg and reg.tried == ("invariant",) and reg.summary()["path"] == "invariant"
    p1, p2 = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(p1), P.image1)
    cv2.imwrite(str(p2), P.image2)
    r = CliRunner().invoke(app, ["homography", str(p1), str(p2)])
    assert r.exit_code == 0, r.output
    assert "matcher auto: invariant path after paper declined" in r.output
    r = CliRunner().invoke(app, ["homography", str(p1), str(p2), "--set", "vision.matcher=paper"])
    assert r.exit_code == 1 and "matcher paper: paper path" in r.output
