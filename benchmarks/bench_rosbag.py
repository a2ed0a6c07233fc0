"""ROS bag import speed: ``auvnav.io.rosbag.read_rosbag`` against the floor of any importer, rosbags' own read +
deserialise loop over the same messages (peer), on a BlueROV2-like ROS 2 MCAP bag written here.

The bag: 60 s of a 100 Hz ``sensor_msgs/Imu``, a 5 Hz Water Linked A50 ``dvl_msgs/DVL`` (4 beams), a 10 Hz
``FluidPressure`` and a 10 Hz mavros ``std_msgs/Float64`` heading. Measures, never asserts; the machine is shared,
so prefer the ratio.

    python benchmarks/bench_rosbag.py [--seconds 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np


def _write(path: Path, seconds: float) -> int:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from auvnav.io.rosmsgs import shipped_msgdefs

    ts = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in shipped_msgdefs():
        ts.register(get_types_from_msg(text, name))
    T = ts.types
    t0 = 1_700_000_000 * 10**9

    def hdr(ns: int, frame: str) -> object:
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame
        )

    def v3(x: float, y: float, z: float) -> object:
        return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    n = 0
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ci = w.add_connection("/mavros/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        cd = w.add_connection("/dvl/data", "dvl_msgs/msg/DVL", typestore=ts)
        cp = w.add_connection("/mavros/imu/static_pressure", "sensor_msgs/msg/FluidPressure", typestore=ts)
        ch = w.add_connection("/mavros/global_position/compass_hdg", "std_msgs/msg/Float64", typestore=ts)
        for i in range(int(seconds * 100)):
            ns = t0 + i * 10_000_000
            imu = T["sensor_msgs/msg/Imu"](
                header=hdr(ns, "base_link"),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=v3(0.01, 0.0, 0.02 * math.sin(i / 100)),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=v3(0.0, 0.0, 9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(ci, ns, bytes(ts.serialize_cdr(imu, "sensor_msgs/msg/Imu")))
            n += 1
            if i % 10 == 0:
                p = T["sensor_msgs/msg/FluidPressure"](header=hdr(ns, "base_link"), fluid_pressure=2e5, variance=0.0)
                w.write(cp, ns, bytes(ts.serialize_cdr(p, "sensor_msgs/msg/FluidPressure")))
                h = T["std_msgs/msg/Float64"](data=90.0)
                w.write(ch, ns, bytes(ts.serialize_cdr(h, "std_msgs/msg/Float64")))
                n += 2
            if i % 20 == 0:
                beams = [
                    T["dvl_msgs/msg/DVLBeam"](id=j, velocity=0.1, distance=3.0, rssi=-40.0, nsd=-90.0, valid=True)
                    for j in range(4)
                ]
                d = T["dvl_msgs/msg/DVL"](
                    header=hdr(ns, "dvl_link"),
                    time=0.0,
                    velocity=v3(0.5, 0.0, 0.0),
                    fom=0.01,
                    altitude=3.0,
                    beams=beams,
                    velocity_valid=True,
                    status=0,
                    form="json_v3",
                )
                w.write(cd, ns, bytes(ts.serialize_cdr(d, "dvl_msgs/msg/DVL")))
                n += 1
    return n


def _peer(path: Path) -> int:
    """rosbags alone: open, read and deserialise every message (no conversion, no bundle)."""
    from rosbags.highlevel import AnyReader

    k = 0
    with AnyReader([path]) as r:
        for conn, _t, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            k += 1
    return k


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from auvnav.io.rosbag import read_rosbag

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bluerov2"
        n = _write(bag, args.seconds)
        mp = Path(tmp) / "m.toml"
        mp.write_text('name = "b"\n[topics]\nheading = "/mavros/global_position/compass_hdg"\n')
        best = {"ours": math.inf, "peer": math.inf}
        for _ in range(args.repeat):
            t = time.perf_counter()
            bundle, _ = read_rosbag(bag, ros_map=mp)
            best["ours"] = min(best["ours"], time.perf_counter() - t)
            t = time.perf_counter()
            k = _peer(bag)
            best["peer"] = min(best["peer"], time.perf_counter() - t)
        assert k == n
        print(f"bag: {n} messages ({args.seconds:g} s: imu 100 Hz, A50 DVL 5 Hz, pressure and heading 10 Hz), MCAP")
        print(f"streams: {', '.join(f'{k} {len(v)}' for k, v in bundle.streams().items())}")
        print(f"read_rosbag (decode + convert + bundle)  {best['ours'] * 1e3:8.1f} ms")
        print(f"rosbags read + deserialise only (peer)   {best['peer'] * 1e3:8.1f} ms")
        print(f"ratio ours / peer                        {best['ours'] / best['peer']:8.2f}")


if __name__ == "__main__":
    main()
