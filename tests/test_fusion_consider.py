"""A compass offset nobody on board observes (heading.offset_sigma_deg) enters the covariances as a consider
parameter: closed form of the added terms, and a planted constant offset that the plain filter is over-confident
about but the considered covariance covers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auvnav.fusion import FusionConfig, run_filter
from auvnav.geometry import interp_vectors
from auvnav.types import HeadingSamples
from test_fusion_truth import make_bundle

SIG = 2.0  # deg


@pytest.fixture(scope="module")
def runs():
    b = make_bundle(240.0, seed=9)
    h = b.heading
    planted = dataclasses.replace(b, heading=HeadingSamples(h.t, np.mod(h.yaw + math.radians(SIG), 2 * math.pi)))
    hs = b.meta.heading.model_copy(update={"offset_sigma_deg": SIG})
    declared = dataclasses.replace(planted, meta=b.meta.model_copy(update={"heading": hs}))
    return planted, run_filter(planted, FusionConfig(), smooth=True), run_filter(declared, FusionConfig(), smooth=True)


def test_added_terms_are_the_closed_form(runs):
    _, r0, r1 = runs
    for a, b in ((r0.trajectory, r1.trajectory), (r0.smoothed, r1.smoothed)):
        np.testing.assert_array_equal(a.pos_n, b.pos_n)  # the estimate is untouched
        d = a.pos_n - a.pos_n[0]
        u = np.column_stack([-d[:, 1], d[:, 0], np.zeros(len(d))])
        s2 = math.radians(SIG) ** 2
        np.testing.assert_allclose(b.pos_cov_n - a.pos_cov_n, s2 * u[:, :, None] * u[:, None, :], atol=1e-12)
        np.testing.assert_allclose(b.att_cov[:, 2, 2] - a.att_cov[:, 2, 2], s2, rtol=1e-12)


def test_planted_offset_is_covered(runs):
    b, r0, r1 = runs
    # no absolute aid: the filter follows the compass, so the whole track turns by the planted offset about the start
    pt = interp_vectors(b.truth.t, b.truth.pos_n, r0.trajectory.t)
    e = (r0.trajectory.pos_n - pt)[-1, :2]

    def nees(tr):
        return float(e @ np.linalg.solve(tr.pos_cov_n[-1, :2, :2], e))

    assert nees(r0.trajectory) > 13.8  # outside the 99.9 % ellipse without it
    assert nees(r1.trajectory) < 9.21  # inside the 99 % ellipse with it


def test_an_offset_state_turns_it_off(runs):
    b, r0, _ = runs
    hs = b.meta.heading.model_copy(update={"offset_sigma_deg": SIG})
    declared = dataclasses.replace(b, meta=b.meta.model_copy(update={"heading": hs}))
    r = run_filter(declared, FusionConfig(estimate_heading_offset=True))
    r2 = run_filter(b, FusionConfig(estimate_heading_offset=True))
    np.testing.assert_array_equal(r.trajectory.pos_cov_n, r2.trajectory.pos_cov_n)
