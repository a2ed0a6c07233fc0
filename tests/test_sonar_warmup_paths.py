"""The sonar warm-up per path (#14): ``warm_sonar_kernels(trajectory=True/False/None)`` registers the planted pair
only with a trajectory prior, only without one, or both; each path leaves its own stamp, so that one path's stamp
never skips the other's warm-up; ``start_kernel_warmup`` hands the path the run takes to the worker."""

from __future__ import annotations

import pytest

import auvnav.sonar.odometry as odometry
from auvnav.sonar import warmup as sw
from test_fusion_rts_relative import RecordingQueue


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh numba cache folder (where the stamps live)."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    return tmp_path


def test_a_trajectory_stamp_does_not_satisfy_the_self_compensation_check(cache):
    assert not any(sw.sonar_kernels_cached(t) for t in (True, False, None))
    sw.mark_sonar_kernels_compiled(True)
    assert sw.sonar_kernels_cached(True)
    assert not sw.sonar_kernels_cached(False)
    assert not sw.sonar_kernels_cached(None)  # None asks for both paths
    sw.mark_sonar_kernels_compiled(False)
    assert all(sw.sonar_kernels_cached(t) for t in (True, False, None))
    assert len(list(cache.glob("auvnav-sonar-*.compiled"))) == 2


def test_a_self_compensation_stamp_does_not_satisfy_the_trajectory_check(cache):
    sw.mark_sonar_kernels_compiled(False)
    assert sw.sonar_kernels_cached(False)
    assert not sw.sonar_kernels_cached(True)
    assert not sw.sonar_kernels_cached(None)


def test_marking_both_paths_satisfies_each(cache):
    sw.mark_sonar_kernels_compiled()
    assert sw.sonar_kernels_cached(True) and sw.sonar_kernels_cached(False)


@pytest.mark.parametrize(("path", "calls"), [(True, [True]), (False, [False]), (None, [True, False])])
def test_the_warm_up_registers_only_the_asked_path_and_stamps_it(cache, monkeypatch, path, calls):
    seen = []

    def register(pings, spec, config, trajectory=None, **_):  # records the path instead of compiling (~10 s)
        seen.append(trajectory is not None)
        return None

    monkeypatch.setattr(odometry, "sonar_relative_motions", register)
    sw.warm_sonar_kernels(None, path)
    assert seen == calls
    assert sw.sonar_kernels_cached(True) == (True in calls)
    assert sw.sonar_kernels_cached(False) == (False in calls)


def test_a_path_that_fails_to_register_leaves_no_stamp(cache, monkeypatch):
    from auvnav.errors import EstimationError

    def register(pings, spec, config, trajectory=None, **_):
        if trajectory is None:
            raise EstimationError("sonar: planted failure")

    monkeypatch.setattr(odometry, "sonar_relative_motions", register)
    sw.warm_sonar_kernels(None, None)
    assert sw.sonar_kernels_cached(True)
    assert not sw.sonar_kernels_cached(False)


def test_start_kernel_warmup_queues_the_sonar_path_the_run_takes(cache, monkeypatch):
    import auvnav.fusion.warmup as fw
    import auvnav.vision.warmup as vw
    from auvnav.pipeline import start_kernel_warmup

    monkeypatch.setattr(fw, "fusion_kernels_cached", lambda: True)
    monkeypatch.setattr(vw, "vision_kernels_cached", lambda: True)

    for path in (True, False, None):
        q = RecordingQueue()
        start_kernel_warmup(q, camera=False, sonar_trajectory=path)
        assert [(n, a[1]) for n, a in q.calls] == [("warm_sonar_kernels", path)]
    sw.mark_sonar_kernels_compiled(True)
    q = RecordingQueue()
    start_kernel_warmup(q, camera=False, sonar_trajectory=True)
    assert q.calls == []  # that path is cached
    q = RecordingQueue()
    start_kernel_warmup(q, camera=False, sonar_trajectory=False)
    assert [n for n, _ in q.calls] == ["warm_sonar_kernels"]  # the other is not
    q = RecordingQueue()
    start_kernel_warmup(q, camera=False)
    assert [n for n, _ in q.calls] == ["warm_sonar_kernels"]  # nor both


def test_sonar_has_prior_follows_the_imu_the_run_uses():
    from auvnav.pipeline import sonar_has_prior
    from auvnav.sensors.registry import REGISTRY
    from auvnav.sim import make_sim_config, simulate

    b = simulate(make_sim_config({"camera": {"enabled": False}}, duration_s=5.0), seed=0).bundle
    assert sonar_has_prior(b)
    assert not sonar_has_prior(b, sensors=("dvl", "depth", "heading", "sonar"))
    assert not sonar_has_prior(b.replace_streams({REGISTRY["imu"].stream: None}))
