"""The sensor registry: every declaration agrees with what the bundle writer writes, the hooks and models it names
exist, ``--sensors`` refuses unknown names in one line, and a sensor kind made up here, in a module of its own
(written to a temporary folder), round-trips through write/read/validate/merge with no other file touched."""

from __future__ import annotations

import importlib
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import auvnav.sensors as sensors
from auvnav.cli import main
from auvnav.cli.run import sensors_help
from auvnav.config import AuvnavConfig
from auvnav.errors import ConfigError, DataError
from auvnav.eval import RunConfig
from auvnav.fusion.problem import check_sensor_names, present_sensors
from auvnav.io import read_bundle, write_bundle
from auvnav.io.merge import merge_bundles
from auvnav.io.summary import summarize_bundle
from auvnav.pipeline.stages import select
from auvnav.report.interactive import _sensor_table
from auvnav.sensors import REGISTRY, SENSORS, STREAMS, SensorKind, SimHook, StreamSchema, TableColumn
from auvnav.sim import make_sim_config, simulate
from auvnav.sim.config import SimConfig
from auvnav.types import CameraFrames, DepthSamples, DepthSpec, MissionBundle, MissionInfo, MissionMeta
from auvnav.types.mission import SensorSpec


def _example(schema: StreamSchema, n: int = 6) -> object:
    """A small stream of any declared table kind, built from its declaration alone."""
    rng = np.random.default_rng(7)
    kw: dict[str, object] = {}
    by_attr: dict[str, list] = {}
    for c in schema.columns:
        by_attr.setdefault(c.attr, []).append(c)
    for attr, cols in by_attr.items():
        c0 = cols[0]
        if attr == "t":
            kw[attr] = 10.0 + 0.25 * np.arange(n)
        elif c0.kind == "flag":
            kw[attr] = np.ones((n, len(cols)) if isinstance(c0.index, int) else n, dtype=bool)
        elif c0.index is None:
            kw[attr] = 1.0 + rng.uniform(size=n)
        elif isinstance(c0.index, int):
            kw[attr] = 0.2 + 0.1 * rng.uniform(size=(n, len(cols)))
        else:
            m = 1 + max(max(c.index) for c in cols)
            kw[attr] = np.tile(np.eye(m) + 0.1 * (np.ones((m, m)) - np.eye(m)), (n, 1, 1))
    for src, dest in schema.rotations:
        kw[dest] = Rotation.from_euler("ZYX", np.asarray(kw.pop(src))[:, ::-1])
    kw.update(schema.constants)
    return schema.data_type(**kw)


def _values(schema: StreamSchema, stream: object, name: str) -> np.ndarray:
    c = schema.column(name)
    v = np.asarray(getattr(stream, c.attr), dtype=np.float64)
    if c.index is None:
        return v
    return v[:, c.index] if isinstance(c.index, int) else v[:, c.index[0], c.index[1]]


def _meta(sections: dict[str, object]) -> MissionMeta:
    return MissionMeta.with_sections(sections, mission=MissionInfo(name="registry-test"))


TABLES = [n for n, s in STREAMS.items() if s.codec == "table"]


@pytest.mark.parametrize("name", TABLES)
def test_every_table_declaration_is_what_the_writer_writes(tmp_path: Path, name: str) -> None:
    schema = STREAMS[name]
    stream = _example(schema)
    bundle = MissionBundle.with_streams(_meta({name: schema.spec()}), {name: stream})
    out = write_bundle(bundle, tmp_path / "b")
    header = (out / schema.file).read_text().splitlines()[0]
    assert header.split(",") == [c.name for c in schema.columns]
    back = read_bundle(out).stream(name)
    assert type(back) is schema.data_type
    for c in schema.columns:
        np.testing.assert_allclose(_values(schema, back, c.name), _values(schema, stream, c.name), rtol=1e-12)


def test_images_declaration_is_what_the_writer_writes(tmp_path: Path) -> None:
    schema = STREAMS["camera"]
    cam = CameraFrames(np.array([0.0, 0.5]), images=np.zeros((2, 8, 8), dtype=np.uint8))
    out = write_bundle(MissionBundle.with_streams(_meta({"camera": schema.spec()}), {"camera": cam}), tmp_path / "b")
    assert (out / schema.file).read_text().splitlines()[0].split(",") == [c.name for c in schema.columns]
    assert read_bundle(out).camera.files == ("frame_000000.png", "frame_000001.png")


