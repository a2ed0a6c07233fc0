"""ROS bag importer, every decoder: bags written here with rosbags' writers (ROS 1, ROS 2 sqlite3, MCAP) holding
planted values of every supported message type, custom (marine) definitions in the bag or only in the shipped
.msg texts, /tf mountings, per-topic clock offsets, covariances as noise, loud drops and --strict, --inspect,
truncated and garbled bags."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from auvnav.errors import DataError
from auvnav.io.rosbag import inspect_rosbag, load_rosbag_map, read_rosbag, shipped_rosbag_maps
from auvnav.io.rosmsgs import DECODERS, shipped_msgdefs
from auvnav.units import G0

T0 = 1_700_000_000
RHO_G = 1025.0 * G0


def _store(ros1: bool) -> Any:
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for name, text in shipped_msgdefs():
        ts.register(get_types_from_msg(text, name))
    if "tf2_msgs/msg/TFMessage" not in ts.fielddefs:  # not in rosbags' ROS 1 store
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"))
    return ts


def _default(ts: Any, node: Any) -> Any:
    kind, detail = node
    k = int(kind)
    if k == 1:  # base
        typ = detail[0]
        return "" if typ == "string" else False if typ == "bool" else 0
    if k == 2:  # message
        return _mk(ts, detail)
    if k == 3:  # fixed array
        sub, n = detail
        if int(sub[0]) == 1:
            return np.zeros(n, dtype=_DT.get(sub[1][0], np.float64))
        return [_default(ts, sub) for _ in range(n)]
    sub = detail[0]  # sequence
    if int(sub[0]) == 1:
        return np.zeros(0, dtype=_DT.get(sub[1][0], np.float64))
    return []


_DT = {"uint8": np.uint8, "int8": np.int8, "float32": np.float32, "float64": np.float64, "int32": np.int32}


def _mk(ts: Any, typename: str, **kw: Any) -> Any:
    """A message of ``typename`` with every field defaulted (zeros, empty) unless given."""
    fields = ts.fielddefs[typename][1]
    vals = {name: kw[name] if name in kw else _default(ts, node) for name, node in fields}
    return ts.types[typename](**vals)


class Bag:
    """Writes one bag of any flavour: ROS 1 (.bag), ROS 2 sqlite3 or MCAP."""

    def __init__(self, path: Path, flavour: str) -> None:
        self.flavour, self.ros1 = flavour, flavour == "ros1"
        self.ts = _store(self.ros1)
        self.path = path
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self.w = Writer(path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plug = StoragePlugin.MCAP if flavour == "mcap" else StoragePlugin.SQLITE3
            self.w = Writer(path, version=9, storage_plugin=plug)
        self.w.open()
        self.conns: dict[str, Any] = {}

    def header(self, ns: int, frame: str = "base_link") -> Any:
        stamp = _mk(self.ts, "builtin_interfaces/msg/Time", sec=ns // 10**9, nanosec=ns % 10**9)
        return _mk(self.ts, "std_msgs/msg/Header", stamp=stamp, frame_id=frame)

    def v3(self, x: float, y: float, z: float) -> Any:
        return _mk(self.ts, "geometry_msgs/msg/Vector3", x=x, y=y, z=z)

    def q(self, x: float, y: float, z: float, w: float) -> Any:
        return _mk(self.ts, "geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)

    def mk(self, typename: str, **kw: Any) -> Any:
        return _mk(self.ts, typename, **kw)

    def write(self, topic: str, typename: str, ns: int, msg: Any) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, typename, typestore=self.ts)
        raw = self.ts.serialize_ros1(msg, typename) if self.ros1 else self.ts.serialize_cdr(msg, typename)
        self.w.write(self.conns[topic], ns, bytes(raw))

    def close(self) -> Path:
        self.w.close()
        return self.path


def _ns(i: int, dt: float) -> int:
    return T0 * 10**9 + round(i * dt * 1e9)


def _a50_type(ros1: bool) -> str:
    return "waterlinked_a50_ros_driver/msg/DVL" if ros1 else "dvl_msgs/msg/DVL"


def _vehicle_bag(path: Path, flavour: str) -> Path:
    """A BlueROV2-like recording: every standard type plus an A50 DVL, DVLDR, a Ping360 and /tf_static."""
    b = Bag(path, flavour)
    M = b.mk
    for i in range(20):
        ns = _ns(i, 0.01)
        cov_w, cov_f = np.diag([1e-4] * 3).ravel(), np.diag([4e-4] * 3).ravel()
        b.write(
            "/mavros/imu/data",
            "sensor_msgs/msg/Imu",
            ns,
            M(
                "sensor_msgs/msg/Imu",
                header=b.header(ns),
                orientation=b.q(0.0, 0.0, 0.0, 1.0),
                orientation_covariance=np.diag([1e-4, 1e-4, 4e-4]).ravel(),
                angular_velocity=b.v3(0.01, 0.02, 0.03),
                angular_velocity_covariance=cov_w,
                linear_acceleration=b.v3(0.1, 0.2, 9.8),
                linear_acceleration_covariance=cov_f,
            ),
        )
        b.write(
            "/mavros/imu/data_raw",
            "sensor_msgs/msg/Imu",
            ns,
            M("sensor_msgs/msg/Imu", header=b.header(ns), orientation_covariance=np.full(9, -1.0)),
        )
        if i % 5 == 0:
            k = i // 5
            b.write(
                "/mavros/imu/mag",
                "sensor_msgs/msg/MagneticField",
                ns,
                M("sensor_msgs/msg/MagneticField", header=b.header(ns), magnetic_field=b.v3(2e-5, 0.0, 4e-5)),
            )
            b.write(
                "/pressure",
                "sensor_msgs/msg/FluidPressure",
                ns,
                M(
                    "sensor_msgs/msg/FluidPressure",
                    header=b.header(ns),
                    fluid_pressure=101325.0 + RHO_G * (10.0 + k),
                    variance=(RHO_G * 0.01) ** 2,
                ),
            )
            b.write(
                "/ping2/range",
                "sensor_msgs/msg/Range",
                ns,
                M(
                    "sensor_msgs/msg/Range",
                    header=b.header(ns, "ping2"),
                    min_range=0.3,
                    max_range=30.0,
                    range=2.5 if k != 2 else 45.0,
                ),
            )
            b.write(
                "/mavros/global_position/compass_hdg",
                "std_msgs/msg/Float64",
                ns,
                M("std_msgs/msg/Float64", data=90.0 + k),
            )
            b.write("/mavros/global_position/rel_alt", "std_msgs/msg/Float64", ns, M("std_msgs/msg/Float64", data=-1.0))
            fix = M(
                "sensor_msgs/msg/NavSatFix",
                header=b.header(ns, "gps"),
                latitude=42.0 + 1e-5 * k,
                longitude=3.0,
                altitude=0.5,
                position_covariance=np.diag([4.0, 1.0, 9.0]).ravel(),  # ENU: east 4, north 1 m^2
                position_covariance_type=2,
            )
            b.write("/mavros/global_position/raw/fix", "sensor_msgs/msg/NavSatFix", ns, fix)
            pc = M(
                "geometry_msgs/msg/PoseWithCovariance",
                pose=M("geometry_msgs/msg/Pose", position=M("geometry_msgs/msg/Point", x=5.0, y=-2.0, z=10.0)),
                covariance=np.diag([0.25, 0.25, 1.0, 0, 0, 0]).ravel(),
            )
            b.write(
                "/usbl/fix",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                ns,
                M("geometry_msgs/msg/PoseWithCovarianceStamped", header=b.header(ns, "usbl"), pose=pc),
            )
            tw = M(
                "geometry_msgs/msg/TwistWithCovariance",
                twist=M("geometry_msgs/msg/Twist", linear=b.v3(9.0, 9.0, 9.0)),
                covariance=np.zeros(36),
            )
            b.write(
                "/dvl/twist",
                "geometry_msgs/msg/TwistWithCovarianceStamped",
                ns,
                M("geometry_msgs/msg/TwistWithCovarianceStamped", header=b.header(ns, "dvl_link"), twist=tw),
            )
            beam_t = _a50_type(b.ros1).replace("DVL", "DVLBeam")
            beams = [
                M(beam_t, id=j, velocity=0.1 * j, distance=3.0 / math.cos(math.radians(22.5)), valid=True)
                for j in range(4)
            ]
            b.write(
                "/dvl/data",
                _a50_type(b.ros1),
                ns,
                M(
                    _a50_type(b.ros1),
                    header=b.header(ns, "dvl_link"),
                    velocity=b.v3(0.5, 0.1, 0.0),
                    fom=0.01,
                    altitude=3.0,
                    beams=beams,
                    velocity_valid=k != 1,
                    status=0,
                ),
            )
            b.write(
                "/dvl/position",
                "dvl_msgs/msg/DVLDR",
                ns,
                M(
                    "dvl_msgs/msg/DVLDR",
                    header=b.header(ns, "dvl_link"),
                    position=b.v3(1.0 * k, 0.0, 0.0),
                    pos_std=0.1,
                    yaw=10.0,
                ),
            )
            od = M(
                "nav_msgs/msg/Odometry",
                header=b.header(ns, "odom"),
                pose=M(
                    "geometry_msgs/msg/PoseWithCovariance",
                    pose=M(
                        "geometry_msgs/msg/Pose",
                        position=M("geometry_msgs/msg/Point", x=1.0, y=2.0, z=-3.0),
                        orientation=b.q(0.0, 0.0, 0.0, 1.0),
                    ),
                ),
            )
            b.write("/odom", "nav_msgs/msg/Odometry", ns, od)
            echo_t = "ping360_sonar/msg/SonarEcho" if b.ros1 else "ping360_sonar_msgs/msg/SonarEcho"
            echo = M(
                echo_t,
                header=b.header(ns, "sonar"),
                angle=0.1 * k,
                gain=1,
                number_of_samples=100,
                transmit_frequency=750,
                speed_of_sound=1500,
                range=10,
                intensities=(np.arange(100) % 250).astype(np.uint8),
            )
            b.write("/ping360_node/sonar/data", echo_t, ns, echo)
        if i % 10 == 0:
            img = (np.arange(120, dtype=np.uint8) * (i + 1)).reshape(10, 12)
            b.write(
                "/camera/image_raw",
                "sensor_msgs/msg/Image",
                ns,
                M(
                    "sensor_msgs/msg/Image",
                    header=b.header(ns, "camera"),
                    height=10,
                    width=12,
                    encoding="mono8",
                    step=12,
                    data=img.ravel(),
                ),
            )
        if i == 0:
            kw = {"K" if b.ros1 else "k": np.array([100.0, 0, 4, 0, 100.0, 3, 0, 0, 1])}
            kw["D" if b.ros1 else "d"] = np.array([0.1, 0, 0, 0, 0])
            b.write(
                "/camera/camera_info",
                "sensor_msgs/msg/CameraInfo",
                ns,
                M("sensor_msgs/msg/CameraInfo", header=b.header(ns, "camera"), height=10, width=12, **kw),
            )
            h = math.radians(45.0) / 2
            tr = M(
                "geometry_msgs/msg/TransformStamped",
                header=b.header(ns, "base_link"),
                child_frame_id="dvl_link",
                transform=M(
                    "geometry_msgs/msg/Transform",
                    translation=b.v3(0.1, 0.0, -0.2),
                    rotation=b.q(0.0, 0.0, math.sin(h), math.cos(h)),
                ),
            )
            b.write("/tf_static", "tf2_msgs/msg/TFMessage", ns, M("tf2_msgs/msg/TFMessage", transforms=[tr]))
    return b.close()


def _map(tmp_path: Path, extra: str = "") -> Path:
    mp = tmp_path / "m.toml"
    mp.write_text(
        'name = "t"\nignore = ["/mavros/imu/data_raw"]\n'
        "[topics]\n"
        'imu = "/mavros/imu/data"\ndvl = "/dvl/data"\ndepth = "/pressure"\n'
        'heading = "/mavros/global_position/compass_hdg"\n' + extra
    )
    return mp


@pytest.fixture(params=["ros1", "sqlite3", "mcap"])
def flavour(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def test_every_type_planted_values(tmp_path: Path, flavour: str) -> None:
    bag = _vehicle_bag(tmp_path / ("v.bag" if flavour == "ros1" else "v"), flavour)
    mp = _map(tmp_path, '[topic_time_offsets_s]\n"/pressure" = 0.5\n')
    bundle, report = read_rosbag(bag, ros_map=mp)
    assert bundle.meta.mission.start_unix_s == float(T0)
    # imu: FLU -> FRD; covariances as noise: ARW = deg(sqrt(1e-4 * 0.01)) * 60, VRW = sqrt(4e-4 * 0.01) * 60
    np.testing.assert_allclose(bundle.imu.accel_b[0], [0.1, -0.2, -9.8])
    assert bundle.meta.imu.gyro_arw_deg_sqrt_h == pytest.approx(math.degrees(1e-3) * 60, rel=1e-5)
    assert bundle.meta.imu.accel_vrw_m_s_sqrt_h == pytest.approx(0.12, rel=1e-5)
    assert bundle.meta.attitude.sigma_deg == pytest.approx(math.degrees(0.01), rel=1e-5)
    assert bundle.meta.attitude.yaw_sigma_deg == pytest.approx(math.degrees(0.02), rel=1e-5)
    assert report.settings["noise_from_messages"]["imu"]["source"].startswith("angular_velocity_covariance")
    # depth: absolute Pa -> m; variance -> sigma 0.01 m; the per-topic clock offset moves the stamps by 0.5 s
    np.testing.assert_allclose(bundle.depth.depth, [10.0, 11.0, 12.0, 13.0], atol=1e-9)
    np.testing.assert_allclose(bundle.depth.t, [0.5, 0.55, 0.6, 0.65], atol=1e-9)
    assert bundle.meta.depth.sigma_m == pytest.approx(0.01, rel=1e-5)
    # A50: velocity_valid false -> all axes invalid; figure of merit -> sigma; the Range topic beats its altitude
    assert bundle.dvl.valid.all(axis=1).tolist() == [True, False, True, True]
    np.testing.assert_allclose(bundle.dvl.vel_d[0], [0.5, 0.1, 0.0])
    assert bundle.meta.dvl.sigma_m_s == pytest.approx(0.01, rel=1e-6)
    assert bundle.altimeter.valid.tolist() == [True, True, False, True]  # 45 m > max_range 30 m
    np.testing.assert_allclose(bundle.altimeter.altitude[0], 2.5, rtol=1e-6)
    # tf_static: dvl_link 45 deg left (FLU) of base_link, 0.1 m ahead, 0.2 m below -> FRD mount
    mt = bundle.meta.dvl.mount
    np.testing.assert_allclose(mt.lever_arm_m, [0.1, 0.0, 0.2], atol=1e-9)
    np.testing.assert_allclose(mt.rotation_rpy_deg, [180.0, 0.0, -45.0], atol=1e-6)
    R = mt.R_bs.as_matrix()  # a DVL x axis 45 deg to port in FLU is 45 deg to port (negative yaw) in FRD
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [math.sqrt(0.5), -math.sqrt(0.5), 0.0], atol=1e-9)
    assert bundle.meta.imu.mount.rotation_rpy_deg == (0.0, 0.0, 0.0)  # frame base_link: identity
    # heading: mavros compass_hdg degrees -> radians
    np.testing.assert_allclose(bundle.heading.yaw, np.radians([90.0, 91.0, 92.0, 93.0]))
    # odometry ENU -> NED
    np.testing.assert_allclose(bundle.reference.pos_n[0], [2.0, 1.0, 3.0])
    # ping360 SonarEcho: bin k at k * range / samples
    assert len(bundle.sonar) == 4 and bundle.sonar.bins.shape == (4, 100)
    np.testing.assert_allclose(bundle.sonar.bin_size, 0.1)
    np.testing.assert_allclose(bundle.sonar.angle, [0.0, 0.1, 0.2, 0.3], atol=1e-6)
    # camera + intrinsics
    assert len(bundle.camera) == 2 and bundle.meta.camera.fx == 100.0 and bundle.meta.camera.dist[0] == 0.1
    # side tables
    ex = report.extras
    np.testing.assert_allclose(ex["gps"][1, 1:3], [42.00001, 3.0])
    np.testing.assert_allclose(ex["gps"][0, 5:8], [4.0, 1.0, 9.0])
    np.testing.assert_allclose(ex["usbl"][0, 1:], [5.0, -2.0, 10.0, 0.25, 0.25, 1.0])
    np.testing.assert_allclose(ex["magnetic_field"][0, 1:], [2e-5, 0.0, 4e-5])
    np.testing.assert_allclose(ex["dvl_dead_reckoning"][3, 1], 3.0)
    np.testing.assert_allclose(ex["dvl_beams"][0, 1:4], [0.0, 3.0 / math.cos(math.radians(22.5)), 1.0])
    np.testing.assert_allclose(ex["dvl_quality"][0, 1], 0.01)
    # every topic reported: used, extras, dropped (with warnings), unknown
    top = {t.name: t for t in report.topics}
    assert top["/dvl/data"].status == "used" and "dvl" in top["/dvl/data"].streams
    assert top["/usbl/fix"].status == "used" and "position" in top["/usbl/fix"].streams
    gps_t = top["/mavros/global_position/raw/fix"]
    assert gps_t.status == "extras" and "position stream is read from /usbl/fix" in gps_t.reason
    # USBL fixes (ENU local frame, REP-103) -> the position stream in NED, per-fix covariance from the message
    np.testing.assert_allclose(bundle.position.pos_n[0], [-2.0, 5.0, -10.0])
    np.testing.assert_allclose(np.diagonal(bundle.position.cov_n[0]), [0.25, 0.25, 1.0])
    assert bundle.meta.position.kind == "usbl" and len(bundle.position) == 4
    assert top["/mavros/imu/data_raw"].status == "dropped" and "ignore" in top["/mavros/imu/data_raw"].reason
    assert top["/dvl/twist"].status == "dropped"
    assert top["/mavros/global_position/rel_alt"].status == "unknown"
    assert top["/tf_static"].status == "used"
    # the map names the DVL, so the other DVL topic is a warning (and nothing else is)
    assert report.warnings == (
        "topic /dvl/twist (geometry_msgs/msg/TwistWithCovarianceStamped, 4 messages) not used: dvl is read "
        "from /dvl/data (the map's choice)",
    )
    with pytest.raises(DataError, match=r"strict: topic /dvl/twist .* not used: dvl is read from /dvl/data"):
        read_rosbag(bag, ros_map=mp, strict=True)


def test_navsatfix_position_stream(tmp_path: Path) -> None:
    import pymap3d

    bag = _vehicle_bag(tmp_path / "v", "mcap")
    mp = _map(tmp_path)
    mp.write_text(mp.read_text().replace('name = "t"\n', 'name = "t"\nposition_source = "gps"\n'))
    bundle, report = read_rosbag(bag, ros_map=mp)
    pos = bundle.position
    n, e, _ = pymap3d.geodetic2ned(42.00003, 3.0, 0.0, 42.0, 3.0, 0.0)
    np.testing.assert_allclose(pos.pos_n[3, :2], [n, e], atol=1e-9)
    assert pos.horizontal_only.all()  # the depth sensor gives the depth
    np.testing.assert_allclose(np.diagonal(pos.cov_n[0])[:2], [1.0, 4.0])  # ENU -> NED
    assert bundle.meta.position.kind == "gps" and bundle.meta.mission.origin_lat_deg == 42.0
    assert report.topics[[t.name for t in report.topics].index("/usbl/fix")].status == "extras"


def test_custom_definitions_only_in_shipped_msg_text(tmp_path: Path) -> None:
    """A ROS 2 sqlite3 bag that lost the definitions of its marine types: the shipped .msg texts decode them."""
    bag = _vehicle_bag(tmp_path / "v", "sqlite3")
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        n = con.execute(
            "DELETE FROM message_definitions WHERE topic_type LIKE 'dvl_msgs/%' OR topic_type LIKE 'ping360%'"
        ).rowcount
    assert n == 3
    bundle, report = read_rosbag(bag, ros_map=_map(tmp_path))
    assert bundle.dvl.valid.all(axis=1).tolist() == [True, False, True, True]
    assert len(bundle.sonar) == 4
    np.testing.assert_allclose(report.extras["dvl_dead_reckoning"][:, 1], [0.0, 1.0, 2.0, 3.0])


@pytest.mark.parametrize("kind", ["marine", "uuv"])
def test_other_dvl_messages(tmp_path: Path, kind: str, flavour: str) -> None:
    b = Bag(tmp_path / ("d.bag" if flavour == "ros1" else "d"), flavour)
    M = b.mk
    for k in range(4):
        ns = _ns(k, 0.2)
        if kind == "marine":
            t = "marine_acoustic_msgs/msg/Dvl"
            msg = M(
                t,
                header=b.header(ns, "dvl"),
                velocity_mode=2 if k == 3 else 1,
                velocity=b.v3(0.3, -0.1, 0.02),
                velocity_covar=np.diag([4e-4, 4e-4, 4e-4]).ravel(),
                altitude=4.0,
                beam_ranges_valid=True,
                beam_velocities_valid=True,
                range=np.full(4, 4.6),
                beam_velocity=np.array([0.1, 0.2, 0.3, 0.4], dtype=np.float32),
            )
        else:
            t = "uuv_sensor_ros_plugins_msgs/msg/DVL"
            cov = np.diag([4e-4, 4e-4, 4e-4]) if k != 1 else np.diag([-1.0, 4e-4, 4e-4])
            beams = [M("uuv_sensor_ros_plugins_msgs/msg/DVLBeam", range=4.6, velocity=0.1) for _ in range(4)]
            msg = M(
                t,
                header=b.header(ns, "dvl"),
                velocity=b.v3(0.3, -0.1, 0.02),
                velocity_covariance=cov.ravel(),
                altitude=4.0 if k != 2 else -1.0,
                beams=beams,
            )
        b.write("/dvl", t, ns, msg)
    bundle, report = read_rosbag(b.close())
    assert bundle.meta.dvl.sigma_m_s == pytest.approx(0.02, rel=1e-6)
    np.testing.assert_allclose(bundle.dvl.vel_d[0], [0.3, -0.1, 0.02])
    if kind == "marine":
        assert len(bundle.dvl) == 3  # the water-track message is a side table, never ground velocity
        np.testing.assert_allclose(report.extras["dvl_water_track"][0, 1:], [0.3, -0.1, 0.02])
        assert bundle.altimeter.valid.all()
        np.testing.assert_allclose(report.extras["dvl_beams"][0, 1:3], [0.1, 4.6], rtol=1e-6)
    else:
        assert bundle.dvl.valid[:, 0].tolist() == [True, False, True, True]  # covariance -1 = invalid
        assert bundle.altimeter.valid.tolist() == [True, True, False, True]


def test_unmapped_heading_and_twist_are_loud(tmp_path: Path) -> None:
    bag = _vehicle_bag(tmp_path / "v.bag", "ros1")
    with pytest.raises(DataError, match=r"2 topics could feed imu .*--inspect"):
        read_rosbag(bag)
    mp = tmp_path / "n.toml"
    mp.write_text('name = "t"\n[topics]\nimu = "/mavros/imu/data"\ndvl = "/dvl/data"\n')
    bundle, report = read_rosbag(bag, ros_map=mp)
    assert bundle.heading is None
    w = "\n".join(report.warnings)
    assert "/mavros/global_position/compass_hdg (std_msgs/msg/Float64, 4 messages) not used" in w
    assert "[topics] heading = '/mavros/global_position/compass_hdg'" in w
    assert "/mavros/imu/data_raw" in w and "rel_alt" not in w


def test_shipped_maps_and_inspect(tmp_path: Path) -> None:
    assert {"bluerov2", "sparus2", "girona500"} <= set(shipped_rosbag_maps())
    for name in shipped_rosbag_maps():
        m = load_rosbag_map(name)
        assert m.kind == "rosbag" and all(r in {d.role for d in DECODERS.values()} for r in m.topics)
    bag = _vehicle_bag(tmp_path / "v", "mcap")
    inv = inspect_rosbag(bag)
    names = {t[0]: t for t in inv.topics}
    assert names["/dvl/data"][1] == "dvl_msgs/msg/DVL" and names["/dvl/data"][3] == "dvl"
    assert inv.proposal["topics"]["heading"] == "/mavros/global_position/compass_hdg"
    assert inv.shipped[0][0] == "bluerov2"
    # the proposed map, written out, imports the bag (the DVL choice is the one with most messages: a tie of 4,
    # broken by name, so the user is told to check it)
    text = inv.summary()
    assert "shipped map bluerov2" in text and "[topics]" in text
    mp = tmp_path / "p.toml"
    mp.write_text(text.split("pass it with --map):\n", 1)[1])
    bundle, _ = read_rosbag(bag, ros_map=mp)
    assert bundle.imu is not None and bundle.heading is not None
    # the shipped BlueROV2 map on this bag: its /mavros/imu/static_pressure is absent, noted, auto-chosen instead
    bundle, report = read_rosbag(bag, ros_map="bluerov2")
    assert any("/mavros/imu/static_pressure for depth is not in the bag" in n for n in report.notes)
    assert bundle.depth is not None and bundle.sonar is not None and bundle.heading is not None
    with pytest.raises(Exception, match=r"eva_auv.toml \(shipped\): kind = 'roscsv': not a rosbag map"):
        load_rosbag_map("eva_auv")


def test_truncated_and_garbled_bags(tmp_path: Path, flavour: str) -> None:
    bag = _vehicle_bag(tmp_path / ("v.bag" if flavour == "ros1" else "v"), flavour)
    mp = _map(tmp_path)
    if flavour == "ros1":
        data = bag.read_bytes()
        cut = tmp_path / "cut.bag"
        cut.write_bytes(data[: len(data) // 2])
        with pytest.raises(DataError, match=r"cut.bag: not a readable ROS bag"):
            read_rosbag(cut, ros_map=mp)
        return
    f = next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"(not a readable ROS bag|bag unreadable after)"):
        read_rosbag(bag, ros_map=mp)
    # garbled bodies: every message of one topic overwritten with junk is dropped and counted, the rest read
    bag2 = _vehicle_bag(tmp_path / "g", "sqlite3")
    db = next(bag2.glob("*.db3"))
    with sqlite3.connect(db) as con:
        (tid,) = con.execute("SELECT id FROM topics WHERE name = '/pressure'").fetchone()
        con.execute("UPDATE messages SET data = ? WHERE topic_id = ?", (b"\x00\x01\x00\x00\xff", tid))
    bundle, report = read_rosbag(bag2, ros_map=mp)
    assert bundle.depth is None and bundle.imu is not None
    assert sum(report.dropped["/pressure"].values()) == 4


def test_cli_inspect_strict_and_map_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from auvnav.cli import main

    bag = _vehicle_bag(tmp_path / "v.bag", "ros1")

    def run(*args: str) -> tuple[int, str, str]:
        rc = main(["import", "rosbag", str(bag), *args])
        out, err = capsys.readouterr()
        return rc, out, err

    rc, out, err = run("--inspect")
    assert rc == 0, err
    assert "/dvl/data" in out and "waterlinked_a50_ros_driver/msg/DVL" in out
    rc, out, err = run("--map", "bluerov2", "--out", str(tmp_path / "b"), "-q")
    assert rc == 0, err
    assert err == ""  # the shipped map uses or deliberately ignores every sensor topic of this bag
    mp = tmp_path / "s.toml"
    mp.write_text('name = "t"\n[topics]\nimu = "/mavros/imu/data"\ndvl = "/dvl/data"\n')
    rc, out, err = run("--map", str(mp), "--out", str(tmp_path / "c"), "-q")
    assert rc == 0 and "warning: topic /dvl/twist" in err
    rc, out, err = run("--map", str(mp), "--out", str(tmp_path / "d"), "--strict")
    assert rc == 2 and err.count("\n") == 1 and "strict: topic" in err
    assert not (tmp_path / "d").exists()
