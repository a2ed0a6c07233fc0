"""Mission bundle I/O: write/read round trips of every stream, atomic writing, BundleWriter, the example bundle."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from auvnav.errors import DataError, OutputError
from auvnav.io import BundleWriter, dumps_toml, read_bundle, read_meta, write_bundle
from auvnav.io.summary import summarize_bundle
from auvnav.types import (
    AltimeterSamples,
    AltimeterSpec,
    AttitudeSamples,
    AttitudeSpec,
    CameraFrames,
    CameraSpec,
    DepthSamples,
    DepthSpec,
    DvlSamples,
    DvlSpec,
    HeadingSamples,
    HeadingSpec,
    ImuSamples,
    ImuSpec,
    MissionBundle,
    MissionInfo,
    MissionMeta,
    Mount,
    SonarPings,
    SonarSpec,
    Trajectory,
)

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "tiny_bundle"


def make_bundle(seed: int = 0, n: int = 60, *, offsets: bool = False) -> MissionBundle:
    """A bundle with every stream, awkward values included (NaN where allowed, lost DVL lock, big times)."""
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.cumsum(rng.uniform(0.005, 0.02, n))
    valid = rng.random((n, 3)) > 0.2
    vel = np.where(valid, rng.normal(0, 0.5, (n, 3)), np.nan)
    off = (
        (lambda x: Mount(time_offset_s=x, lever_arm_m=(0.1, -0.2, 0.3), rotation_rpy_deg=(0, 0, 45)))
        if offsets
        else (lambda x: Mount())
    )
    meta = MissionMeta(
        mission=MissionInfo(name='tiny "quoted"\tname', description="line1\nline2 \\ back", origin_lat_deg=42.1),
        imu=ImuSpec(rate_hz=200.0, mount=off(0.013)),
        dvl=DvlSpec(mount=off(-0.25)),
        depth=DepthSpec(mount=off(0.1)),
        heading=HeadingSpec(mount=off(0.0)),
        attitude=AttitudeSpec(mount=off(0.02)),
        altimeter=AltimeterSpec(mount=off(0.3)),
        sonar=SonarSpec(n_bins=24, mount=off(-0.5)),
        camera=CameraSpec(width=16, height=12, dist=(0.1, -0.01, 0.0, 0.0, 1e-5), mount=off(0.04)),
    )
    nb = rng.integers(10, 25, n)
    bins = rng.integers(0, 256, (n, 24)).astype(np.float32)
    bins[np.arange(24)[None, :] >= nb[:, None]] = 0
    return MissionBundle(
        meta,
        imu=ImuSamples(t, rng.normal(0, 0.1, (n, 3)), np.c_[rng.normal(0, 0.1, (n, 2)), np.full(n, -9.8)]),
        dvl=DvlSamples(t, vel, valid),
        depth=DepthSamples(t, rng.random(n) * 10),
        heading=HeadingSamples(t, rng.uniform(-np.pi, 2 * np.pi, n)),
        attitude=AttitudeSamples(t, np.c_[rng.normal(0, 0.1, (n, 2)), np.where(rng.random(n) > 0.5, np.nan, 1.0)]),
        altimeter=AltimeterSamples(t, np.where(valid[:, 0], rng.uniform(0.5, 20, n), np.nan)),
        sonar=SonarPings(t, np.linspace(-3, 6, n), bins, nb, rng.uniform(0, 1, n), np.full(n, 0.1)),
        camera=CameraFrames(t[:3], images=rng.integers(0, 255, (min(n, 3), 12, 16)).astype(np.uint8)),
        truth=Trajectory(
            t,
            rng.normal(size=(n, 3)),
            att=Rotation.random(n, rng=rng),
            vel_n=rng.normal(size=(n, 3)),
            pos_cov_n=np.tile(np.diag([1.0, 2.0, 3.0]), (n, 1, 1)) + 0.1,
            name="truth",
        ),
        reference=Trajectory(t[::5], rng.normal(size=(len(t[::5]), 3)), name="reference"),
    )


def assert_same(a: MissionBundle, b: MissionBundle, *, atol: float = 0.0) -> None:
    """Every stream of ``a`` equals ``b``'s (times within ``atol``, values exactly)."""
    assert set(a.streams()) == set(b.streams())
    for name, s in a.streams().items():
        r = getattr(b, name)
        np.testing.assert_allclose(r.t, s.t, rtol=0, atol=atol, err_msg=name)
        if name == "imu":
            np.testing.assert_array_equal(r.gyro_b, s.gyro_b)
            np.testing.assert_array_equal(r.accel_b, s.accel_b)
        elif name == "dvl":
            np.testing.assert_array_equal(r.vel_d, s.vel_d)  # NaN == NaN here
            np.testing.assert_array_equal(r.valid, s.valid)
        elif name == "depth":
            np.testing.assert_array_equal(r.depth, s.depth)
        elif name == "heading":
            np.testing.assert_array_equal(r.yaw, s.yaw)
        elif name == "attitude":
            np.testing.assert_array_equal(r.rpy, s.rpy)
        elif name == "altimeter":
            np.testing.assert_array_equal(r.altitude, s.altitude)
            np.testing.assert_array_equal(r.valid, s.valid)
        elif name == "sonar":
            for k in ("angle", "bins", "n_bins", "range0", "bin_size"):
                np.testing.assert_array_equal(getattr(r, k), getattr(s, k), err_msg=k)
            assert r.bins.dtype == np.float32
        elif name == "camera":
            assert len(r) == len(s)
            for i in range(len(r)):
                assert r.path(i).is_file()
        else:
            np.testing.assert_array_equal(r.pos_n, s.pos_n)
            assert r.name == name
            for k in ("vel_n", "pos_cov_n"):
                if getattr(s, k) is None:
                    assert getattr(r, k) is None
                else:
                    np.testing.assert_array_equal(getattr(r, k), getattr(s, k))
            if s.att is None:
                assert r.att is None
            else:
                assert (r.att.inv() * s.att).magnitude().max() < 1e-12


