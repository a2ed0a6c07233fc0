"""The RTS smoother with the relative motions' stochastic clones.

Closed form: a linear-Gaussian chain (the filter's 16-state error layout, one optional state) with clones and
relative motions (a long-lived loop closure, a clone used twice, two clones dropped at one epoch, one dropped and
another taken at one epoch, one refused use, one clone never dropped), filtered by a plain augmented Kalman filter
written here; the smoother's means and covariances must be the batch posterior of the dense joint Gaussian.

End to end: relative motions carry no absolute position: a planted loop closure (the truth's motion between two
times plus a draw of its covariance) on a DVL-aided mission may shrink the drift, never the horizontal position
uncertainty below the start's (exact for a linear-Gaussian model: the common translation of the whole path is in no
relative measurement). The causal filter holds it, and so must the smoother (which, smoothing the base states alone,
counted the loop's information as absolute: 0.0925 m < 0.1 m on 31 % of the epochs; issue 15, 15g).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion import FusionConfig, InitialState, run_filter
from auvnav.fusion.smoother import CloneHistory, rts_smooth
from auvnav.geometry import interp_rotations, interp_vectors, se2_between
from auvnav.sensors.relative import relative_motion_model
from auvnav.sonar.scans import planar_poses
from auvnav.types import RelativeMotions

SIG0 = 0.1  # start position one-sigma, m (FusionConfig's default init_pos_sigma_m)
NB = 16  # position, velocity, attitude, accelerometer and gyro biases, one optional (additive) state


def _rel_block(p0, R0, p1, R1, delta, xr, si):
    """The filter's relative-motion block (``_kernel._ev_rel``) written again: residual, H on the base state, H
    on the clone's (position, attitude) errors."""
    hr, H0p, H0a, H1p, H1a = (np.array(a) for a in relative_motion_model(p0, R0, p1, R1))
    Hx = np.zeros((3, NB))
    Hx[:, 0:3], Hx[:, 6:9] = H1p, H1a
    Hc = np.concatenate([H0p, H0a], axis=1)
    if si >= 0:
        ks = 1.0 + xr[si]
        Hx[:2] *= ks
        Hc[:2] *= ks
        Hx[:2, si] = hr[:2]
        hr[:2] *= ks
    r = delta - hr
    r[2] = (r[2] + np.pi) % (2 * np.pi) - np.pi
    return r, Hx, Hc


