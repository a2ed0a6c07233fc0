"""The graph's seabed (``GraphConfig.floor_heights``): floor depth variables, altimeter factors, camera heights.

Checked: the altimeter and camera-depth models' Jacobians against central differences on the keyframe variables;
on a planted flat floor with white altimeter noise, the graph's camera heights against the truth beat the front
end's per-frame 5 s fits by about the square root of the samples' ratio (closed form: one floor for the mission's
samples against a window's), and the rows' height error leaves their displacements; a floor object (short ranges)
is down-weighted by the altimeter kernel; rows without ``height`` and missions without an altimeter are unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion.graph import _models as M
from auvnav.geometry import interp_rotations, interp_vectors
from auvnav.types import AltimeterSamples, AttitudeSamples, RelativeMotions
from auvnav.types.mission import AltimeterSpec, CameraSpec
from auvnav.types.streams import pad_height_terms

G = np.array([0.0, 0.0, 9.81])


def _state(rng):
    Rk = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).as_matrix()
    pk, vk, ba = rng.normal(0, 1, 3), rng.normal(0, 0.5, 3), rng.normal(0, 1e-3, 3)
    return Rk, pk + np.array([0, 0, 5.0]), vk, ba


def _perturbed(Rk, pk, vk, ba, d):
    """The keyframe variables moved by d (12,): GTSAM's Pose3 chart (R Exp(dtheta), p + R dt), v, b_a additive."""
    return Rk @ Rotation.from_rotvec(d[:3]).as_matrix(), pk + Rk @ d[3:6], vk + d[6:9], ba + d[9:12]


def _numeric(f, x0, n, eps=1e-6):
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * eps))
    return np.array(cols).T


@pytest.mark.parametrize("kind", [M.KERNEL_NONE, M.KERNEL_CAUCHY])
def test_altimeter_jacobian_against_central_differences(kind):
    rng = np.random.default_rng(3)
    Rk, pk, vk, ba = _state(rng)
    n = 4
    tau = np.array([0.0, 0.1, 0.25, 0.4])
    dR = np.array([Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix() for _ in range(n)])
    dp = rng.normal(0, 0.2, (n, 3))
    Jpa = rng.normal(0, 0.05, (n, 3, 3))
    wf = np.array([0.0, 0.2, 0.6, 0.9])
    r_ba = np.array([0.4, 0.1, 0.25])
    e_b = Rotation.from_euler("xy", [0.05, -0.1]).apply([0.0, 0.0, 1.0])
    z = np.full(n, 2.0) + rng.normal(0, 0.3, n)  # some samples several sigmas off (the kernel's own Jacobian)
    f0, f1 = 7.3, 7.4

    def r_of(x):
        R, p, v, b = _perturbed(Rk, pk, vk, ba, x[:12])
        return M.altimeter_eval(R, p, v, b, G, kind, 3.0, tau, dR, dp, Jpa, wf, z, 0.02, r_ba, e_b,
                                f0 + x[12], f1 + x[13], 0, n)[0]  # fmt: skip

    r, J, norm = M.altimeter_eval(Rk, pk, vk, ba, G, kind, 3.0, tau, dR, dp, Jpa, wf, z, 0.02, r_ba, e_b, f0, f1, 0, n)
    Jn = _numeric(r_of, np.zeros(14), 14)
    np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-6 * np.abs(Jn).max())
    # the prediction itself: the range along the beam from the transducer to the level floor
    Rt = Rk @ dR[1]
    pt = pk + vk * tau[1] + 0.5 * G * tau[1] ** 2 + Rk @ (dp[1] + Jpa[1] @ ba)
    q, u = pt + Rt @ r_ba, Rt @ e_b
    h = ((1 - wf[1]) * f0 + wf[1] * f1 - q[2]) / u[2]
    np.testing.assert_allclose(norm[1], abs(h - z[1]) / 0.02, rtol=1e-10)
    np.testing.assert_allclose((q + h * u)[2], (1 - wf[1]) * f0 + wf[1] * f1, atol=1e-12)


def test_point_depth_jacobian_against_central_differences():
    rng = np.random.default_rng(4)
    Rk, pk, vk, ba = _state(rng)
    dR = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix()
    dp, Jpa, r_b = rng.normal(0, 0.2, 3), rng.normal(0, 0.05, (3, 3)), np.array([0.6, -0.1, 0.2])

    def z_of(x):
        R, p, v, b = _perturbed(Rk, pk, vk, ba, x)
        return np.array([M.point_depth_eval(R, p, v, b, G, 0.3, dR, dp, Jpa, r_b)[0]])

    z, J = M.point_depth_eval(Rk, pk, vk, ba, G, 0.3, dR, dp, Jpa, r_b)
    np.testing.assert_allclose(J[None, :], _numeric(z_of, np.zeros(12), 12), rtol=1e-6, atol=1e-9)
    pt = pk + vk * 0.3 + 0.5 * G * 0.09 + Rk @ (dp + Jpa @ ba)
    assert z == pytest.approx((pt + Rk @ dR @ r_b)[2], abs=1e-12)