def test_round_trip_every_stream(tmp_path: Path) -> None:
    b = make_bundle()
    out = write_bundle(b, tmp_path / "b")
    assert out == tmp_path / "b"
    r = read_bundle(out)
    assert_same(b, r)
    assert r.meta.model_dump(exclude={"truth", "reference"}) == b.meta.model_dump(exclude={"truth", "reference"})
    assert r.meta.mission.name == 'tiny "quoted"\tname'
    assert r.root == out
    # camera images encoded as PNG come back pixel for pixel
    import cv2

    for i in range(3):
        img = cv2.imread(str(r.camera.path(i)), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(img, b.camera.images[i])
    # no temporary folder left beside the bundle
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def test_round_trip_with_time_offsets(tmp_path: Path) -> None:
    b = make_bundle(1, offsets=True)
    r = read_bundle(write_bundle(b, tmp_path / "b"))
    assert_same(b, r, atol=1e-6)  # t - offset + offset rounds at 1e9 s
    # the files hold the sensor's own stamps: vehicle time minus the offset
    first = (tmp_path / "b" / "dvl.csv").read_text().splitlines()[1].split(",")[0]
    assert float(first) == pytest.approx(b.dvl.t[0] + 0.25, abs=1e-6)
    assert r.meta.dvl.mount.rotation_rpy_deg == (0.0, 0.0, 45.0)


def test_rewrite_onto_itself_keeps_images(tmp_path: Path) -> None:
    r = read_bundle(write_bundle(make_bundle(2), tmp_path / "b"))
    write_bundle(r, tmp_path / "b")
    r2 = read_bundle(tmp_path / "b")
    assert len(r2.camera) == 3 and all(r2.camera.path(i).is_file() for i in range(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def test_copy_bundle_copies_images(tmp_path: Path) -> None:
    r = read_bundle(write_bundle(make_bundle(3), tmp_path / "a"))
    c = read_bundle(write_bundle(r, tmp_path / "c"))
    assert c.camera.root == tmp_path / "c" / "camera"
    assert (tmp_path / "c" / "camera" / r.camera.files[0]).read_bytes() == r.camera.path(0).read_bytes()


def test_sonar_bins_stored_compactly(tmp_path: Path) -> None:
    b = make_bundle(4)
    write_bundle(b, tmp_path / "b")
    with np.load(tmp_path / "b" / "sonar.npz") as z:
        assert z["bins"].dtype == np.uint8
        assert set(z.files) == {"t", "angle", "bins", "n_bins", "range0", "bin_size"}
    # non-integer intensities stay float32, exactly
    s = b.sonar
    s2 = SonarPings(s.t, s.angle, s.bins + 0.25, s.n_bins, s.range0, s.bin_size)
    meta = MissionMeta(sonar=SonarSpec())
    r = read_bundle(write_bundle(MissionBundle(meta, sonar=s2), tmp_path / "f"))
    np.testing.assert_array_equal(r.sonar.bins, s2.bins)


def test_streams_selection(tmp_path: Path) -> None:
    write_bundle(make_bundle(5), tmp_path / "b")
    r = read_bundle(tmp_path / "b", streams=["imu", "truth"])
    assert set(r.streams()) == {"imu", "truth"}
    with pytest.raises(DataError, match="streams: unknown stream 'gps'"):
        read_bundle(tmp_path / "b", streams=["gps"])


def test_bundle_writer_streaming_camera(tmp_path: Path) -> None:
    import cv2

    t = np.array([0.0, 0.5, 1.0])
    with BundleWriter(tmp_path / "w") as w:
        w.write("truth", Trajectory(t, np.zeros((3, 3)), name="truth"))  # before meta: buffered
        w.write_meta(MissionMeta(camera=CameraSpec(width=8, height=8)))
        names = []
        for i in range(3):
            names.append(f"img/{i:04d}.png")
            (w.camera_dir / "img").mkdir(exist_ok=True)
            cv2.imwrite(str(w.camera_dir / names[-1]), np.full((8, 8), 10 * i, np.uint8))
        w.write("camera", CameraFrames(t, files=tuple(names)))
        assert not (tmp_path / "w").exists()  # nothing visible until the block ends
    r = read_bundle(tmp_path / "w")
    assert r.camera.files == tuple(names)
    assert cv2.imread(str(r.camera.path(2)), cv2.IMREAD_GRAYSCALE)[0, 0] == 20
    assert r.meta.truth is not None  # the [truth] section is added for a truth stream


def test_bundle_writer_failure_leaves_nothing(tmp_path: Path) -> None:
    write_bundle(make_bundle(6), tmp_path / "b")
    before = sorted(p.name for p in (tmp_path / "b").iterdir())
    with pytest.raises(RuntimeError, match="producer crashed"):
        with BundleWriter(tmp_path / "b") as w:
            w.write_meta(MissionMeta(depth=DepthSpec()))
            w.write("depth", DepthSamples([0.0, 1.0], [1.0, 2.0]))
            raise RuntimeError("producer crashed")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == before  # old bundle untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]  # no temporary left
    read_bundle(tmp_path / "b")


def test_bundle_writer_errors(tmp_path: Path) -> None:
    d = DepthSamples([0.0, 1.0], [1.0, 2.0])
    with pytest.raises(DataError, match=r"mission description has a \[dvl\] section but no dvl stream"):
        with BundleWriter(tmp_path / "x") as w:
            w.write_meta(MissionMeta(dvl=DvlSpec()))
    with pytest.raises(DataError, match=r"stream 'depth' has no \[depth\] section"):
        with BundleWriter(tmp_path / "x") as w:
            w.write_meta(MissionMeta())
            w.write("depth", d)
    with pytest.raises(DataError, match="stream 'depth' must be a DepthSamples, got HeadingSamples"):
        with BundleWriter(tmp_path / "x") as w:
            w.write("depth", HeadingSamples([0.0], [1.0]))
    with pytest.raises(DataError, match="stream 'depth' was already written"):
        with BundleWriter(tmp_path / "x") as w:
            w.write_meta(MissionMeta(depth=DepthSpec()))
            w.write("depth", d)
            w.write("depth", d)
    with pytest.raises(OutputError, match="closed without write_meta"):
        with BundleWriter(tmp_path / "x"):
            pass
    with pytest.raises(DataError, match="camera image 'a.png' is not in"):
        with BundleWriter(tmp_path / "x") as w:
            w.write_meta(MissionMeta(camera=CameraSpec()))
            w.write("camera", CameraFrames([0.0], files=("a.png",)))
    with pytest.raises(OutputError, match="outside its 'with' block"):
        BundleWriter(tmp_path / "x").write("depth", d)
    write_bundle(MissionBundle(MissionMeta(depth=DepthSpec()), depth=d), tmp_path / "y")
    with pytest.raises(OutputError, match="already exists"):
        write_bundle(MissionBundle(MissionMeta(depth=DepthSpec()), depth=d), tmp_path / "y", overwrite=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["y"]


def test_custom_file_names(tmp_path: Path) -> None:
    meta = MissionMeta(depth=DepthSpec(file="nav/pressure.csv"))
    d = DepthSamples([0.0, 1.0], [1.0, 2.0])
    write_bundle(MissionBundle(meta, depth=d), tmp_path / "b")
    assert (tmp_path / "b" / "nav" / "pressure.csv").is_file()
    np.testing.assert_array_equal(read_bundle(tmp_path / "b").depth.depth, [1.0, 2.0])
    with pytest.raises(DataError, match=r"depth.file: file name '../x.csv' must be a plain relative path"):
        write_bundle(MissionBundle(MissionMeta(depth=DepthSpec(file="../x.csv")), depth=d), tmp_path / "c")


def test_toml_writer_round_trips() -> None:
    data = {
        "a": 1,
        "b": -0.0,
        "c": 1e-300,
        "d": float("inf"),
        "s": 'quote " back \\ tab \t nl \n ctl \x01 é',
        "l": [1.5, 2.5],
        "t": {"x": True, "sub": {"y": "z"}},
        "weird key": 3,
        "empty": {},
    }
    text = dumps_toml(data, header="hello\nworld")
    assert text.startswith("# hello\n# world\n\n")
    assert tomllib.loads(text) == data


def test_toml_writer_none_policy() -> None:
    """A None table value means 'absent' (left out); None inside an array is refused, never dropped."""
    assert tomllib.loads(dumps_toml({"a": None, "t": {"b": None, "c": 1}})) == {"t": {"c": 1}}
    with pytest.raises(DataError, match=r"TOML imu\.lever_arm_m\[1\]: None inside an array"):
        dumps_toml({"imu": {"lever_arm_m": [0.1, None, 0.3]}})
    with pytest.raises(DataError, match=r"TOML t\[0\]\.x\[0\]: None inside an array"):
        dumps_toml({"t": [{"x": [None]}]})
    with pytest.raises(DataError, match=r"TOML k: cannot write a complex"):
        dumps_toml({"k": 1j})
    assert tomllib.loads(dumps_toml({"k": np.float64(0.1), "i": np.int64(3), "b": np.bool_(True)})) == {
        "k": 0.1,
        "i": 3,
        "b": True,
    }


_scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False),
    st.text(),
)
_keys = st.text(min_size=0, max_size=8)
_values = st.recursive(
    _scalars | st.lists(_scalars, max_size=4),
    lambda inner: st.dictionaries(_keys, inner, max_size=4) | st.lists(st.dictionaries(_keys, inner), max_size=3),
    max_leaves=12,
)


@settings(max_examples=50, deadline=None)
@given(st.dictionaries(_keys, _values, max_size=5))
def test_toml_writer_round_trips_anything_it_accepts(data) -> None:
    """50 generated documents: tomllib reads back exactly what dumps_toml wrote."""
    assert tomllib.loads(dumps_toml(data)) == data


def test_example_bundle_is_valid() -> None:
    b = read_bundle(EXAMPLE)
    assert b.meta.mission.name == "tiny"
    assert len(b.imu) == 21 and b.dvl.invalid_fraction == pytest.approx(0.2)
    # time offset applied: DVL stamps -0.05 .. 1.95 in the file, 0 .. 2 on the vehicle clock
    np.testing.assert_allclose(b.dvl.t, [0.0, 0.5, 1.0, 1.5, 2.0], atol=1e-12)
    # the DVL is turned 45 deg: its reading rotated into b gives 0.5 m/s forward, the truth velocity
    v_b = b.meta.dvl.mount.R_bs.apply(b.dvl.vel_d[0].copy())  # scipy rejects read-only input
    np.testing.assert_allclose(v_b, [0.5, 0.0, 0.0], atol=1e-4)
    rows = {s.name: s for s in summarize_bundle(b)}
    assert rows["imu"].rate_hz == pytest.approx(10.0)
    assert rows["dvl"].largest_gap_s == pytest.approx(0.5)
    assert read_meta(EXAMPLE / "mission.toml") == b.meta


def test_real_stpere_round_trip(tmp_path: Path) -> None:
    """Real streams (St Pere marina, Ribas et al. 2008) survive write/read bit for bit, time offsets included."""
    from auvnav.io.stpere import read_stpere
    from conftest import shared_data

    bundle, _report = read_stpere(shared_data("stpere_marina"))
    back = read_bundle(write_bundle(bundle, tmp_path / "stpere"))
    assert_same(bundle, back, atol=1e-9)
    assert back.meta == bundle.meta


def test_atomic_outputs_get_ordinary_permissions(tmp_path):
    """Temporary files/folders are private while written; the published result follows the umask (not 0600/0700)."""
    import os

    from auvnav.atomic import atomic_dir, atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        with atomic_dir(tmp_path / "run") as d:
            (d / "sub").mkdir()
            (d / "f.txt").write_text("y")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "a.txt").read_text() == "x"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
