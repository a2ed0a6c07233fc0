"""The St Pere import says the DVL mounting figure once: value, uncertainty and whether it was applied."""

from __future__ import annotations

import pytest

from auvnav.io.stpere import read_stpere
from conftest import shared_data


@pytest.mark.parametrize("estimate", [True, False])
def test_dvl_mount_yaw_is_one_note(estimate: bool) -> None:
    _, report = read_stpere(shared_data("stpere_marina"), estimate_dvl_mount=estimate)
    mount = [n for n in report.notes if "MTi yaw: circular mean" in n or n.startswith("DVL mount yaw")]
    assert len(mount) == 1, mount
    assert "+- " in mount[0] and "60-s block means" in mount[0]
    assert mount[0].endswith("applied: [dvl.mount] yaw -25.4 deg" if estimate else "; not applied")
