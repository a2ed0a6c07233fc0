"""``auvnav import ping360`` as a user runs it, the Micron bag reader, and real-data registration checks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.geometry import se2_compose, wrap_angle
from auvnav.io import read_bundle
from auvnav.io.micron import read_micron_bag
from auvnav.io.ping360 import read_ping360
from auvnav.sonar import SonarConfig, build_scans, filter_pings, register_scans
from conftest import shared_data


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-c", "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_import_ping360_writes_a_valid_bundle(tmp_path):
    src = shared_data("ping360") / "20240814-103707755.bin"
    out = tmp_path / "b"
    r = run_cli("import", "ping360", str(src), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "378 pings" in r.stdout
    b = read_bundle(out)
    pings, rep = read_ping360(src)
    assert len(b.sonar) == 378
    np.testing.assert_array_equal(b.sonar.bins, pings.bins)
    np.testing.assert_allclose(b.sonar.bin_size, pings.bin_size)
    assert b.meta.sonar.mount.rotation_rpy_deg == (0.0, 0.0, 180.0)
    assert b.meta.mission.start_unix_s == pytest.approx(1723631827.755)
    js = json.loads((out / "extras" / "import_report.json").read_text())
    assert js["truncated_tail_bytes"] == rep.truncated_tail_bytes > 0
    assert js["n_pings"] == 378


def test_cli_wrong_file_one_line_exit_2(tmp_path):
    bad = tmp_path / "x.bin"
    bad.write_bytes(b"hello world, not a sonar log" * 4)
    r = run_cli("import", "ping360", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "x.bin" in r.stderr and "Ping Viewer" in r.stderr
    assert not (tmp_path / "o").exists()


def test_micron_bags_import_with_readme_geometry():
    d = shared_data("micron_bags")
    for name, dur in (("2014-07-18-20-59-31.bag", 155), ("2014-07-18-21-02-59.bag", 87)):
        pings, rep = read_micron_bag(d / name)
        assert rep.n_dropped == 0 and rep.n_pings == rep.n_messages
        assert rep.n_bins == 200 and rep.bin_size_m == pytest.approx(0.05)
        assert pings.duration == pytest.approx(dur, abs=1.5)
        np.testing.assert_allclose(pings.range0, 0.05, rtol=1e-6)  # distance = (i + 1) * step
        steps = np.degrees(np.diff(np.unwrap(pings.angle)))
        assert np.median(steps) == pytest.approx(1.8, abs=1e-3)  # continuous rotation, increasing
    assert rep.n_pings == 2028


def test_micron_wrong_file_and_topic(tmp_path):
    bad = tmp_path / "x.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    with pytest.raises(DataError, match="x.bag"):
        read_micron_bag(bad)
    with pytest.raises(DataError, match="bag file not found"):
        read_micron_bag(tmp_path / "none.bag")
    d = shared_data("micron_bags")
    with pytest.raises(DataError, match="no topic '/nope'"):
        read_micron_bag(d / "2014-07-18-21-02-59.bag", topic="/nope")


def _closure(m01, m12, m02):
    """Cycle k -> k+1 -> k+2 against k -> k+2: the error and its chi-square with the first-order covariance."""
    e = se2_compose(m01.delta_s, m12.delta_s) - m02.delta_s
    e[2] = wrap_angle(e[2])
    th, d = m01.delta_s[2], m12.delta_s
    c, s = np.cos(th), np.sin(th)
    J1 = np.array([[1, 0, -s * d[0] - c * d[1]], [0, 1, c * d[0] - s * d[1]], [0, 0, 1]])
    J2 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    S = J1 @ m01.cov_s @ J1.T + J2 @ m12.cov_s @ J2.T + m02.cov_s
    return e, float(e @ np.linalg.solve(S, e))


def test_micron_static_head_near_zero_motion_and_cycles_close():
    pings, _ = read_micron_bag(shared_data("micron_bags") / "2014-07-18-20-59-31.bag")
    cfg = SonarConfig()
    f, rep = filter_pings(pings, cfg)
    assert rep.ringing_m[0] == pytest.approx(1.15, abs=0.3)  # "strong ringing in the first metre"
    # the whole bag (87 s, 18 full turns and a partial one): ambiguous pairs (a scene alike at every rotation)
    # are rejected, so every turn is used
    scans = build_scans(f, cfg)[:18]
    assert [s.kind for s in scans] == ["full"] * 18
    m = [register_scans(a, b, cfg) for a, b in zip(scans[:-1], scans[1:], strict=True)]
    ok = [x for x in m if x]
    assert len(ok) >= 4
    # a static head: (near) zero motion for the typical pair (an occasional false match gets through)
    trans = np.hypot(*np.array([x.delta_s[:2] for x in ok]).T)
    rot = np.degrees(np.abs([x.delta_s[2] for x in ok]))
    assert np.median(trans) < 0.15 and np.median(rot) < 2.0
    assert np.sum(trans > 0.5) <= 1
    chi2 = []
    for k in range(len(scans) - 2):
        m02 = register_scans(scans[k], scans[k + 2], cfg)
        if m[k] and m[k + 1] and m02:
            chi2.append(_closure(m[k], m[k + 1], m02)[1])
    assert len(chi2) >= 5
    # the closure stays within the stated covariance: chi-square(3) 99 % bound 11.3 for most cycles
    assert np.median(chi2) < 7.81 and np.mean(np.array(chi2) < 11.34) >= 0.6
