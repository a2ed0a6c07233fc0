"""The stream dataclasses check themselves: time order, finiteness, shapes and plausible units."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError
from auvnav.types import (
    AltimeterSamples,
    AttitudeSamples,
    CameraFrames,
    DepthSamples,
    DvlSamples,
    HeadingSamples,
    ImuSamples,
    Mount,
    RelativeMotions,
    SonarPings,
    Trajectory,
)

T = np.arange(20) * 0.1
G = np.tile([0.0, 0.0, -9.80665], (20, 1))


def test_arrays_are_read_only_float64() -> None:
    imu = ImuSamples(T.tolist(), np.zeros((20, 3), np.float32), G)
    assert imu.t.dtype == np.float64 and imu.gyro_b.dtype == np.float64
    for a in (imu.t, imu.gyro_b, imu.accel_b):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
    alt = AltimeterSamples(T, np.ones(20))
    assert not alt.valid.flags.writeable and alt.valid.all()


@pytest.mark.parametrize(
    ("make", "message", "index"),
    [
        (lambda: DepthSamples([0.0, 1.0, 1.0], [1, 2, 3]), r"depth\.t: duplicate timestamp at sample 2", 2),
        (lambda: DepthSamples([0.0, 2.0, 1.0], [1, 2, 3]), r"depth\.t: decreasing timestamp at sample 2", 2),
        (lambda: DepthSamples([0.0, np.nan], [1, 2]), r"depth\.t: time is not finite at sample 1", 1),
        (lambda: DepthSamples([0.0, 1.0], [1.0, np.inf]), r"depth\.depth: NaN or infinite value at sample 1", 1),
        (lambda: DepthSamples([0.0, 1.0], [1.0]), r"depth\.depth: shape \(1,\)|1 rows but the stream has 2", None),
        (lambda: HeadingSamples([0.0, 1.0], [0.5, 200.0]), r"heading\.yaw: value 200\.0 at sample 1 .*degrees", 1),
        (lambda: ImuSamples(T, np.full((20, 3), 50.0), G), r"imu\.gyro_b: .* rad/s \(is it deg/s\?\)", 0),
        (lambda: ImuSamples(T, np.zeros((20, 3)), G / 9.80665), r"median \|specific force\| is 1\.000.*in g", None),
        (lambda: ImuSamples(T, np.zeros((20, 2)), G), r"imu\.gyro_b: shape \(20, 2\), expected \(N, 3\)", None),
        (
            lambda: DvlSamples(T, np.full((20, 3), 30.0), np.ones((20, 3), bool)),
            r"dvl\.vel_d: .* m/s \(is it cm/s or mm/s\?\)",
            0,
        ),
        (
            lambda: DvlSamples(T, np.full((20, 3), np.nan), np.ones(20, bool)),
            r"dvl\.vel_d: NaN or infinite value at sample 0",
            0,
        ),
        (lambda: AttitudeSamples([0.0], [[0.0, 2.0, 0.0]]), r"attitude\.pitch: .* pitch must be in radians", 0),
        (
            lambda: AltimeterSamples([0.0, 1.0], [1.0, -2.0]),
            r"altimeter\.altitude: negative range -2\.0 at sample 1",
            1,
        ),
        (
            lambda: SonarPings(T, T, np.zeros((19, 8)), bin_size=0.1),
            r"sonar\.bins: shape \(19, 8\), expected \(20, B\) for 20 ping times",
            None,
        ),
        (
            lambda: SonarPings(T, T, np.zeros((20, 8)), n_bins=np.full(20, 9), bin_size=0.1),
            r"sonar\.n_bins: expected 20 integers in \[1, 8\]",
            None,
        ),
        (lambda: SonarPings(T, T, np.zeros((20, 8))), r"sonar\.bin_size: expected a positive bin size", None),
        (lambda: SonarPings(T, T * 100, np.zeros((20, 8)), bin_size=0.1), r"head angle must be in radians", 2),
        (lambda: CameraFrames(T, files=("a.png",)), r"camera\.files: 1 file names for 20 frame times", None),
        (
            lambda: Trajectory(T, np.zeros((20, 3)), att=Rotation.identity(3)),
            r"trajectory\.att: expected a stacked Rotation of 20 attitudes",
            None,
        ),
        (
            lambda: RelativeMotions([1.0], [0.5], np.zeros((1, 3)), np.eye(3)[None]),
            r"relative: t1 <= t0 at row 0",
            0,
        ),
        (
            lambda: RelativeMotions([0.0], [1.0], np.zeros((1, 3)), -np.eye(3)[None]),
            r"relative\.cov: not positive definite",
            None,
        ),
    ],
)
def test_bad_streams(make, message: str, index: int | None) -> None:
    with pytest.raises(DataError, match=message) as info:
        make()
    assert "\n" not in str(info.value)
    if index is not None:
        assert info.value.index == index


def test_lost_lock_is_not_zero_velocity() -> None:
    valid = np.ones((20, 3), bool)
    valid[5] = False
    vel = np.zeros((20, 3))
    vel[5] = np.nan
    dvl = DvlSamples(T, vel, valid)
    assert dvl.invalid_fraction == pytest.approx(1 / 20)
    assert np.isnan(dvl.vel_d[5]).all()


def test_mount_rotation_convention() -> None:
    """R_bs = Rz(yaw) Ry(pitch) Rx(roll): a sensor turned 90 deg to starboard sees the bow on its -y axis."""
    m = Mount(rotation_rpy_deg=(0.0, 0.0, 90.0))
    np.testing.assert_allclose(m.R_bs.apply([0.0, -1.0, 0.0]), [1.0, 0.0, 0.0], atol=1e-12)
    r = Mount(rotation_rpy_deg=(10.0, 20.0, 30.0)).R_bs.as_matrix()
    c, s = math.cos, math.sin
    a, b, y = (math.radians(v) for v in (10.0, 20.0, 30.0))
    Rz = np.array([[c(y), -s(y), 0], [s(y), c(y), 0], [0, 0, 1]])
    Ry = np.array([[c(b), 0, s(b)], [0, 1, 0], [-s(b), 0, c(b)]])
    Rx = np.array([[1, 0, 0], [0, c(a), -s(a)], [0, s(a), c(a)]])
    np.testing.assert_allclose(r, Rz @ Ry @ Rx, atol=1e-12)


def test_trajectory_rpy_round_trip() -> None:
    rpy = np.array([[0.1, -0.2, 3.0], [-0.3, 0.4, -1.0]])
    tr = Trajectory([0.0, 1.0], np.zeros((2, 3)), att=Rotation.from_euler("ZYX", rpy[:, ::-1]))
    np.testing.assert_allclose(tr.rpy, rpy, atol=1e-12)
    assert Trajectory([0.0, 1.0], [[0, 0, 0], [3, 4, 0]]).distance == pytest.approx(5.0)
