"""auvnav's own marker that a set of numba kernels of this exact source was compiled into numba's on-disk cache.

numba's cache files are not read (their layout is not a public API). Instead, whoever compiles a kernel set (a
warm-up, or the first run that used it) leaves a stamp file; whoever wants to know whether a warm-up is needed
looks for it. The name hashes the kernel modules' sources, the numba and Python versions and the machine; it lives
in numba's cache folder (``NUMBA_CACHE_DIR``, else the first module's ``__pycache__``), so clearing that cache
clears the stamp too.

Public API
----------
``kernel_stamp(kind, modules) -> Path``
    The stamp file of the kernel set ``kind`` (e.g. ``"fusion"``) compiled from ``modules``.
``kernels_cached(kind, modules) -> bool``
    Whether the stamp exists (False when it cannot be looked at).
``mark_kernels_compiled(kind, modules) -> None``
    Leave the stamp (best effort: an unwritable cache folder only costs a later warm-up).

Users: :mod:`auvnav.fusion.warmup`, :mod:`auvnav.vision.warmup` and :mod:`auvnav.sonar.warmup`. A foundation
utility (layer L0++, above :mod:`auvnav.atomic`).
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from .atomic import atomic_write_text
from .errors import AuvnavError

__all__ = ["kernel_stamp", "kernels_cached", "mark_kernels_compiled"]


def kernel_stamp(kind: str, modules: Sequence[ModuleType]) -> Path:
    """The stamp file of the ``kind`` kernels compiled from ``modules`` (module docstring)."""
    import numba

    h = hashlib.sha256(f"{numba.__version__} {sys.version} {platform.machine()}".encode())
    for mod in modules:
        h.update(Path(str(mod.__file__)).read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR")
    folder = Path(base) if base else Path(str(modules[0].__file__)).parent / "__pycache__"
    return folder / f"auvnav-{kind}-kernels-{h.hexdigest()[:20]}.compiled"


def kernels_cached(kind: str, modules: Sequence[ModuleType]) -> bool:
    """Whether :func:`kernel_stamp` exists (False when it cannot be looked at)."""
    try:
        return kernel_stamp(kind, modules).is_file()
    except OSError:
        return False


def mark_kernels_compiled(kind: str, modules: Sequence[ModuleType]) -> None:
    """Leave the stamp of :func:`kernel_stamp` (best effort: an unwritable cache folder only costs a warm-up)."""
    try:
        path = kernel_stamp(kind, modules)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, "compiled\n")
    except (OSError, AuvnavError):
        pass
