"""Camera rows whose floor heights share altimeter samples: the graph's sample-noise variables.

Each camera height is a least-squares line through the altimeter samples of a window (``robust_floor_fit``),
linear in the samples' noise, so consecutive frames' heights (and so consecutive rows' scales) err together. The
graph writes each row's height error as ``A n`` (``n`` one unit noise per altimeter sample, prior N(0, 1)) with
the covariance given the heights (:func:`auvnav.fusion.graph.smoother._height_terms`). Checked: the rows' joint
covariance that this implies against a Monte-Carlo of altimeter noise through the front end's own height fits
(planted truth), and the information it gives the states against the joint Gaussian of all rows (closed form).
"""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.fusion.graph.smoother import _height_terms
from auvnav.types import RelativeMotions
from auvnav.types.streams import pad_height_terms
from auvnav.vision.egomotion import floor_height_cov, robust_floor_fit

SIG = 0.02


def _rows(rng, t, h, frames, window=5.0):
    """Rows between consecutive frames: a height Jacobian like a forward motion's scale (``d dx / d h`` about
    ``dx / 2h`` at each end, plus a random part), a fit covariance, the two ends' fits."""
    fits = [robust_floor_fit(t, h, tf, window_s=window, sigma_m=SIG) for tf in frames]
    out = []
    for i in range(len(frames) - 1):
        Gh = np.array([[0.1, 0.1], [0.0, 0.0], [0.0, 0.0]]) + rng.normal(0, 0.02, (3, 2))
        A = rng.normal(0, 3e-4, (3, 3))
        W = A @ A.T + 1e-8 * np.eye(3)
        S = floor_height_cov(fits[i], fits[i + 1])
        a, b = fits[i], fits[i + 1]
        out.append((Gh, W, W + Gh @ S @ Gh.T, (t[a.index], t[b.index]), (a.sigma_m * a.weight, b.sigma_m * b.weight)))
    return fits, out


def test_height_terms_split_the_row_covariance_and_match_monte_carlo():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 30.0, 0.2)  # 5 Hz altimeter
    truth = 1.8 + 0.01 * t
    frames = np.arange(8.0, 14.0, 0.5)  # 2 frames/s: 11 rows whose 5 s windows overlap
    fits, rows = _rows(rng, t, truth, frames)
    hj, ht, hw = pad_height_terms([r[0] for r in rows], [r[3] for r in rows], [r[4] for r in rows])
    m = len(rows)
    # one row: cov_given_rp = the fit + G_h S G_h^T, and A A^T is that height part
    terms = [_height_terms(rows[i][2], hj[i], ht[i], hw[i]) for i in range(m)]
    for i in range(m):
        np.testing.assert_allclose(terms[i][0], rows[i][1], rtol=1e-9, atol=1e-15)
        A = terms[i][1][1]
        np.testing.assert_allclose(A @ A.T, rows[i][2] - rows[i][1], rtol=1e-9, atol=1e-15)
    # across rows: the cross-covariance A_i A_j^T on the shared samples, against 1200 draws of altimeter noise
    # through the same height fits (the rows' height error is G_h (dh0, dh1), to first order)
    times = np.unique(np.concatenate([tr[1][0] for tr in terms]))
    Afull = np.zeros((3 * m, times.size))
    for i, (_, (ti, Ai)) in enumerate(terms):
        Afull[3 * i : 3 * i + 3, np.searchsorted(times, ti)] = Ai
    model = Afull @ Afull.T
    errs = []
    for _ in range(1200):
        hn = truth + rng.normal(0, SIG, t.size)
        dh = np.array([robust_floor_fit(t, hn, tf, window_s=5.0, sigma_m=SIG).height for tf in frames])
        dh -= np.array([f.height for f in fits])
        errs.append(np.concatenate([rows[i][0] @ dh[i : i + 2] for i in range(m)]))
    emp = np.cov(np.array(errs).T)
    scale = np.sqrt(np.outer(np.diag(model), np.diag(model)))
    assert np.abs(emp - model).max() < 0.15 * scale.max()
    # rows 1 and 4 apart are correlated (the windows overlap), and the model says so
    c1 = model[0:3, 3:6]
    assert np.abs(c1).max() > 0.3 * np.sqrt(np.diag(model)[:3].max() * np.diag(model)[3:6].max())


