"""One decoder per ROS message type, in a table: what each type feeds and how its fields become rows.

A :class:`Decoder` turns one deserialised message into rows of *channels*: the bundle streams (``imu``, ``depth``,
``dvl``, ``altimeter``, ``heading``, ``reference``, ``sonar``) and side tables kept as import extras
(``magnetic_field``, ``gps``, ``usbl``, ``dvl_beams``, ``dvl_quality``, ``dvl_dead_reckoning``,
``dvl_water_track``). :data:`DECODERS` maps a message type (``pkg/msg/Name``) to its decoder; the ROS bag importer
looks a topic's type up there and never branches on type names. Images, camera info, ``/tf`` and the Micron
``ScanLine`` need the importer's state and have their own readers there; they are listed in :data:`DECODERS`
with ``special`` set.

Rows hold plain floats in the message's own units and frames; the conversions into the bundle's conventions
(FLU -> FRD, ENU -> NED, pressure -> depth) are made once per stream by the importer. Variances are carried along
(NaN where the message has none, or marks it unknown) so that message covariances can give the sensor noise.

Definitions of the non-standard types ship as ``.msg`` text in ``auvnav/data/msgs/<package>/<Name>.msg`` and are
registered (:func:`shipped_msgdefs`) when a bag lacks them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

__all__ = ["CHANNELS", "DECODERS", "ROLES", "Decoder", "shipped_msgdefs"]

NAN = math.nan

Rows = dict[str, tuple[Any, ...]]

CHANNELS: dict[str, tuple[str, ...]] = {
    "imu": ("wx", "wy", "wz", "fx", "fy", "fz", "qx", "qy", "qz", "qw", "var_w", "var_f", "var_rp", "var_yaw"),
    "depth": ("pressure_pa", "var_pa2"),
    "dvl": ("vx", "vy", "vz", "valid_x", "valid_y", "valid_z", "var"),
    "altimeter": ("altitude_m", "valid"),
    "heading": ("yaw_rad",),
    "reference": ("x", "y", "z", "qx", "qy", "qz", "qw"),
    "magnetic_field": ("bx_T", "by_T", "bz_T"),
    "gps": ("lat_deg", "lon_deg", "alt_m", "status", "var_e_m2", "var_n_m2", "var_u_m2"),
    "usbl": ("x_m", "y_m", "z_m", "var_x_m2", "var_y_m2", "var_z_m2"),
    "dvl_beams": tuple(f"b{i}_{k}" for i in range(4) for k in ("velocity_m_s", "range_m", "valid")),
    "dvl_quality": ("fom_m_s", "status"),
    "dvl_dead_reckoning": ("x_m", "y_m", "z_m", "std_m", "roll_deg", "pitch_deg", "yaw_deg"),
    "dvl_water_track": ("vx_m_s", "vy_m_s", "vz_m_s"),
}
"""Channel -> the fields of its rows (the side-table column names for the extras channels)."""

STREAM_CHANNELS = ("imu", "depth", "dvl", "altimeter", "heading", "reference")


@dataclass(frozen=True)
class Decoder:
    """How one message type is read.

    Attributes
    ----------
    msgtype : str
        ``pkg/msg/Name``.
    role : str
        The map key that names a topic of this type (``[topics] dvl = "/dvl/data"``).
    channels : tuple of str
        Channels its rows may go to (the first is the main one).
    decode : callable or None
        ``decode(msg) -> {channel: row}``; None for the types read by the importer itself (``special``).
    stamped : bool
        The message has a ``header``; otherwise the bag's receive time is the sample time.
    auto : bool
        Used without a map entry when it is the only topic of its role. Generic types (``std_msgs/Float64``,
        plain ``Twist``) are read only where a map names the topic.
    what : str
        One line for ``--inspect`` and the docs.
    """

    msgtype: str
    role: str
    channels: tuple[str, ...]
    decode: Callable[[Any], Rows] | None
    stamped: bool = True
    auto: bool = True
    what: str = ""

    @property
    def special(self) -> bool:
        """Read by the importer itself (images, camera info, tf, ScanLine)."""
        return self.decode is None


def _f(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return NAN


def _diag3(cov: Any, stride: int) -> tuple[float, float, float]:
    try:
        return float(cov[0]), float(cov[stride + 1]), float(cov[2 * stride + 2])
    except (IndexError, TypeError, ValueError):
        return NAN, NAN, NAN


def _var(diag: tuple[float, float, float]) -> float:
    """Mean of a covariance diagonal when every entry is a real variance (> 0); NaN when unknown or flagged."""
    a, b, c = diag
    return (a + b + c) / 3.0 if a > 0 and b > 0 and c > 0 and math.isfinite(a + b + c) else NAN


def _vec(v: Any) -> tuple[float, float, float]:
    return _f(v.x), _f(v.y), _f(v.z)


def _imu(msg: Any) -> Rows:
    w, f, q = _vec(msg.angular_velocity), _vec(msg.linear_acceleration), msg.orientation
    oc = _diag3(msg.orientation_covariance, 3)
    has_q = oc[0] != -1.0  # REP-145: covariance[0] = -1 says "no orientation estimate"
    qv = (_f(q.x), _f(q.y), _f(q.z), _f(q.w)) if has_q else (NAN,) * 4
    var_rp = (oc[0] + oc[1]) / 2 if has_q and oc[0] > 0 and oc[1] > 0 else NAN
    var_y = oc[2] if has_q and oc[2] > 0 else NAN
    row = (
        *w,
        *f,
        *qv,
        _var(_diag3(msg.angular_velocity_covariance, 3)),
        _var(_diag3(msg.linear_acceleration_covariance, 3)),
        var_rp,
        var_y,
    )
    return {"imu": row}


def _pressure(msg: Any) -> Rows:
    v = _f(msg.variance)
    return {"depth": (_f(msg.fluid_pressure), v if v > 0 else NAN)}


def _range(msg: Any) -> Rows:
    r, lo, hi = _f(msg.range), _f(msg.min_range), _f(msg.max_range)
    ok = math.isfinite(r) and (not math.isfinite(lo) or r >= lo) and (not math.isfinite(hi) or hi <= 0 or r <= hi)
    return {"altimeter": (r if ok else NAN, ok)}


def _twist_rows(lin: Any, cov: Any) -> Rows:
    v = _vec(lin)
    d = (NAN, NAN, NAN) if cov is None else _diag3(cov, 6)
    valid = tuple(bool(math.isfinite(x) and not (c < 0)) for x, c in zip(v, d, strict=True))
    return {"dvl": (*v, *valid, _var(d))}


def _twist(msg: Any) -> Rows:
    return _twist_rows(msg.linear, None)


def _twist_stamped(msg: Any) -> Rows:
    return _twist_rows(msg.twist.linear, None)


def _twist_cov(msg: Any) -> Rows:
    return _twist_rows(msg.twist.linear, msg.covariance)


def _twist_cov_stamped(msg: Any) -> Rows:
    return _twist_rows(msg.twist.twist.linear, msg.twist.covariance)


def _odometry(msg: Any) -> Rows:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return {"reference": (*_vec(p), _f(q.x), _f(q.y), _f(q.z), _f(q.w))}


def _pose_cov_stamped(msg: Any) -> Rows:
    p = msg.pose.pose.position
    return {"usbl": (*_vec(p), *_diag3(msg.pose.covariance, 6))}


def _navsatfix(msg: Any) -> Rows:
    c = _diag3(msg.position_covariance, 3)
    known = int(getattr(msg, "position_covariance_type", 0)) != 0
    return {
        "gps": (
            _f(msg.latitude),
            _f(msg.longitude),
            _f(msg.altitude),
            _f(msg.status.status),
            *(c if known else (NAN, NAN, NAN)),
        )
    }


def _magnetic(msg: Any) -> Rows:
    return {"magnetic_field": _vec(msg.magnetic_field)}


def _float64_heading(msg: Any) -> Rows:
    # mavros global_position/compass_hdg: degrees clockwise from north; the unit is converted by the importer
    return {"heading": (_f(msg.data),)}


def _beams(beams: Any, get: Callable[[Any], tuple[float, float, bool]]) -> tuple[float, ...]:
    out: list[float] = []
    for i in range(4):
        if i < len(beams):
            v, r, ok = get(beams[i])
            out.extend((v, r, float(ok)))
        else:
            out.extend((NAN, NAN, 0.0))
    return tuple(out)


def _a50_dvl(msg: Any) -> Rows:
    """Water Linked A50 ``DVL``: velocity (m/s, DVL frame), ``velocity_valid``, ``fom`` (m/s), altitude, beams."""
    ok = bool(msg.velocity_valid)
    v = _vec(msg.velocity)
    fom = _f(msg.fom)
    alt = _f(msg.altitude)
    beams = _beams(msg.beams, lambda b: (_f(b.velocity), _f(b.distance), bool(b.valid)))
    # the figure of merit is the instrument's own estimate of the velocity's standard deviation (m/s)
    var = fom * fom if ok and math.isfinite(fom) and fom > 0 else NAN
    return {
        "dvl": (*v, ok, ok, ok, var),
        "altimeter": (alt if alt > 0 else NAN, bool(alt > 0)),
        "dvl_beams": beams,
        "dvl_quality": (fom, _f(getattr(msg, "status", NAN))),
    }


def _a50_dr(msg: Any) -> Rows:
    """Water Linked A50 ``DVLDR``: the DVL's own dead-reckoned position (m) and attitude (deg)."""
    p = msg.position
    return {
        "dvl_dead_reckoning": (
            *_vec(p),
            _f(getattr(msg, "pos_std", NAN)),
            _f(msg.roll),
            _f(msg.pitch),
            _f(msg.yaw),
        )
    }


