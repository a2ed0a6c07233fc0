"""NEES consistency of the factor graph's marginals over seeded Monte-Carlo runs (issue 15).

Each run is a mission whose sensor noise is drawn exactly as the models declare it (``test_fusion_truth``), plus
planar relative motions (odometry and loop closures) drawn from their own covariances about the truth; the graph
starts from a draw of its initial covariance. The NEES of position, velocity, roll/pitch and yaw against the
truth, averaged over each run's keyframes and then over the ``M`` runs, must lie inside the two-sided 99 %
chi-square bounds of an ``M``-run average, ``chi2.ppf([0.005, 0.995], M dof) / M``: the widest bounds, those of
fully correlated epochs (a smoother's errors are correlated in time), so the test catches a covariance that is
wrong by a clear factor, not a few percent. The slow sibling shows the bound has teeth: the same runs with the DVL
declared three times better than it is fail it (velocity NEES 9.9 against the upper bound 7.1).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from auvnav.campaign.montecarlo import perturbed_start
from auvnav.eval import state_nees
from auvnav.fusion import FusionConfig
from auvnav.fusion.graph import GraphConfig, run_graph
from auvnav.geometry import interp_rotations, interp_vectors
from auvnav.types import RelativeMotions
from test_fusion_truth import make_bundle

DOF = {"position": 3, "velocity": 3, "roll/pitch": 2, "yaw": 1}


def _truth_rel(tr, t0, t1):
    p0, p1 = interp_vectors(tr.t, tr.pos_n, t0), interp_vectors(tr.t, tr.pos_n, t1)
    R0, R1 = interp_rotations(tr.t, tr.att, t0).as_matrix(), interp_rotations(tr.t, tr.att, t1).as_matrix()
    y0, y1 = np.arctan2(R0[:, 1, 0], R0[:, 0, 0]), np.arctan2(R1[:, 1, 0], R1[:, 0, 0])
    d = p1 - p0
    c, s = np.cos(y0), np.sin(y0)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], np.angle(np.exp(1j * (y1 - y0)))])


def _relative(tr, rng, duration):
    """Odometry every 2 s and three loop closures, each drawn from its covariance about the truth."""
    t0 = np.arange(1.0, duration - 3.0, 2.0)
    odo_t = (t0, t0 + 2.0)
    loop_t = (np.array([2.0, 4.0, 6.0]), duration - np.array([6.0, 4.0, 2.5]))
    out = []
    for (a, b), src, sig in ((odo_t, "sonar", (0.03, 0.02, 0.003)), (loop_t, "camera_loop", (0.05, 0.05, 0.005))):
        cov = np.broadcast_to(np.diag(np.square(sig)), (a.size, 3, 3)).copy()
        delta = _truth_rel(tr, a, b) + rng.normal(size=(a.size, 3)) * np.asarray(sig)
        out.append(RelativeMotions(t0=a, t1=b, delta=delta, cov=cov, source=src))
    return out


def graph_nees_runs(runs: int, duration: float, keyframe_s: float, cfg: FusionConfig | None = None) -> np.ndarray:
    """Per-run mean NEES over the keyframes, (runs, 4): position, velocity, roll/pitch, yaw."""
    cfg = cfg or FusionConfig()
    out = []
    for k in range(runs):
        b = make_bundle(duration, seed=100 + k)
        rng = np.random.default_rng(500 + k)
        rel = _relative(b.truth, rng, duration)
        g = run_graph(
            b,
            cfg,
            relative=rel,
            sensors={"dvl", "depth", "heading", "sonar", "camera_loop"},
            initial=perturbed_start(b, cfg, 500 + k),
            graph=GraphConfig(keyframe_s=keyframe_s),
        )
        assert g.report.keyframes >= duration / keyframe_s
        out.append(state_nees(g.trajectory, b.truth).mean(axis=0))
    return np.array(out)


def _bounds(runs: int) -> dict[str, np.ndarray]:
    return {name: chi2.ppf([0.005, 0.995], runs * dof) / runs for name, dof in DOF.items()}


def _inside(nees: np.ndarray) -> dict[str, bool]:
    b = _bounds(nees.shape[0])
    avg = nees.mean(axis=0)
    return {name: bool(b[name][0] < avg[j] < b[name][1]) for j, name in enumerate(DOF)}


def test_graph_marginals_are_consistent_over_monte_carlo_runs():
    nees = graph_nees_runs(4, 30.0, 2.0)
    assert all(_inside(nees).values()), (nees.mean(axis=0), _bounds(4))


@pytest.mark.slow
def test_the_nees_bound_catches_an_overconfident_dvl():
    """The same runs with the DVL declared three times better than it is: the velocity NEES leaves the bound."""
    bad = graph_nees_runs(4, 30.0, 2.0, FusionConfig(dvl_sigma_scale=1.0 / 3.0))
    assert not _inside(bad)["velocity"] and bad[:, 1].mean() > _bounds(4)["velocity"][1]