def _planted_chain(seed: int, att_scale: float, si: int) -> dict:
    """A linear-Gaussian chain, its augmented Kalman filter (the history the smoother reads) and its batch posterior.

    The errors live around a reference path; the filter's nominal is the reference plus its error estimate (the
    attitude's on the left). The relative motions are the filter's model linearised where the smoother linearises
    it (the clone's posterior nominal, the prediction at its end), planted through that linear model.
    """
    rng = np.random.default_rng(seed)
    S, n = 40, NB
    scale = np.array([1.0] * 6 + [att_scale] * 3 + [1e-2] * 6 + [0.05])  # error sizes per state
    ref_p = np.cumsum(rng.normal(0, 0.5, (S + 1, 3)), axis=0)
    yaw = np.linspace(0.3, 2.8, S + 1)
    ref_R = Rotation.from_euler("ZYX", np.c_[yaw, np.full(S + 1, 0.1), np.full(S + 1, -0.15)]).as_matrix()
    ref_v = rng.normal(0, 1, (S + 1, 3))
    ref_b = rng.normal(0, 0.01, (S + 1, 6))
    ref_e = np.full((S + 1, 1), 0.02)

    def rnd_pd(s, f):
        A = rng.normal(0, 1, (n, n))
        return (A @ A.T / n + 0.3 * np.eye(n)) * np.outer(s, s) * f

    Phi = np.stack([np.eye(n) + 0.05 * rng.normal(0, 1, (n, n)) * np.outer(scale, 1 / scale) for _ in range(S)])
    Phi[:, 15, :] = 0.0
    Phi[:, 15, 15] = 1.0  # the optional state is a constant (no process noise, as the scale states)
    Q = np.stack([rnd_pd(scale, 0.05) for _ in range(S)])
    Q[:, 15, :] = Q[:, :, 15] = 0.0
    P0, mu0 = rnd_pd(scale, 1.0), rng.normal(0, 0.3, n) * scale
    Hb = [np.zeros((0, n))] + [rng.normal(0, 1, (2, n)) / scale * (rng.random((2, n)) < 0.3) for _ in range(S)]
    Rb = np.diag([0.5, 0.8])
    # relative motions (start epoch, end epoch, accepted): a long loop, a clone used twice, two clones dropped at
    # epoch 14 where a third is taken, a refused use that drops its clone, one dropped at the last epoch and one
    # whose use the filter never reaches (alive at the end)
    rels = [(2, 35, True), (5, 9, True), (5, 14, True), (9, 14, True), (14, 20, True), (20, 26, False),
            (24, 30, True), (28, 40, True), (33, 99, False)]  # fmt: skip
    rcov = [np.diag(rng.uniform(0.02, 0.06, 3) ** 2) for _ in rels]
    X = [mu0 + np.linalg.cholesky(P0) @ rng.normal(0, 1, n)]
    for k in range(S):
        w = np.zeros(n)
        w[:15] = np.linalg.cholesky(Q[k][:15, :15]) @ rng.normal(0, 1, 15)
        X.append(Phi[k] @ X[-1] + w)
    X = np.array(X)
    S6 = np.zeros((6, n))
    S6[0:3, 0:3], S6[3:6, 6:9] = np.eye(3), np.eye(3)

    def nominal(e, k):
        R = Rotation.from_rotvec(e[6:9]).as_matrix() @ ref_R[k]
        return ref_p[k] + e[0:3], ref_v[k] + e[3:6], R, ref_b[k] + e[9:15], ref_e[k] + e[15:]

    starts = sorted({r[0] for r in rels})
    left = {e0: sum(r[0] == e0 for r in rels) for e0 in starts}
    m, P = mu0.copy(), P0.copy()
    clones: list[int] = []
    ref_err, ref_nom, dropped, acc_rel = {}, {}, {}, []
    delta = np.zeros((len(rels), 3))
    post_m, prior_m = np.zeros((S + 1, n)), np.zeros((S + 1, n))
    post_P, prior_P = np.zeros((S + 1, n, n)), np.zeros((S + 1, n, n))
    rows = []  # the dense model's measurements: (epoch, start epoch or None, H at epoch, H at start, z, R)
    for k1 in range(S + 1):
        if k1 > 0:
            F, Qa = np.eye(P.shape[0]), np.zeros_like(P)
            F[:n, :n], Qa[:n, :n] = Phi[k1 - 1], Q[k1 - 1]
            m, P = F @ m, F @ P @ F.T + Qa
            prior_m[k1], prior_P[k1] = m[:n], P[:n, :n]
            pr = m[:n].copy()
            z = Hb[k1] @ X[k1] + np.sqrt(np.diag(Rb)) * rng.normal(0, 1, 2)
            H = np.zeros((2, P.shape[0]))
            H[:, :n] = Hb[k1]
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + Rb)
            m, P = m + K @ (z - H @ m), (np.eye(P.shape[0]) - K @ H) @ P
            rows.append((k1, None, Hb[k1], None, z, Rb))
            pp, _, Rp, _, ep = nominal(pr, k1)
            for ri, (e0, e1, acc) in enumerate(rels):
                if e1 != k1:
                    continue
                r, Hx, Hc = _rel_block(*ref_nom[e0], pp, Rp, np.zeros(3), np.r_[np.zeros(15), ep], si)
                zl = Hx @ X[k1] + Hc @ S6 @ X[e0] + np.linalg.cholesky(rcov[ri]) @ rng.normal(0, 1, 3)
                # the measured motion whose residual at the nominal is the linear model's
                delta[ri] = -r + zl - Hx @ pr - Hc @ ref_err[e0]
                o = n + 6 * clones.index(e0)
                if acc:
                    Ha = np.zeros((3, P.shape[0]))
                    Ha[:, :n], Ha[:, o : o + 6] = Hx, Hc
                    K = P @ Ha.T @ np.linalg.inv(Ha @ P @ Ha.T + rcov[ri])
                    m, P = m + K @ (zl - Ha @ m), (np.eye(P.shape[0]) - K @ Ha) @ P
                    rows.append((k1, e0, Hx, Hc @ S6, zl, rcov[ri]))
                    acc_rel.append((k1, starts.index(e0), ri))
                left[e0] -= 1
            for e0 in [c for c in clones if left[c] == 0]:
                o = n + 6 * clones.index(e0)
                keep = np.r_[0:o, o + 6 : P.shape[0]]
                m, P = m[keep], P[np.ix_(keep, keep)]
                clones.remove(e0)
                dropped[e0] = k1
            P = 0.5 * (P + P.T)
        post_m[k1], post_P[k1] = m[:n], P[:n, :n]
        if k1 in left:
            ref_err[k1] = S6 @ m[:n]
            ref_nom[k1] = nominal(m[:n], k1)[0::2][:2]
            A = np.zeros((P.shape[0] + 6, P.shape[0]))
            A[: P.shape[0]] = np.eye(P.shape[0])
            A[P.shape[0] :, :n] = S6
            m, P = A @ m, A @ P @ A.T
            clones.append(k1)
    # ---- the batch posterior of the dense joint Gaussian over all epochs ----
    N = n * (S + 1)
    G = np.zeros((N, N))  # X = mean + G (x0 error, w_0 .. w_S-1)
    mean = np.zeros(N)
    T = np.eye(n)
    for k in range(S + 1):
        mean[k * n : (k + 1) * n] = np.linalg.multi_dot([*Phi[:k][::-1], mu0]) if k else mu0
        for j in range(k + 1):
            T = np.eye(n)
            for q in range(j, k):
                T = Phi[q] @ T
            G[k * n : (k + 1) * n, j * n : (j + 1) * n] = T
    W = np.zeros((N, N))
    W[:n, :n] = P0
    for k in range(S):
        W[(k + 1) * n : (k + 2) * n, (k + 1) * n : (k + 2) * n] = Q[k]
    Sx = G @ W @ G.T
    Hs, zs, Rs = [], [], []
    for k1, e0, H1, H0, z, R in rows:
        Hr = np.zeros((len(z), N))
        Hr[:, k1 * n : (k1 + 1) * n] = H1
        if e0 is not None:
            Hr[:, e0 * n : (e0 + 1) * n] += H0
        Hs.append(Hr), zs.append(z), Rs.append(R)
    Hd = np.concatenate(Hs)
    Rd = np.zeros((Hd.shape[0], Hd.shape[0]))
    o = 0
    for R in Rs:
        Rd[o : o + len(R), o : o + len(R)] = R
        o += len(R)
    K = Sx @ Hd.T @ np.linalg.inv(Hd @ Sx @ Hd.T + Rd)
    bm = mean + K @ (np.concatenate(zs) - Hd @ mean)
    bP = Sx - K @ Hd @ Sx
    nom = [nominal(e, k) for k, e in enumerate(post_m)]
    pnom = [nominal(e, k) for k, e in enumerate(prior_m)]
    hist = CloneHistory(
        created=np.array(starts, np.int64),
        dropped=np.array([dropped.get(e0, S + 1) for e0 in starts], np.int64),
        rel_epoch=np.array([a[0] for a in acc_rel], np.int64),
        rel_clone=np.array([a[1] for a in acc_rel], np.int64),
        rel_row=np.array([a[2] for a in acc_rel], np.int64),
        delta=delta,
        cov=np.array(rcov),
        scale_index=np.full(len(rels), si, np.int64),
    )
    return {
        "t": np.arange(S + 1) * 0.5,
        "nom": nom,
        "pnom": pnom,
        "post_P": post_P,
        "prior_P": prior_P,
        "Phi": Phi,
        "hist": hist,
        "batch_mean": bm.reshape(S + 1, n),
        "batch_P": np.stack([bP[k * n : (k + 1) * n, k * n : (k + 1) * n] for k in range(S + 1)]),
        "ref": (ref_p, ref_v, ref_R, ref_b, ref_e),
        "dropped": dropped,
    }


