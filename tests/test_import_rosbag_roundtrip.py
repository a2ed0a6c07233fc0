"""The issue's story, closed loop: a simulated mission written as a BlueROV2-style ROS 2 bag (mavros Imu in REP-103
FLU, an A50 DVL with its mounting in /tf_static, mavros pressure and compass heading, Odometry as the reference),
imported with ``--map bluerov2``, gives back the simulator's streams and mountings, and the fused run uses the DVL
(it beats INS-only instead of equalling it)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from auvnav.io.rosbag import read_rosbag
from auvnav.io.rosmsgs import shipped_msgdefs
from auvnav.units import G0

T0 = 1_700_000_000
D = np.diag([1.0, -1.0, -1.0])  # FRD <-> FLU
R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture(scope="module")
def sim():
    from auvnav.sim import make_sim_config, simulate

    cfg = make_sim_config({"camera": {"enabled": False}, "sonar": {"enabled": False}}, duration_s=30.0)
    return simulate(cfg, seed=4).bundle


def _bag(sim, path: Path) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in shipped_msgdefs():
        ts.register(get_types_from_msg(text, name))
    T = ts.types

    def hdr(t: float, frame: str):
        ns = T0 * 10**9 + round(t * 1e9)
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame
        )

    def v3(v) -> object:
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(q) -> object:
        return T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    meta = sim.meta
    conns: dict[str, object] = {}

    def write(w, topic: str, typ: str, t: float, msg) -> None:
        if topic not in conns:
            conns[topic] = w.add_connection(topic, typ, typestore=ts)
        w.write(conns[topic], T0 * 10**9 + round(t * 1e9), bytes(ts.serialize_cdr(msg, typ)))

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        # tf_static: the DVL and pressure sensor mountings, in the REP-103 FLU base frame
        trs = []
        for frame, mt in (("dvl_link", meta.dvl.mount), ("pressure_link", meta.depth.mount)):
            R_flu = D @ mt.R_bs.as_matrix()  # R_bs (FRD body) = D R_base_sensor -> R_base_sensor = D R_bs
            trs.append(
                T["geometry_msgs/msg/TransformStamped"](
                    header=hdr(0.0, "base_link"),
                    child_frame_id=frame,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=v3(D @ np.array(mt.lever_arm_m)),
                        rotation=quat(Rotation.from_matrix(R_flu).as_quat()),
                    ),
                )
            )
        write(w, "/tf_static", "tf2_msgs/msg/TFMessage", 0.0, T["tf2_msgs/msg/TFMessage"](transforms=trs))
        imu, sp = sim.imu, meta.imu
        dt = 1.0 / sp.rate_hz
        var_w = (math.radians(sp.gyro_arw_deg_sqrt_h) / 60.0) ** 2 / dt
        var_f = (sp.accel_vrw_m_s_sqrt_h / 60.0) ** 2 / dt
        # orientation: the true attitude as an AHRS would publish it (REP-145: FLU body in an ENU world)
        att = sim.truth.att if len(sim.truth) == len(imu) else None
        q_imu = None if att is None else (Rotation.from_matrix(R_ENU_NED) * att * Rotation.from_matrix(D)).as_quat()
        var_att = math.radians(0.2) ** 2
        for i in range(len(imu)):
            msg = T["sensor_msgs/msg/Imu"](
                header=hdr(imu.t[i], "base_link"),
                orientation=quat((0.0, 0.0, 0.0, 1.0) if q_imu is None else q_imu[i]),
                orientation_covariance=np.r_[-1.0, np.zeros(8)] if q_imu is None else np.diag([var_att] * 3).ravel(),
                angular_velocity=v3(D @ imu.gyro_b[i]),
                angular_velocity_covariance=np.diag([var_w] * 3).ravel(),
                linear_acceleration=v3(D @ imu.accel_b[i]),  # REP-103: +g up at rest
                linear_acceleration_covariance=np.diag([var_f] * 3).ravel(),
            )
            write(w, "/mavros/imu/data", "sensor_msgs/msg/Imu", imu.t[i], msg)
        rho_g = 1025.0 * G0
        for t, d in zip(sim.depth.t, sim.depth.depth, strict=True):
            p = T["sensor_msgs/msg/FluidPressure"](
                header=hdr(t, "pressure_link"),
                fluid_pressure=101325.0 + rho_g * d,
                variance=(meta.depth.sigma_m * rho_g) ** 2,
            )
            write(w, "/mavros/imu/static_pressure", "sensor_msgs/msg/FluidPressure", t, p)
        for t, y in zip(sim.heading.t, sim.heading.yaw, strict=True):
            write(
                w,
                "/mavros/global_position/compass_hdg",
                "std_msgs/msg/Float64",
                t,
                T["std_msgs/msg/Float64"](data=math.degrees(y) % 360.0),
            )
        alt = np.interp(sim.dvl.t, sim.altimeter.t, sim.altimeter.altitude)
        for i, t in enumerate(sim.dvl.t):
            ok = bool(sim.dvl.valid[i].all())
            msg = T["dvl_msgs/msg/DVL"](
                header=hdr(t, "dvl_link"),
                time=0.0,
                velocity=v3(np.nan_to_num(sim.dvl.vel_d[i])),
                fom=meta.dvl.sigma_m_s,
                altitude=float(alt[i]),
                beams=[],
                velocity_valid=ok,
                status=0,
                form="json_v3",
            )
            write(w, "/dvl/data", "dvl_msgs/msg/DVL", t, msg)
        tr = sim.truth
        q_enu = (Rotation.from_matrix(R_ENU_NED) * tr.att * Rotation.from_matrix(D)).as_quat()
        for i in range(0, len(tr), 10):
            p_enu = R_ENU_NED @ tr.pos_n[i]
            od = T["nav_msgs/msg/Odometry"](
                header=hdr(tr.t[i], "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=p_enu[0], y=p_enu[1], z=p_enu[2]),
                        orientation=quat(q_enu[i]),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=v3((0, 0, 0)), angular=v3((0, 0, 0))),
                    covariance=np.zeros(36),
                ),
            )
            write(w, "/odom", "nav_msgs/msg/Odometry", tr.t[i], od)
    return path


def test_bluerov2_bag_gives_back_the_mission(sim, tmp_path: Path) -> None:
    bundle, report = read_rosbag(_bag(sim, tmp_path / "rov"), ros_map="bluerov2", strict=True)
    assert not report.warnings
    np.testing.assert_array_equal(sim.truth.t, sim.imu.t)  # the orientation written is the truth's at IMU times
    np.testing.assert_allclose(
        (Rotation.from_euler("ZYX", bundle.attitude.rpy[:, ::-1]).inv() * sim.truth.att).magnitude(), 0.0, atol=1e-9
    )
    assert bundle.meta.attitude.sigma_deg == pytest.approx(0.2)
    np.testing.assert_allclose(bundle.imu.t, sim.imu.t, atol=1e-9)
    np.testing.assert_allclose(bundle.imu.gyro_b, sim.imu.gyro_b, atol=1e-12)
    np.testing.assert_allclose(bundle.imu.accel_b, sim.imu.accel_b, atol=1e-12)
    assert bundle.meta.imu.gyro_arw_deg_sqrt_h == pytest.approx(sim.meta.imu.gyro_arw_deg_sqrt_h, rel=1e-4)
    assert bundle.meta.imu.accel_vrw_m_s_sqrt_h == pytest.approx(sim.meta.imu.accel_vrw_m_s_sqrt_h, rel=1e-4)
    np.testing.assert_allclose(bundle.dvl.vel_d, sim.dvl.vel_d, atol=1e-12)
    np.testing.assert_allclose(bundle.meta.dvl.mount.R_bs.as_matrix(), sim.meta.dvl.mount.R_bs.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(bundle.meta.dvl.mount.lever_arm_m, sim.meta.dvl.mount.lever_arm_m, atol=1e-9)
    np.testing.assert_allclose(bundle.meta.depth.mount.lever_arm_m, sim.meta.depth.mount.lever_arm_m, atol=1e-9)
    assert bundle.meta.dvl.sigma_m_s == pytest.approx(sim.meta.dvl.sigma_m_s)
    np.testing.assert_allclose(bundle.depth.depth, sim.depth.depth, atol=1e-9)
    assert bundle.meta.depth.sigma_m == pytest.approx(sim.meta.depth.sigma_m, rel=1e-6)
    err = np.angle(np.exp(1j * (bundle.heading.yaw - sim.heading.yaw)))
    assert np.abs(err).max() < 1e-9
    tr = sim.truth
    np.testing.assert_allclose(bundle.reference.pos_n, tr.pos_n[::10], atol=1e-9)
    np.testing.assert_allclose((bundle.reference.att.inv() * tr.att[::10]).magnitude(), 0.0, atol=1e-9)


@pytest.mark.slow
def test_fused_run_uses_the_imported_dvl(sim, tmp_path: Path) -> None:
    from auvnav.pipeline import run_mission

    bundle, _ = read_rosbag(_bag(sim, tmp_path / "rov"), ros_map="bluerov2")
    res = run_mission(bundle, smooth=False)
    m = {x.name: x for x in res.evaluation.metrics}
    assert res.reference_kind == "reference"  # the Odometry topic
    assert res.fusion.accepted.get("dvl", 0) > 100 and res.fusion.accepted.get("attitude", 0) > 1000
    # the same run on the simulator's own bundle (truth as the reference) gives the same fused accuracy
    ref = run_mission(sim, smooth=False)
    r = {x.name: x for x in ref.evaluation.metrics}
    assert m["fused"].ate_m < 0.5 * m["ins_only"].ate_m
    assert m["fused"].ate_m < 2.0 * r["fused"].ate_m + 0.02
