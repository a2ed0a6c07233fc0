"""The fusion warm-up's second worker (:func:`auvnav.fusion.warmup.warm_fusion_parts`) compiles exactly the
signatures the filter and the smoother use, so that numba's on-disk cache hands them over to the first worker."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PARTS = """
from auvnav.fusion.warmup import warm_fusion_parts
warm_fusion_parts()
"""

KERNELS = r"""
import json
from numba.core import event
compiled = []
class Names(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", Names())
from auvnav.fusion.warmup import warm_fusion_kernels
warm_fusion_kernels()
print(json.dumps(compiled))
"""

# what warm_fusion_parts calls (and the loop helpers they call)
PART_NAMES = {
    "exp_so3",
    "skew",
    "wrap_angle",
    "dvl_model",
    "depth_model",
    "compass_model",
    "roll_pitch_model",
    "position_model",
    "relative_motion_model",
    "yaw_jacobian",
    "mat_mul",
    "mat_mul_t",
    "mat_vec",
    "mat_t_vec",
    "_update",
    "_chol_small",
    "rts_loop",
    "_solve_t",
    "_log",
}


@pytest.mark.slow
def test_the_kernels_warm_up_loads_the_parts_from_the_cache(tmp_path):
    """On a fresh cache, the parts' warm-up first; the kernels' warm-up then compiles none of them (~20 s)."""
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=src)
    subprocess.run([sys.executable, "-c", PARTS], env=env, capture_output=True, text=True, check=True)
    r = subprocess.run([sys.executable, "-c", KERNELS], env=env, capture_output=True, text=True, check=True)
    compiled = json.loads(r.stdout.strip().splitlines()[-1])
    assert "filter_loop" in compiled and "_propagate" in compiled  # the epoch loop's own pieces compiled here
    assert PART_NAMES.isdisjoint(compiled), sorted(PART_NAMES.intersection(compiled))
