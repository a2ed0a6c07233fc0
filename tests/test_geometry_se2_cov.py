"""``se2_compose_cov``: the compounding covariance against central differences of ``se2_compose``."""

from __future__ import annotations

import numpy as np

from auvnav.geometry import se2_compose, se2_compose_cov


def _numeric_jacobians(a, d, h=1e-6):
    J1, J2 = np.empty((3, 3)), np.empty((3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        J1[:, i] = (se2_compose(a + e, d) - se2_compose(a - e, d)) / (2 * h)
        J2[:, i] = (se2_compose(a, d + e) - se2_compose(a, d - e)) / (2 * h)
    return J1, J2


def test_compounding_covariance_matches_central_differences():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = np.array([*rng.normal(0, 5, 2), rng.uniform(-3, 3)])
        d = np.array([*rng.normal(0, 2, 2), rng.uniform(-1, 1)])
        L1, L2 = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        P1, P2 = L1 @ L1.T, L2 @ L2.T
        T, P = se2_compose_cov(a, P1, d, P2)
        J1, J2 = _numeric_jacobians(a, d)
        np.testing.assert_allclose(T, se2_compose(a, d))
        np.testing.assert_allclose(P, J1 @ P1 @ J1.T + J2 @ P2 @ J2.T, rtol=1e-6, atol=1e-8)