def _smooth(c: dict, clones: bool = True):
    """The smoother on the planted history: smoothed errors (S + 1, 16) and covariances (the base-state recursion
    alone with ``clones=False``)."""
    from auvnav.fusion._kernel import rts_loop
    from auvnav.fusion.smoother import _smooth_clones

    nom, pnom = c["nom"], c["pnom"]
    xs = np.array([np.r_[p, v, b] for p, v, _, b, _ in nom])
    Rs = np.array([R for _, _, R, _, _ in nom])
    ex = np.array([e for *_, e in nom])
    xm = np.array([np.r_[p, v, b] for p, v, _, b, _ in pnom])
    Rm = np.array([R for _, _, R, _, _ in pnom])
    es, Ps = ex.copy(), c["post_P"].copy()
    if clones:
        _smooth_clones(xs, Rs, es, ex, c["post_P"], c["prior_P"], c["Phi"], xm, Rm, Ps, c["hist"])
    else:
        rts_loop(xs, Rs, es, ex, c["post_P"], c["prior_P"], c["Phi"], xm, Rm, Ps)
    ref_p, ref_v, ref_R, ref_b, ref_e = c["ref"]
    att = Rotation.from_matrix(np.einsum("kij,klj->kil", Rs, ref_R)).as_rotvec()
    err = np.c_[xs[:, 0:3] - ref_p, xs[:, 3:6] - ref_v, att, xs[:, 6:12] - ref_b, es - ref_e]
    return err, Ps


