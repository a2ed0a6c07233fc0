"""The graph's relative-motion factor (:func:`auvnav.fusion.graph._models.relative_eval`).

* Pinned: ``tests/data/relative_pin.npz`` holds the factor's residual and Jacobians on 40 random cases, written by
  the factor before it called :func:`auvnav.sensors.relative_motion_model` (the refactor keeps the results).
  Regenerate on purpose only: ``PYTHONPATH=src python tests/test_fusion_graph_relative.py --regen``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from auvnav.fusion.graph import _models as M

PIN = Path(__file__).resolve().parent / "data" / "relative_pin.npz"
G = np.array([0.0, 0.0, 9.81])


def _rot(rng, s=0.4):
    return Rotation.from_rotvec(rng.normal(0, s, 3)).as_matrix()


def _pin_cases(n=40):
    rng = np.random.default_rng(20261217)
    return [
        (
            Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.normal(0, 0.2), rng.normal(0, 0.2)]).as_matrix(),
            rng.normal(0, 3, 3), rng.normal(0, 1, 3),
            Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.normal(0, 0.2), rng.normal(0, 0.2)]).as_matrix(),
            rng.normal(0, 3, 3), rng.normal(0, 1, 3),
            float(rng.normal(0, 0.02)), G,
            float(rng.uniform(0, 1)), _rot(rng), rng.normal(0, 0.2, 3),
            float(rng.uniform(0, 1)), _rot(rng), rng.normal(0, 0.2, 3),
            np.array([rng.normal(0, 2), rng.normal(0, 2), rng.uniform(-3, 3)]),
        )
        for _ in range(n)
    ]  # fmt: skip


def _new_args(c, ba_a=np.zeros(3), ba_b=np.zeros(3), Jpa_a=np.zeros((3, 3)), Jpa_b=np.zeros((3, 3))):
    """A pinned case in today's argument order (no bias, no roll/pitch terms: the factor's earlier inputs)."""
    Ra, pa, va, Rb, pb, vb, s, g, ta, dRa, dpa, tb, dRb, dpb, z = c
    return (Ra, pa, va, ba_a, Rb, pb, vb, ba_b, s, g, ta, dRa, dpa, Jpa_a, tb, dRb, dpb, Jpa_b, z,
            np.zeros(4), np.zeros((3, 4)))  # fmt: skip


def _pin_run():
    outs = [M.relative_eval(*_new_args(c)) for c in _pin_cases()]
    # today's outputs: residual, pose a, velocity a, bias a, pose b, velocity b, bias b, scale; the pin has no bias
    return {f"out{i}": np.stack([o[j] for o in outs]) for i, j in enumerate((0, 1, 2, 4, 5, 7))}


def test_relative_factor_is_the_pinned_one():
    """Residual and every Jacobian block on 40 random cases equal the pinned ones (1e-12); with no accelerometer
    bias the bias increments ``J_pa`` change nothing but the bias columns."""
    pin = np.load(PIN)
    got = _pin_run()
    assert set(got) == set(pin.files)
    for key in got:
        np.testing.assert_allclose(got[key], pin[key], rtol=0, atol=1e-12, err_msg=key)
    rng = np.random.default_rng(1)
    c = _pin_cases(1)[0]
    J3 = rng.normal(0, 0.1, (2, 3, 3))
    a, b = M.relative_eval(*_new_args(c)), M.relative_eval(*_new_args(c, Jpa_a=J3[0], Jpa_b=J3[1]))
    for i in (0, 1, 2, 4, 5, 7):
        np.testing.assert_allclose(a[i], b[i], rtol=0, atol=1e-15)
    assert np.abs(b[3]).max() > 0 and np.abs(b[6]).max() > 0


if __name__ == "__main__" and "--regen" in sys.argv:
    np.savez_compressed(PIN, **_pin_run())


def _pose(rng, yaw):
    R = Rotation.from_euler("ZYX", [yaw, rng.normal(0, 0.1), rng.normal(0, 0.1)]).as_matrix()
    return R, rng.normal(0, 2, 3), rng.normal(0, 0.5, 3)


def _retract(R, p, d):
    """GTSAM's Pose3 chart: ``R Exp(dtheta)``, ``p + R dt``."""
    return R @ Rotation.from_rotvec(d[:3]).as_matrix(), p + R @ d[3:6]


