"""The one list of sensor kinds and bundle streams: what each is, how it is stored, configured and simulated.

Each sensor kind is declared once, as plain data, in its own module of :mod:`auvnav.sensors` (``KIND``), and
registered in ``auvnav/sensors/__init__.py``: its ``--sensors`` name and role, its bundle stream
(:class:`StreamSchema`: file, codec, table columns with their units, the stream dataclass, the ``mission.toml``
section model holding its noise and mounting keys) and its simulator hook (:class:`SimHook`). The layers above
interpret the declarations: :mod:`auvnav.io` reads, writes and validates every stream from its schema,
``auvnav validate`` summarises them, the simulator calls each hook, ``--sensors`` and ``[run] sensors`` accept
the registered names, the fusion problem and the pipeline select by role. Nothing else keeps a list of sensors,
so a new sensor kind is one module plus one line of registration (``tests/test_sensors_registry.py`` shows it
with a sensor made up in the test).

Roles
-----
``inertial``
    Propagates the state (the IMU).
``aiding``
    An absolute or body-frame measurement of the state (DVL velocity, depth, compass heading, AHRS attitude,
    position fixes).
``relative``
    A relative motion between two past times from a front end (sonar, camera); its loop closures are served as
    ``<name>_loop``.
``support``
    Read by a front end only (the altimeter scales the camera motion), or by no estimator yet.

Codecs
------
``table``
    A CSV file with a header (:mod:`auvnav.io.tables`), one column per :class:`TableColumn`; io maps the columns
    onto the stream dataclass's attributes as declared.
``sonar.npz``
    A NumPy ``.npz`` archive of the arrays the schema lists (:class:`NpzArray`), with the ping checks of
    :mod:`auvnav.io.bundle`.
``images``
    A table of times and image file names (the schema's columns) and the images in the bundle's ``camera/``
    folder.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, overload

__all__ = [
    "CODECS",
    "REGISTRY",
    "ROLES",
    "SENSORS",
    "STREAMS",
    "NpzArray",
    "SensorKind",
    "SimHook",
    "StreamSchema",
    "TableColumn",
    "register",
    "register_stream",
    "sensor",
    "unregister",
]

ROLES = ("inertial", "aiding", "relative", "support")
CODECS = ("table", "sonar.npz", "images")
_COLUMN_KINDS = ("float", "flag", "text")


@dataclass(frozen=True)
class TableColumn:
    """One column of a table stream, and where its values live in the stream dataclass.

    Attributes
    ----------
    name : str
        Header name, unit-suffixed (``gyro_x_rad_s``).
    unit : str
        The unit spelt out (``"rad/s"``; ``"1"`` for a flag or a dimensionless value, ``""`` for text).
    attr : str
        The stream dataclass attribute (and constructor keyword) the column belongs to; ``"t"`` is the time,
        shifted by the sensor's ``mount.time_offset_s``.
    index : None, int or (int, int)
        Where in the attribute: None for a 1-D attribute, ``k`` for column ``k`` of an ``(N, K)`` attribute,
        ``(i, j)`` for entry ``(i, j)`` and ``(j, i)`` of a symmetric ``(N, M, M)`` attribute.
    kind : str
        ``"float"`` (float64), ``"flag"`` (0 or 1 in the file, bool in memory) or ``"text"``.
    required : bool
        Whether the header must hold it. Optional columns of one attribute go together: all or none.
    allow_nan : bool
        Whether ``nan`` (a missing value) may appear; infinities never may.
    nan_unless_flag : str, optional
        ``nan`` may appear only where this flag column is 0 (a DVL velocity without bottom lock).
    nan_with : str, optional
        ``nan`` may appear only where this column is ``nan`` too, and is written where it is (the down
        covariances of a horizontal-only fix).
    default_finite_of : str, optional
        For an optional flag: when the file lacks it, 1 where this column is finite.
    """

    name: str
    unit: str
    attr: str
    index: int | tuple[int, int] | None = None
    kind: str = "float"
    required: bool = True
    allow_nan: bool = False
    nan_unless_flag: str | None = None
    nan_with: str | None = None
    default_finite_of: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in _COLUMN_KINDS:
            raise ValueError(f"column {self.name!r}: kind {self.kind!r} is not one of {', '.join(_COLUMN_KINDS)}")


@dataclass(frozen=True)
class NpzArray:
    """One array of an ``.npz`` stream.

    Attributes
    ----------
    name : str
    unit : str
    shape : str
        Its shape in words (``"(N,)"``, ``"(N, B)"``, ``"(N,) or scalar"``).
    required : bool
    """

    name: str
    unit: str
    shape: str
    required: bool = True


@dataclass(frozen=True)
class StreamSchema:
    """How one bundle stream is stored and described.

    Attributes
    ----------
    name : str
        The stream name: the :class:`~auvnav.types.MissionBundle` attribute (or ``other_streams`` key) and the
        ``mission.toml`` section.
    file : str
        Default file name inside the bundle (``[name] file`` overrides it).
    codec : str
        One of :data:`CODECS`.
    data_type : type
        The stream dataclass of :mod:`auvnav.types` (or the kind's own).
    spec : type
        The ``mission.toml`` section model: a subclass of :class:`auvnav.types.mission.SensorSpec` whose fields
        are the section's keys (noise figures with units and defaults, ``file``, ``mount``).
    columns : tuple of TableColumn
        The table columns in file order (``table`` and ``images`` codecs).
    arrays : tuple of NpzArray
        The archive's arrays (``sonar.npz``).
    rotations : tuple of (str, str)
        ``(columns_attr, keyword)``: the roll, pitch, yaw columns of ``columns_attr`` are read into ``keyword`` as
        a stacked :class:`~scipy.spatial.transform.Rotation` (written back from the stream's ``columns_attr``).
    constants : tuple of (str, object)
        Extra constructor keywords (a trajectory's ``name``).
    invalid : tuple of str
        Columns marking a sample invalid for ``validate``'s summary: a flag at 0 or a ``nan`` in any of them.
    joinable : bool
        Two recordings of it apart in time may be joined into one (``auvnav merge``).
    description : str
        One line for help texts and docs.
    """

    name: str
    file: str
    codec: str
    data_type: type
    spec: type
    columns: tuple[TableColumn, ...] = ()
    arrays: tuple[NpzArray, ...] = ()
    rotations: tuple[tuple[str, str], ...] = ()
    constants: tuple[tuple[str, Any], ...] = ()
    invalid: tuple[str, ...] = ()
    joinable: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        if self.codec not in CODECS:
            raise ValueError(f"stream {self.name!r}: codec {self.codec!r} is not one of {', '.join(CODECS)}")
        names = [c.name for c in self.columns]
        if len(set(names)) != len(names):
            raise ValueError(f"stream {self.name!r}: a column is declared twice")
        if self.codec != "sonar.npz" and not any(c.attr == "t" for c in self.columns):
            raise ValueError(f"stream {self.name!r}: no time column (attr 't')")
        for c in self.columns:
            for ref in (c.nan_unless_flag, c.nan_with, c.default_finite_of):
                if ref is not None and ref not in names:
                    raise ValueError(f"stream {self.name!r}: column {c.name!r} refers to unknown column {ref!r}")
            flag = self.column(c.nan_unless_flag) if c.nan_unless_flag is not None else None
            if flag is not None and (flag.kind != "flag" or not (flag.required or flag.default_finite_of)):
                raise ValueError(f"stream {self.name!r}: {c.name!r} needs a required flag (or one with a default)")
        for k in self.invalid:
            if k not in names:
                raise ValueError(f"stream {self.name!r}: invalid names unknown column {k!r}")

    def column(self, name: str) -> TableColumn:
        """The column called ``name`` (KeyError when none)."""
        for c in self.columns:
            if c.name == name:
                return c
        raise KeyError(name)

    def mission_keys(self) -> tuple[tuple[str, Any, str], ...]:
        """The section's own keys beyond ``file`` and ``mount``: ``(key, default, description)`` each.

        The units are in the descriptions (``"one-sigma depth noise, m"``); the mounting keys are those of
        :class:`auvnav.types.Mount` for every stream.
        """
        out = []
        for key, f in self.spec.model_fields.items():
            if key in ("file", "mount"):
                continue
            out.append((key, f.default, f.description or ""))
        return tuple(out)


@dataclass(frozen=True)
class SimHook:
    """How the simulator makes a sensor's stream (:mod:`auvnav.sim` interprets it).

    Attributes
    ----------
    function : str
        The function that simulates it, returning ``(stream, spec, ...)``: a name in :mod:`auvnav.sim`
        (``"simulate_dvl"``), or ``"module:function"`` for a kind that brings its own (imported when simulating).
    config : str or None
        The :class:`~auvnav.sim.config.SimConfig` section configuring it (its ``enabled`` switches it on); None
        for a kind without a section of its own: it is simulated whenever registered, and gets ``config=None``.
    seed_slot : int
        Which child of ``SeedSequence(seed)`` feeds its noise (fixed per sensor, unique, 0 is the world), so that
        enabling or adding a sensor never changes another's noise.
    args : tuple of str
        Positional arguments by name, taken from ``truth``, ``world``, ``config`` (its section), ``rng``.
    kwargs : tuple of str
        Keyword arguments by name, from ``progress`` (a ``fraction -> None`` callback) and ``camera_dir``.
    stage : str
        The timing and progress stage it runs in (consecutive hooks of one stage share it).
    extra : str, optional
        The :class:`~auvnav.sim.SimResult` field the function's third result goes to (the IMU's errors).
    """

    function: str
    config: str | None
    seed_slot: int
    args: tuple[str, ...] = ("truth", "config", "rng")
    kwargs: tuple[str, ...] = ()
    stage: str = "nav"
    extra: str | None = None


@dataclass(frozen=True)
class SensorKind:
    """One sensor kind of the registry.

    Attributes
    ----------
    name : str
        The ``--sensors`` name (lower case, unique).
    stream : str
        The :class:`~auvnav.types.MissionBundle` attribute holding its stream (and the ``mission.toml`` section).
    role : str
        One of :data:`ROLES`.
    description : str
        One line for help texts.
    models : tuple of str
        The names, in :mod:`auvnav.sensors`, of its compiled measurement models (model + Jacobians, written once,
        called by the filter kernel and from Python); empty for a kind no estimator update reads.
    schema : StreamSchema, optional
        How its stream is stored (registered with it); None for a kind whose stream another kind declares.
    sim : SimHook, optional
        How the simulator makes it; None when the simulator does not.
    """

    name: str
    stream: str
    role: str
    description: str
    models: tuple[str, ...] = ()
    schema: StreamSchema | None = None
    sim: SimHook | None = None


REGISTRY: dict[str, SensorKind] = {}
"""Every sensor kind by name, in registration order (the order of ``--sensors`` help and of diagnostics)."""

STREAMS: dict[str, StreamSchema] = {}
"""Every bundle stream by name, in registration order: the sensors' streams, then ``truth`` and ``reference``."""


class _Names(Sequence[str]):
    """A live, read-only view of the registered sensor names (so a kind registered later is in it)."""

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[str, ...]: ...
    def __getitem__(self, i: int | slice) -> str | tuple[str, ...]:
        return tuple(REGISTRY)[i]

    def __len__(self) -> int:
        return len(REGISTRY)

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(REGISTRY))

    def __contains__(self, x: object) -> bool:
        return x in REGISTRY

    def __repr__(self) -> str:
        return repr(tuple(REGISTRY))


SENSORS: Sequence[str] = _Names()
"""The registered sensor names, live (``--sensors`` and ``[run] sensors`` accept these); ``tuple(SENSORS)``
freezes them."""


def register_stream(schema: StreamSchema) -> StreamSchema:
    """Add a stream to :data:`STREAMS` (a name registered twice must be the same schema)."""
    old = STREAMS.get(schema.name)
    if old is not None and old != schema:
        raise ValueError(f"stream {schema.name!r} is already registered as {old}")
    files = {s.file: n for n, s in STREAMS.items() if n != schema.name}
    if schema.file in files:
        raise ValueError(f"stream {schema.name!r}: file {schema.file!r} is already stream {files[schema.file]!r}'s")
    STREAMS[schema.name] = schema
    return schema


def register(kind: SensorKind) -> SensorKind:
    """Add a sensor kind to :data:`REGISTRY`, and its stream schema to :data:`STREAMS`.

    A name registered twice must be the same kind; simulator seed slots must be unique.
    """
    if kind.role not in ROLES:
        raise ValueError(f"sensor {kind.name!r}: unknown role {kind.role!r}")
    old = REGISTRY.get(kind.name)
    if old is not None and old != kind:
        raise ValueError(f"sensor {kind.name!r} is already registered as {old}")
    if kind.schema is not None and kind.schema.name != kind.stream:
        raise ValueError(f"sensor {kind.name!r}: stream {kind.stream!r} but its schema is {kind.schema.name!r}")
    if kind.schema is None and kind.stream not in STREAMS:
        raise ValueError(f"sensor {kind.name!r}: stream {kind.stream!r} is not registered and it declares none")
    if kind.sim is not None:
        slots = {k.sim.seed_slot: n for n, k in REGISTRY.items() if k.sim is not None and n != kind.name}
        if kind.sim.seed_slot <= 0 or kind.sim.seed_slot in slots:
            raise ValueError(f"sensor {kind.name!r}: simulator seed slot {kind.sim.seed_slot} is 0 or taken")
    if kind.schema is not None:
        register_stream(kind.schema)
    REGISTRY[kind.name] = kind
    return kind


def unregister(name: str) -> None:
    """Remove a sensor kind and its stream (for tests that register a kind of their own)."""
    kind = REGISTRY.pop(name)
    if kind.schema is not None and not any(k.stream == kind.stream for k in REGISTRY.values()):
        STREAMS.pop(kind.stream, None)


def sensor(name: str) -> SensorKind:
    """The registered kind called ``name`` (KeyError when none)."""
    return REGISTRY[name]
