"""The MCAP's ``/tf``: ``ned`` -> ``base_link`` from the fused poses and the sonar/camera mountings, so that
Foxglove can place ``/sonar/ping`` (frame ``sonar``) in ``ned``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.eval import write_trajectory_csv
from auvnav.export import Georef, export_run, read_mcap_messages
from auvnav.types import Trajectory


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory) -> Path:
    from auvnav.io import BundleWriter
    from auvnav.sim import make_sim_config, simulate

    d = tmp_path_factory.mktemp("tf") / "bundle"
    cfg = make_sim_config({"camera": {"fps": 1.0}}, duration_s=2.0)
    with BundleWriter(d) as w:
        sim = simulate(cfg, seed=2, camera_dir=w.camera_dir)
        meta = sim.bundle.meta
        mount = meta.sonar.mount.model_copy(update={"lever_arm_m": (0.4, -0.1, 0.3), "rotation_rpy_deg": (0, 0, 90)})
        meta = meta.model_copy(update={"sonar": meta.sonar.model_copy(update={"mount": mount})})
        w.write_all(dataclasses.replace(sim.bundle, meta=meta))
    return d


def test_the_pings_frame_reaches_ned_through_tf(tmp_path, bundle_dir):
    """Planted: a fused track turning 0.5 rad/s and a sonar mounted 0.4 m forward, 0.1 m port, 0.3 m down, turned
    90 deg. The ``/tf`` messages hold each pose and the mounting; composing them places a ping's first bin where
    the closed form ``p_n + R_nb (r_bs_b + R_bs [r cos a, r sin a, 0])`` puts it."""
    from auvnav.io import read_bundle

    run = tmp_path / "run"
    t = np.linspace(0.0, 2.0, 21)
    pos = np.column_stack([t, 0.5 * t, np.full_like(t, 2.0)])
    att = Rotation.from_euler("z", 0.5 * t[:, None])
    write_trajectory_csv(Trajectory(t, pos, att, name="fused"), run / "estimators" / "fused.csv")
    (run / "georef.json").write_text(Georef(None, None, 0.0, None).to_json())
    (run / "run.json").write_text(json.dumps({"bundle": str(bundle_dir)}))
    export_run(run, tmp_path / "e", formats="mcap")
    msgs = read_mcap_messages(tmp_path / "e" / "run.mcap")
    tf = [(s, ns, m) for topic, s, ns, m in msgs if topic == "/tf"]
    assert {s for s, _, _ in tf} == {"foxglove.FrameTransform"}
    body = [(ns, m) for _, ns, m in tf if m["child_frame_id"] == "base_link"]
    assert len(body) == len(t) and all(m["parent_frame_id"] == "ned" for _, m in body)
    (sonar_ns, sonar_tf), *_ = [(ns, m) for _, ns, m in tf if m["child_frame_id"] == "sonar"]
    assert sonar_tf["parent_frame_id"] == "base_link" and sonar_ns == body[0][0]
    assert [sonar_tf["translation"][k] for k in "xyz"] == pytest.approx([0.4, -0.1, 0.3])
    cams = [m for _, _, m in tf if m["child_frame_id"] == "camera"]
    assert len(cams) == 1 and cams[0]["parent_frame_id"] == "base_link"

    def rigid(m):
        return np.array([m["translation"][k] for k in "xyz"]), Rotation.from_quat([m["rotation"][k] for k in "xyzw"])

    b = read_bundle(bundle_dir, streams=("sonar",))
    pings = [(ns, m) for topic, _, ns, m in msgs if topic == "/sonar/ping"]
    assert pings and all(m["frame_id"] == "sonar" for _, m in pings)
    k = 10
    stamp_k = body[k][0]
    ping_ns, ping = min(pings, key=lambda x: abs(x[0] - stamp_k))
    j = int(np.argmin(np.abs(b.sonar.t - ping_ns * 1e-9)))
    assert ping["start_angle"] == pytest.approx(b.sonar.angle[j])
    # compose the /tf chain at pose k (the nearest pose: a 0.1 s grid)
    p_nb, R_nb = rigid(body[k][1])
    p_bs, R_bs = rigid(sonar_tf)
    r, a = ping["ranges"][0], ping["start_angle"]
    beam = np.array([r * np.cos(a), r * np.sin(a), 0.0])
    via_tf = p_nb + R_nb.apply(p_bs + R_bs.apply(beam))
    closed = pos[k] + att[k].apply(np.array([0.4, -0.1, 0.3]) + Rotation.from_euler("z", np.pi / 2).apply(beam))
    np.testing.assert_allclose(via_tf, closed, atol=1e-9)
