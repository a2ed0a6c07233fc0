"""The graph's DVL noise is taken at the predicted speed, not the measured one (issue 15).

With a speed-dependent DVL noise ``sigma = sig0 + sigk |v|``, weights ``1 / sigma(|z|)^2`` from each sample's
*measured* speed are correlated with the sample's own along-track noise: a weighted fit of the velocity is then
biased low by ``-2 sigk sigma`` (first order), which the graph's DVL scale variable takes. The planted mission below
has a large ``sigk`` so that the closed-form bias (about -2 %) is many of the estimate's sigmas; the graph must
recover the planted scale.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.fusion.graph.smoother import dvl_sample_sigma
from auvnav.geometry import interp_vectors
from auvnav.types import DvlSamples, PositionFixes, PositionSpec
from test_fusion_truth import make_bundle, speed_noise_dvl

SIG0, SIGK, SPEED = 0.005, 0.1, 1.0


def _mission(seed: int, scale: float):
    """60 s, IMU + depth + compass, position fixes every second (0.02 m), and a 20 Hz DVL reading ``1 + scale``
    times the exact velocity plus N(0, sig0 + sigk |v|) per axis, declared as such."""
    b = make_bundle(60.0, seed=seed, dvl_rate=20.0, speed=SPEED)
    rng = np.random.default_rng(100 + seed)
    td = b.dvl.t
    exact, noise, sig = speed_noise_dvl(b, rng, SIG0, SIGK, speed=SPEED)
    z = (1.0 + scale) * exact + noise
    tf = np.arange(1.0, 59.0, 1.0)
    zf = interp_vectors(b.truth.t, b.truth.pos_n, tf) + rng.normal(0, 0.02, (tf.size, 3))
    dspec = b.meta.dvl.model_copy(update={"sigma_m_s": SIG0, "sigma_per_speed": SIGK, "scale_sigma": 0.05})
    meta = b.meta.model_copy(update={"dvl": dspec, "position": PositionSpec()})
    fixes = PositionFixes(tf, zf, np.tile(np.eye(3) * 0.02**2, (tf.size, 1, 1)))
    b = dataclasses.replace(b, meta=meta, dvl=DvlSamples(td, z, np.ones(z.shape, bool)), position=fixes)
    return b, float(np.mean(-2.0 * SIGK * sig[:, 0] / np.linalg.norm(exact, axis=1)))


def test_dvl_scale_is_not_biased_by_the_measured_speed_weights():
    """Planted +0.5 % DVL scale, speed-dependent noise of 0.105 m/s at 1 m/s: the graph's DVL scale is within 3 of
    its sigmas of the plant, and nearer to it than a quarter of the closed-form weighting bias (-2 sigk sigma / v,
    about -0.021, which the measured-speed weights gave)."""
    planted = 0.005
    b, bias = _mission(3, planted)
    assert bias < -0.015  # the weighting bias the test is built to see
    cfg = FusionConfig(estimate_dvl_scale=True)
    res = run_graph(b, cfg, graph=GraphConfig(keyframe_s=1.0))
    k = float(res.options["dvl_scale"][-1])
    sig = float(res.report.constants_sigma["dvl_scale"][0])
    print(f"DVL scale {k:+.5f} +- {sig:.5f} (planted {planted:+.4f}; measured-speed weights' bias {bias:+.4f})")
    assert sig < 0.2 * abs(bias)
    assert abs(k - planted) < 3.0 * sig
    assert abs(k - planted) < 0.25 * abs(bias)


def test_dvl_sample_sigma_is_the_linearisation_points_speed():
    """``dvl_sample_sigma`` is ``sig0 + sigk (1 + s) |R_bn v_n + omega_b x r|`` of the pass it is given (closed
    form on a planted constant-rate pass), whatever the measurements."""
    from scipy.spatial.transform import Rotation

    from auvnav.types import Trajectory

    t = np.linspace(0.0, 10.0, 101)
    yaw = 0.1 * t
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, np.full_like(t, 0.02), np.full_like(t, -0.01)]))
    vel_n = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(t)]) * 0.8
    tr = Trajectory(t, np.zeros((t.size, 3)), att, vel_n=vel_n, name="pass")
    bg = np.tile([1e-3, -2e-3, 5e-3], (t.size, 1))
    gyro = np.tile([0.0, 0.0, 0.1], (t.size, 1)) + bg
    r = np.array([0.3, 0.1, 0.2])
    tq = np.array([0.55, 3.3, 9.1])
    got = dvl_sample_sigma(tq, 0.005, 0.02, tr, bg, t, gyro, r, 0.003)
    Rq = Rotation.from_euler("ZYX", np.column_stack([0.1 * tq, np.full(3, 0.02), np.full(3, -0.01)]))
    vq = np.column_stack([np.cos(0.1 * tq), np.sin(0.1 * tq), np.zeros(3)]) * 0.8
    vb = Rq.inv().apply(vq) + np.cross([0.0, 0.0, 0.1], r)
    np.testing.assert_allclose(got, 0.005 + 0.02 * 1.003 * np.linalg.norm(vb, axis=1), rtol=1e-3)
