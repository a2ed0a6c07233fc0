"""The one list of sensor kinds: their ``--sensors`` names, the bundle stream each reads and its role.

Every place that used to keep its own sensor list (``--sensors`` and ``[run] sensors``, the pipeline's selection,
the fusion problem) iterates :data:`REGISTRY`. A sensor kind is registered with :func:`register`; its name is
what ``--sensors`` accepts and what the run's diagnostics are keyed by.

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
    Read by a front end only (the altimeter scales the camera motion).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["REGISTRY", "SENSORS", "SensorKind", "register", "sensor"]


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
        ``"inertial"``, ``"aiding"``, ``"relative"`` or ``"support"``.
    description : str
        One line for help texts.
    """

    name: str
    stream: str
    role: str
    description: str


REGISTRY: dict[str, SensorKind] = {}
"""Every sensor kind by name, in registration order (the order of ``--sensors`` help and of diagnostics)."""


def register(kind: SensorKind) -> SensorKind:
    """Add a sensor kind to :data:`REGISTRY` (a name registered twice must be the same kind)."""
    if kind.role not in ("inertial", "aiding", "relative", "support"):
        raise ValueError(f"sensor {kind.name!r}: unknown role {kind.role!r}")
    old = REGISTRY.get(kind.name)
    if old is not None and old != kind:
        raise ValueError(f"sensor {kind.name!r} is already registered as {old}")
    REGISTRY[kind.name] = kind
    return kind


def sensor(name: str) -> SensorKind:
    """The registered kind called ``name`` (KeyError when none)."""
    return REGISTRY[name]


for _k in (
    SensorKind("imu", "imu", "inertial", "strapdown IMU (gyro + accelerometer), imu.csv"),
    SensorKind("dvl", "dvl", "aiding", "Doppler velocity log bottom-track velocity, dvl.csv"),
    SensorKind("depth", "depth", "aiding", "pressure depth, depth.csv"),
    SensorKind("heading", "heading", "aiding", "compass heading, heading.csv"),
    SensorKind("attitude", "attitude", "aiding", "AHRS/MRU roll, pitch (and yaw), attitude.csv"),
    SensorKind("position", "position", "aiding", "absolute position fixes (USBL, GPS), position.csv"),
    SensorKind("altimeter", "altimeter", "support", "altitude above the floor (scales the camera), altimeter.csv"),
    SensorKind("sonar", "sonar", "relative", "imaging-sonar scan registration and loop closures, sonar.npz"),
    SensorKind("camera", "camera", "relative", "downward camera homographies and loop closures, camera.csv"),
):
    register(_k)

SENSORS: tuple[str, ...] = tuple(REGISTRY)
"""The sensor names at import time (``--sensors`` accepts these)."""
