"""The camera and sonar front ends in worker processes: the same results for any number of workers.

A short simulated pool mission with every sensor (camera frames on disk, as a real bundle) is run with the front
ends in this process (``run.workers=1``) and in a pool of two spawned workers; everything must be bit-identical.
"""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.config import load_config
from auvnav.pipeline import STAGES, run_mission
from auvnav.pipeline.frontends import camera_chunks, camera_every

CHUNK = 6


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    from auvnav.io import BundleWriter, read_bundle
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"fps": 4.0}}, duration_s=14.0)
    path = tmp_path_factory.mktemp("pool") / "bundle"
    with BundleWriter(path) as w:
        sim = simulate(cfg, seed=5, camera_dir=w.camera_dir)
        w.write_all(sim.bundle)
    return read_bundle(path)


def _run(bundle, workers: int, stages: list | None = None):
    cfg = load_config(overrides=[f"run.workers={workers}", f"run.camera_chunk_pairs={CHUNK}", "run.baselines=false"])
    progress = (lambda s, f: stages.append((s, f))) if stages is not None else None
    return run_mission(bundle, cfg, progress=progress)


@pytest.fixture(scope="module")
def runs(bundle):
    stages: list = []
    return _run(bundle, 1), _run(bundle, 2, stages), stages


def _same_motions(a, b) -> None:
    assert len(a) == len(b) > 0
    for k in ("t0", "t1", "delta", "cov"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_pooled_front_ends_equal_in_process(runs, bundle):
    serial, pooled, _ = runs
    assert serial.parallel["workers"] == 1 and pooled.parallel["workers"] == 2
    n_pairs = (len(bundle.camera) - 1) // camera_every(bundle, 4.0)
    assert pooled.parallel["camera_chunks"] == -(-n_pairs // CHUNK) and pooled.parallel["camera_chunks"] > 2
    assert set(serial.relative) == set(pooled.relative) == {"sonar", "camera"}
    for src in ("sonar", "camera"):
        _same_motions(serial.relative[src], pooled.relative[src])
    rs, rp = serial.reports["camera"], pooled.reports["camera"]
    assert rs.n_pairs == rp.n_pairs == n_pairs  # every pair, once, in time order
    assert np.all(np.diff(rp.t0) > 0)
    for k in ("t0", "t1", "ok", "putative", "inliers", "rms_px", "H_21", "scale"):
        np.testing.assert_array_equal(getattr(rs, k), getattr(rp, k), err_msg=k)
    assert rs.reasons == rp.reasons
    np.testing.assert_array_equal(serial.main.pos_n, pooled.main.pos_n)
    assert set(pooled.parallel["busy_s"]) == {"sonar", "camera"}
    assert pooled.wall_s > 0


def test_progress_finishes_stages_in_order(runs):
    *_, stages = runs
    ran = [s for s, f in stages if f == 1.0]
    assert ran == [s for s in STAGES if s in ran]
    assert {"prior", "sonar", "camera", "fusion"} <= set(ran)
    cam = [f for s, f in stages if s == "camera"]
    assert cam == sorted(cam) and cam[0] == 0.0 and cam[-1] == 1.0


def test_main_script_without_guard_runs_in_process(bundle, runs, monkeypatch):
    from auvnav import executor

    monkeypatch.setattr(executor, "_spawn_is_safe", lambda: False)
    res = _run(bundle, 2)
    assert res.parallel["workers"] == 1
    _same_motions(res.relative["camera"], runs[0].relative["camera"])


def test_chunks_cover_every_pair_once():
    assert camera_chunks(13, 5) == [(0, 5), (5, 10), (10, 13)]
    assert camera_chunks(0, 5) == [(0, 0)]


@pytest.mark.slow
def test_figures_drawn_in_the_pool_equal_in_process(runs, tmp_path):
    from auvnav.pipeline import start_kernel_warmup, worker_pool, write_outputs

    res = runs[1]
    cfg = load_config(overrides=["run.workers=2"])
    with worker_pool(cfg) as pool:
        assert pool is not None
        assert start_kernel_warmup(pool, cfg) is None  # the runs above left numba's cache valid
        pooled = write_outputs(res, tmp_path / "pooled", pool=pool)
    here = write_outputs(res, tmp_path / "here")
    assert pooled == here and len(pooled.figures) >= 6
    assert pooled.figures[0].paper_fig == "2-5"  # the camera figures come first, as the report reads
    for f in pooled.figures:
        assert (tmp_path / "pooled" / f.file).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with worker_pool(load_config(overrides=["run.workers=1"])) as pool:
        assert pool is None


def test_pose_homographies_match_the_registered_pairs(runs, bundle):
    """Frames placed on the floor with the true poses imply the same pair homographies as the images show."""
    from auvnav.fusion import interpolate_trajectory
    from auvnav.vision.mosaic import camera_heights, pose_floor_homographies

    res = runs[0]
    assert res.mosaic is not None and res.mosaic_kind == "pose"
    rep, spec, alt = res.reports["camera"], bundle.meta.camera, bundle.altimeter

    def floor_maps(t):
        tr = interpolate_trajectory(bundle.truth, t)
        rng_m = np.interp(t, alt.t[alt.valid], alt.altitude[alt.valid])
        h = camera_heights(rng_m, tr.att, spec, bundle.meta.altimeter.mount)
        return pose_floor_homographies(spec, tr.pos_n, tr.att, h)

    G0, G1 = floor_maps(rep.t0), floor_maps(rep.t1)
    w, h = spec.width, spec.height
    pts = np.array([[0.25 * w, 0.6 * h, 1.0], [0.75 * w, 0.6 * h, 1.0], [0.5 * w, 0.9 * h, 1.0]]).T

    def moved(H):
        q = H @ pts
        return q[:2] / q[2]

    gap, motion = [], []
    for k in np.flatnonzero(rep.ok):
        seen = moved(rep.H_21[k])
        gap.append(np.linalg.norm(moved(np.linalg.solve(G1[k], G0[k])) - seen, axis=0).max())
        motion.append(np.linalg.norm(seen - pts[:2], axis=0).max())
    assert len(gap) > 20
    # a wrong direction, yaw sign or mounting would be off by about the motion itself
    assert np.median(gap) < 0.06 * np.median(motion)


def test_warmup_skips_the_front_ends_a_bundle_does_not_have(monkeypatch):
    """On a fresh cache the camera and sonar warm-ups are queued only for a bundle with that stream (St Pere has
    neither: their ~9 s of compile would only take the fusion compile's second core)."""
    import auvnav.fusion.warmup as fw
    import auvnav.sonar.warmup as sw
    import auvnav.vision.warmup as vw
    from auvnav.pipeline import start_kernel_warmup

    for mod, name in ((fw, "fusion_kernels_cached"), (sw, "sonar_kernels_cached"), (vw, "vision_kernels_cached")):
        monkeypatch.setattr(mod, name, lambda *a, **k: False)

    class Queue:  # records what would run; a real pool would compile for ~20 s here
        kind, workers = "local", 2

        def __init__(self):
            self.names = []

        def submit(self, fn, *args):
            self.names.append(fn.__name__)

    for camera, sonar in ((True, True), (False, False), (True, False), (False, True)):
        q = Queue()
        start_kernel_warmup(q, camera=camera, sonar=sonar)
        assert q.names[:2] == ["warm_fusion_parts", "warm_fusion_kernels"]
        assert ("_warm_vision_kernels" in q.names) == camera
        assert ("warm_sonar_kernels" in q.names) == sonar
