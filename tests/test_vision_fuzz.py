"""Hypothesis fuzz of the homography estimator and the pair pipeline: a fit, a falsy failure, or a DataError."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from auvnav.errors import DataError
from auvnav.vision import HomographyFailure, HomographyFit, VisionConfig, estimate_homography, register_images

coords = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, width=64)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(0, 40),
    data=st.data(),
    dup=st.booleans(),
)
def test_estimate_homography_never_crashes(n, data, dup):
    a = data.draw(arrays(np.float64, (n, 2), elements=coords))
    b = data.draw(arrays(np.float64, (n, 2), elements=coords))
    if dup and n:
        a[:] = a[0]  # all points equal
    fit = estimate_homography(a, b, max_trials=50, rng=0)
    assert isinstance(fit, HomographyFit | HomographyFailure)
    if fit:
        assert np.all(np.isfinite(fit.H_21)) and fit.inliers.shape == (n,)
        assert fit.report.n_inliers == int(fit.inliers.sum()) >= 4
    else:
        assert fit.reason and "\n" not in fit.reason


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    h=st.integers(1, 64),
    w=st.integers(1, 64),
    fill=st.sampled_from(["zeros", "noise", "nan", "huge"]),
)
def test_register_images_gives_a_result_or_a_one_line_error(h, w, fill):
    rng = np.random.default_rng(h * 100 + w)
    if fill == "zeros":
        im = np.zeros((h, w), np.float32)
    elif fill == "noise":
        im = (rng.random((h, w)) * 255).astype(np.uint8)
    elif fill == "nan":
        im = np.full((h, w), np.nan, np.float32)
    else:
        im = (rng.random((h, w)) * 1e30).astype(np.float32)
    try:
        reg = register_images(im, im[::-1].copy(), VisionConfig(max_corners=50))
    except DataError as exc:
        assert "\n" not in str(exc)
    else:
        assert bool(reg) == (reg.H_21 is not None)