def test_relative_jacobian_with_roll_pitch_terms_matches_central_differences():
    """All Jacobian blocks (pose, velocity at both ends through the IMU increments, scale) of a row conditioned
    on the graph's roll/pitch, against central differences."""
    rng = np.random.default_rng(7)
    xa0 = (*_pose(rng, 0.4), rng.normal(0, 0.02, 3))
    xb0 = (*_pose(rng, 2.9), rng.normal(0, 0.02, 3))
    ca = (0.3, _rot(rng, 0.2), rng.normal(0, 0.2, 3), rng.normal(0, 0.1, (3, 3)))
    cb = (0.7, _rot(rng, 0.2), rng.normal(0, 0.2, 3), rng.normal(0, 0.1, (3, 3)))
    z, rp, Grp = np.array([1.0, 2.0, 0.3]), rng.normal(0, 0.1, 4), rng.normal(0, 3.0, (3, 4))

    def ev(xa, xb, s, rp=rp, Grp=Grp):
        return M.relative_eval(*xa, *xb, s, G, *ca, *cb, z, rp, Grp)

    out = ev(xa0, xb0, 0.01)
    eps = 1e-6
    for end in (0, 1):
        Jn = np.zeros((3, 12))
        for i in range(12):
            r = []
            for e in (eps, -eps):
                d = np.zeros(12)
                d[i] = e
                R, p, v, ba = xa0 if end == 0 else xb0
                x = (*_retract(R, p, d), v + d[6:9], ba + d[9:12])
                r.append(ev(x, xb0, 0.01)[0] if end == 0 else ev(xa0, x, 0.01)[0])
            Jn[:, i] = (r[0] - r[1]) / (2 * eps)
        o = 1 + 3 * end
        np.testing.assert_allclose(np.hstack([out[o], out[o + 1], out[o + 2][:, :3]]), Jn, atol=1e-6)
        assert np.all(out[o + 2][:, 3:] == 0)  # no gyro-bias column
    Js = (ev(xa0, xb0, 0.01 + eps)[0] - ev(xa0, xb0, 0.01 - eps)[0]) / (2 * eps)
    np.testing.assert_allclose(out[7][:, 0], Js, atol=1e-7)
    # the plain row plus G (rp - q): the conditioning term alone, from the roll/pitch model written here
    Ra, Rb = xa0[0], xb0[0]
    plain = ev(xa0, xb0, 0.01, np.zeros(4), np.zeros((3, 4)))[0]
    q = [Rotation.from_matrix(R @ dR).as_euler("ZYX")[[2, 1]] for R, dR in ((Ra, ca[1]), (Rb, cb[1]))]
    want = plain + Grp @ (rp - np.concatenate(q))
    np.testing.assert_allclose(out[0], want, atol=1e-12)


def _chain_case(rng, n=4):
    """n frames (each its own keyframe), n - 1 camera rows sharing frames, an AHRS roll/pitch at every frame."""
    xs = [_pose(rng, 0.3 * f) for f in range(n)]
    S = np.radians(0.3) ** 2 * np.eye(2)  # AHRS roll/pitch noise
    rp = [Rotation.from_matrix(x[0]).as_euler("ZYX")[[2, 1]] + rng.normal(0, 0.01, 2) for x in xs]
    rows = []
    for i in range(n - 1):
        A = rng.normal(0, 0.005, (3, 3))
        W = A @ A.T + np.diag([1e-5, 1e-5, 1e-6])  # the fit and the heights: given the true attitude
        Grp = rng.normal(0, 3.0, (3, 4))  # ~ the camera height: metres per radian of tilt
        rows.append((i, i + 1, rng.normal(0, 1, 3), W, Grp, np.concatenate([rp[i], rp[i + 1]])))
    return xs, S, rp, rows


def _row_jac(xs, row, Grp):
    a, b, z, W, _, rpab = row
    I3, z3, Z3 = np.eye(3), np.zeros(3), np.zeros((3, 3))
    (Ra, pa, va), (Rb, pb, vb) = xs[a], xs[b]
    r, Jxa, _, _, Jxb, _, _, _ = M.relative_eval(
        Ra, pa, va, z3, Rb, pb, vb, z3, 0.0, G, 0.0, I3, z3, Z3, 0.0, I3, z3, Z3, z,
        rpab if Grp is not None else np.zeros(4), Grp if Grp is not None else np.zeros((3, 4)),
    )  # fmt: skip
    J = np.zeros((3, 6 * len(xs)))
    J[:, 6 * a : 6 * a + 6] = Jxa
    J[:, 6 * b : 6 * b + 6] = Jxb
    return r, J


