"""``auvnav run``'s lines: the fusion-loses verdict said once (a warning, not again as a note); images read once."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

import auvnav.report
from auvnav.cli import main
from auvnav.errors import DataError

LOSES = "FUSION LOSES to dead reckoning against the reference: ATE fused 2.965 m, dead reckoning 2.929 m"


def test_the_verdict_is_one_warning_and_the_images_are_checked_once(tmp_path, example_bundle, monkeypatch, capsys):
    seen = {}

    def fake_run_to_folder(bundle, out, **kw):
        seen.update(kw)
        return SimpleNamespace(
            notes=(LOSES, "sensor altimeter: present but not used"), evaluation=None, estimator="e", primary_note="p"
        )

    monkeypatch.setattr(auvnav.report, "run_to_folder", fake_run_to_folder)
    assert main(["run", str(example_bundle), "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert err.count("FUSION LOSES") == 1 and f"warning: {LOSES}\n" in err
    assert "note: sensor altimeter: present but not used\n" in err
    assert "trajectory.csv: p\n" in err  # which estimate the primary output is, one line
    # the CLI checked the camera images itself (its refusal is the only line): run_to_folder does not again
    assert seen["images_checked"] is True


def test_run_to_folder_skips_the_image_check_only_when_told(tmp_path, example_bundle, monkeypatch):
    import auvnav.report.run as rr
    from auvnav.io import read_bundle

    calls = []
    monkeypatch.setattr(rr, "check_camera_images", calls.append)

    def stop(*a, **k):
        raise DataError("stop here")  # the folder guard comes right after the check

    monkeypatch.setattr(rr, "output_dir", stop)
    b = read_bundle(example_bundle)
    for checked, n in ((False, 1), (True, 1)):
        with pytest.raises(DataError, match="stop here"):
            rr.run_to_folder(b, tmp_path / "run", images_checked=checked)
        assert len(calls) == n