def _marine_dvl(msg: Any) -> Rows:
    """``marine_acoustic_msgs/Dvl``: bottom (mode 1) or water (mode 2) track, covariance, altitude, 4 beams."""
    v = _vec(msg.velocity)
    d = _diag3(msg.velocity_covar, 3)
    ranges = np.asarray(msg.range, dtype=np.float64).ravel()
    bv = np.asarray(msg.beam_velocity, dtype=np.float64).ravel()
    rv = bool(msg.beam_ranges_valid)
    beams = tuple(
        x
        for i in range(4)
        for x in (
            float(bv[i]) if i < bv.size and bool(msg.beam_velocities_valid) else NAN,
            float(ranges[i]) if i < ranges.size and rv else NAN,
            float(rv and i < ranges.size and ranges[i] > 0),
        )
    )
    alt = _f(msg.altitude)
    rows: Rows = {"altimeter": (alt if alt > 0 else NAN, bool(alt > 0)), "dvl_beams": beams}
    if int(msg.velocity_mode) == 2:
        rows["dvl_water_track"] = v
    else:
        valid = tuple(bool(math.isfinite(x)) for x in v)
        rows["dvl"] = (*v, *valid, _var(d))
    return rows


def _uuv_dvl(msg: Any) -> Rows:
    """UUV Simulator (and COLA2) ``DVL``: velocity, covariance (-1 = invalid), altitude, beams."""
    v = _vec(msg.velocity)
    d = _diag3(msg.velocity_covariance, 3)
    valid = tuple(bool(math.isfinite(x) and not (c < 0)) for x, c in zip(v, d, strict=True))
    alt = _f(msg.altitude)
    beams = _beams(msg.beams, lambda b: (_f(b.velocity), _f(b.range), bool(_f(b.range) > 0)))
    return {
        "dvl": (*v, *valid, _var(d)),
        "altimeter": (alt if alt > 0 else NAN, bool(alt > 0)),
        "dvl_beams": beams,
    }


