"""Every measurement Jacobian against central finite differences of the nonlinear model, perturbing the state the
way the filter's error state does (``p + dp``, ``v + dv``, ``Exp(phi) R``, ``bg + dbg``, ``(1 + s)``,
``R_bd Exp(mu)``). The models are the compiled ones of each sensor's module, the very functions the filter kernel
calls (one copy of each); their values are checked against the simulator's vectorised models too."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion import _kernel as K
from auvnav.ins import exp_so3
from auvnav.sensors import attitude, depth, depth_of_sensor, dvl, dvl_velocity, heading, heading_of, relative
from auvnav.sensors._so3 import exp_so3 as exp_compiled
from auvnav.sensors._so3 import wrap_angle, yaw_jacobian


def _c(f):
    """``f`` with its array arguments made C-contiguous float64 (one compiled signature, as in the kernel)."""

    def g(*args):
        return f(*(np.ascontiguousarray(a, dtype=np.float64) if isinstance(a, np.ndarray) else a for a in args))

    return g


dvl_model = _c(dvl.dvl_model)
depth_model = _c(depth.depth_model)
compass_model = _c(heading.compass_model)
heading_model = _c(heading.heading_model)
roll_pitch_model = _c(attitude.roll_pitch_model)
relative_motion_model = _c(relative.relative_motion_model)

EPS = 1e-6


def _fd(f, x0, eps=EPS):
    """Central-difference Jacobian of f at x0 (perturbing each component of a 3-vector)."""
    cols = []
    for i in range(len(x0)):
        d = np.zeros(len(x0))
        d[i] = eps
        cols.append((np.atleast_1d(f(x0 + d)) - np.atleast_1d(f(x0 - d))) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.fixture(params=[0, 1, 2])
def state(request):
    rng = np.random.default_rng(request.param)
    R = Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.6)]).as_matrix()
    return {
        "p": rng.normal(0, 10, 3),
        "v": rng.normal(0, 1, 3),
        "R": R,
        "w": rng.normal(0, 0.2, 3),
        "r": rng.normal(0, 0.5, 3),
        "Rbd": Rotation.from_euler("ZYX", rng.normal(0, 0.8, 3)).as_matrix(),
        "s": rng.normal(0, 0.01),
        "rng": rng,
    }


def test_dvl_jacobians(state):
    v, R, w, r, Rbd, s = state["v"], state["R"], state["w"], state["r"], state["Rbd"], state["s"]

    def h(v_=v, R_=R, w_=w, Rbd_=Rbd, s_=s):
        return dvl_model(v_, R_, w_, r, Rbd_, s_)[0]

    z, Hv, Ha, Hbg, Hs, Hmu = dvl_model(v, R, w, r, Rbd, s)
    # the reference model of auvnav.sensors (used by the simulator) agrees
    ref = (1 + s) * dvl_velocity(v, Rotation.from_matrix(R), w, r, Rotation.from_matrix(Rbd))
    assert np.allclose(z, ref, atol=1e-12)
    assert np.allclose(Hv, _fd(lambda x: h(v_=v + x), np.zeros(3)), atol=1e-7)
    assert np.allclose(Ha, _fd(lambda x: h(R_=exp_so3(x) @ R), np.zeros(3)), atol=1e-7)
    assert np.allclose(Hbg, _fd(lambda x: h(w_=w - x), np.zeros(3)), atol=1e-7)
    assert np.allclose(Hs, _fd(lambda x: h(s_=s + x[0]), np.zeros(1))[:, 0], atol=1e-7)
    assert np.allclose(Hmu, _fd(lambda x: h(Rbd_=Rbd @ exp_so3(x)), np.zeros(3)), atol=1e-7)


def test_depth_jacobians(state):
    p, R, r = state["p"], state["R"], state["r"]
    z, Hp, Ha = depth_model(p, R, r)
    assert z == pytest.approx(float(depth_of_sensor(p, Rotation.from_matrix(R), r)))
    assert np.allclose(Hp, _fd(lambda x: depth_model(p + x, R, r)[0], np.zeros(3))[0], atol=1e-7)
    assert np.allclose(Ha, _fd(lambda x: depth_model(p, exp_so3(x) @ R, r)[0], np.zeros(3))[0], atol=1e-7)


def test_heading_and_roll_pitch_jacobians(state):
    R = state["R"]
    z, Ha = heading_model(R, 0.1)
    assert z == pytest.approx(float(heading_of(Rotation.from_matrix(R))) + 0.1)
    fd = _fd(lambda x: np.unwrap([heading_model(R, 0.1)[0], heading_model(exp_so3(x) @ R, 0.1)[0]])[1], np.zeros(3))
    assert np.allclose(Ha, fd[0], atol=1e-6)
    assert np.array_equal(_c(yaw_jacobian)(R), Ha)
    rp, H = roll_pitch_model(R)
    assert np.allclose(rp, Rotation.from_matrix(R).as_euler("ZYX")[::-1][:2])
    assert np.allclose(H, _fd(lambda x: roll_pitch_model(exp_so3(x) @ R)[0], np.zeros(3)), atol=1e-6)


def test_compass_deviation_jacobians(state):
    """The deviation model is the simulator's (Bowditch's B, C, D, E), its Jacobians are the finite differences,
    and with no deviation it is the plain heading model."""
    from auvnav.sim.nav import compass_deviation

    R = state["R"]
    coeffs = state["rng"].normal(0, np.deg2rad(2.0), 4)
    z, Ha, Hd = compass_model(R, 0.1, coeffs)
    yaw = float(heading_of(Rotation.from_matrix(R)))
    assert z == pytest.approx(yaw + 0.1 + float(compass_deviation(np.array([yaw]), tuple(np.rad2deg(coeffs)))[0]))

    def h(phi=np.zeros(3), c=coeffs):
        return compass_model(exp_so3(phi) @ R, 0.1, c)[0]

    fd = _fd(lambda x: np.unwrap([z, h(phi=x)])[1], np.zeros(3))
    assert np.allclose(Ha, fd[0], atol=1e-6)
    d = np.zeros(4)
    for i in range(4):
        d[:] = 0.0
        d[i] = EPS
        assert Hd[i] == pytest.approx((h(c=coeffs + d) - h(c=coeffs - d)) / (2 * EPS), abs=1e-7)
    # no deviation: the plain heading model
    z0, Ha0, _ = compass_model(R, 0.0, np.zeros(4))
    assert z0 == pytest.approx(heading_model(R, 0.0)[0]) and np.allclose(Ha0, heading_model(R, 0.0)[1])


def test_relative_motion_jacobians(state):
    rng = state["rng"]
    p0, R0 = state["p"], state["R"]
    p1 = p0 + rng.normal(0, 3, 3)
    R1 = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix() @ R0
    h, H0p, H0a, H1p, H1a = relative_motion_model(p0, R0, p1, R1)
    psi0 = np.arctan2(R0[1, 0], R0[0, 0])
    c, s = np.cos(psi0), np.sin(psi0)
    d = (p1 - p0)[:2]
    assert np.allclose(h[:2], [c * d[0] + s * d[1], -s * d[0] + c * d[1]])

    def f(p0_=p0, R0_=R0, p1_=p1, R1_=R1):
        return relative_motion_model(p0_, R0_, p1_, R1_)[0]

    assert np.allclose(H0p, _fd(lambda x: f(p0_=p0 + x), np.zeros(3)), atol=1e-7)
    assert np.allclose(H1p, _fd(lambda x: f(p1_=p1 + x), np.zeros(3)), atol=1e-7)
    assert np.allclose(H0a, _fd(lambda x: f(R0_=exp_so3(x) @ R0), np.zeros(3)), atol=1e-6)
    assert np.allclose(H1a, _fd(lambda x: f(R1_=exp_so3(x) @ R1), np.zeros(3)), atol=1e-6)


def test_kernel_exp_matches_rodrigues():
    rng = np.random.default_rng(0)
    for phi in (rng.normal(0, 1, 3), np.array([1e-9, -2e-9, 0.0]), np.zeros(3)):
        assert np.allclose(exp_compiled(phi), Rotation.from_rotvec(phi).as_matrix(), atol=1e-14)
        assert np.allclose(exp_so3(phi), Rotation.from_rotvec(phi).as_matrix(), atol=1e-14)


def test_factored_joseph_update_equals_the_explicit_joseph_form_with_clones():
    """The O(n^2 m) evaluation equals (I - KH) P (I - KH)^T + K R K^T on a large augmented state (many clones)."""
    rng = np.random.default_rng(7)
    n, m = 23 + 6 * 20, 3
    A = rng.normal(size=(n, n))
    P = A @ A.T / n + np.eye(n)
    H = np.zeros((m, n))
    H[:, :9] = rng.normal(size=(m, 9))
    H[:, 40:46] = rng.normal(size=(m, 6))  # a clone's columns
    Rm = np.diag([0.3, 0.2, 0.1])
    r = rng.normal(size=m)
    st, _, dx, Pn = K._update(P, H, r, Rm, 1e9, True)
    S = H @ P @ H.T + Rm
    Kg = np.linalg.solve(S, H @ P).T
    IKH = np.eye(n) - Kg @ H
    assert st == K.ST_OK
    assert np.allclose(Pn, IKH @ P @ IKH.T + Kg @ Rm @ Kg.T, atol=1e-12, rtol=1e-10)
    assert np.array_equal(Pn, Pn.T)
    assert np.allclose(dx, Kg @ r)


def test_joseph_update_matches_the_textbook_update():
    """The kernel's Joseph-form update equals P - K H P for the optimal gain, and its NIS is r' S^-1 r."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    P = A @ A.T + 6 * np.eye(6)
    H = rng.normal(size=(2, 6))
    Rm = np.diag([0.5, 0.2])
    r = rng.normal(size=2)
    st, nis, dx, Pn = K._update(P, H, r, Rm, 1e9, True)
    S = H @ P @ H.T + Rm
    Kg = P @ H.T @ np.linalg.inv(S)
    assert st == K.ST_OK
    assert nis == pytest.approx(r @ np.linalg.solve(S, r))
    assert np.allclose(dx, Kg @ r)
    assert np.allclose(Pn, P - Kg @ H @ P)
    st, nis2, dx, Pn = K._update(P, H, r, Rm, nis * 0.5, True)
    assert st == K.ST_GATE and np.array_equal(Pn, P) and not dx.any()


def test_wrap_angle_is_the_representative_in_minus_pi_to_pi():
    a = np.array([-7.0, -np.pi, -1.0, 0.0, 1.0, np.pi - 1e-12, np.pi, 4.0, 20.0])
    w = np.array([wrap_angle(x) for x in a])
    assert np.all((w >= -np.pi) & (w < np.pi))
    assert np.allclose(np.round((a - w) / (2 * np.pi)), (a - w) / (2 * np.pi), atol=1e-12)
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)
