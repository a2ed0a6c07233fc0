"""The downward monocular camera as a sensor kind: its stream ``camera.csv`` + ``camera/`` and simulator hook.

Role ``relative``: the front end (:mod:`auvnav.vision`, paper Section II) turns frame pairs into homography
motions and loop closures. Its intrinsics are the ``[camera]`` section of ``mission.toml``
(:class:`auvnav.types.CameraSpec`).
"""

from __future__ import annotations

from ...types import CameraFrames, CameraSpec
from ..registry import SensorKind, SimHook, StreamSchema, TableColumn

__all__ = ["KIND"]

KIND = SensorKind(
    "camera",
    "camera",
    "relative",
    "downward camera homographies and loop closures, camera.csv",
    models=("relative_motion_model",),
    schema=StreamSchema(
        "camera",
        "camera.csv",
        "images",
        CameraFrames,
        CameraSpec,
        columns=(TableColumn("t_s", "s", "t"), TableColumn("file", "", "files", kind="text")),
        description="frame times and image files relative to camera/",
    ),
    sim=SimHook(
        "simulate_camera",
        "camera",
        seed_slot=8,
        args=("truth", "world", "config", "rng"),
        kwargs=("camera_dir", "progress"),
        stage="camera",
    ),
)