FLOOR = 8.0  # the planted floor's depth, m (the vehicle at 4-6 m)
R_BA = np.array([0.4, 0.0, 0.25])  # the altimeter's lever arm, beam straight down
R_BC = np.array([0.6, 0.0, 0.2])  # the camera's
SIG_ALT = 0.02


def _ranges(truth, t, floor):
    """Exact altimeter ranges at ``t`` to the floor depth ``floor(x)`` (m) from the truth, beam along body z."""
    p = interp_vectors(truth.t, truth.pos_n, t)
    R = interp_rotations(truth.t, truth.att, t)
    q, u = p + R.apply(R_BA), R.apply([0.0, 0.0, 1.0])
    return (floor(q[:, 0]) - q[:, 2]) / u[:, 2], p, R


def _planted(duration=60.0, seed=2, floor=lambda x: np.full(np.shape(x), FLOOR), box=None):
    """``make_bundle`` with a 5 Hz altimeter (white noise ``SIG_ALT``; ``box``: (t0, t1, height) of an object
    under the beam) and camera rows every 0.5 s made from the truth, each moved by its front-end heights' error
    (the front end's own height fits, ``camera_heights``) through a scale-like height Jacobian."""
    from auvnav.vision.egomotion import body_heights, camera_heights, floor_height_cov, robust_floor_fit
    from test_fusion_truth import make_bundle

    b = make_bundle(duration, seed=seed)
    rng = np.random.default_rng(seed + 100)
    ta = np.arange(0.05, duration - 0.05, 0.2)
    rng_true, _, _ = _ranges(b.truth, ta, floor)
    z = rng_true + rng.normal(0, SIG_ALT, ta.size)
    if box is not None:
        z = np.where((ta > box[0]) & (ta < box[1]), z - box[2], z)
    alt = AltimeterSamples(ta, z)
    am = AltimeterSpec(rate_hz=5.0, sigma_m=SIG_ALT, mount={"lever_arm_m": tuple(R_BA)})
    cam = CameraSpec(mount={"lever_arm_m": tuple(R_BC)})
    meta = b.meta.model_copy(update={"altimeter": am, "camera": cam})
    b = dataclasses.replace(b, meta=meta, altimeter=alt)
    ahrs = AttitudeSamples(b.truth.t, np.ascontiguousarray(b.truth.att.as_euler("ZYX")[:, ::-1]))  # roll, pitch, yaw
    tc = np.arange(5.0, duration - 5.0, 0.5)
    hf = camera_heights(tc, altimeter=alt, attitude=ahrs, altimeter_mount=am.mount, r_bc=R_BC, altitude_sigma_m=SIG_ALT)
    # the true camera heights: the floor below less the camera's depth
    p = interp_vectors(b.truth.t, b.truth.pos_n, tc)
    R = interp_rotations(b.truth.t, b.truth.att, tc)
    h_true = floor(p[:, 0]) - (p + R.apply(R_BC))[:, 2]
    at, hb = body_heights(alt, ahrs, am.mount)
    fits = [robust_floor_fit(at, hb, t, window_s=5.0, sigma_m=SIG_ALT) for t in tc]
    y = R.as_euler("ZYX")[:, 0]
    rows = dict(d=[], c=[], g=[], t=[], w=[])
    for i in range(tc.size - 1):
        dxy = p[i + 1, :2] - p[i, :2]
        c, s = np.cos(y[i]), np.sin(y[i])
        d = np.array([c * dxy[0] + s * dxy[1], -s * dxy[0] + c * dxy[1], np.angle(np.exp(1j * (y[i + 1] - y[i])))])
        Gh = np.array([[d[0], d[0]], [d[1], d[1]], [0.0, 0.0]]) / (h_true[i] + h_true[i + 1])
        W = np.diag([1e-3, 1e-3, np.deg2rad(0.05)]) ** 2
        S = floor_height_cov(fits[i], fits[i + 1])
        rows["d"].append(d + Gh @ (hf[i : i + 2] - h_true[i : i + 2]) + rng.multivariate_normal(np.zeros(3), W))
        rows["c"].append(W + Gh @ S @ Gh.T)
        rows["g"].append(Gh)
        a, bb = fits[i], fits[i + 1]
        rows["t"].append((at[a.index], at[bb.index]))
        rows["w"].append((a.sigma_m * a.weight, bb.sigma_m * bb.weight))
    m = tc.size - 1
    hj, ht, hw = pad_height_terms(rows["g"], rows["t"], rows["w"])
    cg = np.array(rows["c"])
    rel = RelativeMotions(tc[:-1], tc[1:], np.array(rows["d"]), cg, "camera", rp_assumed=np.zeros((m, 4)),
                          rp_jacobian=np.zeros((m, 3, 4)), cov_given_rp=cg, height_jacobian=hj, height_t=ht,
                          height_w=hw, height=np.column_stack([hf[:-1], hf[1:]]))  # fmt: skip
    return b, rel, tc, hf, h_true


