"""The TUM export says when a stamp-pairing peer (evo) would pair few reference poses, and with which
``--t_max_diff`` it pairs them all: St Pere's fused track (the MTi's irregular 11.5 Hz) paired 62 of 1500 DGPS fixes
at evo's default 0.01 s, and evo's ATE was computed on those 62 without a word.

evo is GPL: it is used here, in a test, as the peer; the library never imports it.
"""

from __future__ import annotations

import numpy as np
import pytest

from auvnav.eval import ESTIMATORS_DIR, TRUTH_FILE, format_trajectory_csv
from auvnav.export import plan_export
from auvnav.export.tracks import EVO_DEFAULT_MAX_DIFF_S, nearest_stamp_gap_s, tum_pairing_note
from auvnav.types import Trajectory

sync = pytest.importorskip("evo.core.sync")


def _tracks() -> dict[str, Trajectory]:
    """A 1 Hz reference at .9 s and an estimate at irregular 8-15 Hz over the same 60 s, and one at its times."""
    rng = np.random.default_rng(4)
    t_ref = np.arange(60.0) + 0.9
    t_est = np.cumsum(rng.uniform(1 / 15, 1 / 8, 900))
    t_est = t_est[t_est < 61.5]
    pos = lambda t: np.column_stack([0.3 * t, np.sin(t), np.zeros_like(t)])  # noqa: E731
    return {
        "fused": Trajectory(t_est, pos(t_est), name="fused"),
        "smoothed": Trajectory(t_ref.copy(), pos(t_ref), name="smoothed"),  # at the reference's times: no loss
        "truth": Trajectory(t_ref, pos(t_ref), name="truth"),
    }


def test_the_note_counts_evo_s_pairs_and_gives_the_max_diff_that_pairs_all():
    tr = _tracks()
    ref, est = tr["truth"].t, tr["fused"].t
    default = len(sync.matching_time_indices(ref, est, EVO_DEFAULT_MAX_DIFF_S)[0])
    inside = int(np.count_nonzero((ref >= est[0]) & (ref <= est[-1])))
    assert 0 < default < inside  # the peer drops most reference poses at its default
    note = tum_pairing_note(tr, "truth")
    assert note is not None and "smoothed" not in note
    need = float(note.rsplit("(", 1)[1].rstrip(")"))
    assert f"fused {default} of {inside} ({need:.3f})" in note
    assert len(sync.matching_time_indices(ref, est, need)[0]) == inside  # the value given pairs every one
    assert need == pytest.approx(nearest_stamp_gap_s(ref, est).max(), abs=1e-3)
    assert len(sync.matching_time_indices(ref, est, need - 2e-3)[0]) < inside  # and is (near) the least that does
    assert tum_pairing_note({"truth": tr["truth"], "smoothed": tr["smoothed"]}, "truth") is None


def test_export_of_a_run_folder_says_it(tmp_path):
    tr = _tracks()
    (tmp_path / ESTIMATORS_DIR).mkdir()
    for name in ("fused", "smoothed"):
        (tmp_path / ESTIMATORS_DIR / f"{name}.csv").write_text(format_trajectory_csv(tr[name]))
    (tmp_path / TRUTH_FILE).write_text(format_trajectory_csv(tr["truth"]))
    notes = plan_export(tmp_path, "tum").notes
    assert [n for n in notes if n.startswith("tum: paired by time stamp with tum/truth.tum")]
    assert not [n for n in plan_export(tmp_path, "kitti").notes if n.startswith("tum:")]


def test_the_diverged_note_names_only_the_track_maps_written(tmp_path):
    """EVA's export (no geodetic origin: no KML) said the INS-only track was left out of "the GeoJSON/KML tracks"."""
    tr = _tracks()
    (tmp_path / ESTIMATORS_DIR).mkdir()
    for name in ("fused", "ins_only"):  # the INS-only baseline is always kept off the maps
        (tmp_path / ESTIMATORS_DIR / f"{name}.csv").write_text(format_trajectory_csv(tr["fused"]))
    notes = plan_export(tmp_path).notes
    assert any(n.startswith("kml left out") for n in notes)
    assert any(n.startswith("ins_only left out of the GeoJSON tracks: it is the INS-only baseline") for n in notes)
    assert not [n for n in notes if "GeoJSON/KML" in n]