def _sonar_echo(msg: Any) -> Rows:
    """``ping360_sonar/SonarEcho``: angle (rad), range (m), samples (uint8)."""
    data = np.asarray(msg.intensities, dtype=np.float32).ravel()
    n = int(msg.number_of_samples) or data.size
    return {"sonar": (_f(msg.angle), _f(msg.range), n, data)}


def _d(msgtype: str, role: str, channels: tuple[str, ...], fn: Callable[[Any], Rows] | None, what: str, **kw: Any):
    return msgtype, Decoder(msgtype, role, channels, fn, what=what, **kw)


DECODERS: dict[str, Decoder] = dict(
    [
        _d("sensor_msgs/msg/Imu", "imu", ("imu",), _imu, "rate, specific force, orientation (-> imu, attitude)"),
        _d("sensor_msgs/msg/MagneticField", "magnetic", ("magnetic_field",), _magnetic, "field, T (-> extras)"),
        _d("sensor_msgs/msg/FluidPressure", "depth", ("depth",), _pressure, "absolute pressure, Pa (-> depth)"),
        _d("sensor_msgs/msg/Range", "altimeter", ("altimeter",), _range, "range, m (-> altimeter)"),
        _d("sensor_msgs/msg/NavSatFix", "gps", ("gps",), _navsatfix, "latitude, longitude (-> extras gps)"),
        _d("sensor_msgs/msg/Image", "camera", (), None, "raw image (-> camera)"),
        _d("sensor_msgs/msg/CompressedImage", "camera", (), None, "JPEG/PNG bytes (-> camera)"),
        _d("sensor_msgs/msg/CameraInfo", "camera_info", (), None, "intrinsics (-> camera spec)"),
        _d("geometry_msgs/msg/Twist", "dvl", ("dvl",), _twist, "velocity (-> dvl)", stamped=False, auto=False),
        _d("geometry_msgs/msg/TwistStamped", "dvl", ("dvl",), _twist_stamped, "velocity (-> dvl)", auto=False),
        _d(
            "geometry_msgs/msg/TwistWithCovariance",
            "dvl",
            ("dvl",),
            _twist_cov,
            "velocity, covariance (-> dvl)",
            stamped=False,
            auto=False,
        ),
        _d(
            "geometry_msgs/msg/TwistWithCovarianceStamped",
            "dvl",
            ("dvl",),
            _twist_cov_stamped,
            "velocity, covariance; negative variance = invalid axis (-> dvl)",
        ),
        _d(
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            "usbl",
            ("usbl",),
            _pose_cov_stamped,
            "position fix, covariance (-> extras usbl)",
        ),
        _d("nav_msgs/msg/Odometry", "reference", ("reference",), _odometry, "pose (-> reference)"),
        _d(
            "std_msgs/msg/Float64",
            "heading",
            ("heading",),
            _float64_heading,
            "heading (mavros compass_hdg, deg; -> heading; only where the map names it)",
            stamped=False,
            auto=False,
        ),
        _d(
            "waterlinked_a50_ros_driver/msg/DVL",
            "dvl",
            ("dvl", "altimeter", "dvl_beams", "dvl_quality"),
            _a50_dvl,
            "A50 velocity, validity, figure of merit, altitude, beams (-> dvl, altimeter)",
        ),
        _d(
            "dvl_msgs/msg/DVL",
            "dvl",
            ("dvl", "altimeter", "dvl_beams", "dvl_quality"),
            _a50_dvl,
            "A50 (ROS 2 driver) velocity, validity, figure of merit, altitude, beams (-> dvl, altimeter)",
        ),
        _d(
            "dvl_msgs/msg/DVLDR",
            "dvl_dr",
            ("dvl_dead_reckoning",),
            _a50_dr,
            "A50 dead-reckoned position and attitude (-> extras)",
        ),
        _d(
            "marine_acoustic_msgs/msg/Dvl",
            "dvl",
            ("dvl", "altimeter", "dvl_beams", "dvl_water_track"),
            _marine_dvl,
            "bottom/water track, covariance, altitude, beams (-> dvl, altimeter)",
        ),
        _d(
            "uuv_sensor_ros_plugins_msgs/msg/DVL",
            "dvl",
            ("dvl", "altimeter", "dvl_beams"),
            _uuv_dvl,
            "velocity, covariance, altitude, beams (-> dvl, altimeter)",
        ),
        _d(
            "uuv_sensor_plugins_ros_msgs/msg/DVL",
            "dvl",
            ("dvl", "altimeter", "dvl_beams"),
            _uuv_dvl,
            "velocity, covariance, altitude, beams (-> dvl, altimeter)",
        ),
        _d(
            "cola2_msgs/msg/DVL",
            "dvl",
            ("dvl", "altimeter", "dvl_beams"),
            _uuv_dvl,
            "velocity, covariance, altitude, beams (-> dvl, altimeter)",
        ),
        _d("ping360_sonar/msg/SonarEcho", "sonar", ("sonar",), _sonar_echo, "Ping360 ping (-> sonar)"),
        _d(
            "ping360_sonar_msgs/msg/SonarEcho",
            "sonar",
            ("sonar",),
            _sonar_echo,
            "Ping360 ping, ROS 2 driver (-> sonar)",
        ),
        _d("micron_driver_ros/msg/ScanLine", "sonar", (), None, "Micron ping (-> sonar)"),
        _d("tf2_msgs/msg/TFMessage", "tf", (), None, "transforms (-> mountings)"),
    ]
)
"""Message type -> its decoder (every type the ROS bag importer reads)."""

