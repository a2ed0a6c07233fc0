"""A camera pair the front end refused is counted in the run's notes, with the first one's frames and reason."""

from __future__ import annotations

import numpy as np

from auvnav.pipeline.frontends import FrontEnds
from auvnav.pipeline.stages import collect
from auvnav.types import RelativeMotions
from auvnav.vision import CameraMotionReport


def _camera(ok: list[bool], reasons: tuple[str, ...]) -> FrontEnds:
    t0 = np.arange(len(ok), dtype=float)
    n = int(sum(ok))
    rel = RelativeMotions(t0[ok], t0[ok] + 1.0, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), source="camera")
    rep = CameraMotionReport(
        t0=t0,
        t1=t0 + 1.0,
        ok=np.array(ok),
        putative=np.zeros(len(ok), dtype=np.int64),
        inliers=np.zeros(len(ok), dtype=np.int64),
        rms_px=np.zeros(len(ok)),
        H_21=np.zeros((len(ok), 3, 3)),
        reasons=reasons,
        ms=1.0,
        path=tuple("paper" if o else "" for o in ok),
    )
    return FrontEnds(prior=None, sonar=None, camera=(rel, rep), parallel={})


def test_a_refused_camera_pair_is_counted_with_its_reason():
    front = _camera([True, True, False, True], ("", "", "too few inliers (7 < 12)", ""))
    notes = collect(front).notes
    assert notes == (
        "camera: 3 of 4 pairs registered (by matcher path: paper 3); "
        "1 refused (first: frames at 2.000-3.000 s, too few inliers (7 < 12))",
    )


def test_every_pair_registered_says_so():
    (note,) = collect(_camera([True, True], ("", ""))).notes
    assert note == "camera: 2 of 2 pairs registered (by matcher path: paper 2)"


def test_sonar_pairs_are_counted_when_some_registered():
    from auvnav.sonar import SonarOdometryReport

    rel = RelativeMotions([0.0], [5.0], np.zeros((1, 3)), np.eye(3)[None], source="sonar")
    rep = SonarOdometryReport(
        n_pings=378, n_scans=4, n_pairs=3, n_accepted=1, rejections=[(1, 2, "ambiguous peak"), (2, 3, "x")],
        matches=[], scans=[], filter=None,
    )  # fmt: skip
    (note,) = collect(FrontEnds(prior=None, sonar=(rel, rep), camera=None, parallel={})).notes
    assert note == "sonar: 378 pings, 4 scans, 1/3 pairs registered; 2 rejected (first: ambiguous peak)"
