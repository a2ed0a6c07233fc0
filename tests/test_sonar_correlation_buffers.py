"""The correlation's in-place and box shortcuts (issue 17, speed) against the forms they replaced, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest


def _sparse(rng: np.random.Generator, shape: tuple[int, int], frac: float = 0.35) -> np.ndarray:
    return (rng.random(shape) * (rng.random(shape) < frac)).astype(np.float32)


@pytest.mark.parametrize("sigma", [0.5, 1.0, 0.1])  # 0.1: no padding (a 1 x 1 kernel)
def test_blur_polar_in_its_padding_is_the_copy_form(sigma):
    """An image binned into the middle rows of its padded array and blurred there (``_blur_polar(pad=)``) is the
    periodic blur of the image copied into a fresh padded array, to the bit; a pad that does not hold the image
    falls back to the copy."""
    from auvnav.sonar.correlation import _blur_polar, _blur_radius

    rng = np.random.default_rng(3)
    img = _sparse(rng, (40, 23))
    ref = _blur_polar(img.copy(), sigma)
    r = _blur_radius(sigma)
    pad = np.full((40 + 2 * r, 23), 7.0, np.float32)  # stale values in the wrapped rows
    pad[r : r + 40] = img
    got = _blur_polar(pad[r : r + 40], sigma, pad=pad)
    np.testing.assert_array_equal(got, ref)
    if r:
        assert np.shares_memory(got, pad)
    other = np.zeros_like(pad)  # not img's array: the copy form
    got2 = _blur_polar(img, sigma, pad=other)
    np.testing.assert_array_equal(got2, ref)
    assert not np.shares_memory(got2, other)


def test_blur_grid_in_place_is_the_new_array():
    """``blur_grid(img, s, dst=img)`` (the crop's a image and b's image in their scratch arrays) gives the values of
    the blur into a new array."""
    from auvnav.sonar.scans import blur_grid

    rng = np.random.default_rng(4)
    img = _sparse(rng, (64, 64))
    ref = blur_grid(img.copy(), 1.0)
    got = blur_grid(img, 1.0, dst=img)
    np.testing.assert_array_equal(got, ref)
    assert np.shares_memory(got, img)


def test_crop_union_is_the_union_mask_box():
    """The bounding box of ``a != 0 or b != 0`` from the two images' own boxes is the one of the union mask: zero
    margins of either, one image empty, both empty (left whole), NaN counting as nonzero, periodic axes whole."""
    from auvnav.sonar.correlation import _crop_union

    def reference(a, b, circular):
        nz = (a != 0) | (b != 0)
        sl = []
        for ax in range(2):
            if circular[ax]:
                sl.append(slice(None))
                continue
            idx = np.flatnonzero(nz.any(axis=1 - ax))
            sl.append(slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(None))
        return a[tuple(sl)], b[tuple(sl)]

    rng = np.random.default_rng(5)
    a, b = _sparse(rng, (50, 60)), _sparse(rng, (50, 60))
    a[:7], a[:, -9:], b[-4:], b[:, :3] = 0, 0, 0, 0
    nan = np.zeros((50, 60), np.float32)
    nan[20, 33] = np.nan
    empty = np.zeros((50, 60), np.float32)
    cases = [(a, b), (b, a), (a, empty), (empty, b), (empty, empty), (nan, empty), (a[:, 5:], b[:, 5:])]
    for x, y in cases:
        for circ in ((False, False), (True, False), (False, True), (True, True)):
            got, ref = _crop_union(x, y, circ), reference(x, y, circ)
            for g, r in zip(got, ref, strict=True):
                assert g.shape == r.shape
                np.testing.assert_array_equal(g, r)
