"""The DVL's scale-factor error, applied by the simulator, declared in mission.toml and modelled (issue 15).

The simulator multiplies every DVL velocity by ``1 + scale_error`` (0.2 % by default, a datasheet's long-term
accuracy). It used not to declare it, so neither the ESKF + RTS nor the graph had a state for it: a 1 mm/s bias
along the track at 0.5 m/s, against a smoothed velocity one-sigma of about 1.5 mm/s, which made the smoothed
velocity over-confident on the simulated pool (mean NEES about 4 for 3 dof). Now ``[dvl] scale_sigma`` declares it
and the estimators carry a scale state when it is declared (``[fusion] estimate_dvl_scale`` unset).

The Monte-Carlo test plants a 1 % scale (five times the default, so that a missing term is unmistakable in a short
mission) and checks the run-averaged velocity NEES of the filter and of the smoother against the two-sided 99 %
chi-square bounds of an ``M``-run average (those of fully correlated epochs, as ``test_fusion_graph_nees``), and the
share of epochs whose ``M``-run average lies inside its 95 % bounds (at least 85 %). With the scale state forced
off (what the old simulator's undeclared scale gave) the filter's velocity NEES is 8.8 and the smoother's 24, with
30 % and 0 % of the epochs inside (slow test); another slow test runs the graph, which gets the same variable.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from auvnav.campaign.montecarlo import perturbed_start
from auvnav.eval import state_nees
from auvnav.fusion import FusionConfig, interpolate_trajectory, run_filter
from auvnav.fusion.layout import dvl_scale_prior, wants_dvl_scale
from auvnav.sensors import dvl_velocity
from auvnav.sim import make_sim_config, simulate

AIDS = {"dvl", "depth", "heading", "attitude"}


def _mission(duration: float, seed: int, scale: float | None = None):
    dvl = {} if scale is None else {"scale_error": scale}
    cfg = make_sim_config({"sonar": {"enabled": False}, "camera": {"enabled": False}, "dvl": dvl}, duration_s=duration)
    return simulate(cfg, seed=seed)


def test_the_simulator_declares_the_dvl_scale_it_applies():
    """mission.toml's ``dvl.scale_sigma`` is the applied scale; the DVL errors against the ideal DVL are that scale
    along the velocity plus white noise of the declared sigma."""
    assert _mission(10.0, 0).bundle.meta.dvl.scale_sigma == 0.002  # the simulator's default
    res = _mission(200.0, 3, scale=0.01)
    b, spec = res.bundle, res.bundle.meta.dvl
    assert spec.scale_sigma == 0.01
    d, s = b.dvl, res.truth.state(b.dvl.t)
    h = dvl_velocity(s.vel_n, s.att, s.omega_b, spec.mount.r_b, spec.mount.R_bs)
    ok = d.valid.all(axis=1)
    e, h = d.vel_d[ok] - h[ok], h[ok]
    s_hat = float(np.sum(e * h) / np.sum(h * h))  # least-squares scale of the errors
    assert abs(s_hat - 0.01) < 1.5e-3
    sig = spec.sigma_m_s + spec.sigma_per_speed * np.linalg.norm(h, axis=1)
    z = (e - s_hat * h) / sig[:, None]
    assert np.all(np.abs(z.var(axis=0) - 1.0) < 0.1), z.var(axis=0)
    assert np.all(np.abs(z.mean(axis=0)) < 0.1)
    quiet = {"sonar": {"enabled": False}, "camera": {"enabled": False}, "dvl": {"noiseless": True}}
    assert simulate(make_sim_config(quiet, duration_s=10.0), seed=0).bundle.meta.dvl.scale_sigma == 0.0


def test_a_declared_dvl_scale_turns_the_state_on_with_its_prior():
    meta = _mission(10.0, 0, scale=0.004).bundle.meta
    assert wants_dvl_scale(meta, FusionConfig()) and dvl_scale_prior(meta, FusionConfig()) == 0.004
    assert not wants_dvl_scale(meta, FusionConfig(), dvl=False)
    assert not wants_dvl_scale(meta, FusionConfig(estimate_dvl_scale=False))
    assert dvl_scale_prior(meta, FusionConfig(dvl_scale_sigma=0.02)) == 0.02
    calibrated = meta.model_copy(update={"dvl": meta.dvl.model_copy(update={"scale_sigma": 0.0})})
    assert not wants_dvl_scale(calibrated, FusionConfig()) and dvl_scale_prior(calibrated, FusionConfig()) == 0.01


def _velocity_nees(
    runs: int, duration: float, scale: float, estimator: str = "eskf", cfg: FusionConfig | None = None
) -> dict[str, np.ndarray]:
    """Velocity NEES (runs, epochs) of the filter and the smoother (or the graph) against the truth, every 2 s."""
    cfg = cfg or FusionConfig()
    out: dict[str, list[np.ndarray]] = {}
    scales: list[float] = []
    for k in range(runs):
        b = _mission(duration, 20 + k, scale=scale).bundle
        init = perturbed_start(b, cfg, 700 + k)
        tq = np.arange(10.0, duration - 1.0, 2.0)
        if estimator == "graph":
            from auvnav.fusion.graph import run_graph

            trajs = {"graph": run_graph(b, cfg, sensors=AIDS, initial=init).trajectory}
        else:
            r = run_filter(b, cfg, sensors=AIDS, smooth=True, initial=init)
            if "dvl_scale" in r.options:
                scales.append(r.options["dvl_scale"][-1])
            trajs = {"filter": r.trajectory, "smoothed": r.smoothed}
        for name, tr in trajs.items():
            out.setdefault(name, []).append(state_nees(interpolate_trajectory(tr, tq), b.truth)[:, 1])
    res = {k: np.array(v) for k, v in out.items()}
    if scales:
        res["scale"] = np.array(scales)
    return res


def _check(nees: np.ndarray) -> None:
    m = nees.shape[0]
    lo, hi = chi2.ppf([0.005, 0.995], 3 * m) / m
    avg = nees.mean(axis=0)
    assert lo < avg.mean() < hi, (avg.mean(), lo, hi)
    lo95, hi95 = chi2.ppf([0.025, 0.975], 3 * m) / m
    share = np.mean((avg > lo95) & (avg < hi95))
    assert share >= 0.85, share


def test_smoothed_velocity_is_consistent_with_a_planted_dvl_scale():
    """Three 300 s pool missions, DVL + IMU + depth + compass + AHRS, a 1 % DVL scale: the filter and the RTS
    velocity NEES inside the bounds (module docstring); the scale state moves to the planted 1 % (it is seen only
    through the turns: the three runs end at 0.52, 0.87 and 1.01 %)."""
    nees = _velocity_nees(3, 300.0, 0.01)
    assert 0.006 < nees.pop("scale").mean() < 0.014
    assert set(nees) == {"filter", "smoothed"}
    for v in nees.values():
        _check(v)


@pytest.mark.slow
def test_the_bound_catches_an_unmodelled_dvl_scale():
    """The same runs with the scale state forced off (as before the declaration): smoothed velocity NEES about
    24, no epoch inside."""
    nees = _velocity_nees(3, 300.0, 0.01, cfg=FusionConfig(estimate_dvl_scale=False))["smoothed"]
    with pytest.raises(AssertionError):
        _check(nees)
    assert nees.mean() > chi2.ppf(0.995, 9) / 3


@pytest.mark.slow
def test_graph_velocity_is_consistent_with_a_planted_dvl_scale():
    """The same missions through the factor graph (its DVL scale variable, switched on by the declaration)."""
    _check(_velocity_nees(3, 300.0, 0.01, estimator="graph")["graph"])
