"""The camera warm-up on tiny inputs (:func:`auvnav.vision.warmup.warm_vision_kernels` without a bundle) compiles
exactly what a run's frame pairs then call: on its cache, registering pairs of a simulated mission compiles nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

WARM = """
from auvnav.vision.warmup import vision_kernels_cached, warm_vision_kernels
assert not vision_kernels_cached()
warm_vision_kernels()
assert vision_kernels_cached()
"""

PAIRS = r"""
import json
from numba.core import event
compiled = []
class Names(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
from auvnav.sim import make_sim_config, simulate
from auvnav.vision.egomotion import camera_relative_motions
b = simulate(make_sim_config({"sonar": {"enabled": False}}, duration_s=2.0), seed=1).bundle
event.register("numba:compile", Names())
rel, rep = camera_relative_motions(
    b.camera, b.meta.camera, altimeter=b.altimeter, attitude=b.attitude, every=1, pairs=slice(0, 3)
)
print(json.dumps([compiled, int(rep.ok.sum())]))
"""


@pytest.mark.slow
def test_the_tiny_input_warm_up_leaves_nothing_for_the_pairs_to_compile(tmp_path):
    """On a fresh cache, the warm-up leaves its stamp; three registered pairs afterwards compile nothing (~25 s)."""
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=src)
    subprocess.run([sys.executable, "-c", WARM], env=env, capture_output=True, text=True, check=True)
    r = subprocess.run([sys.executable, "-c", PAIRS], env=env, capture_output=True, text=True, check=True)
    compiled, ok = json.loads(r.stdout.strip().splitlines()[-1])
    assert ok == 3  # the pairs did run through the kernels
    assert compiled == [], compiled
    # the listener sees the compiles: the same pairs on a cache of their own compile the kernels (~10 s)
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "alone")
    r = subprocess.run([sys.executable, "-c", PAIRS], env=env, capture_output=True, text=True, check=True)
    compiled, ok = json.loads(r.stdout.strip().splitlines()[-1])
    assert ok == 3 and {"ransac_batch", "_ncc_mutual_window", "lm_system"} <= set(compiled), compiled
