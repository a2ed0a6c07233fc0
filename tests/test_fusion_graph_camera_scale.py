"""The camera sources' own scale prior (``GraphConfig.camera_scale_sigma``), checked against the closed form.

For a Gaussian posterior the marginal of one variable is its prior times the likelihood with every other variable
integrated out, and that likelihood does not depend on the variable's prior. So from one solve with the
default prior ``s0`` (mean ``m0``, sigma ``q0``) the likelihood's information ``I = 1/q0^2 - 1/s0^2`` and mean
``mu = m0 / (q0^2 I)`` follow, and with the prior ``s1`` the posterior is predicted exactly: precision ``I +
1/s1^2``, mean ``mu I / (I + 1/s1^2)``. Planted truth: camera rows from the truth, scaled 1 + 0.004 long.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph


def planted_camera_rows():
    """A 60 s simulated mission, camera rows from its truth 0.4 % long (a scale state's truth +0.004) every 0.5 s,
    and sonar rows from the truth every 2 s: ``(bundle, camera rows, sonar rows)`` (also the ESKF's test's)."""
    from test_fusion_relative import _relative_from_truth
    from test_fusion_truth import make_bundle

    b = make_bundle(60.0, seed=3)
    rng = np.random.default_rng(11)
    tc = np.arange(2.0, 58.0, 0.5)
    cam = _relative_from_truth(b.truth, tc[:-1], tc[1:], [2e-3, 2e-3, np.deg2rad(0.05)], rng, "camera")
    d = cam.delta.copy()
    d[:, :2] *= 1.004  # the rows read 0.4 % long: the scale variable's truth is +0.004
    cam = dataclasses.replace(cam, delta=d)
    ts = np.arange(1.0, 59.0, 2.0)
    son = _relative_from_truth(b.truth, ts[:-1], ts[1:], [0.02, 0.02, np.deg2rad(0.3)], rng, "sonar")
    return b, cam, son


@pytest.fixture(scope="module")
def solves():
    b, cam, son = planted_camera_rows()
    cfg = FusionConfig()  # relative_scale_sigma 0.05
    out = {}
    for s1 in (None, 0.01, 0.002):
        g = run_graph(b, cfg, relative=[cam, son], graph=GraphConfig(odometry_kernel="none", camera_scale_sigma=s1))
        out[s1] = g
    return cfg, out


def _est(g, src):
    return float(g.options[f"{src}_scale"][-1]), float(g.report.constants_sigma[f"{src}_scale"][0])


def test_camera_scale_prior_gives_the_closed_form_posterior(solves):
    cfg, out = solves
    s0 = cfg.relative_scale_sigma
    m0, q0 = _est(out[None], "camera")
    info = 1.0 / q0**2 - 1.0 / s0**2
    assert info > 0
    mu = m0 / (q0**2 * info)
    assert abs(mu - 0.004) < 4.0 / np.sqrt(info)  # the rows' own reading of their scale: near the planted truth
    for s1 in (0.01, 0.002):
        m1, q1 = _est(out[s1], "camera")
        p1 = info + 1.0 / s1**2
        np.testing.assert_allclose(q1, 1.0 / np.sqrt(p1), rtol=0.02)
        np.testing.assert_allclose(m1, mu * info / p1, rtol=0.03, atol=0.02 / np.sqrt(p1))
    # the tight prior is not idle: it pulls the estimate towards 0 by more than its own tolerance
    assert _est(out[0.002], "camera")[0] < m0 - 0.1 * abs(m0 - mu * info / (info + 1.0 / 0.002**2))
    assert info / (info + 1.0 / 0.002**2) < 0.95


def test_camera_scale_prior_leaves_the_other_sources_alone(solves):
    _, out = solves
    # the sonar's scale keeps fusion.relative_scale_sigma: its posterior moves only through the shared states
    q_def = _est(out[None], "sonar")[1]
    q_tight = _est(out[0.002], "sonar")[1]
    assert q_tight <= q_def * 1.0001
    assert q_tight > 0.5 * q_def
