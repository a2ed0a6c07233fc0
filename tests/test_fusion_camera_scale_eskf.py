"""The camera sources' scale prior in the ESKF (``FusionConfig.camera_scale_sigma``), the figure the graph reads too.

The prior's one-sigma per source (:func:`auvnav.fusion.layout.relative_scale_prior`) is the initial covariance of
each relative source's scale state. Checked: the figure per source; unset or equal to ``relative_scale_sigma`` the
filter's output is bit-identical to the default; and the camera scale's final estimate under three priors against
the closed form of a Gaussian marginal: with the prior ``s`` the posterior mean is ``mu I / (I + 1/s^2)``, so
``1 / m`` is linear in ``1 / s^2``; two priors fix the line, the third is predicted. Planted truth: camera rows from
the truth, 0.4 % long.
"""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.fusion import FusionConfig, run_filter
from auvnav.fusion.graph import GraphConfig
from auvnav.fusion.layout import relative_scale_prior


def test_the_prior_per_source():
    cfg = FusionConfig(camera_scale_sigma=0.001)
    assert relative_scale_prior("camera", cfg) == 0.001
    assert relative_scale_prior("camera_loop", cfg) == 0.001
    assert relative_scale_prior("sonar", cfg) == cfg.relative_scale_sigma == 0.05
    assert relative_scale_prior("sonar_loop", cfg) == 0.05
    for src in ("camera", "camera_loop", "sonar"):
        assert relative_scale_prior(src, FusionConfig()) == 0.05
    # the graph's own setting stays a graph-only override, and does not reach the ESKF's FusionConfig
    assert FusionConfig(graph=GraphConfig(camera_scale_sigma=0.001)).camera_scale_sigma is None


@pytest.fixture(scope="module")
def runs():
    from test_fusion_graph_camera_scale import planted_camera_rows

    b, cam, son = planted_camera_rows()
    out = {}
    for key, cfg in (
        ("default", FusionConfig()),
        ("same", FusionConfig(camera_scale_sigma=0.05)),
        (0.01, FusionConfig(camera_scale_sigma=0.01)),
        (0.005, FusionConfig(camera_scale_sigma=0.005)),
        (0.002, FusionConfig(camera_scale_sigma=0.002)),
        (0.0005, FusionConfig(camera_scale_sigma=0.0005)),
    ):
        out[key] = run_filter(b, cfg, relative=[cam, son], smooth=True)
    return out


def test_unset_or_equal_is_bit_identical(runs):
    a, b = runs["default"], runs["same"]
    for x, y in ((a.trajectory, b.trajectory), (a.smoothed, b.smoothed)):
        assert np.array_equal(x.pos_n, y.pos_n) and np.array_equal(x.pos_cov_n, y.pos_cov_n)
        assert np.array_equal(x.vel_n, y.vel_n)
    assert a.options.keys() == b.options.keys()
    for k in a.options:
        assert np.array_equal(a.options[k], b.options[k])


def test_camera_scale_follows_the_gaussian_closed_form(runs):
    m = {s: float(runs[s].options["camera_scale"][-1]) for s in ("default", 0.01, 0.005, 0.002, 0.0005)}
    x = {"default": 1 / 0.05**2, 0.01: 1 / 0.01**2, 0.005: 1 / 0.005**2, 0.002: 1 / 0.002**2, 0.0005: 1 / 0.0005**2}
    assert abs(m["default"] - 0.004) < 0.0015  # the rows' own reading: near the planted truth
    # 1/m = 1/mu + (1/(mu I)) x: the line through the default and 0.01, then 0.005 and 0.002 predicted
    slope = (1 / m[0.01] - 1 / m["default"]) / (x[0.01] - x["default"])
    icpt = 1 / m["default"] - slope * x["default"]
    assert slope > 0 and icpt > 0
    for s in (0.005, 0.002, 0.0005):
        np.testing.assert_allclose(m[s], 1 / (icpt + slope * x[s]), rtol=0.02)
    # the tight prior is not idle: it pulls the estimate well towards 0
    assert m[0.0005] < 0.8 * m["default"]
    # the sonar's scale keeps relative_scale_sigma: it moves only through the shared states, a little
    ds = float(runs["default"].options["sonar_scale"][-1])
    dt = float(runs[0.0005].options["sonar_scale"][-1])
    assert abs(dt - ds) < 0.2 * 0.05
