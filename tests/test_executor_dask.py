"""The executor seam on a real Dask cluster: a scheduler and two workers on 127.0.0.1, started here.

Results on Dask must equal the local executor's bit for bit (a task's result depends on its inputs alone); a
worker killed mid-batch leaves the batch to finish on the other one with nothing half-written; an unreachable
scheduler is one line and exit code 2.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from auvnav.campaign import run_batch, run_montecarlo
from auvnav.config import load_config
from auvnav.executor import open_pool

REPO = Path(__file__).resolve().parents[1]


class Cluster:
    """``dask scheduler`` plus ``n`` single-threaded ``dask worker`` processes on loopback (random ports)."""

    def __init__(self, tmp: Path, n_workers: int = 2) -> None:
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.file = tmp / "scheduler.json"
        env = dict(os.environ)
        # the tests folder too: a task defined there (_channel_task) is pickled by reference, imported where it runs
        path = [str(REPO / "src"), str(REPO / "tests"), env.get("PYTHONPATH", "")]
        env["PYTHONPATH"] = os.pathsep.join(path).rstrip(os.pathsep)
        env["DASK_DISTRIBUTED__WORKER__DAEMON"] = "False"
        self.env = env
        self.scheduler = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0"]
            + ["--no-dashboard", "--scheduler-file", str(self.file)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while not self.file.exists():
            if time.monotonic() > deadline or self.scheduler.poll() is not None:
                self.close()
                pytest.fail("the dask scheduler did not start")
            time.sleep(0.2)
        import json

        while True:
            try:
                self.address = json.loads(self.file.read_text())["address"]
                break
            except (ValueError, KeyError):
                time.sleep(0.1)
        self.workers = [self._worker(k) for k in range(n_workers)]
        from distributed import Client

        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n_workers, timeout=120)

    def _worker(self, k: int) -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny"]
            + ["--no-dashboard", "--host", "127.0.0.1", "--name", f"w{k}", "--local-directory", str(self.tmp)],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    def close(self) -> None:
        for p in [*getattr(self, "workers", []), self.scheduler]:
            if p.poll() is None:
                p.terminate()
        for p in [*getattr(self, "workers", []), self.scheduler]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("dask"))
    yield c
    c.close()


def _simulate(path: Path, seed: int, duration: float = 12.0, camera: bool = False) -> Path:
    from auvnav.io import BundleWriter
    from auvnav.sim import make_sim_config, simulate

    data = {"camera": {"enabled": camera, "fps": 4.0}, "sonar": {"enabled": False}}
    cfg = make_sim_config(data, duration_s=duration)
    with BundleWriter(path) as w:
        sim = simulate(cfg, seed=seed, camera_dir=w.camera_dir)
        w.write_all(sim.bundle)
    return path


@pytest.fixture(scope="module")
def missions(tmp_path_factory):
    root = tmp_path_factory.mktemp("missions")
    return [_simulate(root / f"dive{k}", seed=k) for k in range(3)]


FAST = ["run.figures=false"]


def _outputs(run_dir: Path) -> dict[str, bytes]:
    """Every estimate and metric a run wrote (run.json holds timings and is left out)."""
    files = [run_dir / "trajectory.csv", run_dir / "metrics.json", *sorted((run_dir / "estimators").glob("*.csv"))]
    return {f.name: f.read_bytes() for f in files}


def test_batch_on_dask_equals_local(cluster, missions, tmp_path):
    cfg = load_config(overrides=FAST)
    local = run_batch(missions, tmp_path / "local", config=cfg, workers=1)
    dask = run_batch(missions, tmp_path / "dask", config=cfg, scheduler=cluster.address)
    assert dask.executor["kind"] == "dask" and dask.executor["workers"] == 2
    assert [r.status for r in local.rows] == [r.status for r in dask.rows] == ["done"] * 3
    assert len({r.worker for r in dask.rows}) == 2  # the missions were spread over both workers
    for r in local.rows:
        assert _outputs(tmp_path / "local" / "missions" / r.name) == _outputs(tmp_path / "dask" / "missions" / r.name)
    for a, b in zip(local.rows, dask.rows, strict=True):
        assert a.ate_fused_m == b.ate_fused_m and a.distance_m == b.distance_m and a.gated == b.gated
    text = (tmp_path / "dask" / "campaign.csv").read_text().splitlines()
    assert text[0].startswith("name,bundle,status") and len(text) == 4
    # a rerun skips the complete missions
    again = run_batch(missions, tmp_path / "dask", config=cfg, scheduler=cluster.address)
    assert [r.status for r in again.rows] == ["complete"] * 3


@pytest.mark.parametrize("kind", ["in-process", "local", "dask"])
def test_a_progress_channel_brings_each_message_back_while_the_task_runs(cluster, tmp_path, kind):
    """The channel back from the tasks, per executor (in this process, the local pool's manager queue, Dask's
    event topic): each task waits for its first message to reach this process before it goes on, so the
    messages come as they are sent, not when the task ends; all of them, each task's in order, by the close."""
    from _channel_task import echo_task
    from auvnav.executor import progress_channel

    got: dict[int, list] = {}
    lock = threading.Lock()

    def sink(message) -> None:
        k, what, x = message
        with lock:
            got.setdefault(int(k), []).append((what, x))
        if what == "start":
            (tmp_path / f"ack-{int(k)}").touch()

    how = {"in-process": {"workers": 1}, "local": {"workers": 2}, "dask": {"scheduler": cluster.address}}[kind]
    with open_pool(**how) as pool:
        assert (pool.kind if pool is not None else "in-process") == kind
        with progress_channel(pool, sink) as send:
            if pool is None:
                ok = [echo_task(k, str(tmp_path), send) for k in range(4)]
            else:
                ok = [f.result(timeout=600) for f in [pool.submit(echo_task, k, str(tmp_path), send) for k in range(4)]]
    assert ok == [True] * 4
    assert got == {k: [("start", 0.0)] + [("step", float(i)) for i in range(5)] for k in range(4)}


