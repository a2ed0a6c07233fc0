"""The fusion kernels called from Python, compiled ahead of time at install (numba's ``pycc``), else numba's JIT.

:func:`auvnav.fusion.run_filter` calls :func:`auvnav.fusion._kernel.filter_loop` and the smoother calls
``rts_loop`` and ``clones_smooth``, each with one fixed signature (C-contiguous writable arrays and plain scalars:
``auvnav.fusion.filter._fixed``). Compiled by numba's JIT they cost about 23 s of CPU on a first run. ``pip
install`` builds them once ahead of time into the extension module ``auvnav.fusion._aot_fusion`` (``setup.py``
runs :func:`build` in a fresh interpreter: ``python src/auvnav/fusion/_aot.py OUT.so``), for a generic CPU of the
machine's architecture (the same instructions run on any such CPU; the arithmetic is the JIT's, see below).

At run time :func:`kernels` hands out the ahead-of-time functions when the module is there and was built from
these sources by this numba and Python (a stamp compiled into the module and computed again here), else numba's
JIT dispatchers; :func:`kernel_path_note` is the one line that says which (``auvnav run`` prints it and keeps it
in run.json). An ahead-of-time function takes exactly its signature, so each call is checked first (dtype,
dimensions, C order, writable; scalar types); a call with other types goes to the JIT dispatcher and is named in
that line. ``tests/test_fusion_aot.py`` compares the two paths array for array.

Why the results are the JIT's to the bit: both are LLVM at the same optimisation level from the same numba IR,
without fast-math (no reassociation, no fused multiply-add contraction), so the generic-CPU code does the same
floating-point operations in the same order; ``benchmarks/bench_compile.py --results`` found every one of its 110
arrays identical (docs/benchmarks.md, "Ahead-of-time fusion kernels").

Set ``AUVNAV_AOT=0`` to skip the module (the JIT path) and, at install, to skip building it.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["AOT_MODULE", "KERNELS", "Kernels", "build", "expected_stamp", "kernel_path_note", "kernels"]

AOT_MODULE = "_aot_fusion"

# the argument types of the kernels called from Python (codes of ``signature``): the one signature each is called
# with (``auvnav.fusion.filter._fixed``); ``auvnav.fusion.warmup`` compiles the JIT with the same
FILTER_LOOP = (
    "f1 f3 f2 f2 f3 f3 f3 f3 f3 f2 b1 f1 f1 b f8 f2 f2 f2 f2 f2 f2 f2 f1 f1 f2 f2 i8 i8 i8 i8 i8 i8 f2 i1 i1 i1 f2 b2 "
    "f8 f8 f1 f2 f1 f8 f1 f1 f8 f2 f1 f8 f8 f8 f2 f3 i1 f1 f2 f3 i1 i1 i1 i1 i8 i8 f1 b i8 i8 f1 i8 b f2 f2 f3 f2 f2 "
    "f3 f2 f2 f1 i1 f3 f3 f3 f2 f3 f2 i1 i1 i1 i1"
)
RTS_LOOP = "f2 f3 f2 f2 f3 f3 f3 f2 f3 f3"
CLONES_SMOOTH = "f2 f3 f2 f2 f3 f3 f3 f2 f3 f3 i1 f2 i1 i1 f2 f3 f3 f3 i1 i1 b1 i2 f1 f1 f1 f1 f1 f1 f1"
# name, return type ("i8" or None), argument codes
KERNELS = (("filter_loop", "i8", FILTER_LOOP), ("rts_loop", None, RTS_LOOP), ("clones_smooth", None, CLONES_SMOOTH))

# the modules whose source is compiled into the kernels (the stamp hashes them), relative to the package auvnav
_SOURCES = (
    "fusion/_kernel.py",
    "sensors/_so3.py",
    "sensors/attitude.py",
    "sensors/depth.py",
    "sensors/dvl.py",
    "sensors/heading.py",
    "sensors/position.py",
    "sensors/relative.py",
)

# dtype kind/itemsize and dimensions of each array code; scalar codes map to their Python type
_ARRAYS = {
    "f1": ("f", 8, 1),
    "f2": ("f", 8, 2),
    "f3": ("f", 8, 3),
    "i1": ("i", 8, 1),
    "i2": ("i", 8, 2),
    "b1": ("b", 1, 1),
    "b2": ("b", 1, 2),
}
_SCALARS: dict[str, type] = {"i8": int, "f8": float, "b": bool}


def signature(spec: str) -> tuple[Any, ...]:
    """numba argument types of a code string (f1/f2/f3 float64 arrays of 1-3 dimensions, i1/i2 int64 arrays,
    b1/b2 bool arrays, all C-contiguous; i8/f8/b int64, float64 and bool scalars)."""
    from numba import types as nt

    dtypes = {"f": nt.float64, "i": nt.int64, "b": nt.bool_}
    scalars = {"i8": nt.int64, "f8": nt.float64, "b": nt.boolean}
    out = []
    for c in spec.split():
        if c in _ARRAYS:
            kind, _, ndim = _ARRAYS[c]
            out.append(nt.Array(dtypes[kind], ndim, "C"))
        else:
            out.append(scalars[c])
    return tuple(out)


def _package_dir() -> Path:
    return Path(__file__).resolve().parent.parent


def expected_stamp(package_dir: Path | None = None) -> int:
    """The stamp an ahead-of-time module of these kernels carries: a hash of the kernel modules' sources, the
    signatures, numba's, llvmlite's and Python's versions and the machine's architecture (a 60-bit integer)."""
    import llvmlite
    import numba

    h = hashlib.sha256(
        f"{numba.__version__} {llvmlite.__version__} {sys.version} {platform.machine()} {KERNELS}".encode()
    )
    base = package_dir or _package_dir()
    for rel in _SOURCES:
        h.update((base / rel).read_bytes())
    return int(h.hexdigest()[:15], 16)


def build(output: str | os.PathLike[str]) -> None:
    """Compile the kernels of :data:`KERNELS` ahead of time into the extension module file ``output`` (its name
    must be ``_aot_fusion`` plus the interpreter's extension suffix), with the stamp of :func:`expected_stamp`.

    numba's ``pycc`` (pending deprecation in numba 0.68, still its AOT compiler) with a C compiler; a generic CPU
    of this architecture. About 30 s of CPU. Imports :mod:`auvnav.fusion._kernel`, so run it where that imports
    (the ``__main__`` block below sets that up without the rest of auvnav).
    """
    import warnings

    from numba import types as nt

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending-deprecation warning: this is the use it warns about
        from numba.pycc import CC

    from . import _kernel

    out = Path(output).resolve()
    name = out.name.split(".")[0]
    if name != AOT_MODULE:
        raise ValueError(f"{out}: the module file must be named {AOT_MODULE}<extension suffix>")
    cc = CC(name)
    cc.output_dir = str(out.parent)
    cc.output_file = out.name
    cc.verbose = False
    stamp = expected_stamp()

    def source_stamp() -> int:
        return stamp

    cc.export("source_stamp", nt.int64())(source_stamp)
    for fname, ret, spec in KERNELS:
        fn = getattr(_kernel, fname)
        while hasattr(fn, "py_func"):  # the Python function under numba's decorator(s)
            fn = fn.py_func
        restype = nt.int64 if ret == "i8" else nt.none
        cc.export(fname, restype(*signature(spec)))(fn)
    cc.compile()


def _matches(args: Sequence[Any], codes: Sequence[str]) -> bool:
    """Whether ``args`` are exactly the types of ``codes`` (the ahead-of-time function checks only item sizes)."""
    import numpy as np

    if len(args) != len(codes):
        return False
    for a, c in zip(args, codes, strict=True):
        if c in _ARRAYS:
            kind, size, ndim = _ARRAYS[c]
            if not (
                isinstance(a, np.ndarray)
                and a.dtype.kind == kind
                and a.dtype.itemsize == size
                and a.dtype.isnative
                and a.ndim == ndim
                and a.flags.c_contiguous
                and a.flags.aligned
                and a.flags.writeable
            ):
                return False
        elif type(a) is not _SCALARS[c]:
            return False
    return True


@dataclass
class Kernels:
    """The kernels the fusion calls from Python and which path they come from.

    Attributes
    ----------
    aot : bool
        True: the ahead-of-time module's functions (each call checked against its signature); False: numba's
        JIT dispatchers of :mod:`auvnav.fusion._kernel`.
    reason : str
        Why the JIT path, when it is (empty otherwise).
    origin : str
        The module file of the ahead-of-time path (empty otherwise).
    mismatched : set of str
        Kernels that were called with other argument types than their signature and went to the JIT.
    """

    aot: bool
    reason: str = ""
    origin: str = ""
    mismatched: set[str] = field(default_factory=set)
    _fns: dict[str, Callable[..., Any]] = field(default_factory=dict, repr=False)

    def __getattr__(self, name: str) -> Callable[..., Any]:
        try:
            return self.__dict__["_fns"][name]
        except KeyError:
            raise AttributeError(name) from None


def _checked(
    name: str, aot_fn: Callable[..., Any], jit_fn: Callable[..., Any], codes: Sequence[str], ks: Kernels
) -> Callable[..., Any]:
    """``aot_fn`` behind a check of its signature; a call with other types goes to ``jit_fn`` (numba's JIT
    dispatcher, which compiles for them) and is recorded in ``ks.mismatched``."""

    def call(*args: Any) -> Any:
        if _matches(args, codes):
            return aot_fn(*args)
        ks.mismatched.add(name)
        return jit_fn(*args)

    call.__name__ = name
    return call


def _load(module: Any, where: str) -> Kernels:
    """The :class:`Kernels` of an imported ahead-of-time ``module`` (or its refusal, on the JIT path)."""
    from . import _kernel

    jit = Kernels(False, _fns={n: getattr(_kernel, n) for n, _, _ in KERNELS})
    try:
        got = int(module.source_stamp())
    except Exception as exc:  # not a module of ours
        jit.reason = f"{where} has no stamp ({exc})"
        return jit
    if got != expected_stamp():
        jit.reason = f"{where} was built from other sources or by another numba/Python (reinstall: pip install .)"
        return jit
    missing = [n for n, _, _ in KERNELS if not hasattr(module, n)]
    if missing:
        jit.reason = f"{where} lacks {', '.join(missing)}"
        return jit
    ks = Kernels(True, origin=where)
    ks._fns.update(
        {n: _checked(n, getattr(module, n), getattr(_kernel, n), spec.split(), ks) for n, _, spec in KERNELS}
    )
    return ks


@functools.cache
def kernels() -> Kernels:
    """The fusion kernels called from Python: the ahead-of-time module's when it is valid, else numba's JIT
    (module docstring). Decided once per process."""
    from . import _kernel

    def jit(reason: str) -> Kernels:
        return Kernels(False, reason=reason, _fns={n: getattr(_kernel, n) for n, _, _ in KERNELS})

    if os.environ.get("AUVNAV_AOT", "1").strip() == "0":
        return jit("AUVNAV_AOT=0")
    try:
        from . import _aot_fusion  # type: ignore[attr-defined]
    except ImportError as exc:
        return jit(f"no ahead-of-time module ({exc}; pip install . builds it)")
    return _load(_aot_fusion, Path(str(getattr(_aot_fusion, "__file__", AOT_MODULE))).name)


def kernel_path_note() -> str:
    """One line: which path the fusion kernels take (and, on the JIT path, why: it compiles on a first run)."""
    ks = kernels()
    if ks.aot:
        line = f"fusion kernels: ahead-of-time build ({ks.origin})"
        if ks.mismatched:
            line += f"; {', '.join(sorted(ks.mismatched))} called with other argument types: numba JIT for those"
        return line
    return f"fusion kernels: numba JIT, compiled once per install ({ks.reason})"


def _main(argv: Sequence[str]) -> int:
    """``python _aot.py OUT``: build the module into OUT with this file's auvnav sources, without importing the
    rest of auvnav (the build environment has numba and numpy only): its packages are entered as bare namespaces."""
    import tempfile
    import types

    if len(argv) != 1:
        print("usage: python _aot.py OUTPUT_MODULE_FILE", file=sys.stderr)
        return 2
    pkg = Path(__file__).resolve().parent.parent
    # numba's cache of the kernels' pieces (compiled on the way) goes to a scratch folder, not the source tree,
    # removed afterwards (each install would otherwise leave one in the temporary folder)
    scratch = tempfile.mkdtemp(prefix="auvnav-aot-")
    os.environ["NUMBA_CACHE_DIR"] = scratch
    for name, path in (("auvnav", pkg), ("auvnav.fusion", pkg / "fusion"), ("auvnav.sensors", pkg / "sensors")):
        mod = types.ModuleType(name)
        mod.__path__ = [str(path)]
        sys.modules[name] = mod
    import importlib
    import shutil

    try:
        importlib.import_module("auvnav.fusion._aot").build(argv[0])
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
