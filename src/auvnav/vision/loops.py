"""Camera loop closure: pairs of frames that see the same patch of floor at two visits (beyond the paper).

Frame-to-frame odometry (paper Section II) is a chain whose errors add up; against a DVL-aided INS it mostly
repeats what the DVL measured. When the vehicle passes again over floor it has already imaged (the laps of a
pool mission, the crossings of a survey), registering the new frame with the old one measures the drift
accumulated in between directly. The pair is registered exactly like an odometry pair
(:func:`~auvnav.vision.egomotion.camera_relative_motions` with ``pair_frames=``): it is the same homography
between two views of the floor, only farther apart in time. The fusion filter serves the row with a stochastic
clone of the state at the earlier frame, whatever the time between the two (:func:`auvnav.fusion.run_filter`).

Candidates come from a trajectory (the pipeline's prior aided-INS pass): frame ``j`` is a candidate for frame
``i`` when it lies ``loop_min_gap_s`` or more before it, the two views' positions on the trajectory are closer than
``loop_max_offset`` times the narrower side of the floor footprint (so most of the image overlaps whatever the
altitude) and their headings differ by at most ``loop_max_yaw_deg``. Of the earliest visit (the first run of
consecutive candidate frames) the nearest frame is taken: the first visit carries the least drift, so each closure
ties the vehicle to the best-known part of its past. At most one closure per ``loop_spacing_s``: each closure keeps
a filter clone alive until it is used.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..geometry import interp_rotations, interp_vectors, wrap_angle
from ..types import AltimeterSamples, CameraSpec, Trajectory
from .config import VisionConfig

__all__ = ["camera_loop_pairs"]


def camera_loop_pairs(
    t: NDArray[np.float64],
    trajectory: Trajectory,
    spec: CameraSpec,
    *,
    altimeter: AltimeterSamples,
    config: VisionConfig | None = None,
    every: int = 1,
) -> NDArray[np.int64]:
    """Frame pairs ``(j, i)`` to register as loop closures (module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Frame times, s (``CameraFrames.t``).
    trajectory : Trajectory
        Body poses covering the frames (position and yaw; the camera is taken at the body origin for the search).
    spec : CameraSpec
        Image size and focal lengths (the footprint).
    altimeter : AltimeterSamples
        Range to the floor (the footprint's size); frames without a valid range within 2 s are not used.
    config : VisionConfig, optional
        ``loop_closure``, ``loop_min_gap_s``, ``loop_max_offset``, ``loop_max_yaw_deg``, ``loop_spacing_s``.
    every : int
        Only frames ``0, every, 2 every, ...`` are used (those the odometry registers).

    Returns
    -------
    ndarray of int64, shape (P, 2)
        Frame indices, ``j < i``, sorted by ``i``; empty when ``loop_closure`` is off or nothing revisits.
    """
    cfg = config or VisionConfig()
    t = np.asarray(t, dtype=np.float64)
    frames = np.arange(0, t.size, max(int(every), 1), dtype=np.int64)
    if not cfg.loop_closure or frames.size < 2 or len(trajectory) < 2:
        return np.zeros((0, 2), np.int64)
    tt = t[frames]
    inside = (tt >= trajectory.t[0]) & (tt <= trajectory.t[-1])
    frames, tt = frames[inside], tt[inside]
    if frames.size < 2 or trajectory.att is None:
        return np.zeros((0, 2), np.int64)
    pos = interp_vectors(trajectory.t, trajectory.pos_n, tt)[:, :2]
    yaw = interp_rotations(trajectory.t, trajectory.att, tt).as_euler("ZYX")[:, 0]
    # footprint: the narrower side of the floor patch in view at each frame's altitude
    ok = np.asarray(altimeter.valid, dtype=bool) & np.isfinite(altimeter.altitude)
    at, ah = np.asarray(altimeter.t)[ok], np.asarray(altimeter.altitude)[ok]
    if at.size == 0:
        return np.zeros((0, 2), np.int64)
    h = np.interp(tt, at, ah)
    near = np.abs(at[np.clip(np.searchsorted(at, tt), 0, at.size - 1)] - tt) <= 2.0
    reach = cfg.loop_max_offset * h * min(spec.width / spec.fx, spec.height / spec.fy)
    max_yaw = math.radians(cfg.loop_max_yaw_deg)
    out: list[tuple[int, int]] = []
    t_last = -np.inf
    for k in range(frames.size):
        if not near[k] or tt[k] - t_last < cfg.loop_spacing_s:
            continue
        cand = np.flatnonzero((tt <= tt[k] - cfg.loop_min_gap_s) & near)
        if cand.size == 0:
            continue
        d = np.hypot(pos[cand, 0] - pos[k, 0], pos[cand, 1] - pos[k, 1])
        sel = (d <= reach[k]) & (np.abs(wrap_angle(yaw[cand] - yaw[k])) <= max_yaw)
        cand, d = cand[sel], d[sel]
        if cand.size == 0:
            continue
        # the earliest visit: the first run of consecutive candidate frames; its nearest frame
        run = np.flatnonzero(np.diff(cand) > 1)
        end = int(run[0]) + 1 if run.size else cand.size
        best = int(cand[int(np.argmin(d[:end]))])
        out.append((int(frames[best]), int(frames[k])))
        t_last = tt[k]
    return np.array(out, dtype=np.int64).reshape(-1, 2)