def test_montecarlo_on_dask_equals_local(cluster, tmp_path):
    """... and each seed's stages reach ``stage_progress`` on either executor, the same stages in the same order
    (simulate, then the pipeline's), each stage from its start to its end."""
    cfg = load_config(overrides=[*FAST, "sim.camera.enabled=false", "sim.sonar.enabled=false"])
    kw = {"scenario": "pool", "duration_s": 12.0, "config": cfg}
    stages: dict[str, dict[int, list]] = {"local": {}, "dask": {}}

    def on(where: str):
        return lambda seed, stage, f: stages[where].setdefault(seed, []).append((stage, f))

    local = run_montecarlo(4, tmp_path / "local", workers=1, stage_progress=on("local"), **kw)
    dask = run_montecarlo(4, tmp_path / "dask", scheduler=cluster.address, stage_progress=on("dask"), **kw)
    assert sorted(stages["local"]) == sorted(stages["dask"]) == [0, 1, 2, 3]
    for seed, calls in stages["local"].items():
        names = list(dict.fromkeys(name for name, _ in calls))
        assert names[0] == "simulate" and "fusion" in names and "outputs" in names, names
        assert names == list(dict.fromkeys(name for name, _ in stages["dask"][seed]))
        for name in names:  # each stage told from its start to its end, rising
            fs = [f for n, f in calls if n == name]
            assert fs == sorted(fs) and fs[-1] == 1.0, (name, fs)
    assert local.seeds == dask.seeds == (0, 1, 2, 3) and not local.failed
    for est in ("fused", "smoothed"):
        np.testing.assert_array_equal(local.nees[est], dask.nees[est])
        assert local.nees[est].shape[0] == 4 and local.nees[est].shape[2] == 4
    assert local.consistency == dask.consistency
    assert set(local.consistency["fused"]) == {"position", "velocity", "roll_pitch", "yaw"}
    for k in ("montecarlo.json", "montecarlo.csv", "nees.png", "ate.png"):
        assert (tmp_path / "dask" / k).is_file()


def test_run_front_ends_on_dask_equal_local(cluster, tmp_path):
    """The camera chunks of one run sent to the Dask workers: the same motions and estimate as in-process."""
    from auvnav.io import read_bundle
    from auvnav.pipeline import run_mission

    b = read_bundle(_simulate(tmp_path / "cam", seed=3, duration=10.0, camera=True))
    base = ["run.camera_chunk_pairs=6", "run.baselines=false"]
    here = run_mission(b, load_config(overrides=[*base, "run.workers=1"]))
    cfg = load_config(overrides=[*base, f"run.scheduler={cluster.address}"])
    from auvnav.pipeline import worker_pool

    with worker_pool(cfg) as pool:
        assert pool is not None and pool.kind == "dask"
        there = run_mission(b, cfg, pool=pool)
    assert there.parallel["workers"] == 2 and there.parallel["camera_chunks"] > 2
    a, c = here.relative["camera"], there.relative["camera"]
    for k in ("t0", "t1", "delta", "cov"):
        np.testing.assert_array_equal(getattr(a, k), getattr(c, k), err_msg=k)
    np.testing.assert_array_equal(here.estimates["fused"].pos_n, there.estimates["fused"].pos_n)


def test_batch_survives_a_killed_worker(tmp_path, missions):
    c = Cluster(tmp_path / "cl")
    try:
        extra = [_simulate(tmp_path / f"more{k}", seed=10 + k) for k in range(3)]
        out = tmp_path / "camp"
        done: dict = {}

        def go() -> None:
            done["camp"] = run_batch([*missions, *extra], out, config=load_config(overrides=FAST), scheduler=c.address)

        th = threading.Thread(target=go)
        th.start()
        deadline = time.monotonic() + 300
        while not list((out / "missions").glob(".*auvnav-tmp*")) and time.monotonic() < deadline:
            time.sleep(0.05)  # kill a worker while it is writing a run folder
        c.workers[0].send_signal(signal.SIGKILL)
        c.workers[0].wait(timeout=30)  # reaped, as a nanny or init would: its pid is then gone
        th.join(timeout=600)
        assert not th.is_alive()
        camp = done["camp"]
        assert [r.status for r in camp.rows] == ["done"] * 6
        for r in camp.rows:
            assert (out / "missions" / r.name / "run.json").is_file()
        assert not list((out / "missions").glob(".*"))  # no temporary folder of the killed task is left
    finally:
        c.close()


def test_unreachable_scheduler_is_one_line(tmp_path, missions):
    from auvnav.errors import ConfigError

    with pytest.raises(ConfigError, match="cannot reach the Dask scheduler"):
        with open_pool(scheduler="tcp://127.0.0.1:9", timeout_s=1.0):
            pass
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    p = subprocess.run(
        [sys.executable, "-m", "auvnav", "batch", str(missions[0]), "--out", str(tmp_path / "o")]
        + ["--scheduler", "tcp://127.0.0.1:9"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0] and "Traceback" not in p.stderr


def test_batch_refuses_a_users_folder_and_a_bundle_inside(tmp_path, missions):
    from auvnav.errors import OutputError

    mine = tmp_path / "precious"
    mine.mkdir()
    (mine / "thesis.tex").write_text("x")
    with pytest.raises(OutputError, match="did not write"):
        run_batch(missions[:1], mine, workers=1)
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]
    with pytest.raises(OutputError):
        run_batch(missions[:1], missions[0] / "camp", workers=1)
    assert not (missions[0] / "camp").exists()