def _ahrs_jac(xs, f, rpf):
    """Roll/pitch residual of frame f and its Jacobian on the pose chart (q(R Exp(dtheta)): H_q R)."""
    from auvnav.sensors.attitude import roll_pitch_model

    q, Hq = roll_pitch_model(xs[f][0])
    J = np.zeros((2, 6 * len(xs)))
    J[:, 6 * f : 6 * f + 3] = Hq @ xs[f][0]
    return q - rpf, J


def test_rows_conditioned_on_attitude_are_the_joint_gaussian_of_a_shared_frame_chain():
    """Closed form: rows ``z_i = h_i(x) + G_i (e_i, e_i+1) + w_i`` that share the AHRS errors ``e_f`` of their
    frames, with the AHRS ``y_f = q_f(x) + e_f``, have the joint covariance ``[[W + A S A^T, A S], [S A^T, S]]``
    (``A`` stacking the rows' G blocks; consecutive rows correlated through their common frame). The rows conditioned
    on the graph's attitude (``relative_eval`` with ``G_rp``, covariance ``W``) plus independent AHRS factors give
    the same information matrix and the same Gauss-Newton step as that joint Gaussian; independent rows with the
    marginal covariance ``W + G S G^T`` do not (over-confident along some direction)."""
    rng = np.random.default_rng(3)
    xs, S, rp, rows = _chain_case(rng)
    n = len(xs)
    N = 6 * n
    prior = 1e2 * np.eye(N)  # a weak common prior makes both informations invertible (absolute pose, yaw)
    # the joint Gaussian
    H, y = [], []
    for row in rows:
        r, J = _row_jac(xs, row, None)
        H.append(J)
        y.append(r)
    for f in range(n):
        r, J = _ahrs_jac(xs, f, rp[f])
        H.append(J)
        y.append(r)
    H, y = np.vstack(H), np.concatenate(y)
    m = 3 * len(rows)
    A = np.zeros((m, 2 * n))
    for i, (a, b, _, _, Grp, _) in enumerate(rows):
        A[3 * i : 3 * i + 3, 2 * a : 2 * a + 2] = Grp[:, :2]
        A[3 * i : 3 * i + 3, 2 * b : 2 * b + 2] = Grp[:, 2:]
    Sf = np.kron(np.eye(n), S)
    Wd = np.zeros((m, m))
    for i, row in enumerate(rows):
        Wd[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = row[3]
    Sig = np.block([[Wd + A @ Sf @ A.T, A @ Sf], [Sf @ A.T, Sf]])
    assert np.abs(Sig[0:3, 3:6]).max() > 0  # consecutive rows are correlated through their common frame
    Si = np.linalg.inv(Sig)
    info_joint = H.T @ Si @ H + prior
    step_joint = -np.linalg.solve(info_joint, H.T @ Si @ y)
    # the factors: conditioned rows + independent AHRS
    info_c, grad_c = prior.copy(), np.zeros(N)
    info_m = prior.copy()
    for row in rows:
        r, J = _row_jac(xs, row, row[4])
        Wi = np.linalg.inv(row[3])
        info_c += J.T @ Wi @ J
        grad_c += J.T @ Wi @ r
        _, Jp = _row_jac(xs, row, None)
        info_m += Jp.T @ np.linalg.inv(row[3] + row[4] @ np.kron(np.eye(2), S) @ row[4].T) @ Jp
    for f in range(n):
        r, J = _ahrs_jac(xs, f, rp[f])
        info_c += J.T @ np.linalg.solve(S, J)
        grad_c += J.T @ np.linalg.solve(S, r)
        info_m += J.T @ np.linalg.solve(S, J)
    np.testing.assert_allclose(info_c, info_joint, rtol=1e-8, atol=1e-6 * np.abs(info_joint).max())
    np.testing.assert_allclose(-np.linalg.solve(info_c, grad_c), step_joint, rtol=1e-7, atol=1e-12)
    # the rows taken as independent: their covariance is below the joint one along some direction
    P_joint, P_m = np.linalg.inv(info_joint), np.linalg.inv(info_m)
    L = np.linalg.cholesky(P_joint)
    ratio = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, P_m).T))
    assert ratio.min() < 0.8, ratio  # 0.38 here (and under-confident along others: max 251)
