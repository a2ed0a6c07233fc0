"""The seed lists of the benchmarks' ``--seeds`` options: ``"0-9"``, ``"3"``, ``"0-2,5,7-8"``."""

from __future__ import annotations

__all__ = ["parse_seeds"]


def parse_seeds(text: str) -> list[int]:
    """Seeds named by ``text``: comma-separated single seeds and inclusive ranges ``a-b``, in the order given."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.strip().partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out
