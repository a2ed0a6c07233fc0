"""Lucas-Kanade refinement under a lamp's illumination fixed in the image (issue 15, 15q).

A camera's lamps light the floor with a pattern that does not move with the floor, so the two images of a pair
(after the warp stage's coarse warp) carry different smooth gains over the same texture. Planted: a seabed image
and the same image shifted by a known sub-pixel amount, each multiplied by its own linear gain ramp (the ramps'
difference stands for ``g(H x) / g(x)``). The refined shift must stay as close to the planted one as without the
ramps; with the band-pass only globally normalised it was 2.9x worse (median error 0.067 px against 0.023 px).
"""

from __future__ import annotations

import cv2
import numpy as np

from auvnav.vision import VisionConfig, detect_features, lk_refine
from auvnav.vision.invariant import _u8_bandpass
from auvnav.vision.synthetic import make_texture, planted_pair


def test_lk_refine_is_not_moved_by_a_gain_ramp_between_the_images():
    seabed = make_texture((1400, 1400), res_m=0.004, floor_down_m=10.0, rng=3)
    P = planted_pair(seabed, rng=0, noise_sigma=0.0)
    im = P.image1.astype(np.float32) * 0.4 + 30.0  # headroom: the ramps below do not clip
    shift = np.array([0.37, -0.61])
    M = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    im2 = cv2.warpAffine(im, M, (640, 480), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    x = np.arange(640, dtype=np.float32)[None, :] - 320.0
    cfg = VisionConfig()

    def refined(g1, g2):
        e1 = im * (g1[..., None] if im.ndim == 3 else g1)
        e2 = im2 * (g2[..., None] if im.ndim == 3 else g2)
        f1 = detect_features(np.clip(e1, 0, 255).astype(np.uint8), cfg)
        f2 = detect_features(np.clip(e2, 0, 255).astype(np.uint8), cfg)
        xy1 = f1.xy[:300]
        xy2, ok = lk_refine(_u8_bandpass(f1.image), _u8_bandpass(f2.image), xy1, np.round(xy1 + shift))
        assert ok.mean() > 0.95
        return float(np.median(np.abs(xy2[ok] - xy1[ok] - shift)))

    flat = refined(np.ones_like(x), np.ones_like(x))
    ramp = refined(1.0 + 0.002 * x, 1.0 - 0.002 * x)  # gain 0.36-1.64 across the image, opposite ramps
    assert flat < 0.03
    assert ramp < 0.03 and ramp < 1.3 * flat