def test_declarations_name_what_exists() -> None:
    sim_core = importlib.import_module("auvnav.sim.core")
    slots = [0]
    for name, kind in REGISTRY.items():
        assert kind.schema is None or kind.schema.name == kind.stream == name
        assert issubclass(STREAMS[kind.stream].spec, SensorSpec)
        for model in kind.models:
            assert callable(getattr(sensors, model)), model
        if kind.sim is not None:
            assert callable(sim_core._hook_function(kind)), name  # the look-up the simulator does
            assert hasattr(SimConfig(), kind.sim.config), name
            slots.append(kind.sim.seed_slot)
        for key, _default, description in STREAMS[kind.stream].mission_keys():
            assert description, f"[{name}] {key} has no description (with its unit)"
    assert len(slots) == len(set(slots))
    assert [n for n in STREAMS if n not in REGISTRY] == ["truth", "reference"]


def test_typed_bundle_attributes_agree_with_the_declarations() -> None:
    """The typed attributes of MissionBundle / MissionMeta (kept for ``bundle.dvl``) are registered streams of the
    declared types: the declarations, not these attributes, are the list."""
    import typing

    hints = typing.get_type_hints(MissionBundle)
    typed = [f for f in MissionBundle.__dataclass_fields__ if f not in ("meta", "root", "other_streams")]
    assert set(typed) == set(STREAMS)
    for name in typed:
        assert STREAMS[name].data_type in typing.get_args(hints[name]), name
        assert STREAMS[name].spec in typing.get_args(MissionMeta.model_fields[name].annotation), name