ROLES: dict[str, tuple[str, ...]] = {}
for _t, _dec in DECODERS.items():
    ROLES.setdefault(_dec.role, ())
    ROLES[_dec.role] = (*ROLES[_dec.role], _t)
"""Map key (``[topics] <role> = "/topic"``) -> the message types a topic of that role may have."""

# shipped definitions, dependencies first (registered only when a bag lacks them)
_SHIPPED = (
    "waterlinked_a50_ros_driver/msg/DVLBeam",
    "waterlinked_a50_ros_driver/msg/DVL",
    "dvl_msgs/msg/DVLBeam",
    "dvl_msgs/msg/DVL",
    "dvl_msgs/msg/DVLDR",
    "marine_acoustic_msgs/msg/Dvl",
    "uuv_sensor_ros_plugins_msgs/msg/DVLBeam",
    "uuv_sensor_ros_plugins_msgs/msg/DVL",
    "ping360_sonar/msg/SonarEcho",
    "ping360_sonar_msgs/msg/SonarEcho",
)


def shipped_msgdefs() -> list[tuple[str, str]]:
    """``(msgtype, .msg text)`` of the definitions shipped in ``auvnav/data/msgs``, dependencies first."""
    root = resources.files("auvnav") / "data" / "msgs"
    out = []
    for name in _SHIPPED:
        pkg, _, typ = name.split("/")
        out.append((name, (root / pkg / f"{typ}.msg").read_text(encoding="utf-8")))
    return out
