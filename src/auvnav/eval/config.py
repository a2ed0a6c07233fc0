"""Configuration sections of evaluation (``[eval]``) and of the end-to-end run (``[run]``).

The ``[run]`` section lives here rather than in :mod:`auvnav.pipeline` because :mod:`auvnav.config` (which
gathers every section) sits below the pipeline in the layer order and may not import it.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..sensors.registry import REGISTRY, SENSORS

__all__ = ["ALIGNMENTS", "SENSORS", "Alignment", "EvalConfig", "RunConfig"]

Alignment = Literal["none", "se2", "posyaw", "se3", "sim3"]
ALIGNMENTS: tuple[str, ...] = ("none", "se2", "posyaw", "se3", "sim3")


class EvalConfig(BaseModel):
    """Trajectory evaluation: alignment, segment lengths and association."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    align: Alignment = Field(
        "se2",
        description="alignment of the estimate onto the truth before ATE/RPE: none, se2, posyaw, se3 or sim3",
    )
    rpe_lengths_m: tuple[float, ...] = Field(
        (5.0, 10.0, 20.0, 50.0),
        description="path lengths of the relative-pose-error segments, m (those longer than the path are skipped)",
    )
    max_gap_s: float | None = Field(
        None,
        gt=0,
        description="never interpolate across a gap longer than this, s (unset: 5 x the median sample interval)",
    )


class RunConfig(BaseModel):
    """End-to-end run: which sensors feed the estimate and which outputs are made."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sensors: tuple[str, ...] = Field(
        default_factory=lambda: tuple(REGISTRY),
        description="sensors used by the fused estimate (auvnav.sensors.REGISTRY names; default all)",
    )
    smooth: bool = Field(
        True,
        description="run the smoother (the RTS pass over the filter) and evaluate it; trajectory.csv is then the "
        "smoothed estimate (false: the causal filter alone, as fused)",
    )
    baselines: bool = Field(True, description="also run INS-only, constant-velocity and dead-reckoning baselines")
    figures: bool = Field(True, description="write the figures and report.html")
    camera_rate_hz: float = Field(
        4.0, gt=0, description="rate of the camera frames used for odometry and the mosaic, frames/s (paper: 20/5)"
    )
    mosaic_max_frames: int = Field(
        120, ge=2, description="the mosaic shows this many consecutive odometry frames from the middle of the mission"
    )
    workers: int = Field(
        0,
        ge=0,
        description="worker processes for the camera and sonar front ends (0: one per CPU core; 1: in this process)",
    )
    scheduler: str | None = Field(
        None,
        description="address of a Dask scheduler (tcp://HOST:8786) to run the front ends on; unset: local workers",
    )
    camera_chunk_pairs: int = Field(
        48,
        ge=1,
        description="camera frame pairs per work chunk (results depend on this, never on the number of workers)",
    )

    @field_validator("sensors")
    @classmethod
    def _known(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [s for s in v if s not in SENSORS]
        if bad:
            raise ValueError(f"unknown sensor {bad[0]!r}; expected some of {', '.join(SENSORS)}")
        return tuple(dict.fromkeys(v))
