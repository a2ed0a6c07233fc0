"""The fusion kernels' ahead-of-time path (auvnav.fusion._aot): the same arrays as numba's JIT, calls checked
against the signature, a stale or foreign module refused with its reason."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from auvnav.fusion import _aot, _kernel
from auvnav.fusion import filter as filter_mod
from auvnav.fusion.config import FusionConfig
from auvnav.fusion.filter import run_filter
from auvnav.sim import make_sim_config, simulate
from auvnav.types import RelativeMotions

SRC = Path(_aot.__file__).resolve()


def _jit() -> _aot.Kernels:
    return _aot.Kernels(False, reason="test", _fns={n: getattr(_kernel, n) for n, _, _ in _aot.KERNELS})


def _arrays(every: bool) -> dict[str, np.ndarray]:
    """Every array of a filtered and smoothed 30 s mission with USBL fixes and a relative-motion source (the
    clone-aware smoother), ``every`` optional state on or none."""
    sim = {"camera": {"enabled": False}, "sonar": {"enabled": False}, "usbl": {"enabled": True}}
    b = simulate(make_sim_config(sim, duration_s=30.0), seed=2).bundle
    tr = b.truth
    k = np.arange(0, len(tr), max(1, len(tr) // 12))
    rng = np.random.default_rng(0)
    d = tr.pos_n[k[1:]] - tr.pos_n[k[:-1]]
    yaw = tr.att.as_euler("ZYX")[:, 0][k[:-1]]
    delta = np.stack([np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1], -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]])
    delta = np.c_[delta.T, np.zeros(k.size - 1)] + rng.normal(0.0, 0.03, (k.size - 1, 3))
    cov = np.tile(np.diag([0.03**2, 0.03**2, 0.03**2]), (k.size - 1, 1, 1))
    rel = [RelativeMotions(t0=tr.t[k[:-1]], t1=tr.t[k[1:]], delta=delta, cov=cov, source="camera")]
    on = dict.fromkeys(("estimate_dvl_scale", "estimate_heading_offset", "estimate_gyro_scale"), True)
    r = run_filter(b, FusionConfig(**on) if every else None, relative=rel, smooth=True)
    out = {}
    for which in ("trajectory", "smoothed"):
        t = getattr(r, which)
        for f in ("pos_n", "vel_n", "pos_cov_n", "vel_cov_n", "att_cov"):
            out[f"{which}.{f}"] = np.asarray(getattr(t, f))
        out[f"{which}.att"] = t.att.as_matrix()
    for key, a in r.nis.items():
        out[f"nis.{key}"] = np.asarray(a, dtype=float)
    out["ba"], out["bg"] = r.accel_bias_b, r.gyro_bias_b
    return out


def test_aot_and_jit_paths_give_identical_arrays(monkeypatch):
    ks = _aot.kernels()
    if not ks.aot:
        pytest.skip(f"no ahead-of-time build in this install: {ks.reason}")
    for every in (False, True):
        aot = _arrays(every)
        assert not ks.mismatched, "the filter called an AOT kernel with other types than its signature"
        with monkeypatch.context() as m:
            m.setattr(_aot, "kernels", _jit)
            m.setattr(filter_mod, "kernels", _jit)
            jit = _arrays(every)
        assert set(aot) == set(jit)
        for key in aot:
            assert np.array_equal(aot[key], jit[key], equal_nan=True), key


def test_a_call_off_the_signature_goes_to_the_jit():
    calls: list[str] = []
    ks = _aot.Kernels(True, origin="x.so")
    fn = _aot._checked("k", lambda *a: calls.append("aot"), lambda *a: calls.append("jit"), "f2 i8 b".split(), ks)
    a = np.zeros((3, 4))
    fn(a, 3, True)
    assert calls == ["aot"] and not ks.mismatched
    ro = a.copy()
    ro.flags.writeable = False
    for args in ((np.asfortranarray(a), 3, True), (a[:, ::2], 3, True), (ro, 3, True), (a.astype(np.int64), 3, True),
                 (a[0], 3, True), (a, True, True), (a, 3.0, True), (a, 3, 1), (a, 3)):  # fmt: skip
        calls.clear()
        fn(*args)
        assert calls == ["jit"], args
    assert ks.mismatched == {"k"}
    assert "k called with other argument types" in _note(ks)


def _note(ks: _aot.Kernels) -> str:
    saved = _aot.kernels
    try:
        _aot.kernels = lambda: ks  # type: ignore[assignment]
        return _aot.kernel_path_note()
    finally:
        _aot.kernels = saved  # type: ignore[assignment]


class _Module:
    def __init__(self, stamp: int, names=("filter_loop", "rts_loop", "clones_smooth")):
        self._stamp = stamp
        for n in names:
            setattr(self, n, lambda *a: None)

    def source_stamp(self) -> int:
        return self._stamp


def test_a_module_of_other_sources_is_refused_with_its_reason():
    ok = _aot._load(_Module(_aot.expected_stamp()), "m.so")
    assert ok.aot and ok.origin == "m.so"
    assert _note(ok) == "fusion kernels: ahead-of-time build (m.so)"
    stale = _aot._load(_Module(_aot.expected_stamp() ^ 1), "m.so")
    assert not stale.aot and "built from other sources" in stale.reason
    assert stale.filter_loop is _kernel.filter_loop
    assert _note(stale).startswith("fusion kernels: numba JIT, compiled once per install (m.so was built from")
    short = _aot._load(_Module(_aot.expected_stamp(), names=("filter_loop",)), "m.so")
    assert not short.aot and short.reason == "m.so lacks rts_loop, clones_smooth"
    assert not _aot._load(object(), "m.so").aot


def test_the_stamp_follows_the_kernel_sources(tmp_path):
    pkg = SRC.parent.parent
    for rel in _aot._SOURCES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes((pkg / rel).read_bytes())
    assert _aot.expected_stamp(tmp_path) == _aot.expected_stamp()
    with open(tmp_path / "sensors" / "dvl.py", "a") as f:
        f.write("\n")
    assert _aot.expected_stamp(tmp_path) != _aot.expected_stamp()


@pytest.mark.slow
def test_the_build_gives_a_module_that_loads(tmp_path):
    """The install's build step (setup.py runs it) into a scratch folder; about 30 s of CPU."""
    out = tmp_path / f"{_aot.AOT_MODULE}{sysconfig.get_config_var('EXT_SUFFIX')}"
    subprocess.run([sys.executable, str(SRC), str(out)], check=True)
    spec = importlib.util.spec_from_file_location(_aot.AOT_MODULE, out)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ks = _aot._load(mod, out.name)
    assert ks.aot, ks.reason
