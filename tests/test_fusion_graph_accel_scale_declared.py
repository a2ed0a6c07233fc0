"""The graph's accelerometer scale variable follows mission.toml's ``[imu] accel_scale_ppm``
(:func:`auvnav.fusion.graph.smoother.accel_scale_prior`, ``GraphConfig.estimate_accel_scale``).

* Which figure: the setting's ``accel_scale_sigma_ppm``, else the declared one; off when nothing is declared (real
  logs), when the mission declares 0 (calibrated) or when ``estimate_accel_scale`` is false; true without a figure
  is a one-line ConfigError.
* Planted truth: a 300 s simulated pool mission whose accelerometer reads 1500 ppm too much on x and 1000 ppm too
  little on y (planted on scale-free samples), its mission.toml declaring 2000 ppm: the default graph takes the
  declared figure as the prior and recovers x within three marginal sigmas, its sigma a fraction of the prior (the
  pitch changes of the dives show it); y (the pool's roll stays within 0.2 deg) within three sigmas too.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.errors import ConfigError
from auvnav.fusion.graph import GraphConfig
from auvnav.fusion.graph.smoother import accel_scale_prior
from auvnav.types import ImuSpec


@pytest.mark.parametrize(
    ("declared", "setting", "expect", "source"),
    [
        (None, {}, None, "not declared"),  # St Pere, EVA: nothing changes
        (0.0, {}, None, "declared 0 ppm"),  # calibrated
        (300.0, {}, 300.0, "from mission.toml imu.accel_scale_ppm"),
        (300.0, {"accel_scale_sigma_ppm": 120.0}, 120.0, "from fusion.graph.accel_scale_sigma_ppm"),
        (None, {"accel_scale_sigma_ppm": 120.0}, 120.0, "from fusion.graph.accel_scale_sigma_ppm"),
        (300.0, {"estimate_accel_scale": False}, None, "estimate_accel_scale = false"),
        (300.0, {"estimate_accel_scale": False, "accel_scale_sigma_ppm": 120.0}, None, "= false"),
        (300.0, {"estimate_accel_scale": True}, 300.0, "from mission.toml"),
    ],
)
def test_which_figure_the_graph_uses(declared, setting, expect, source):
    sigma, note = accel_scale_prior(GraphConfig(**setting), ImuSpec(accel_scale_ppm=declared))
    assert sigma == expect
    assert note.startswith("accelerometer scale: ") and source in note and "\n" not in note
    assert ("not modelled" in note) == (expect is None)


@pytest.mark.parametrize("declared", [None, 0.0])
def test_forced_on_without_a_figure_is_a_config_error(declared):
    with pytest.raises(ConfigError, match=r"fusion\.graph\.estimate_accel_scale.*accel_scale_sigma_ppm") as err:
        accel_scale_prior(GraphConfig(estimate_accel_scale=True), ImuSpec(accel_scale_ppm=declared))
    assert "\n" not in str(err.value)


def test_graph_recovers_a_planted_accel_scale_with_the_declared_prior():
    from auvnav.fusion import FusionConfig
    from auvnav.fusion.graph import run_graph
    from auvnav.sim import make_sim_config, simulate

    over = {"imu": {"accel_scale_ppm": 0.0}, "camera": {"enabled": False}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=300.0), seed=2).bundle
    assert b.meta.imu.accel_scale_ppm == 0.0  # the simulator declares what it drew with: nothing here
    s_true = np.array([1500e-6, -1000e-6, 0.0])
    imu = dataclasses.replace(b.imu, accel_b=b.imu.accel_b * (1.0 + s_true))
    meta = b.meta.model_copy(update={"imu": b.meta.imu.model_copy(update={"accel_scale_ppm": 2000.0})})
    b = dataclasses.replace(b, imu=imu, meta=meta)
    sens = {"dvl", "depth", "heading", "attitude"}
    g = run_graph(b, FusionConfig(), sensors=sens)
    assert g.report.accel_scale_sigma_ppm == 2000.0 and "from mission.toml" in g.report.accel_scale_note
    s = g.options["accel_scale"][-1]
    sig = g.report.constants_sigma["accel_scale"]
    assert np.all(np.abs(s - s_true[:2]) < 3.0 * sig), (s * 1e6, sig * 1e6)
    assert sig[0] < 0.3 * 2000e-6  # x learnt: the dives' pitch changes move gravity onto it
    assert np.all(sig <= 2000e-6 * (1 + 1e-6))  # no marginal wider than its prior
    # declared but switched off: no variable, the accelerometer taken as exact (one variable fewer)
    off = run_graph(b, FusionConfig(), sensors=sens, graph=GraphConfig(estimate_accel_scale=False))
    assert "accel_scale" not in off.options and off.report.accel_scale_sigma_ppm is None
    assert off.report.variables == g.report.variables - 1
    # what the variable is for: the horizontal path nearer the truth with it than with the scale taken as exact
    from auvnav.geometry import interp_vectors

    def err(tr):
        return np.sqrt(
            np.mean(np.sum((tr.pos_n[:, :2] - interp_vectors(b.truth.t, b.truth.pos_n, tr.t)[:, :2]) ** 2, 1))
        )

    assert err(g.trajectory) <= err(off.trajectory) * 1.05


def test_the_run_notes_say_which_figure_the_graph_used():
    """Through the pipeline's fusion stage: the graph backend on a simulated mission (declared 300 ppm) notes the
    figure it took; the same mission with the figure undeclared (as St Pere's and EVA's) notes nothing."""
    from auvnav.config import load_config
    from auvnav.pipeline.stages import Motions, fuse, select
    from auvnav.sim import make_sim_config, simulate

    over = {"camera": {"enabled": False}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=20.0), seed=4).bundle
    cfg = load_config(overrides=["fusion.backend=graph", "fusion.graph.keyframe_s=2.0"])
    sensors = ("imu", "dvl", "depth", "heading")
    notes = fuse(select(b, cfg, sensors, True), cfg, Motions()).notes
    assert "graph: accelerometer scale: x/y variable, prior 300 ppm from mission.toml imu.accel_scale_ppm" in notes
    undeclared = dataclasses.replace(
        b, meta=b.meta.model_copy(update={"imu": b.meta.imu.model_copy(update={"accel_scale_ppm": None})})
    )
    fused = fuse(select(undeclared, cfg, sensors, True), cfg, Motions())
    assert not [n for n in fused.notes if "accelerometer scale" in n]
    assert "accel_scale" not in fused.result.options


def test_the_eskf_says_it_does_not_use_a_declared_accel_scale():
    """The default backend (ESKF) on a mission declaring imu.accel_scale_ppm says in one note that it does not model
    it (ux9: the figure was silently unused); undeclared, nothing is said."""
    from auvnav.config import load_config
    from auvnav.pipeline.stages import Motions, fuse, select
    from auvnav.sim import make_sim_config, simulate

    over = {"camera": {"enabled": False}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=20.0), seed=4).bundle
    cfg = load_config()
    sensors = ("imu", "dvl", "depth", "heading")
    notes = fuse(select(b, cfg, sensors, False), cfg, Motions()).notes
    said = [n for n in notes if "accel_scale_ppm" in n]
    assert said == [
        "imu: accel_scale_ppm 300 declared in mission.toml; the ESKF does not model an accelerometer scale factor "
        '(the graph backend, fusion.backend = "graph", does)'
    ]
    undeclared = dataclasses.replace(
        b, meta=b.meta.model_copy(update={"imu": b.meta.imu.model_copy(update={"accel_scale_ppm": None})})
    )
    assert not [n for n in fuse(select(undeclared, cfg, sensors, False), cfg, Motions()).notes if "accel_scale" in n]


def test_run_json_constants_carry_the_graphs_estimate_and_sigma():
    """run.json ``fusion.constants`` (pipeline.outputs.fusion_constants) gives the graph's estimated accelerometer
    scale with its marginal sigma, the value the estimator holds (ux9: a declared figure's estimate was nowhere)."""
    from auvnav.config import load_config
    from auvnav.pipeline.outputs import fusion_constants
    from auvnav.pipeline.stages import Motions, fuse, select
    from auvnav.sim import make_sim_config, simulate

    over = {"camera": {"enabled": False}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=20.0), seed=4).bundle
    cfg = load_config(overrides=["fusion.backend=graph", "fusion.graph.keyframe_s=2.0"])
    res = fuse(select(b, cfg, ("imu", "dvl", "depth", "heading"), True), cfg, Motions()).result
    c = fusion_constants(res)["accel_scale"]
    np.testing.assert_array_equal(c["value"], res.options["accel_scale"][-1])
    np.testing.assert_array_equal(c["sigma"], res.report.constants_sigma["accel_scale"])
    assert c["unit"] == "fraction (x, y)" and 0 < max(c["sigma"]) <= 300e-6 * (1 + 1e-9)  # no wider than its prior


def test_the_graph_runs_primary_output_is_named_as_the_graphs_solution():
    """``auvnav run`` with the graph backend: its solution is the primary (smoothed) output, and the
    ``trajectory.csv:`` line does not call ``estimators/fused.csv`` a causal filter's track (the graph has none:
    fused and smoothed are both its solution)."""
    from auvnav.config import load_config
    from auvnav.pipeline import run_mission
    from auvnav.sim import make_sim_config, simulate

    over = {"camera": {"enabled": False}, "sonar": {"enabled": False}}
    b = simulate(make_sim_config(over, duration_s=20.0), seed=4).bundle
    cfg = load_config(overrides=["fusion.backend=graph", "fusion.graph.keyframe_s=2.0", "run.baselines=false"])
    res = run_mission(b, cfg, sensors=("imu", "dvl", "depth", "heading"))
    assert res.smooth and res.main_name == "smoothed"
    np.testing.assert_array_equal(res.main.pos_n, res.estimates["fused"].pos_n)
    assert res.primary_note == (
        "smoothed (the factor graph's solution over the whole mission; estimators/fused.csv is the same)"
    )
