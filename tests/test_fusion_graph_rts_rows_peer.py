"""The factor graph and the ESKF + RTS as peers on a loop-free mission with relative-motion rows.

A batch smoother and an RTS smoother over the same linearised model estimate the same path. The issue's own test
(``test_fusion_graph.test_graph_agrees_with_rts_without_loops``) checks it with IMU, DVL, depth and compass only;
this one adds odometry rows (planted from the truth with noise drawn from their covariance, no roll/pitch terms, so
both estimators take the same row model), loose (the camera rows' size with their AHRS term, ~7 mm) and stiff (the
size of the rows given the roll/pitch, ~2 / 0.4 mm). On the simulated pool the graph differs from the RTS only
through its conditioned camera rows (docs/benchmarks.md, issue 15, 15v); with the same row covariance in both it
must agree, the rows' scale variable included.
"""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.fusion import FusionConfig, run_filter
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.geometry import interp_rotations, interp_vectors
from auvnav.sensors.relative import relative_motion_model
from auvnav.types import RelativeMotions
from test_fusion_truth import make_bundle


@pytest.fixture(scope="module")
def mission():
    return make_bundle(120.0, seed=4)


def _rows(b, sig_along: float, sig_across: float, sig_yaw: float, seed: int) -> RelativeMotions:
    """Rows every 0.5 s from 2 s to the end, ``h(truth) + n`` with ``n ~ N(0, diag(sigma^2))``."""
    tr = b.truth
    t = np.arange(2.0, tr.t[-1] - 1.0, 0.5)
    t0, t1 = t[:-1], t[1:]
    p0, p1 = interp_vectors(tr.t, tr.pos_n, t0), interp_vectors(tr.t, tr.pos_n, t1)
    R0 = interp_rotations(tr.t, tr.att, t0).as_matrix()
    R1 = interp_rotations(tr.t, tr.att, t1).as_matrix()
    h = np.array([relative_motion_model(p0[j], R0[j], p1[j], R1[j])[0] for j in range(t0.size)])
    sig = np.array([sig_along, sig_across, sig_yaw])
    z = h + np.random.default_rng(seed).standard_normal(h.shape) * sig
    z[:, 2] = np.angle(np.exp(1j * z[:, 2]))
    return RelativeMotions(t0, t1, z, np.tile(np.diag(sig**2), (t0.size, 1, 1)), "camera")


@pytest.mark.parametrize(("sig_along", "sig_across", "sig_yaw"), [(7e-3, 6e-3, 8e-4), (2e-3, 4e-4, 1.6e-4)])
def test_graph_and_rts_agree_with_odometry_rows_and_no_loops(mission, sig_along, sig_across, sig_yaw):
    """Same rows, same covariance: the graph's path within a quarter of the RTS's smoothed sigma (RMS) (the
    start's prior taken out: the horizontal position is a gauge both share) and the rows' scale estimates within a
    fifth of the graph's marginal sigma of it, which the rows make far smaller than its 5 % prior."""
    b = mission
    cfg = FusionConfig()
    rows = _rows(b, sig_along, sig_across, sig_yaw, seed=11)
    use = {"dvl", "depth", "heading", "camera"}
    rts = run_filter(b, cfg, sensors=use, relative=[rows], smooth=True)
    g = run_graph(b, cfg, sensors=use, relative=[rows], graph=GraphConfig(odometry_kernel="none"))
    tj, sm = g.trajectory, rts.smoothed
    m = (tj.t > 5.0) & (tj.t < sm.t[-1])
    d = (tj.pos_n[m] - interp_vectors(sm.t, sm.pos_n, tj.t[m]))[:, :2]
    P = interp_vectors(sm.t, sm.pos_cov_n.reshape(-1, 9), tj.t[m]).reshape(-1, 3, 3)[:, :2, :2]
    P = P - cfg.init_pos_sigma_m**2 * np.eye(2)
    ok = np.linalg.eigvalsh(P)[:, 0] > 1e-12
    m2 = np.einsum("ni,nij,nj->n", d[ok], np.linalg.inv(P[ok]), d[ok])
    assert ok.sum() > 0.9 * ok.size
    assert np.sqrt(np.mean(m2)) < 0.25  # RMS Mahalanobis distance of the two paths (2 dof)
    s_g, s_r = float(g.options["camera_scale"][-1]), float(rts.options["camera_scale"][-1])
    sig_s = float(g.report.constants_sigma["camera_scale"][0])
    assert abs(s_g - s_r) < 0.2 * sig_s
    assert sig_s < 0.01
