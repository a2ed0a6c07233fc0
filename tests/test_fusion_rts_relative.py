"""Relative motions carry no absolute position: a planted loop closure (the truth's motion between two times plus
a draw of its covariance) on a DVL-aided mission may shrink the drift, never the horizontal position uncertainty
below the start's (exact for a linear-Gaussian model: the common translation of the whole path is not in any
relative measurement). The causal filter holds it; the RTS smoother, which marginalises the clones, does not
(it counts the loop's information as absolute: ``docs/benchmarks.md``, issue 15, 15g)."""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.fusion import FusionConfig, InitialState, run_filter
from auvnav.geometry import interp_rotations, interp_vectors, se2_between
from auvnav.sonar.scans import planar_poses
from auvnav.types import RelativeMotions

SIG0 = 0.1  # start position one-sigma, m (FusionConfig's default init_pos_sigma_m)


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


def _min_horizontal_sigma(traj) -> np.ndarray:
    return np.sqrt(np.linalg.eigvalsh(traj.pos_cov_n[:, :2, :2])[:, 0])


def test_the_loop_closure_is_used_and_the_filter_keeps_the_start_uncertainty(loop_run):
    with_loop, without = loop_run
    assert with_loop.accepted.get("camera_loop") == 1
    # the loop reduces the drift: the filter's horizontal uncertainty at the revisit falls
    k = np.searchsorted(with_loop.trajectory.t, 111.0)
    assert np.trace(with_loop.trajectory.pos_cov_n[k, :2, :2]) < 0.9 * np.trace(without.trajectory.pos_cov_n[k, :2, :2])
    assert _min_horizontal_sigma(with_loop.trajectory).min() >= SIG0 * (1 - 1e-6)


@pytest.mark.xfail(
    strict=True,
    reason="known defect: the RTS smoother marginalises the stochastic clones, so a loop closure's information "
    "comes back as absolute position (here 0.0925 m < 0.1 m on 31 % of the epochs; seed 8 of the pool 0.086 m)",
)
def test_the_rts_smoother_keeps_the_start_uncertainty(loop_run):
    with_loop, _ = loop_run
    assert _min_horizontal_sigma(with_loop.smoothed).min() >= SIG0 * (1 - 1e-3)
