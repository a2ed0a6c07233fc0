"""Atomic output for the I/O layer: re-exports :mod:`auvnav.atomic` (where the implementation lives)."""

from ..atomic import atomic_dir, atomic_write_bytes, atomic_write_text

__all__ = ["atomic_dir", "atomic_write_bytes", "atomic_write_text"]
