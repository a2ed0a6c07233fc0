"""ROS bag importer: synthetic ROS1 and ROS2 (MCAP) bags with planted values, ambiguity, bad input, Micron bags."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from auvnav.errors import ConfigError, DataError
from auvnav.io import read_bundle, write_bundle
from auvnav.io.rosbag import load_rosbag_map, read_rosbag
from auvnav.units import G0
from conftest import shared_data

T0 = 1_700_000_000


class _Msgs:
    """Builds messages of one type store (ROS1 or ROS2 field layouts)."""

    def __init__(self, store: Stores) -> None:
        self.ts = get_typestore(store)
        self.ros1 = store == Stores.ROS1_NOETIC

    def __getattr__(self, name: str):  # e.g. self.Imu -> the dataclass
        for pkg in ("builtin_interfaces", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_msgs"):
            key = f"{pkg}/msg/{name}"
            if key in self.ts.types:
                return self.ts.types[key]
        raise AttributeError(name)

    def header(self, i: int, dt: float, frame: str = "base") -> object:
        ns = round(i * dt * 1e9)
        stamp = self.Time(sec=T0 + ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        if self.ros1:
            return self.Header(seq=i, stamp=stamp, frame_id=frame)
        return self.Header(stamp=stamp, frame_id=frame)

    def imu(self, i: int, acc_z: float = 9.8, yaw_enu_deg: float | None = None) -> object:
        q = (0.0, 0.0, 0.0, 1.0)
        if yaw_enu_deg is not None:
            h = math.radians(yaw_enu_deg) / 2
            q = (0.0, 0.0, math.sin(h), math.cos(h))
        return self.Imu(
            header=self.header(i, 0.01),
            orientation=self.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=np.full(9, -1.0) if yaw_enu_deg is None else np.zeros(9),
            angular_velocity=self.Vector3(x=0.01, y=0.02, z=0.03),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self.Vector3(x=0.1, y=0.2, z=acc_z),
            linear_acceleration_covariance=np.zeros(9),
        )

    def serialize(self, msg: object, msgtype: str) -> bytes:
        return self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)


def _ros1_bag(path: Path, *, two_imus: bool = False) -> Path:
    from rosbags.rosbag1 import Writer

    M = _Msgs(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        c_imu = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=M.ts)
        c_imu2 = w.add_connection("/imu2", "sensor_msgs/msg/Imu", typestore=M.ts) if two_imus else None
        c_p = w.add_connection("/pressure", "sensor_msgs/msg/FluidPressure", typestore=M.ts)
        c_v = w.add_connection("/dvl/twist", "geometry_msgs/msg/TwistWithCovarianceStamped", typestore=M.ts)
        c_o = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=M.ts)
        c_i = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=M.ts)
        c_ci = w.add_connection("/camera/camera_info", "sensor_msgs/msg/CameraInfo", typestore=M.ts)
        for i in range(20):
            t = (T0 * 10**9) + i * 10_000_000
            w.write(c_imu, t, M.serialize(M.imu(i), "sensor_msgs/msg/Imu"))
            if c_imu2 is not None:
                w.write(c_imu2, t, M.serialize(M.imu(i), "sensor_msgs/msg/Imu"))
            if i % 5 == 0:
                p = M.FluidPressure(
                    header=M.header(i, 0.01), fluid_pressure=101325.0 + 1025.0 * G0 * 10.0, variance=0.0
                )
                w.write(c_p, t, M.serialize(p, "sensor_msgs/msg/FluidPressure"))
                cov = np.zeros(36)
                cov[0] = -1.0 if i == 5 else 1e-4  # the driver's "x invalid" flag on one message
                tw = M.TwistWithCovarianceStamped(
                    header=M.header(i, 0.01, "dvl"),
                    twist=M.TwistWithCovariance(
                        twist=M.Twist(linear=M.Vector3(x=0.5, y=0.1, z=0.0), angular=M.Vector3(x=0.0, y=0.0, z=0.0)),
                        covariance=cov,
                    ),
                )
                w.write(c_v, t, M.serialize(tw, "geometry_msgs/msg/TwistWithCovarianceStamped"))
                od = M.Odometry(
                    header=M.header(i, 0.01, "odom"),
                    child_frame_id="base_link",
                    pose=M.PoseWithCovariance(
                        pose=M.Pose(
                            position=M.Point(x=1.0, y=2.0, z=-3.0),
                            orientation=M.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                        ),
                        covariance=np.zeros(36),
                    ),
                    twist=M.TwistWithCovariance(
                        twist=M.Twist(linear=M.Vector3(x=0.0, y=0.0, z=0.0), angular=M.Vector3(x=0.0, y=0.0, z=0.0)),
                        covariance=np.zeros(36),
                    ),
                )
                w.write(c_o, t, M.serialize(od, "nav_msgs/msg/Odometry"))
            if i % 10 == 0:
                img = (np.arange(10 * 12, dtype=np.uint8) * (i + 1)).reshape(10, 12)
                im = M.Image(
                    header=M.header(i, 0.01, "cam"),
                    height=10,
                    width=12,
                    encoding="mono8",
                    is_bigendian=0,
                    step=12,
                    data=img.ravel(),
                )
                w.write(c_i, t, M.serialize(im, "sensor_msgs/msg/Image"))
                if i == 0:
                    K = np.array([100.0, 0, 4, 0, 100.0, 3, 0, 0, 1])
                    ci = M.CameraInfo(
                        header=M.header(i, 0.01, "cam"),
                        height=10,
                        width=12,
                        distortion_model="plumb_bob",
                        D=np.array([0.1, 0, 0, 0, 0]),
                        K=K,
                        R=np.eye(3).ravel(),
                        P=np.zeros(12),
                        binning_x=0,
                        binning_y=0,
                        roi=M.RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
                    )
                    w.write(c_ci, t, M.serialize(ci, "sensor_msgs/msg/CameraInfo"))
    return path


def test_ros1_planted_values(tmp_path: Path) -> None:
    bundle, report = read_rosbag(_ros1_bag(tmp_path / "a.bag"))
    assert bundle.meta.mission.start_unix_s == float(T0)
    imu = bundle.imu
    assert len(imu) == 20 and imu.t[1] == 0.01
    np.testing.assert_allclose(imu.accel_b[0], [0.1, -0.2, -9.8])  # REP-103 FLU (+g up) -> FRD specific force
    np.testing.assert_allclose(imu.gyro_b[0], [0.01, -0.02, -0.03])
    np.testing.assert_allclose(bundle.depth.depth, 10.0)
    assert bundle.dvl.valid[:, 0].tolist() == [True, False, True, True]
    assert report.dropped["dvl (axes marked invalid)"] == {"flagged invalid by the message or non-finite": 1}
    # Odometry ENU (1, 2, -3) -> NED (2, 1, 3); identity ENU/FLU attitude = heading east
    np.testing.assert_allclose(bundle.reference.pos_n[0], [2.0, 1.0, 3.0])
    np.testing.assert_allclose(bundle.reference.rpy[0], [0.0, 0.0, math.pi / 2], atol=1e-12)
    cam = bundle.camera
    assert len(cam) == 2 and cam.images is not None
    np.testing.assert_array_equal(cam.images[1], (np.arange(120, dtype=np.uint8) * 11).reshape(10, 12))
    assert (bundle.meta.camera.fx, bundle.meta.camera.cx, bundle.meta.camera.dist[0]) == (100.0, 4.0, 0.1)


def test_ambiguous_topics_need_a_map(tmp_path: Path) -> None:
    bag = _ros1_bag(tmp_path / "b.bag", two_imus=True)
    with pytest.raises(DataError, match=r"b.bag: 2 topics could feed imu \(/imu/data, /imu2\); name one in a map"):
        read_rosbag(bag)
    mp = tmp_path / "m.toml"
    mp.write_text('name = "t"\n[topics]\nimu = "/imu2"\n')
    bundle, report = read_rosbag(bag, ros_map=mp)
    assert report.settings["topics"]["imu"] == "/imu2" and len(bundle.imu) == 20
    # a mount's time offset is applied: the bundle in memory is on the vehicle clock, the file keeps the stamps
    mp.write_text('name = "t"\n[topics]\nimu = "/imu2"\n[mounts.dvl]\ntime_offset_s = -0.25\n')
    shifted, _ = read_rosbag(bag, ros_map=mp)
    np.testing.assert_allclose(shifted.dvl.t, bundle.dvl.t - 0.25, atol=1e-12)
    np.testing.assert_array_equal(shifted.imu.t, bundle.imu.t)
    back = read_bundle(write_bundle(shifted, tmp_path / "shifted"))
    np.testing.assert_allclose(back.dvl.t, shifted.dvl.t, atol=1e-9)
    mp.write_text('name = "t"\n[topics]\nimu = "/nope"\n')
    with pytest.raises(DataError, match=r"map topic '/nope' for imu is not in the bag"):
        read_rosbag(bag, ros_map=mp)
    mp.write_text('name = "t"\n[topics]\nimu = "/pressure"\n')
    with pytest.raises(DataError, match=r"topic '/pressure' has type sensor_msgs/msg/FluidPressure, expected"):
        read_rosbag(bag, ros_map=mp)
    mp.write_text('name = "t"\n[topics]\nlidar = "/fix"\n')
    with pytest.raises(ConfigError, match=r"m.toml: topics.lidar: unknown stream"):
        load_rosbag_map(mp)
    mp.write_text('name = "t"\nimu_axis = "flu"\n')
    with pytest.raises(ConfigError, match=r"m.toml: imu_axis: unknown key"):
        load_rosbag_map(mp)


def test_ros2_mcap(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    M = _Msgs(Stores.ROS2_HUMBLE)
    path = tmp_path / "r2"
    import cv2

    img = (np.arange(120, dtype=np.uint8) * 3).reshape(10, 12)
    png = np.frombuffer(cv2.imencode(".png", img)[1].tobytes(), dtype=np.uint8)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=M.ts)
        ci = w.add_connection("/cam/compressed", "sensor_msgs/msg/CompressedImage", typestore=M.ts)
        for i in range(15):
            msg = M.imu(i, acc_z=9.81, yaw_enu_deg=30.0)
            w.write(c, T0 * 10**9 + i * 10_000_000, M.serialize(msg, "sensor_msgs/msg/Imu"))
        cm = M.CompressedImage(header=M.header(3, 0.01, "cam"), format="png", data=png)
        w.write(ci, T0 * 10**9 + 30_000_000, M.serialize(cm, "sensor_msgs/msg/CompressedImage"))
    bundle, report = read_rosbag(path)
    assert len(bundle.imu) == 15
    np.testing.assert_allclose(bundle.imu.accel_b[:, 2], -9.81)
    # 30 deg counter-clockwise from east (ENU yaw) is a heading of 60 deg from north, level
    np.testing.assert_allclose(bundle.attitude.rpy, np.tile(np.radians([0.0, 0.0, 60.0]), (15, 1)), atol=1e-12)
    assert report.kept["attitude"] == 15
    np.testing.assert_array_equal(bundle.camera.images[0], img)
    assert bundle.camera.t[0] == 0.03


@pytest.mark.parametrize("to_files", [False, True])
def test_a_compressed_image_cut_short_is_dropped_not_decoded_grey(tmp_path: Path, to_files: bool) -> None:
    """OpenCV decodes a cut JPEG message (grey below the cut): it is dropped with its reason, in memory or on its
    way to a bundle's image files, and the complete frames are kept."""
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer

    M = _Msgs(Stores.ROS2_HUMBLE)
    path = tmp_path / "r2"
    img = np.random.default_rng(1).integers(0, 255, size=(24, 32), dtype=np.uint8)
    jpg = cv2.imencode(".jpg", img)[1].tobytes()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ci = w.add_connection("/cam/compressed", "sensor_msgs/msg/CompressedImage", typestore=M.ts)
        for k, data in enumerate((jpg, jpg[: len(jpg) // 2], jpg)):
            cm = M.CompressedImage(header=M.header(k, 0.1, "cam"), format="jpeg", data=np.frombuffer(data, np.uint8))
            w.write(ci, T0 * 10**9 + k * 100_000_000, M.serialize(cm, "sensor_msgs/msg/CompressedImage"))
    image_dir = tmp_path / "img" if to_files else None
    if image_dir is not None:
        image_dir.mkdir()
    bundle, report = read_rosbag(path, image_dir=image_dir)
    assert len(bundle.camera) == 2 and report.kept["camera"] == 2
    assert report.dropped["camera"] == {"compressed image cut short (no end marker)": 1}
    np.testing.assert_allclose(bundle.camera.t, [0.0, 0.2])  # the middle frame (0.1 s) is the cut one
    if image_dir is not None:
        assert sorted(p.name for p in image_dir.iterdir()) == list(bundle.camera.files)


def test_bad_bags(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\x00garbage" * 20)
    with pytest.raises(DataError, match=r"junk.bag: not a readable ROS bag"):
        read_rosbag(junk)
    good = _ros1_bag(tmp_path / "t.bag")
    trunc = tmp_path / "trunc.bag"
    trunc.write_bytes(good.read_bytes()[:300])
    with pytest.raises(DataError, match=r"trunc.bag: not a readable ROS bag"):
        read_rosbag(trunc)
    with pytest.raises(DataError, match=r"none.bag: bag not found"):
        read_rosbag(tmp_path / "none.bag")


def test_cli_rosbag_writes_images(tmp_path: Path) -> None:
    bag = _ros1_bag(tmp_path / "c.bag")
    out = tmp_path / "bundle"
    cmd = "import sys; from auvnav.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run(
        [sys.executable, "-c", cmd, "import", "rosbag", str(bag), "--out", str(out), "-q"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    back = read_bundle(out)
    assert back.camera.files == ("1700000000_000000000.png", "1700000000_100000000.png")
    import cv2

    img = cv2.imread(str(back.camera.path(1)), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(img, (np.arange(120, dtype=np.uint8) * 11).reshape(10, 12))
    np.testing.assert_allclose(back.reference.pos_n[:, 2], 3.0)


def test_real_micron_bags() -> None:
    folder = shared_data("micron_bags")
    for name, n in (("2014-07-18-21-02-59.bag", 2028), ("2014-07-18-20-59-31.bag", 3616)):
        bundle, report = read_rosbag(folder / name)
        sonar = bundle.sonar
        assert len(sonar) == n  # ScanLine message count of the bag
        assert bundle.meta.sonar.n_bins == 200
        np.testing.assert_allclose(sonar.bin_size, 0.05, rtol=1e-6)
        assert bundle.meta.sonar.step_deg == pytest.approx(1.8, abs=0.01)
        assert sonar.t[0] < 5.0 and bundle.meta.mission.start_unix_s == math.floor(bundle.meta.mission.start_unix_s)
        assert any("/rosout" in note for note in report.notes)
        rosout = {t.name: t for t in report.topics}["/rosout"]
        assert rosout.status == "unknown" and not report.warnings
        # the shipped Sparus II map names this layout's topic
        mapped, rep2 = read_rosbag(folder / name, ros_map="sparus2", strict=True)
        assert len(mapped.sonar) == n and rep2.settings["topics"]["sonar"] == "/micron_driver/scan_line"