def test_unknown_sensor_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = MissionBundle.with_streams(_meta({"imu": STREAMS["imu"].spec()}), {"imu": _example(STREAMS["imu"])})
    path = write_bundle(b, tmp_path / "b")
    rc = main(["run", str(path), "--out", str(tmp_path / "run"), "--sensors", "imu,sonarr"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert "unknown sensor 'sonarr'" in err and ", ".join(REGISTRY) in err
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match="unknown sensor 'gps'"):
        check_sensor_names(["imu", "gps"])
    with pytest.raises(ValueError, match="unknown sensor 'gps'"):
        RunConfig(sensors=("gps",))


# ----------------------------------------------------------------------------------------- a made-up sensor kind

DUMMY = '''
"""A CTD water-temperature sensor: the whole of a new sensor kind, in one module."""

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from auvnav.errors import DataError
from auvnav.sensors import SensorKind, SimHook, StreamSchema, TableColumn, register
from auvnav.types.mission import SensorSpec


@dataclass(frozen=True, eq=False)
class WaterTemperature:
    t: np.ndarray
    temp_c: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.t, dtype=np.float64)
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise DataError(f"water_temp.t: not strictly increasing at sample {bad[0] + 1}", index=int(bad[0]) + 1)
        if np.shape(self.temp_c) != t.shape:
            raise DataError("water_temp.temp_c: expected one temperature per time")

    def __len__(self):
        return len(self.t)


class WaterTempSpec(SensorSpec):
    rate_hz: float = Field(1.0, gt=0, description="nominal sample rate, Hz")
    sigma_c: float = Field(0.01, gt=0, description="one-sigma temperature noise, degC")


def simulate_water_temp(truth, rng):
    """Its simulator hook: 1 Hz, 12 degC at the surface cooling 0.05 degC per metre of depth, 0.01 degC noise."""
    t = np.arange(truth.t0, truth.t1, 1.0)
    temp = 12.0 - 0.05 * truth.state(t).pos_n[:, 2] + 0.01 * rng.standard_normal(t.size)
    return WaterTemperature(t, temp), WaterTempSpec(sigma_c=0.01)


KIND = register(
    SensorKind(
        "water_temp",
        "water_temp",
        "support",
        "CTD water temperature, water_temp.csv",
        schema=StreamSchema(
            "water_temp",
            "water_temp.csv",
            "table",
            WaterTemperature,
            WaterTempSpec,
            columns=(TableColumn("t_s", "s", "t"), TableColumn("temp_c", "degC", "temp_c")),
            joinable=True,
            description="water temperature at the vehicle",
        ),
        sim=SimHook("auvnav_water_temp:simulate_water_temp", None, seed_slot=101, args=("truth", "rng")),
    )
)
'''


@pytest.fixture
def dummy(tmp_path: Path) -> Iterator[object]:
    """The made-up kind's module, written to a temporary folder, imported (which registers it), then removed."""
    folder = tmp_path / "plugin"
    folder.mkdir()
    (folder / "auvnav_water_temp.py").write_text(textwrap.dedent(DUMMY))
    sys.path.insert(0, str(folder))
    try:
        yield importlib.import_module("auvnav_water_temp")
    finally:
        sys.path.remove(str(folder))
        sys.modules.pop("auvnav_water_temp", None)
        if "water_temp" in REGISTRY:
            sensors.unregister("water_temp")
    assert "water_temp" not in REGISTRY and "water_temp" not in STREAMS


def _dummy_bundle(mod: object, t0: float = 0.0) -> MissionBundle:
    t = t0 + np.arange(8.0)
    meta = _meta({"depth": DepthSpec(), "water_temp": mod.WaterTempSpec(sigma_c=0.02)})  # type: ignore[attr-defined]
    return MissionBundle.with_streams(
        meta,
        {
            "depth": DepthSamples(t, 5.0 + 0.1 * np.arange(8)),
            "water_temp": mod.WaterTemperature(t, 12.0 + 0.01 * np.arange(8)),  # type: ignore[attr-defined]
        },
    )


def test_a_new_sensor_module_needs_no_other_file(
    dummy: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_bundle(_dummy_bundle(dummy), tmp_path / "b")
    # written from its declaration: its section in mission.toml, its table with the declared header
    toml = (path / "mission.toml").read_text()
    assert "[water_temp]" in toml and "sigma_c = 0.02" in toml
    assert (path / "water_temp.csv").read_text().splitlines()[0] == "t_s,temp_c"
    # read back and checked from it
    b = read_bundle(path)
    wt = b.stream("water_temp")
    assert isinstance(wt, dummy.WaterTemperature)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(wt.temp_c, 12.0 + 0.01 * np.arange(8))
    assert b.meta.section("water_temp").sigma_c == 0.02
    # validate: the summary lists it
    assert [r.name for r in summarize_bundle(b)] == ["depth", "water_temp"]
    assert main(["validate", str(path)]) == 0
    assert "water_temp" in capsys.readouterr().out
    # --sensors and [run] sensors accept it, its help names it, the fusion problem sees it present
    assert check_sensor_names(["depth", "water_temp"]) == ("depth", "water_temp")
    assert RunConfig(sensors=("water_temp",)).sensors == ("water_temp",)
    assert "water_temp" in RunConfig().sensors and "water_temp" in sensors_help()
    assert present_sensors(b) == ("depth", "water_temp")
    # merge joins two recordings of it apart in time (declared joinable)
    merged, _ = merge_bundles(b, _dummy_bundle(dummy, t0=100.0))
    assert len(merged.stream("water_temp")) == 16


def test_a_new_sensor_reaches_the_run_selection_and_the_report(dummy: object) -> None:
    b = _dummy_bundle(dummy)
    b = b.replace_streams({"imu": _example(STREAMS["imu"])})
    b = MissionBundle.with_streams(
        b.meta.with_sections({**b.meta.sections(), "imu": STREAMS["imu"].spec()}, mission=b.meta.mission),
        b.streams(),
    )
    sel = select(b, AuvnavConfig(), None, None)
    assert sel.used == ("imu", "depth", "water_temp") and sel.backend == "eskf"
    assert "water_temp" in sel.selection["requested"]
    sel = select(b, AuvnavConfig(), ["imu", "depth"], None)
    assert "sensor water_temp: present in the bundle but not in --sensors (not used)" in sel.notes
    run = {"sensors": ["imu", "depth"], "notes": list(sel.notes), "config": {"run": {"sensors": list(SENSORS)}}}
    html = _sensor_table(run)
    assert "<tr><td>water_temp</td><td>no</td>" in html and "present in the bundle but not in --sensors" in html


def test_a_new_sensor_is_validated_from_its_declaration(dummy: object, tmp_path: Path) -> None:
    path = write_bundle(_dummy_bundle(dummy), tmp_path / "b")
    csv = path / "water_temp.csv"
    lines = csv.read_text().splitlines()
    lines[2] = lines[2].split(",")[0] + ",nan"
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"water_temp\.csv:3: .*temp_c"):
        read_bundle(path)
    lines[2] = lines[1]  # a repeated time: the stream's own check, with the line
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"water_temp\.csv:3: .*not strictly increasing"):
        read_bundle(path)
    toml = path / "mission.toml"
    toml.write_text(toml.read_text().replace("sigma_c = 0.02", "sigma_c = 0.02\nsigma_k = 1.0"))
    with pytest.raises(DataError, match=r"water_temp\.sigma_k: unknown key"):
        read_bundle(path)