@pytest.mark.parametrize("si", [-1, 15])
def test_planted_chain_covariances_are_the_batch_posterior(si):
    """Relative motions with and without a relative-scale state (the optional state 15 scales the planar part)."""
    c = _planted_chain(1, 0.05, si)
    _, Ps = _smooth(c)
    bP = c["batch_P"]
    sd = np.sqrt(np.einsum("kii->ki", bP))
    assert np.all(np.abs(Ps - bP) <= 1e-9 * sd[:, :, None] * sd[:, None, :])
    # the public entry point gives the same position, velocity and attitude blocks
    nom, pnom = c["nom"], c["pnom"]
    traj = rts_smooth(
        c["t"],
        *(np.array([a[i] for a in nom]) for i in (0, 1, 2)),
        np.array([a[3][:3] for a in nom]),
        np.array([a[3][3:] for a in nom]),
        np.array([a[4] for a in nom]),
        c["post_P"],
        c["prior_P"],
        c["Phi"],
        np.array([np.r_[p, v, b] for p, v, _, b, _ in pnom]),
        np.array([a[2] for a in pnom]),
        clones=c["hist"],
    )
    np.testing.assert_allclose(traj.pos_cov_n, Ps[:, 0:3, 0:3], rtol=0, atol=1e-15)
    # the loop closure made the difference: the base-state recursion alone is not the batch posterior
    _, P0 = _smooth(c, clones=False)
    assert np.abs(P0 - bP).max() > 1e-3 * np.abs(bP).max()


def test_planted_chain_means_are_the_batch_posterior():
    """Small attitude errors (1e-7 rad) so that the manifold's second-order terms stay negligible."""
    c = _planted_chain(2, 1e-7, -1)
    err, _ = _smooth(c)
    sd = np.sqrt(np.einsum("kii->ki", c["batch_P"]))
    assert np.all(np.abs(err - c["batch_mean"]) <= 1e-6 * sd)


