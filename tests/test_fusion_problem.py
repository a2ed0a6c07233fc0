"""The estimator seam: build_problem (sensor selection, state layout), the backend registry, per-sensor
diagnostics, and the position-fix stream type with its position.csv codec."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auvnav.errors import ConfigError, DataError
from auvnav.fusion import (
    FusionConfig,
    FusionResult,
    StateLayout,
    backend_names,
    build_problem,
    eskf_layout,
    estimate,
    register_backend,
    run_filter,
)
from auvnav.fusion._aot import kernels
from auvnav.fusion.backends import BACKENDS
from auvnav.io import read_bundle, write_bundle
from auvnav.sensors import SENSORS
from auvnav.types import MissionBundle, MissionMeta, PositionFixes, PositionSpec, RelativeMotions


@pytest.fixture(scope="module")
def bundle():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=20.0)
    return simulate(cfg, seed=3).bundle


def test_sensor_names_are_each_stream_on_its_own():
    assert "heading" in SENSORS and "attitude" in SENSORS and "position" in SENSORS
    assert len(set(SENSORS)) == len(SENSORS)


def test_build_problem_selects_streams_and_says_what_is_absent_or_unused(bundle):
    p = build_problem(bundle, sensors=["imu", "dvl", "depth", "position"])
    assert p.sensors == ("imu", "dvl", "depth")
    assert p.absent == ("position",)
    assert "heading" in p.unused and "attitude" in p.unused
    assert p.bundle.heading is None and p.bundle.attitude is None and p.bundle.dvl is bundle.dvl
    assert p.bundle.truth is bundle.truth
    assert p.filter_sensors == frozenset({"dvl", "depth"})
    every = build_problem(bundle)
    assert every.absent == () and every.unused == ()
    with pytest.raises(ConfigError, match=r"^--sensors: unknown sensor 'gps'; expected some of imu, dvl"):
        build_problem(bundle, sensors=["imu", "gps"])


def test_relative_motions_follow_their_source(bundle):
    rel = [
        RelativeMotions.from_rows([1.0], [2.0], [np.zeros(3)], [np.eye(3)], "sonar"),
        RelativeMotions.from_rows([1.0], [3.0], [np.zeros(3)], [np.eye(3)], "sonar_loop"),
        RelativeMotions.from_rows([1.0], [2.0], [np.zeros(3)], [np.eye(3)], "camera"),
    ]
    p = build_problem(bundle, sensors=["imu", "dvl", "sonar"], relative=rel)
    # the bundle has no sonar stream, so the sonar is absent and none of its motions is kept
    assert p.relative == () and p.absent == ("sonar",)


def test_state_layout_names_every_block():
    cfg = FusionConfig(estimate_dvl_scale=True, estimate_heading_offset=True, estimate_depth_bias=True)
    lay = eskf_layout(MissionMeta(), cfg, depth=True, heading=True, relative_sources=["sonar", "camera"])
    assert lay.names == ("p", "v", "att", "ba", "bg", "dvl_scale", "heading_offset", "depth_bias") + (
        "camera_scale",
        "sonar_scale",
    )
    assert lay.start("p") == 0 and lay.start("bg") == 12 and lay.start("dvl_scale") == 15
    assert lay.start("heading_offset") == 16 and lay.start("depth_bias") == 17
    assert lay.start("dvl_misalignment") == -1 and "gyro_scale" not in lay
    assert lay.slice("camera_scale") == slice(18, 19) and lay.size == 20
    assert lay.relative_sources() == ("camera", "sonar")
    # no depth stream: no depth-bias state
    assert "depth_bias" not in eskf_layout(MissionMeta(), cfg, depth=False, heading=True)
    assert isinstance(lay, StateLayout)


def test_eskf_backend_is_run_filter_and_diagnostics_agree(bundle):
    p = build_problem(bundle, sensors=["imu", "dvl", "depth", "heading"], name="x")
    a = estimate(p)
    b = run_filter(bundle, p.config, sensors={"dvl", "depth", "heading"}, name="x")
    assert np.array_equal(a.trajectory.pos_n, b.trajectory.pos_n)
    assert a.accepted == b.accepted
    d = a.diagnostics
    assert set(d) == {"dvl", "depth", "heading"}
    for s, x in d.items():
        assert x.accepted == a.accepted[s] and x.rejected == a.rejected[s]
        assert x.gated == a.reasons[s].get("gate", 0)
        assert x.nis_mean == pytest.approx(float(np.mean(a.nis[s])))
    # a consistent filter: mean NIS near its degrees of freedom on this simulated mission
    assert 0.3 < d["depth"].nis_mean / d["depth"].nis_dof_mean < 3.0


def test_backend_registry_dispatches_on_the_config(bundle):
    seen = []

    def fake(problem):
        seen.append(problem.sensors)
        return estimate(problem, backend="eskf")

    register_backend("fake-test", fake)
    try:
        assert "fake-test" in backend_names() and "eskf" in backend_names()
        p = build_problem(bundle, FusionConfig(backend="fake-test"), sensors=["imu", "depth"])
        res = estimate(p)
        assert isinstance(res, FusionResult) and seen == [("imu", "depth")]
        with pytest.raises(ConfigError, match=r"^fusion.backend: unknown backend 'nope'; expected one of"):
            estimate(p, backend="nope")
    finally:
        BACKENDS.pop("fake-test")


def _fixes(n=6):
    t = np.arange(n) * 10.0
    p = np.column_stack([np.arange(n) * 1.5, -np.arange(n) * 0.5, 5.0 + np.zeros(n)])
    c = np.tile(np.diag([0.25, 0.36, 0.49]), (n, 1, 1))
    c[:, 0, 1] = c[:, 1, 0] = 0.05
    return t, p, c


def test_position_fixes_check_themselves():
    t, p, c = _fixes()
    f = PositionFixes(t, p, c)
    assert not f.horizontal_only.any()
    p2 = p.copy()
    p2[2, 2] = np.nan
    c2 = c.copy()
    c2[2, 2, :] = c2[2, :, 2] = np.nan
    f2 = PositionFixes(t, p2, c2)
    assert f2.horizontal_only.tolist() == [False, False, True, False, False, False] and f2.cov_n[2, 2, 2] == 0
    bad = c.copy()
    bad[3] = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(DataError, match="position.cov_n: not positive definite at fix 3") as ei:
        PositionFixes(t, p, bad)
    assert ei.value.index == 3
    asym = c.copy()
    asym[1, 0, 2] = 0.1
    with pytest.raises(DataError, match="not symmetric at fix 1"):
        PositionFixes(t, p, asym)


def test_position_csv_round_trip_and_latency(tmp_path):
    t, p, c = _fixes()
    p[4, 2] = np.nan
    c[4, 2, :] = c[4, :, 2] = 0.0
    spec = PositionSpec.model_validate({"mount": {"lever_arm_m": [0.5, 0.0, -0.3], "time_offset_s": -1.25}})
    b = MissionBundle(meta=MissionMeta(position=spec), position=PositionFixes(t, p, c))
    write_bundle(b, tmp_path / "b")
    text = (tmp_path / "b" / "position.csv").read_text()
    assert text.splitlines()[0].startswith("t_s,north_m,east_m,down_m,cov_nn_m2")
    r = read_bundle(tmp_path / "b")
    assert np.array_equal(r.position.pos_n, p, equal_nan=True) and np.array_equal(r.position.cov_n, c)
    assert np.allclose(r.position.t, t)
    assert r.meta.position.mount.r_b.tolist() == [0.5, 0.0, -0.3]
    # the file holds the stamped times: the latency is undone on reading
    assert text.splitlines()[1].split(",")[0] == "1.25"
    lines = text.splitlines()
    f = lines[3].split(",")
    f[9] = "nan"
    lines[3] = ",".join(f)
    (tmp_path / "b" / "position.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"position.csv:4: a row with a down_m needs finite"):
        read_bundle(tmp_path / "b")


def test_problem_is_frozen(bundle):
    p = build_problem(bundle, sensors=["imu", "depth"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.smooth = True  # type: ignore[misc]


def test_one_compiled_kernel_for_every_sensor_subset(bundle):
    """Compile once: read-only bundle arrays and the stand-ins of absent sensors give the kernel one signature."""
    from auvnav.fusion import _kernel as K

    rel = RelativeMotions.from_rows([2.0, 4.0], [5.0, 8.0], [np.zeros(3)] * 2, [np.eye(3)] * 2, "camera")
    for sensors in (["imu"], ["imu", "depth"], ["imu", "dvl", "heading"], ["imu", "attitude"], None):
        estimate(build_problem(bundle, sensors=sensors))
    estimate(build_problem(bundle, FusionConfig(estimate_dvl_scale=True), sensors=["imu", "dvl"]))
    tr = bundle.truth
    k = np.arange(0, len(tr), 50)
    fixes = PositionFixes(tr.t[k], tr.pos_n[k], np.tile(np.eye(3) * 0.01, (k.size, 1, 1)))
    with_fixes = dataclasses.replace(
        bundle, position=fixes, meta=bundle.meta.model_copy(update={"position": PositionSpec()})
    )
    estimate(build_problem(with_fixes, sensors=["imu", "attitude", "position"]))
    run_filter(bundle, relative=[rel], sensors={"dvl", "camera"}, smooth=True)
    run_filter(bundle, sensors={"dvl", "depth", "heading"}, smooth=True)  # no clones: the plain RTS loop
    ks = kernels()
    if ks.aot:
        # the ahead-of-time functions take one signature each: every call above matched it (none went to the JIT);
        # the JIT dispatchers are compiled only where another test compares the two paths, once at most
        assert not ks.mismatched, ks.mismatched
        assert len(K.filter_loop.signatures) <= 1 and len(K.rts_loop.signatures) <= 1
    else:
        assert len(K.filter_loop.signatures) == 1
        assert len(K.rts_loop.signatures) == 1