def _graph_heights(res, tc):
    """The graph's camera heights at ``tc``: its floor depth less the camera's depth at its keyframes."""
    tr = res.trajectory
    cz = tr.pos_n[:, 2] + tr.att.apply(R_BC)[:, 2]
    return np.interp(tc, tr.t, res.options["floor_depth"] - cz)


@pytest.mark.slow
def test_flat_floor_heights_beat_the_per_frame_fit_by_sqrt_n():
    """A flat floor, white altimeter noise: the graph's one floor depth averages every sample (about 270 here),
    the front end's 5 s fits about 25 each, so the graph's camera heights are about sqrt(270 / 25) = 3.3x closer
    to the truth (its error: the floor's, common to all frames, and the vehicle's depth, which the depth sensor
    and the IMU hold to a few mm). The front end's errors pass into the rows; on the graph's heights they leave."""
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph

    b, rel, tc, hf, h_true = _planted()
    cfg = FusionConfig()
    on = run_graph(b, cfg, relative=[rel], graph=GraphConfig(floor_heights=True, floor_sigma_m_per_sqrt_m=0.0))
    e_front = hf - h_true
    e_graph = _graph_heights(on, tc) - h_true
    n_all = on.report.factors["altimeter"].t.size
    # the front end's fit error is its declared sigma (sanity), the graph's about sigma / sqrt(all samples)
    rms_f = float(np.sqrt(np.mean(e_front**2)))
    rms_g = float(np.sqrt(np.mean(e_graph**2)))
    assert 0.6 * SIG_ALT / 5.0 < rms_f < 1.6 * SIG_ALT / 5.0 * 1.3, rms_f  # a parabola through ~25 samples
    assert rms_g < 3.0 * SIG_ALT / np.sqrt(n_all) + 2e-3, (rms_g, n_all)
    assert rms_g < rms_f / 2.0, (rms_g, rms_f)
    assert on.report.downweighted.get("altimeter", 0) == 0
    # with the floor off the graph has no altimeter factor and no floor option
    off = run_graph(b, cfg, relative=[rel], graph=GraphConfig())
    assert "altimeter" not in off.report.factors and "floor_depth" not in off.options
    # rows without their heights: the floor is not built (nothing to condition), the graph as with it off
    bare = dataclasses.replace(rel, height=None)
    same = run_graph(b, cfg, relative=[bare], graph=GraphConfig(floor_heights=True))
    np.testing.assert_allclose(same.trajectory.pos_n, off.trajectory.pos_n, atol=1e-9)


@pytest.mark.slow
def test_sloped_floor_random_walk_follows_and_a_box_is_down_weighted():
    """A floor sloping 2 % along x and a 0.5 m box under the beam for 3 s: with the random walk (1 cm per sqrt(m))
    the graph's heights follow the slope, closer to the truth than the front end's fits; the box's samples (25
    sigmas short) are the altimeter factors the kernel down-weights."""
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import GraphConfig, run_graph

    slope = 0.02

    def floor(x):
        return FLOOR + slope * (np.asarray(x) - 20.0)

    b, rel, tc, hf, h_true = _planted(floor=floor, box=(30.0, 33.0, 0.5))
    res = run_graph(b, FusionConfig(), relative=[rel], graph=GraphConfig(floor_heights=True))
    rep = res.report.factors["altimeter"]
    inbox = (rep.t > 30.0) & (rep.t < 33.0)
    assert rep.downweighted(0.5)[inbox].mean() > 0.9 and rep.downweighted(0.5)[~inbox].mean() < 0.02
    far = np.abs(tc - 31.5) > 4.0  # the front end's fits near the box have their own (robust) trouble
    e_graph = (_graph_heights(res, tc) - h_true)[far]
    e_front = (hf - h_true)[far]
    assert np.sqrt(np.mean(e_graph**2)) < np.sqrt(np.mean(e_front**2)), (e_graph.std(), e_front.std())
    # a flat floor model on the sloped floor cannot follow it: its heights are off by the slope's excursion
    flat = run_graph(b, FusionConfig(), relative=[rel],
                     graph=GraphConfig(floor_heights=True, floor_sigma_m_per_sqrt_m=0.0))  # fmt: skip
    e_flat = (_graph_heights(flat, tc) - h_true)[far]
    assert np.sqrt(np.mean(e_flat**2)) > 3 * np.sqrt(np.mean(e_graph**2))