def test_sample_noise_variables_give_the_joint_gaussian_of_the_rows():
    """Marginalising the samples' unit noises out of (rows given the heights, N(0, I) priors) leaves the rows'
    joint Gaussian with covariance blockdiag(W_i) + A A^T: the same information on the states (closed form), which
    independent rows with their full covariances do not give."""
    rng = np.random.default_rng(6)
    t = np.arange(0.0, 30.0, 0.2)
    frames = np.arange(8.0, 14.0, 0.5)
    _, rows = _rows(rng, t, 1.8 + 0.0 * t, frames)
    hj, ht, hw = pad_height_terms([r[0] for r in rows], [r[3] for r in rows], [r[4] for r in rows])
    m = len(rows)
    terms = [_height_terms(rows[i][2], hj[i], ht[i], hw[i]) for i in range(m)]
    times = np.unique(np.concatenate([tr[1][0] for tr in terms]))
    nx = 2 * len(frames)  # a 2-D position per frame; row i measures p_(i+1) - p_i (and a yaw, unobserved here)
    Hx = np.zeros((3 * m, nx))
    for i in range(m):
        Hx[3 * i : 3 * i + 2, 2 * i : 2 * i + 2] = -np.eye(2)
        Hx[3 * i : 3 * i + 2, 2 * i + 2 : 2 * i + 4] = np.eye(2)
    Afull = np.zeros((3 * m, times.size))
    Wd = np.zeros((3 * m, 3 * m))
    for i, (Wc, (ti, Ai)) in enumerate(terms):
        Afull[3 * i : 3 * i + 3, np.searchsorted(times, ti)] = Ai
        Wd[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = Wc
    prior = 1e-2 * np.eye(nx)
    info_joint = Hx.T @ np.linalg.solve(Wd + Afull @ Afull.T, Hx) + prior
    # the graph: variables (x, n); rows whitened by W_i, unit priors on n; the Schur complement on x
    Jfull = np.hstack([Hx, Afull])
    Wi = np.linalg.inv(Wd)
    info = Jfull.T @ Wi @ Jfull
    info[nx:, nx:] += np.eye(times.size)
    info[:nx, :nx] += prior
    schur = info[:nx, :nx] - info[:nx, nx:] @ np.linalg.solve(info[nx:, nx:], info[nx:, :nx])
    np.testing.assert_allclose(schur, info_joint, rtol=1e-7, atol=1e-9 * np.abs(info_joint).max())
    # independent rows (each with its own full covariance W_i + A_i A_i^T): over-confident on the mean velocity
    info_ind = prior.copy()
    for i in range(m):
        Hi = Hx[3 * i : 3 * i + 3]
        info_ind += Hi.T @ np.linalg.solve(rows[i][2], Hi)
    d = np.zeros(nx)
    d[-2], d[0] = 1.0, -1.0  # the along-x displacement over the whole sequence
    v_joint, v_ind = d @ np.linalg.solve(info_joint, d), d @ np.linalg.solve(info_ind, d)
    assert v_ind < 0.5 * v_joint, (v_ind, v_joint)


def test_relative_motions_height_terms_go_together_and_pad():
    z = np.zeros
    base = dict(t0=np.array([0.0]), t1=np.array([1.0]), delta=z((1, 3)), cov=np.eye(3)[None] * 1e-4,
                rp_assumed=z((1, 4)), rp_jacobian=z((1, 3, 4)), cov_given_rp=np.eye(3)[None] * 1e-4)  # fmt: skip
    from auvnav.errors import DataError

    with pytest.raises(DataError, match="go together"):
        RelativeMotions(**base, height_jacobian=z((1, 3, 2)))
    hj, ht, hw = pad_height_terms([z((3, 2))], [([1.0, 2.0], [2.0])], [([0.1, 0.2], [0.3])])
    assert ht.shape == (1, 2, 2) and hw[0, 1, 1] == 0.0
    r = RelativeMotions(**base, height_jacobian=hj, height_t=ht, height_w=hw)
    assert r.height_w.shape == (1, 2, 2)


@pytest.mark.slow
def test_run_graph_gives_the_shared_samples_their_variables():
    """Through run_graph: camera rows (from the truth) whose heights share 5 Hz altimeter samples in 5 s windows,
    a planted draw of the samples' noise moving every row by its height error. With ``correlate_heights`` the graph
    has one variable per sample used and, as the rows can no longer average a common scale error down, a larger
    velocity sigma than with the rows independent."""
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph
    from test_fusion_relative import _relative_from_truth
    from test_fusion_truth import make_bundle

    b = make_bundle(40.0, seed=2)
    rng = np.random.default_rng(8)
    tc = np.arange(3.0, 37.0, 0.5)
    base = _relative_from_truth(b.truth, tc[:-1], tc[1:], [1e-3, 1e-3, np.deg2rad(0.05)], rng, "camera")
    ts = np.arange(0.0, 40.0, 0.2)
    n = rng.normal(0, 1, ts.size)
    h, sig = 2.0, 0.02
    fits = []
    for tf in tc:  # the mean of the samples within 2.5 s: weight sigma / count on each
        k = np.flatnonzero(np.abs(ts - tf) <= 2.5)
        fits.append((ts[k], np.full(k.size, sig / k.size)))
    jac, tt, ww, delta, cg = [], [], [], [], []
    for i in range(len(base)):
        L = base.delta[i, :2]
        Gh = np.array([[L[0], L[0]], [L[1], L[1]], [0.0, 0.0]]) / (2 * h)  # a scale error of the displacement
        (ta, wa), (tb, wb) = fits[i], fits[i + 1]
        dh = np.array([wa @ n[np.searchsorted(ts, ta)], wb @ n[np.searchsorted(ts, tb)]])
        common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
        S = np.array([[wa @ wa, wa[ia] @ wb[ib]], [wa[ia] @ wb[ib], wb @ wb]])
        jac.append(Gh)
        tt.append((ta, tb))
        ww.append((wa, wb))
        delta.append(base.delta[i] + Gh @ dh)
        cg.append(base.cov[i] + Gh @ S @ Gh.T)
    hj, ht, hw = pad_height_terms(jac, tt, ww)
    m = len(base)
    rows = RelativeMotions(base.t0, base.t1, np.array(delta), np.array(cg), "camera", rp_assumed=np.zeros((m, 4)),
                           rp_jacobian=np.zeros((m, 3, 4)), cov_given_rp=np.array(cg), height_jacobian=hj,
                           height_t=ht, height_w=hw)  # fmt: skip
    cfg = FusionConfig()
    on = run_graph(b, cfg, relative=[rows], graph=GraphConfig(odometry_kernel="none", correlate_heights=True))
    off = run_graph(b, cfg, relative=[rows], graph=GraphConfig(odometry_kernel="none"))
    used = np.unique(ht[hw != 0])
    assert on.report.variables - off.report.variables == used.size

    # the horizontal velocity sigma over the rows' span, median over the keyframes
    def vsig(r):
        k = (r.trajectory.t > 5.0) & (r.trajectory.t < 35.0)
        return np.median(np.sqrt(r.trajectory.vel_cov_n[k, 0, 0] + r.trajectory.vel_cov_n[k, 1, 1]))

    assert vsig(on) > 1.05 * vsig(off), (vsig(on), vsig(off))
