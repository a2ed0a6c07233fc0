"""Shared test fixtures: the real-data folder (``../shared/data``), skipped with a reason when absent."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


def shared_data(name: str) -> Path:
    """Path of ``../shared/data/<name>``; skips the calling test when it is absent."""
    path = SHARED_DATA / name
    if not path.exists():
        pytest.skip(f"real data {path} is absent (it lives in ../shared/data beside the repository)")
    return path


@pytest.fixture
def data_dir():
    """Fixture form of :func:`shared_data`: ``data_dir("ping360")``."""
    return shared_data


EXAMPLE_BUNDLE = REPO / "examples" / "tiny_bundle"
"""The hand-written example bundle shipped with the repository (imu, dvl, depth, heading, truth; 2 s)."""


@pytest.fixture
def example_bundle() -> Path:
    """Path of ``examples/tiny_bundle`` (always present: it is part of the repository)."""
    return EXAMPLE_BUNDLE
