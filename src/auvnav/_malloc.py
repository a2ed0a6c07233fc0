"""glibc's heap kept between calls, for the ``auvnav`` command line and its own worker processes only (never at
library import, never in a program it starts).

Under glibc's default thresholds a freed block above the (dynamic) mmap threshold goes back to the kernel, and the
heap's top above 128 KiB is trimmed, so the sonar's scan-forming temporaries (megabytes each, allocated and freed
on every frame pair) are mapped, faulted in page by page and unmapped again on every call: hundreds of minor page
faults a pair (docs/benchmarks.md, 17y's and pf1's sections). :func:`tune_malloc` raises the three thresholds with
``mallopt`` so that freed memory stays in the process's heap and is reused:

- ``M_MMAP_THRESHOLD`` (-3) to 32 MiB: blocks below it come from the heap. Setting it turns glibc's dynamic
  threshold off; 32 MiB is the largest a 64-bit glibc accepts (``HEAP_MAX_SIZE / 2``);
- ``M_TRIM_THRESHOLD`` (-1) to 256 MiB: the heap's free top is returned to the kernel only above that;
- ``M_TOP_PAD`` (-2) to 64 MiB: each time the heap grows, it grows by that much more.

The option numbers are those of glibc's ``malloc/malloc.h`` ("mallopt options that actually do something").
The cost is memory: up to the trim threshold of freed heap stays resident in each process (measured in
docs/benchmarks.md, pf1's section). Values are unchanged (the allocator's placement only).

The spawned pool workers (new interpreters, where the parent's ``mallopt`` does not reach) get the same values
from their pool's initializer (:func:`worker_tuning` in the parent, handed over as an initializer argument;
:func:`apply_tuning` in the worker: :mod:`auvnav.executor`'s local pool, the camera simulator's pool). Nothing is
put into the environment, so any other program the process starts (a shell command, a viewer, a user's tool)
keeps glibc's defaults; a Dask cluster's workers are the user's processes and are left alone too. Nothing is done
when the user set any ``MALLOC_*`` variable or ``glibc.malloc`` tunable (theirs win, and reach every process by
the environment as they always do), when ``AUVNAV_MALLOC_TUNE=0``, or off glibc (musl, macOS, Windows: silently).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

TUNE_ENV = "AUVNAV_MALLOC_TUNE"
"""Environment variable: ``0`` (or ``false``, ``no``, ``off``) leaves glibc's allocator at its defaults."""

M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3

SETTINGS: tuple[tuple[int, str, int], ...] = (
    (M_MMAP_THRESHOLD, "MALLOC_MMAP_THRESHOLD_", 32 << 20),
    (M_TRIM_THRESHOLD, "MALLOC_TRIM_THRESHOLD_", 256 << 20),
    (M_TOP_PAD, "MALLOC_TOP_PAD_", 64 << 20),
)
"""``(mallopt option, glibc's environment alias, bytes)`` for each threshold raised (the alias: how a user sets
the same value by hand, for every process)."""

Tuning = tuple[tuple[int, int], ...]
"""``((mallopt option, bytes), ...)``: what :func:`apply_tuning` sets."""

_APPLIED: list[tuple[int, int]] = []
"""What :func:`tune_malloc` set in this process (empty: glibc's defaults, or the user's own)."""

_OFF = ("0", "false", "no", "off")


def _user_tuned(environ: Mapping[str, str]) -> bool:
    """Whether the user set glibc's allocator themselves (any ``MALLOC_*`` alias or a ``glibc.malloc`` tunable)."""
    return any(k.startswith("MALLOC_") for k in environ) or "glibc.malloc." in environ.get("GLIBC_TUNABLES", "")


def _is_glibc() -> bool:
    """Whether this process runs on glibc (musl, macOS and Windows have no ``CS_GNU_LIBC_VERSION``)."""
    try:
        return bool(os.confstr("CS_GNU_LIBC_VERSION"))
    except (AttributeError, ValueError, OSError):
        return False


def apply_tuning(settings: Tuning) -> bool:
    """Set each ``(mallopt option, bytes)`` of ``settings`` in this process with glibc's ``mallopt``.

    Returns
    -------
    bool
        True when every value was taken; False off glibc, without ``mallopt``, or when it refused one.
    """
    if not settings or not _is_glibc():
        return False
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
        mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
        mallopt.restype = ctypes.c_int
        return all([mallopt(int(option), int(value)) == 1 for option, value in settings])
    except (OSError, AttributeError, TypeError):
        return False


def tune_malloc(environ: Mapping[str, str] | None = None) -> bool:
    """Raise glibc's mmap / trim thresholds and top pad for this process and its own pool workers.

    Parameters
    ----------
    environ : mapping, optional
        The environment to read the user's settings from (``os.environ``); never written.

    Returns
    -------
    bool
        True when this process's thresholds were set (and :func:`worker_tuning` hands them to the pools it opens);
        False when skipped (opt-out, the user's own ``MALLOC_*`` settings, not glibc, ``mallopt`` not found or
        refusing a value).
    """
    env = os.environ if environ is None else environ
    if env.get(TUNE_ENV, "").strip().lower() in _OFF or _user_tuned(env) or not _is_glibc():
        return False
    settings = tuple((option, value) for option, _, value in SETTINGS)
    ok = apply_tuning(settings)
    if ok:
        _APPLIED[:] = settings
    return ok


def worker_tuning() -> Tuning:
    """What this process's own spawned workers should set (:func:`apply_tuning` in their initializer): the
    values :func:`tune_malloc` set here, or none (a library user's process, the opt-out, the user's own
    ``MALLOC_*`` settings, which the workers inherit by the environment)."""
    return tuple(_APPLIED)