def test_a_new_sensor_is_simulated_by_its_own_hook_and_changes_no_other_stream(dummy: object, tmp_path: Path) -> None:
    cfg = make_sim_config(
        {"sonar": {"enabled": False}, "camera": {"enabled": False}, "pool": {"texture_res_m": 0.05}}, duration_s=10.0
    )
    with_it = simulate(cfg, seed=3)
    wt = with_it.bundle.stream("water_temp")
    assert isinstance(wt, dummy.WaterTemperature) and len(wt) == 10  # type: ignore[attr-defined]
    depth = with_it.truth.state(wt.t).pos_n[:, 2]
    np.testing.assert_allclose(wt.temp_c, 12.0 - 0.05 * depth, atol=0.05)  # the planted profile, 5 sigma
    assert with_it.bundle.meta.section("water_temp").sigma_c == 0.01
    back = read_bundle(write_bundle(with_it.bundle, tmp_path / "sim"))
    np.testing.assert_array_equal(back.stream("water_temp").temp_c, wt.temp_c)
    sensors.unregister("water_temp")
    without = simulate(cfg, seed=3)
    assert without.bundle.stream("water_temp") is None
    assert list(without.bundle.streams()) == [n for n in with_it.bundle.streams() if n != "water_temp"]
    for name, s in without.bundle.streams().items():  # its own seed slot: every other stream to the bit
        other = with_it.bundle.stream(name)
        for f in ("t", "gyro_b", "accel_b", "vel_d", "depth", "yaw", "rpy", "altitude", "pos_n"):
            if hasattr(s, f):
                np.testing.assert_array_equal(getattr(s, f), getattr(other, f))


def test_bad_declarations_are_refused() -> None:
    t = TableColumn("t_s", "s", "t")
    spec = STREAMS["depth"].spec
    with pytest.raises(ValueError, match="refers to unknown column 'valid'"):
        StreamSchema(
            "x", "x.csv", "table", DepthSamples, spec, columns=(t, TableColumn("a", "m", "a", nan_with="valid"))
        )
    with pytest.raises(ValueError, match="needs a required flag"):
        StreamSchema(
            "x",
            "x.csv",
            "table",
            DepthSamples,
            spec,
            columns=(t, TableColumn("a", "m", "a", nan_unless_flag="ok"), TableColumn("ok", "1", "ok", required=False)),
        )
    with pytest.raises(ValueError, match="no time column"):
        StreamSchema("x", "x.csv", "table", DepthSamples, spec, columns=(TableColumn("a", "m", "a"),))
    with pytest.raises(ValueError, match="codec"):
        StreamSchema("x", "x.csv", "hdf5", DepthSamples, spec, columns=(t,))
    depth = STREAMS["depth"]
    with pytest.raises(ValueError, match="file 'depth.csv' is already stream 'depth'"):
        sensors.register_stream(StreamSchema("depth2", "depth.csv", "table", DepthSamples, spec, columns=depth.columns))
    with pytest.raises(ValueError, match="unknown role"):
        sensors.register(SensorKind("x", "depth", "magic", "x"))
    with pytest.raises(ValueError, match="seed slot 2 is 0 or taken"):
        sensors.register(SensorKind("x", "depth", "support", "x", sim=SimHook("f", None, seed_slot=2)))
    with pytest.raises(ValueError, match="already registered"):
        sensors.register(SensorKind("dvl", "dvl", "support", "another dvl"))
    assert "x" not in REGISTRY and "depth2" not in STREAMS


def test_seed_slots_keep_every_old_simulation_reproducible() -> None:
    """Each kind's seed slot is the child of ``SeedSequence(seed)`` it drew from before the registry (the old
    spawn order world, imu, dvl, depth, heading, mru, altimeter, sonar, camera, usbl), so a seed gives the
    bundles it always gave."""
    sim_core = importlib.import_module("auvnav.sim.core")
    old = ("world", "imu", "dvl", "depth", "heading", "attitude", "altimeter", "sonar", "camera", "position")
    slots = {n: k.sim.seed_slot for n, k in REGISTRY.items() if k.sim is not None}
    assert slots == {n: i for i, n in enumerate(old) if n != "world"}
    children = np.random.SeedSequence(5).spawn(len(old))
    for i in range(len(old)):
        a = np.random.default_rng(children[i]).standard_normal(4)
        np.testing.assert_array_equal(sim_core._rng(5, i).standard_normal(4), a)
