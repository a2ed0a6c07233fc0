"""The graph's aiding factors (:mod:`auvnav.fusion.graph._models`) against closed forms and a pinned mission.

* Residuals: each DVL, depth, compass and roll/pitch row equals the measurement model written here from scratch
  with scipy rotations (the keyframe state propagated by the IMU increments of the factor's docstring).
* Jacobians: central differences on the keyframe variables (GTSAM's Pose3 chart), with DVL scale and misalignment.
* Whole graph: a 30 s IMU + DVL (one partial lock) + depth + compass + AHRS mission with compass deviation and
  depth offset solved and compared with ``tests/data/graph_pin.npz``, written by the graph before its aiding
  factors called the compiled models of :mod:`auvnav.sensors` (the refactor keeps the results).
  Regenerate on purpose only: ``PYTHONPATH=src python tests/test_fusion_graph_models.py --regen``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.fusion.graph import _models as M
from auvnav.types import AttitudeSamples, AttitudeSpec, DvlSamples
from test_fusion_truth import make_bundle

PIN = Path(__file__).resolve().parent / "data" / "graph_pin.npz"
G = np.array([0.0, 0.0, 9.81])


def _rot(rng):
    return Rotation.from_rotvec(rng.normal(0, 0.4, 3)).as_matrix()


def _case(rng, n=3):
    c = {
        "v_tau": rng.uniform(0, 0.8, n), "v_dR": np.stack([_rot(rng) for _ in range(n)]),
        "v_dv": rng.normal(0, 0.3, (n, 3)), "v_Jva": rng.normal(0, 0.3, (n, 3, 3)), "v_w": rng.normal(0, 0.2, (n, 3)),
        "v_z": rng.normal(0, 1, (n, 3)), "v_valid": np.array([[1, 1, 1], [1, 0, 1], [0, 1, 1]], bool)[:n],
        "v_sig": None, "r_bd": np.array([0.3, -0.1, 0.2]), "R_bd": _rot(rng),
        "d_tau": rng.uniform(0, 0.8, n), "d_dR": np.stack([_rot(rng) for _ in range(n)]),
        "d_dp": rng.normal(0, 0.3, (n, 3)), "d_Jpa": rng.normal(0, 0.3, (n, 3, 3)), "d_z": rng.normal(0, 3, n),
        "r_dep": np.array([-0.2, 0.1, 0.4]),
        "h_dR": np.stack([_rot(rng) for _ in range(n)]), "h_z": rng.uniform(-3, 3, n),
        "q_dR": np.stack([_rot(rng) for _ in range(n)]), "q_z": rng.normal(0, 0.3, (n, 2)),
    }  # fmt: skip
    c["v_sig"] = 0.01 + 0.002 * np.linalg.norm(c["v_z"], axis=1)  # each sample's noise (dvl_sample_sigma)
    return c


def _state(rng):
    return {
        "R": Rotation.from_euler("ZYX", [1.0, 0.2, -0.3]).as_matrix(),
        "p": rng.normal(0, 3, 3),
        "v": rng.normal(0, 1, 3),
        "ba": rng.normal(0, 0.01, 3),
        "bg": rng.normal(0, 0.001, 3),
        "dev": rng.normal(0, 0.02, 4),
        "db": rng.normal(0, 0.05, 1),
        "dvl": np.array([0.003, 0.01, -0.02, 0.015]),  # DVL scale, misalignment (rad)
    }


def _eval(c, s, kind=M.KERNEL_NONE, kwid=3.0):
    n = c["v_tau"].size
    m = int(c["v_valid"].sum()) + 4 * n
    return M.aiding_eval(
        s["R"], s["p"], s["v"], s["ba"], s["bg"], s["dev"], s["db"], s["dvl"], G, kind, np.full(4, kwid),
        c["v_tau"], c["v_dR"], c["v_dv"], c["v_Jva"], c["v_w"], c["v_z"], c["v_valid"], c["v_sig"], c["r_bd"],
        c["R_bd"], 0, n, c["d_tau"], c["d_dR"], c["d_dp"], c["d_Jpa"], c["d_z"], 0.05, c["r_dep"], 0, n,
        c["h_dR"], c["h_z"], 0.02, 0, n, c["q_dR"], c["q_z"], 0.01, 0, n, m,
    )  # fmt: skip


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _reference(c, s):
    """The whitened residuals written from the models' definitions (no kernel), in the factor's row order."""
    out = []
    Rk, pk, vk, ba, bg = s["R"], s["p"], s["v"], s["ba"], s["bg"]
    k = 1.0 + s["dvl"][0]
    R_bd = c["R_bd"] @ Rotation.from_rotvec(s["dvl"][1:]).as_matrix()
    for j in range(c["v_tau"].size):
        Rt = Rk @ c["v_dR"][j]
        vt = vk + G * c["v_tau"][j] + Rk @ (c["v_dv"][j] + c["v_Jva"][j] @ ba)
        vd = k * R_bd.T @ (Rt.T @ vt + np.cross(c["v_w"][j] - bg, c["r_bd"]))
        sig = 0.01 + 0.002 * np.linalg.norm(c["v_z"][j])
        out += [(vd[a] - c["v_z"][j, a]) / sig for a in range(3) if c["v_valid"][j, a]]
    for j in range(c["d_tau"].size):
        tau = c["d_tau"][j]
        Rt = Rk @ c["d_dR"][j]
        pt = pk + vk * tau + 0.5 * G * tau**2 + Rk @ (c["d_dp"][j] + c["d_Jpa"][j] @ ba)
        out.append((pt[2] + (Rt @ c["r_dep"])[2] + s["db"][0] - c["d_z"][j]) / 0.05)
    for j in range(c["h_z"].size):
        psi = Rotation.from_matrix(Rk @ c["h_dR"][j]).as_euler("ZYX")[0]
        B, C, D, E = s["dev"]
        h = psi + B * np.sin(psi) + C * np.cos(psi) + D * np.sin(2 * psi) + E * np.cos(2 * psi)
        out.append(_wrap(h - c["h_z"][j]) / 0.02)
    for j in range(c["q_z"].shape[0]):
        _, pitch, roll = Rotation.from_matrix(Rk @ c["q_dR"][j]).as_euler("ZYX")
        out += [_wrap(roll - c["q_z"][j, 0]) / 0.01, _wrap(pitch - c["q_z"][j, 1]) / 0.01]
    return np.array(out)


def _perturb(s, i, eps):
    """State moved along the i-th of the 24 tangent directions (GTSAM's Pose3 chart for the pose)."""
    s = {k: np.array(v, dtype=float, copy=True) for k, v in s.items()}
    d = np.zeros(24)
    d[i] = eps
    pose = gtsam.Pose3(gtsam.Rot3(s["R"]), s["p"]).retract(d[:6])
    s["R"], s["p"] = pose.rotation().matrix(), pose.translation()
    s["v"] = s["v"] + d[6:9]
    s["ba"] = s["ba"] + d[9:12]
    s["bg"] = s["bg"] + d[12:15]
    s["dev"] = s["dev"] + d[15:19]
    s["db"] = s["db"] + d[19:20]
    s["dvl"] = s["dvl"] + d[20:24]
    return s


def test_aiding_residuals_match_the_measurement_models():
    """Every row is ``(h(x) - z) / sigma`` of its sensor at the state predicted from the keyframe."""
    rng = np.random.default_rng(11)
    c, s = _case(rng), _state(rng)
    r, _, blk, bn = _eval(c, s)
    np.testing.assert_allclose(r, _reference(c, s), rtol=1e-12, atol=1e-10)
    assert [int(b[0]) for b in blk] == [M.BLOCK_DVL] * 3 + [M.BLOCK_DEPTH] * 3 + [M.BLOCK_HEADING] * 3 + [
        M.BLOCK_ATT
    ] * 3
    assert [int(b[2]) for b in blk] == [3, 2, 2] + [1] * 6 + [2] * 3
    np.testing.assert_allclose(bn[:3], [np.linalg.norm(r[0:3]), np.linalg.norm(r[3:5]), np.linalg.norm(r[5:7])])


@pytest.mark.parametrize(("kind", "kwid"), [(M.KERNEL_NONE, 3.0), (M.KERNEL_HUBER, 1.0), (M.KERNEL_CAUCHY, 1.0)])
def test_aiding_jacobian_with_dvl_calibration_matches_central_differences(kind, kwid):
    """All 24 columns (pose, velocity, biases, deviation, depth offset, DVL scale and misalignment)."""
    rng = np.random.default_rng(13)
    c, s = _case(rng), _state(rng)
    r, J, _, bn = _eval(c, s, kind, kwid)
    assert (bn > kwid).sum() > 5
    eps = 1e-6
    Jn = np.stack(
        [(_eval(c, _perturb(s, i, eps), kind, kwid)[0] - _eval(c, _perturb(s, i, -eps), kind, kwid)[0]) / (2 * eps)
         for i in range(24)],
        axis=1,
    )  # fmt: skip
    np.testing.assert_allclose(J[:, :24], Jn, rtol=1e-5, atol=1e-5 * np.abs(Jn).max())
    assert np.abs(J[: int(c["v_valid"].sum()), 20:24]).min() > 0  # the DVL rows see scale and misalignment
    assert not J[int(c["v_valid"].sum()) :, 20:24].any()


def pin_mission():
    """30 s mission: IMU, DVL (one stretch of a lost beam), depth, compass and AHRS roll/pitch."""
    b = make_bundle(30.0, seed=4)
    tr = b.truth
    rng = np.random.default_rng(40)
    ta = np.arange(0.011, 30.0 - 1e-6, 0.1)
    ypr = tr.att[np.round(ta * 200).astype(int)].as_euler("ZYX")
    rpy = np.column_stack([ypr[:, 2], ypr[:, 1], np.full(ta.size, np.nan)])
    rpy = rpy + rng.normal(0, 0.2 * np.pi / 180, rpy.shape)
    valid = b.dvl.valid.copy()
    valid[40:60, 1] = False
    meta = b.meta.model_copy(update={"attitude": AttitudeSpec(rate_hz=10.0, sigma_deg=0.2)})
    return dataclasses.replace(
        b, meta=meta, attitude=AttitudeSamples(ta, rpy), dvl=DvlSamples(b.dvl.t, b.dvl.vel_d, valid)
    )


def pin_run():
    cfg = FusionConfig(estimate_compass_deviation=True, estimate_depth_bias=True)
    # the kernel widths on the whitened norm as when the pin was made (kernel_width_per_dof is tested on its own)
    res = run_graph(pin_mission(), cfg, graph=GraphConfig(keyframe_s=1.0, kernel_width_per_dof=False))
    tr = res.trajectory
    out = {
        "pos": tr.pos_n, "att": tr.att.as_rotvec(), "vel": tr.vel_n, "pos_cov": tr.pos_cov_n,
        "vel_cov": tr.vel_cov_n, "att_cov": tr.att_cov, "ba": res.accel_bias_b, "bg": res.gyro_bias_b,
        "dev": res.options["compass_deviation"][-1], "db": res.options["depth_bias"][-1:],
        "error": np.array([res.report.error_initial, res.report.error_final]),
    }  # fmt: skip
    for s, rep in res.report.factors.items():
        out[f"norm_{s}"] = rep.norm
    return out


def test_graph_results_are_the_pinned_ones():
    """The whole solution (path, attitude, velocity, biases, calibration, marginals, residuals) is the one pinned."""
    pin = np.load(PIN)
    got = pin_run()
    assert set(got) == set(pin.files)
    for key in ("pos", "vel", "att", "ba", "bg", "dev", "db"):
        np.testing.assert_allclose(got[key], pin[key], rtol=0, atol=1e-7, err_msg=key)
    for key in ("pos_cov", "vel_cov", "att_cov", "error"):
        np.testing.assert_allclose(got[key], pin[key], rtol=1e-6, atol=1e-7 * np.abs(pin[key]).max(), err_msg=key)
    # the whitened residual norms to 1e-7: the aiding streams' IMU increments come from one preintegration pass
    # (``smoother.increments_at``), whose intervals are also split at the other streams' times; that moves the
    # interval model's higher-order terms, and 4 of the 300 depth norms by 4-8e-8 (the path and marginals above
    # do not move beyond their own bounds)
    for key in (k for k in pin.files if k.startswith("norm_")):
        np.testing.assert_allclose(got[key], pin[key], rtol=1e-6, atol=1e-7, err_msg=key)


if __name__ == "__main__" and "--regen" in sys.argv:
    PIN.parent.mkdir(exist_ok=True)
    np.savez_compressed(PIN, **pin_run())


@pytest.mark.slow
def test_stpere_graph_marginals_hold_the_gps():
    """St Pere whole log (MTi + DVL + depth): the graph's marginals exist (GTSAM's single-variable route fails
    there; the joint (x_k, v_k) route does not) and the DGPS fixes, never used, lie inside the graph's 95 %
    horizontal ellipse (its covariance plus the GPS noise from the data) as for the ESKF's check."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from auvnav.fusion.mounting import ahrs_yaw_mounting, remount_ahrs
    from auvnav.io.stpere import read_stpere
    from bench_realdata import ellipse_share, gps_noise
    from conftest import shared_data

    raw, _ = read_stpere(shared_data("stpere_marina"))
    veh = remount_ahrs(raw, ahrs_yaw_mounting(raw), heading_sigma_deg=1.0)
    tr = run_graph(veh, FusionConfig(init_from_truth=False)).trajectory
    assert tr.pos_cov_n is not None and np.all(np.linalg.eigvalsh(tr.pos_cov_n) > 0)
    assert ellipse_share(tr, veh.reference, gps_noise(veh.reference)) >= 0.95


def test_graph_recovers_a_planted_dvl_scale_and_misalignment():
    """IMU + DVL + depth + compass with position fixes every 2 s (0.05 m): the DVL readings planted with a scale
    of 1 +- 1 % and a mounting misalignment of +-(0.5, -0.5, 1) deg are recovered by the graph's DVL variables
    (``estimate_dvl_scale`` / ``estimate_dvl_misalignment``): the gain (estimate(+) - estimate(-)) / (2 planted)
    is near 1 for the scale and the yaw, and each estimate is near its planted value."""
    from auvnav.fusion.layout import dvl_scale_prior
    from auvnav.geometry import interp_vectors
    from auvnav.types import PositionFixes, PositionSpec

    b = make_bundle(60.0, seed=5)
    tf = np.arange(1.0, 59.0, 2.0)
    rng = np.random.default_rng(50)
    zf = interp_vectors(b.truth.t, b.truth.pos_n, tf) + rng.normal(0, 0.05, (tf.size, 3))
    meta = b.meta.model_copy(update={"position": PositionSpec()})
    b = dataclasses.replace(b, meta=meta, position=PositionFixes(tf, zf, np.tile(np.eye(3) * 0.05**2, (tf.size, 1, 1))))
    cfg = FusionConfig(estimate_dvl_scale=True, estimate_dvl_misalignment=True)
    ds, mu = 0.01, np.deg2rad([0.5, -0.5, 1.0])
    est = {}
    for sgn in (1.0, -1.0):
        R_planted = Rotation.from_rotvec(-sgn * mu).as_matrix()  # R_db,true = Exp(-mu) R_db
        vd = (1.0 + sgn * ds) * (b.dvl.vel_d @ R_planted.T)
        res = run_graph(dataclasses.replace(b, dvl=dataclasses.replace(b.dvl, vel_d=vd)), cfg)
        est[sgn] = (res.options["dvl_scale"][-1], res.options["dvl_misalignment"][-1])
        assert res.options["dvl_scale"].shape == (res.trajectory.t.size,)
        # the scale's marginal one-sigma (GraphReport.constants_sigma): learnt from the fixes, inside its prior,
        # and the estimate within 4 of it of the planted scale
        sig = res.report.constants_sigma["dvl_scale"]
        assert sig.shape == (1,) and 0.0 < sig[0] < dvl_scale_prior(b.meta, cfg)
        assert abs(est[sgn][0] - sgn * ds) < 4.0 * sig[0], (est[sgn][0], sig[0])
        print(f"planted {sgn * ds:+.3f}: scale {est[sgn][0]:+.5f} +- {sig[0]:.5f}")
    gain_s = (est[1.0][0] - est[-1.0][0]) / (2 * ds)
    gain_mu = (est[1.0][1] - est[-1.0][1]) / (2 * mu)
    assert 0.8 < gain_s < 1.2 and 0.8 < gain_mu[2] < 1.2
    for sgn in (1.0, -1.0):
        assert abs(est[sgn][0] - sgn * ds) < 0.25 * ds
        assert abs(est[sgn][1][2] - sgn * mu[2]) < 0.25 * mu[2]
    print(f"gain scale {gain_s:.2f}, misalignment {np.round(gain_mu, 2)}")


def test_dvl_calibration_is_off_by_default():
    res = run_graph(make_bundle(10.0, seed=1), FusionConfig(), graph=GraphConfig(keyframe_s=2.0, marginals=False))
    assert "dvl_scale" not in res.options and "dvl_misalignment" not in res.options