def _min_horizontal_sigma(traj) -> np.ndarray:
    return np.sqrt(np.linalg.eigvalsh(traj.pos_cov_n[:, :2, :2])[:, 0])


@pytest.fixture(scope="module")
def loop_run():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"sonar": {"enabled": False}, "camera": {"enabled": False}}, duration_s=120.0)
    b = simulate(cfg, seed=2).bundle
    tr = b.truth
    t0, t1 = np.array([10.0]), np.array([110.0])
    cov = np.diag([0.01**2, 0.01**2, np.deg2rad(0.2) ** 2])[None]
    rng = np.random.default_rng(5)
    delta = se2_between(planar_poses(tr, t0), planar_poses(tr, t1)) + rng.standard_normal(3) * np.sqrt(np.diag(cov[0]))
    rows = RelativeMotions(t0, t1, delta, cov, "camera_loop")
    ts = float(b.imu.t[0])
    init = InitialState(
        ts,
        interp_vectors(tr.t, tr.pos_n, [ts])[0],
        interp_vectors(tr.t, tr.vel_n, [ts])[0],
        interp_rotations(tr.t, tr.att, [ts])[0],
        "truth",
    )
    fcfg = FusionConfig(init_pos_sigma_m=SIG0)
    sens = {"dvl", "depth", "heading", "camera_loop"}
    with_loop = run_filter(b, fcfg, sensors=sens, relative=[rows], smooth=True, initial=init)
    without = run_filter(b, fcfg, sensors=sens - {"camera_loop"}, smooth=True, initial=init)
    return with_loop, without


def test_the_loop_closure_is_used_and_the_filter_keeps_the_start_uncertainty(loop_run):
    with_loop, without = loop_run
    assert with_loop.accepted.get("camera_loop") == 1
    # the loop reduces the drift: the filter's horizontal uncertainty at the revisit falls
    k = np.searchsorted(with_loop.trajectory.t, 111.0)
    assert np.trace(with_loop.trajectory.pos_cov_n[k, :2, :2]) < 0.9 * np.trace(without.trajectory.pos_cov_n[k, :2, :2])
    assert _min_horizontal_sigma(with_loop.trajectory).min() >= SIG0 * (1 - 1e-6)


def test_the_rts_smoother_keeps_the_start_uncertainty(loop_run):
    with_loop, without = loop_run
    assert _min_horizontal_sigma(with_loop.smoothed).min() >= SIG0 * (1 - 1e-3)


class RecordingQueue:
    """A stand-in for a local two-worker pool that records what ``start_kernel_warmup`` would submit to it."""

    kind, workers = "local", 2

    def __init__(self):
        self.calls = []

    def submit(self, fn, *args):
        self.calls.append((fn.__name__, args))


def test_the_warmup_compiles_the_clone_passes_only_for_a_bundle_with_relative_motions(monkeypatch):
    """``start_kernel_warmup`` asks the parts' worker for the clone-aware passes (~9 s of compile) only when the
    bundle has a camera or a sonar (St Pere has neither and never calls them)."""
    import auvnav.fusion.warmup as fw
    import auvnav.sonar.warmup as sw
    import auvnav.vision.warmup as vw
    from auvnav.pipeline import start_kernel_warmup

    for mod, name in ((fw, "fusion_kernels_cached"), (sw, "sonar_kernels_cached"), (vw, "vision_kernels_cached")):
        monkeypatch.setattr(mod, name, lambda *a, **k: False)

    for camera, sonar in ((True, True), (False, False), (True, False), (False, True)):
        q = RecordingQueue()
        start_kernel_warmup(q, camera=camera, sonar=sonar)
        assert [a for name, a in q.calls if name == "warm_fusion_parts"] == [(camera or sonar,)]
