"""Robust homography (paper Section II-D): planted truth, H&Z's table, degenerate input, OpenCV agreement."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.vision import (
    apply_homography,
    dlt_homography,
    estimate_homography,
    hartley_normalization,
    ransac_trials,
    refine_homography,
    symmetric_transfer_error,
)
from auvnav.vision.homography import _lm_residuals

H_TRUE = np.array([[1.03, -0.08, 25.0], [0.06, 0.97, -14.0], [2e-5, -3e-5, 1.0]])
CORNERS = np.array([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])


def corner_error(H_est: np.ndarray, H_ref: np.ndarray) -> float:
    return float(np.abs(apply_homography(H_est, CORNERS) - apply_homography(H_ref, CORNERS)).max())


def planted(n_in: int, n_out: int, noise: float, seed: int = 3):
    rng = np.random.default_rng(seed)
    x1 = rng.uniform([0, 0], [640, 480], size=(n_in + n_out, 2))
    x2 = apply_homography(H_TRUE, x1)
    x2[:n_in] += rng.normal(0.0, noise, size=(n_in, 2))
    # outliers: displaced by 20-80 px in a random direction (far beyond the threshold)
    ang = rng.uniform(0, 2 * np.pi, n_out)
    r = rng.uniform(20, 80, n_out)
    x2[n_in:] += np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    perm = rng.permutation(n_in + n_out)
    truth = np.zeros(n_in + n_out, bool)
    truth[:n_in] = True
    return x1[perm], x2[perm], truth[perm]


def test_planted_outliers_exact_inlier_set_and_subpixel_corners():
    x1, x2, truth = planted(150, 100, noise=0.3)
    fit = estimate_homography(x1, x2, sigma=1.0, rng=7)
    assert fit
    np.testing.assert_array_equal(fit.inliers, truth)
    assert corner_error(fit.H_21, H_TRUE) < 0.1
    assert fit.report.n_inliers == 150 and fit.report.n_points == 250
    assert fit.report.refined
    assert fit.report.rms_px < 1.0


def test_seeded_fit_is_reproducible():
    x1, x2, _ = planted(60, 60, noise=0.5)
    a = estimate_homography(x1, x2, rng=11)
    b = estimate_homography(x1, x2, rng=11)
    np.testing.assert_array_equal(a.H_21, b.H_21)
    assert a.report.trials == b.report.trials


@pytest.mark.parametrize(
    ("outlier_fraction", "n_table"),
    [(0.05, 3), (0.10, 5), (0.20, 9), (0.25, 13), (0.30, 17), (0.40, 34), (0.50, 72)],
)
def test_ransac_trials_matches_hartley_zisserman_table_4_3(outlier_fraction, n_table):
    assert ransac_trials(1.0 - outlier_fraction, sample_size=4, confidence=0.99) == n_table


def test_ransac_trials_edges():
    assert ransac_trials(1.0) == 1
    assert ransac_trials(0.0) == np.inf
    with pytest.raises(DataError, match=r"inlier_ratio must be in \[0, 1\], got 1.5"):
        ransac_trials(1.5)


def test_adaptive_count_stops_as_the_table_says():
    # all clean: the first sample holds every point, N(w = 1) = 1
    x1, x2, _ = planted(80, 0, noise=0.0)
    fit = estimate_homography(x1, x2, rng=0, refine=False)
    assert fit.report.trials == 1
    # exactly half outliers, noiseless inliers: N can never drop below the table's 72; stopping soon after
    x1, x2, truth = planted(100, 100, noise=0.0)
    fit = estimate_homography(x1, x2, rng=0)
    np.testing.assert_array_equal(fit.inliers, truth)
    assert 72 <= fit.report.trials < 400
    # capped at max_trials when no consensus emerges (pure noise)
    rng = np.random.default_rng(5)
    fit = estimate_homography(rng.uniform(0, 500, (60, 2)), rng.uniform(0, 500, (60, 2)), max_trials=50, rng=0)
    assert not fit or fit.report.trials == 50


def test_fewer_than_four_matches_is_a_failure_object():
    fit = estimate_homography(np.zeros((3, 2)), np.ones((3, 2)))
    assert not fit
    assert fit.reason == "need at least 4 correspondences, got 3"
    assert fit.H_21 is None and fit.inliers.shape == (3,)


def test_collinear_points_are_a_failure_object():
    x = np.column_stack([np.linspace(0, 100, 20), 2 * np.linspace(0, 100, 20) + 3])
    fit = estimate_homography(x, x + 5.0)
    assert not fit
    assert fit.reason == "all 20 points are collinear in image 1"


def test_too_few_inliers_is_a_failure_object():
    rng = np.random.default_rng(2)
    fit = estimate_homography(rng.uniform(0, 500, (30, 2)), rng.uniform(0, 500, (30, 2)), min_inliers=10)
    assert not fit
    assert fit.reason.startswith("only ") and "(need 10)" in fit.reason


def test_bad_arguments_raise_one_line_errors():
    with pytest.raises(DataError, match=r"xy1: shape \(5, 3\), expected \(N, 2\) pixels \(x, y\)"):
        estimate_homography(np.zeros((5, 3)), np.zeros((5, 2)))
    with pytest.raises(DataError, match=r"xy1/xy2: shapes \(5, 2\) and \(6, 2\) differ"):
        estimate_homography(np.zeros((5, 2)), np.zeros((6, 2)))
    bad = np.zeros((5, 2))
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="xy2: NaN or infinite coordinate at row 3"):
        estimate_homography(np.zeros((5, 2)), bad)
    with pytest.raises(DataError, match="sigma must be > 0 pixels"):
        estimate_homography(np.zeros((5, 2)), np.zeros((5, 2)), sigma=0.0)


def test_agrees_with_opencv_findhomography_on_clean_correspondences():
    x1, x2, _ = planted(200, 0, noise=0.2, seed=9)
    ours = estimate_homography(x1, x2, rng=0)
    cv, _ = cv2.findHomography(x1, x2, 0)
    assert ours
    assert corner_error(ours.H_21, cv) < 0.05
    assert corner_error(dlt_homography(x1, x2), cv) < 0.05


def test_dlt_exact_on_noiseless_points_and_inverse_round_trip():
    x1, x2, _ = planted(10, 0, noise=0.0)
    H = dlt_homography(x1, x2)
    np.testing.assert_allclose(H, H_TRUE / H_TRUE[2, 2], rtol=1e-9, atol=1e-9)
    back = apply_homography(np.linalg.inv(H), apply_homography(H, x1))
    np.testing.assert_allclose(back, x1, atol=1e-9)
    assert symmetric_transfer_error(H, x1, x2).max() < 1e-16


def test_hartley_normalisation_centroid_and_mean_distance():
    rng = np.random.default_rng(0)
    p = rng.uniform(100, 700, (50, 2))
    T = hartley_normalization(p)
    q = p @ T[:2, :2].T + T[:2, 2]
    np.testing.assert_allclose(q.mean(axis=0), 0.0, atol=1e-12)
    assert np.sqrt((q**2).sum(axis=1)).mean() == pytest.approx(np.sqrt(2.0))


def test_symmetric_transfer_error_closed_form():
    H = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, 4.0], [0.0, 0.0, 1.0]])
    # x' off by (1, 0) from H x: both directions are off by 1 px -> d^2 = 2
    d2 = symmetric_transfer_error(H, np.array([[10.0, 10.0]]), np.array([[14.0, 14.0]]))
    assert d2[0] == pytest.approx(2.0)


def test_refinement_jacobian_matches_finite_differences():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(12, 2))
    b = apply_homography(np.array([[1.1, 0.1, 0.2], [-0.05, 0.9, 0.1], [0.05, -0.02, 1.0]]), a) + 0.01
    h = np.array([1.1, 0.1, 0.2, -0.05, 0.9, 0.1, 0.05, -0.02, 1.0])
    r, J = _lm_residuals(h, a, b, 0.7, 1.3, True)
    eps = 1e-7
    num = np.empty_like(J)
    for k in range(9):
        d = np.zeros(9)
        d[k] = eps
        num[:, k] = (
            _lm_residuals(h + d, a, b, 0.7, 1.3, False)[0] - _lm_residuals(h - d, a, b, 0.7, 1.3, False)[0]
        ) / (2 * eps)
    np.testing.assert_allclose(J, num, rtol=1e-5, atol=1e-6)


def test_compiled_kernels_agree_with_the_numpy_forms():
    from auvnav.vision import _kernels as kn

    rng = np.random.default_rng(5)
    a = rng.normal(size=(30, 2))
    Ht = np.array([[1.1, 0.1, 0.2], [-0.05, 0.9, 0.1], [0.05, -0.02, 1.0]])
    b = apply_homography(Ht, a) + rng.normal(scale=0.01, size=(30, 2))
    h = Ht.ravel() / np.linalg.norm(Ht)
    # Gauss-Newton system == J^T J, J^T r, r.r of the tested residuals
    r, J = _lm_residuals(h, a, b, 0.7, 1.3, True)
    JTJ, g = np.empty((9, 9)), np.empty(9)
    cost = kn.lm_system(h, a, b, 0.7, 1.3, JTJ, g)
    np.testing.assert_allclose(JTJ, J.T @ J, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-10, atol=1e-14)
    assert cost == pytest.approx(float(r @ r), rel=1e-12)
    assert kn.lm_cost(h, a, b, 0.7, 1.3) == pytest.approx(cost, rel=1e-12)
    # DLT normal matrix == A^T A of the explicit 2N x 9 system
    x, y, u, v = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    z, o = np.zeros(30), np.ones(30)
    A = np.vstack(
        [
            np.column_stack([z, z, z, -x, -y, -o, v * x, v * y, v]),
            np.column_stack([x, y, o, z, z, z, -u * x, -u * y, -u]),
        ]
    )
    np.testing.assert_allclose(kn.dlt_normal_matrix(a, b), A.T @ A, rtol=1e-12, atol=1e-12)
    # the projective-basis 4-point homography maps the 4 points exactly
    Hb = np.empty((3, 3))
    Ba, Bb, Ai = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    assert kn._basis(a[:4], Ba) and kn._basis(b[:4], Bb)
    kn._adjugate(Ba, Ai)
    kn._mul3(Bb, Ai, Hb)
    np.testing.assert_allclose(apply_homography(Hb, a[:4]), b[:4], atol=1e-12)
    # inlier mask and d^2 as the numpy definition of eq. (5)
    d2 = kn.sym_transfer_d2(Ht, a, b)
    back = apply_homography(np.linalg.inv(Ht), b)
    want = ((apply_homography(Ht, a) - b) ** 2).sum(1) + ((back - a) ** 2).sum(1)
    np.testing.assert_allclose(d2, want, rtol=1e-9, atol=1e-18)
    t2 = float(np.median(want))
    np.testing.assert_array_equal(kn.inlier_mask(Ht, a, b, t2), want < t2)


def test_refinement_lowers_the_symmetric_transfer_cost():
    x1, x2, _ = planted(100, 0, noise=1.0, seed=12)
    H0 = dlt_homography(x1, x2)
    H1, c0, c1 = refine_homography(H0, x1, x2)
    assert c1 <= c0
    assert symmetric_transfer_error(H1, x1, x2).sum() == pytest.approx(c1, rel=1e-9)
