"""Tracks for GIS and other tools: GeoJSON, KML (one layer per estimator, time stamps), TUM and KITTI files.

* GeoJSON (RFC 7946): a ``FeatureCollection`` with one ``LineString`` feature per estimator; coordinates
  ``[lon, lat, alt]`` (deg, deg, m above the ellipsoid) with 10 decimals (about 0.01 mm); ``properties`` carry
  ``estimator``, ``t_s`` (mission times, s), ``times`` (ISO 8601 UTC, when the start time is known) and the
  georeferencing. Without a geodetic origin the coordinates are ``[east, north, -down]`` metres in the local
  engineering CRS, declared in a ``crs`` member and in ``properties.georeferenced = false`` (not RFC 7946 then:
  that is said in the file).
* KML 2.2: a ``Folder`` per estimator holding a ``gx:Track`` (a ``when`` per sample, ``gx:coord`` lon lat alt)
  when the start time is known, else a ``LineString``; altitude mode ``absolute``. Geodetic origin required.
* Diverged estimators (:func:`diverged_tracks`: the INS-only baseline, and any estimator that leaves the mission
  area by more than :data:`DIVERGED_MARGIN_M` or its size) are left out of the GeoJSON and the KML by default, so
  that a GIS "zoom to layer" shows the mission, not half the globe; each file names them (GeoJSON ``left_out``, the
  KML document's ``description``), :func:`write_tracks` ``include_diverged=True`` keeps them. The MCAP's map
  channels (``/<estimator>/fix``) follow the same rule (:func:`auvnav.export.mcap.write_run_mcap`); TUM, KITTI
  and the MCAP's poses keep every estimator.
* Scale-free tracks (a camera chain without an altimeter, ``length_unit``: units of the floor distance, not
  metres) are only ever written in the local engineering CRS: the GeoJSON says the unit (``length_unit`` and its
  ``note``), the TUM files in a comment line; a geodetic origin is not used for them (no KML).
* Start-heading tracks (``start_heading``: a run that fused no compass, AHRS yaw or position fix, so its "north"
  is the vehicle's heading at the start, :data:`START_HEADING_NOTE`) are never placed on the Earth either: rotated
  by the unknown start heading they would look right and be wrong. The GeoJSON is in the local engineering CRS and
  says so (``heading_reference`` ``"start"`` and its ``note``), no KML, and each estimator's TUM file says it in a
  comment line; a reference or truth (``metric``) keeps geographic north.
* TUM: ``t x y z qx qy qz qw`` per estimator, absolute Unix times when the start time is known.
* KITTI odometry: one line per pose, the 3x4 matrix ``[R_nb | p_n]`` row-major (12 numbers), with a
  ``<name>_times.txt`` beside it (KITTI's poses have no time column).
"""

from __future__ import annotations

import dataclasses
import json
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_write_text
from ..errors import DataError
from ..eval import AlignmentResult, epoch_ns
from ..text import and_list
from ..types import Trajectory
from ..types.georef import LOCAL_CRS_WKT, Georef

__all__ = [
    "DIVERGED_MARGIN_M",
    "MAP_TRACKS",
    "MCAP_MAP",
    "START_HEADING_NOTE",
    "EVO_DEFAULT_MAX_DIFF_S",
    "diverged_estimators",
    "diverged_tracks",
    "nearest_stamp_gap_s",
    "tum_pairing_note",
    "left_out_note",
    "left_out_reason",
    "format_geojson",
    "format_kitti",
    "format_kml",
    "format_tum_absolute",
    "tum_heading_comment",
    "read_geojson_tracks",
    "read_kml_tracks",
    "write_tracks",
]

F64 = NDArray[np.float64]
KML_NS = "http://www.opengis.net/kml/2.2"
GX_NS = "http://www.google.com/kml/ext/2.2"


_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)

DIVERGED_MARGIN_M = 1000.0
"""The least distance, m, an estimator may go outside the mission area before it counts as diverged
(:func:`diverged_tracks`; the bound is this or the area's own size, whichever is larger)."""

INS_ONLY = "ins_only"
UNALIGNED = "before any alignment"
"""How :func:`diverged_tracks` says its reason's distance is of the track as estimated (as a map shows it)."""
_ANCHORS = (("truth", "reference"), ("smoothed",), ("fused",))


def diverged_tracks(tracks: Mapping[str, Trajectory], *, placed: Mapping[str, str] | None = None) -> dict[str, str]:
    """The estimators a map would better leave out, with why: ``{name: reason}``.

    The mission area is the box the reference spans (``truth`` / ``reference``), else the ``smoothed``, else the
    ``fused`` track's, else the first track's (north, east, down). An estimator is diverged when it is the
    INS-only baseline (``ins_only``: free inertial navigation, which drifts without bound and is a baseline, not a
    position) or when a sample of it is not finite or lies outside that box grown on every side by
    ``max(DIVERGED_MARGIN_M, the box's largest side)``. The tracks the area is taken from are never left out.

    The reason says how far and on which positions: ``goes 4,058.1 km outside the mission area before any
    alignment (bound 1.0 km)`` for a track as estimated (what a map shows), ``placed[name]`` instead of ``before
    any alignment`` where the caller moved the track (:func:`diverged_estimators`: ``after its se2 alignment``),
    so that a run's map note and its metrics' caption, which judge the same estimator on different positions, do
    not give two distances without saying why.
    """
    placed = placed or {}
    if not tracks:
        return {}
    anchors = next(([n for n in names if n in tracks] for names in _ANCHORS if any(n in tracks for n in names)), [])
    anchors = anchors or [next(iter(tracks))]
    pts = np.concatenate([np.asarray(tracks[n].pos_n, dtype=np.float64) for n in anchors])
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return {}
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = max(DIVERGED_MARGIN_M, float((hi - lo).max()))
    out: dict[str, str] = {}
    for name, tr in tracks.items():
        if name in anchors:
            continue
        p = np.asarray(tr.pos_n, dtype=np.float64)
        if not np.isfinite(p).all():
            out[name] = "has non-finite positions"
            continue
        far = float(np.max(np.maximum(lo - p, p - hi).clip(min=0.0), initial=0.0))
        on = placed.get(name, UNALIGNED)
        where = f"goes {far / 1000.0:,.1f} km outside the mission area {on} (bound {margin / 1000.0:,.1f} km)"
        if name == INS_ONLY:
            out[name] = _INS_BASELINE + (f", {where}" if far > margin else "")
        elif far > margin:
            out[name] = where
    return out


def diverged_estimators(
    tracks: Mapping[str, Trajectory],
    *,
    aligned: Mapping[str, AlignmentResult | None] | None = None,
    scale_free: bool = False,
) -> dict[str, str]:
    """The estimators that diverged, with where: ``{name: reason}``, the :func:`diverged_tracks` rule without its
    INS-only exception.

    An estimator here has a sample that is not finite or lies outside the mission area grown by the bound of
    :func:`diverged_tracks` (the INS-only baseline too, only when it went that far: a short INS-only track that
    stayed near the mission is a baseline, not a divergence); its metrics measure that divergence, not a position
    error, which the metrics tables say (``auvnav run``/``eval``, ``metrics.json``'s ``diverged``, the report).

    Parameters
    ----------
    tracks : mapping of str to Trajectory
        The estimates and the reference (``truth`` / ``reference``: the mission area, as :func:`diverged_tracks`).
    aligned : mapping of str to AlignmentResult, optional
        The alignment each estimate's metrics were computed after (:attr:`auvnav.eval.Metrics.transform`): that
        estimate is judged where its alignment puts it, as its metrics measure it, so that one in another frame
        (an external track in UTM, evaluated with ``se3``) or of another scale (a scale-free chain, ``sim3``) is
        not called diverged for its frame, and the reason says so (``goes 2.5 km outside the mission area after
        its se2 alignment (bound 1.0 km)``). The reference is never moved; an estimate without an entry (or None,
        or ``none``) is judged as it is (``before any alignment``).
    scale_free : bool
        The estimates are in units of their own (a scale-free camera chain, ``run.json`` ``length_unit``), so a
        ``sim3`` alignment's scale is their unit in metres and they are judged after it, scale included. Otherwise
        (metres) a ``sim3`` scale is no unit but part of the fit, which can squeeze a diverged track onto the
        reference (St Pere's ``ins_only``, 4,058 km out, read 32.5 m ATE at a scale of 1.5e-05): a metric estimate
        is judged after its sim3 alignment's rotation and translation without the scale (:func:`_unscaled`), and
        the reason says so (``after its sim3 alignment without its scale of 1.51e-05``).
    """
    aligned = {k: a for k, a in (aligned or {}).items() if k in tracks and a is not None and a.mode != "none"}
    rigid = {k for k, a in aligned.items() if a.mode == "sim3" and not scale_free}

    def place(k: str, tr: Trajectory) -> Trajectory:
        a = aligned[k]
        return Trajectory(tr.t, _unscaled(a, tr.pos_n) if k in rigid else a.apply(tr.pos_n), None, name=tr.name)

    moved = {k: place(k, tr) if k in aligned else tr for k, tr in tracks.items()}
    placed = {
        k: f"after its sim3 alignment without its scale of {a.scale:.3g}"
        if k in rigid
        else f"after its {a.mode} alignment"
        for k, a in aligned.items()
    }
    return {k: _past_baseline(v) for k, v in diverged_tracks(moved, placed=placed).items() if v != _INS_BASELINE}


def _unscaled(alignment: AlignmentResult, pos_n: NDArray) -> F64:
    """``pos_n`` (N, 3) placed by ``alignment``'s rotation and translation without its scale: rotated about the
    track's mean position (of its finite samples), which goes where the full alignment puts it (``s R c + t``,
    the reference's centroid for the samples the alignment fitted), so that the track keeps its own extent."""
    p = np.asarray(pos_n, dtype=np.float64)
    finite = np.isfinite(p).all(axis=1)
    c = p[finite].mean(axis=0) if finite.any() else np.zeros(3)
    return (p - c) @ alignment.R.T + alignment.apply(c)


_INS_BASELINE = "the INS-only baseline"
"""How :func:`diverged_tracks` names the INS-only baseline's reason (alone, or followed by ``, goes ...``)."""


def _past_baseline(why: str) -> str:
    """A :func:`diverged_tracks` reason without its INS-only baseline part: ``goes 3.1 km outside ...`` (empty
    for the baseline that stayed near the mission; any other reason as it is)."""
    return why.removeprefix(_INS_BASELINE).lstrip(", ")


MAP_TRACKS = "the GeoJSON/KML tracks"
"""Where :func:`left_out_note` says the diverged estimators were left out, by default."""
MCAP_MAP = "the MCAP map (/<estimator>/fix)"
"""The MCAP's map part (its ``foxglove.LocationFix`` channels) as :func:`left_out_note` names it."""


def left_out_reason(name: str, why: str, *, subject: str | None = None) -> str:
    """Why ``name`` was left out of the maps, as a clause (``why`` from :func:`diverged_tracks`): the INS-only
    baseline is left out by default whatever its drift, which the clause says instead of calling it diverged;
    any other estimator diverged. ``subject`` replaces the name (``"it"`` where the sentence named it already)."""
    who = name if subject is None else subject
    if why.startswith(_INS_BASELINE):
        far = _past_baseline(why)
        return f"{who} is the INS-only baseline (free inertial navigation), left out by default" + (
            f", and it {far}" if far else ""
        )
    return f"{who} diverged: {why}"


def left_out_note(
    left: Mapping[str, str],
    *,
    how: str = "auvnav export --include-diverged",
    where: str = MAP_TRACKS,
) -> str | None:
    """One note line naming the estimators left out of the maps (``where``: :data:`MAP_TRACKS`, and/or
    :data:`MCAP_MAP`), why (:func:`left_out_reason`) and the command that keeps them (``how``), or None when none
    was: ``ins_only left out of the GeoJSON tracks: it is the INS-only baseline (free inertial navigation), left
    out by default; auvnav export --include-diverged keeps it``."""
    if not left:
        return None
    names = list(left)
    one = len(names) == 1
    who = and_list(names)
    why = "; ".join(left_out_reason(k, v, subject="it" if one else None) for k, v in left.items())
    return f"{who} left out of {where}: {why}; {how} keeps {'it' if one else 'them'}"


EVO_DEFAULT_MAX_DIFF_S = 0.01
"""evo's default ``--t_max_diff`` (s): a pose pair counts only when its stamps are at most this far apart."""


def nearest_stamp_gap_s(t_ref: NDArray, t_est: NDArray) -> NDArray:
    """For each reference time inside the estimate's span, the time to the estimate's nearest sample (s).

    Parameters
    ----------
    t_ref, t_est : ndarray, shape (N,) and (M,)
        Increasing times (s) of the reference and of the estimate, on one clock.

    Returns
    -------
    ndarray, shape (K,)
        One value per reference time in ``[t_est[0], t_est[-1]]`` (K <= N).
    """
    t_ref, t_est = np.asarray(t_ref, dtype=np.float64), np.asarray(t_est, dtype=np.float64)
    inside = t_ref[(t_ref >= t_est[0]) & (t_ref <= t_est[-1])]
    j = np.clip(np.searchsorted(t_est, inside), 1, len(t_est) - 1) if len(t_est) > 1 else np.zeros(len(inside), int)
    return np.minimum(np.abs(inside - t_est[j]), np.abs(inside - t_est[np.maximum(j - 1, 0)]))


def tum_pairing_note(tracks: Mapping[str, Trajectory], reference: str) -> str | None:
    """One note line when a TUM peer's timestamp pairing would drop reference poses, else None.

    A stamp-pairing tool (evo's ``evo_ape``/``evo_rpe``: the reference pose pairs with the estimate's nearest
    pose when they are at most ``--t_max_diff`` apart, default :data:`EVO_DEFAULT_MAX_DIFF_S`) pairs few poses
    when the estimate is not sampled at the reference's times: St Pere's fused track (the MTi's irregular 11.5 Hz)
    paired 62 of the 1500 DGPS fixes, and the ATE evo printed was on those 62. For each estimator that loses
    reference poses so, the note gives how many pair at the default and the ``--t_max_diff`` (rounded up to the
    millisecond) that pairs every reference pose inside its span: the largest time from a reference stamp to
    the estimate's nearest sample.
    """
    ref = tracks.get(reference)
    if ref is None or len(ref) == 0:
        return None
    parts = []
    for name, tr in tracks.items():
        if name == reference or name in ("truth", "reference") or len(tr) == 0:
            continue
        gap = nearest_stamp_gap_s(ref.t, tr.t)
        paired = int(np.count_nonzero(gap <= EVO_DEFAULT_MAX_DIFF_S))
        if len(gap) and paired < len(gap):
            need = np.ceil(float(gap.max()) * 1000.0 + 1e-6) / 1000.0
            parts.append(f"{name} {paired} of {len(gap)} ({need:.3f})")
    if not parts:
        return None
    return (
        f"tum: paired by time stamp with tum/{reference}.tum at evo's default --t_max_diff "
        f"{EVO_DEFAULT_MAX_DIFF_S:g} s, the estimates keep few of its poses (estimator, poses paired of those in "
        f"its span, the --t_max_diff that pairs them all): {', '.join(parts)}"
    )


def _iso_times(t: NDArray, georef: Georef) -> list[str] | None:
    """ISO 8601 UTC times of mission times ``t``, to the nearest millisecond (None without a start time)."""
    if georef.start_unix_s is None:
        return None
    ms = (epoch_ns(t, float(georef.start_unix_s)) + 500_000) // 1_000_000
    return [
        (_EPOCH + timedelta(milliseconds=int(m))).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        for m in ms.tolist()
    ]


START_HEADING_NOTE = (
    "north is the vehicle's heading at the start, not geographic (no compass, AHRS yaw or position fix was fused): "
    "yaw and north/east are relative to it, and the yaw sigma is the uncertainty in that frame"
)
"""What a start-heading track's files say of its frame (module docstring)."""


def format_geojson(
    tracks: Mapping[str, Trajectory],
    georef: Georef,
    *,
    left_out: Mapping[str, str] | None = None,
    length_unit: str | None = None,
    metric: tuple[str, ...] = ("truth", "reference"),
    start_heading: bool = False,
) -> str:
    """GeoJSON text of the tracks (module docstring); ``left_out`` (name -> reason) is recorded as ``left_out``.

    ``length_unit`` (a scale-free run's estimates, None: metres; the tracks named in ``metric`` are in metres,
    each feature's ``properties.length_unit`` says which) needs a ``georef`` without a geodetic origin: placing
    floor-distance units on the Earth is refused (:class:`DataError`). ``start_heading`` (the estimates' north is
    their start heading, :data:`START_HEADING_NOTE`) likewise needs a ``georef`` without a geodetic origin."""
    if length_unit is not None and georef.geodetic:
        raise DataError(f"tracks in {length_unit} cannot be placed on a map: write them without the geodetic origin")
    if start_heading and georef.geodetic:
        raise DataError(
            "tracks whose north is their start heading cannot be placed on a map (they would be rotated by it): "
            "write them without the geodetic origin"
        )
    feats = []
    for name, tr in tracks.items():
        if georef.geodetic:
            lat, lon, alt = georef.ned_to_geodetic(tr.pos_n)
            coords = [
                [round(float(a), 10), round(float(b), 10), round(float(c), 4)]
                for a, b, c in zip(lon, lat, alt, strict=True)
            ]
        else:
            coords = [[round(float(e), 4), round(float(n), 4), round(float(-d), 4)] for n, e, d in tr.pos_n]
        props: dict[str, object] = {
            "estimator": name,
            "georeferenced": georef.geodetic,
            "t_s": [round(float(t), 6) for t in tr.t],
        }
        if length_unit is not None:
            props["length_unit"] = "m" if name in metric else length_unit
        iso = _iso_times(tr.t, georef)
        if iso is not None:
            props["times"] = iso
        feats.append(
            {"type": "Feature", "properties": props, "geometry": {"type": "LineString", "coordinates": coords}}
        )
    doc: dict[str, object] = {"type": "FeatureCollection", "features": feats, "georef": georef.to_dict()}
    if not georef.geodetic:
        doc["crs"] = {"type": "name", "properties": {"name": "auvnav-local-engineering", "wkt": LOCAL_CRS_WKT}}
        doc["note"] = "no geodetic origin: coordinates are east, north, up metres of the local engineering CRS"
    if length_unit is not None:
        doc["length_unit"] = length_unit
        doc["note"] = (
            f"coordinates are east, north, up of the local engineering CRS, the estimates' in {length_unit}, "
            f"{' and '.join(m for m in metric if m in tracks) or 'no reference'} in metres (properties.length_unit)"
        )
    if start_heading:
        doc["heading_reference"] = "start"
        doc["note"] = f"{doc['note']}; the estimates' {START_HEADING_NOTE}"
    if left_out:
        doc["left_out"] = dict(left_out)
    return json.dumps(doc, separators=(",", ":")) + "\n"


def read_geojson_tracks(path: str | Path, georef: Georef | None = None) -> dict[str, tuple[F64, F64]]:
    """Read a track GeoJSON back: estimator name -> (times (N,) s, ``n``-frame positions (N, 3) m).

    ``georef`` defaults to the one stored in the file.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        g = georef or Georef(
            doc["georef"]["origin_lat_deg"],
            doc["georef"]["origin_lon_deg"],
            float(doc["georef"]["origin_alt_m"]),
            doc["georef"]["start_unix_s"],
        )
        out = {}
        for f in doc["features"]:
            c = np.asarray(f["geometry"]["coordinates"], dtype=np.float64)
            t = np.asarray(f["properties"]["t_s"], dtype=np.float64)
            pos = g.geodetic_to_ned(c[:, 1], c[:, 0], c[:, 2]) if g.geodetic else c[:, [1, 0, 2]] * [1, 1, -1]
            out[str(f["properties"]["estimator"])] = (t, pos)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise DataError(f"{path}: not an auvnav track GeoJSON ({exc})") from None
    return out


def format_kml(
    tracks: Mapping[str, Trajectory],
    georef: Georef,
    *,
    name: str = "auvnav",
    left_out: Mapping[str, str] | None = None,
) -> str:
    """KML text of the tracks (module docstring); needs a geodetic origin. ``left_out`` (name -> reason) is said
    in the document's ``description``."""
    if not georef.geodetic:
        raise DataError("KML needs a geodetic origin (mission.toml origin_lat_deg/origin_lon_deg)")
    ET.register_namespace("", KML_NS)
    ET.register_namespace("gx", GX_NS)
    k = f"{{{KML_NS}}}"
    root = ET.Element(f"{k}kml")
    doc = ET.SubElement(root, f"{k}Document")
    ET.SubElement(doc, f"{k}name").text = name
    if left_out:
        ET.SubElement(doc, f"{k}description").text = "left out: " + "; ".join(
            left_out_reason(n, why) for n, why in left_out.items()
        )
    colors = ("ff0000ff", "ffff0000", "ff00aa00", "ff00ffff", "ffff00ff", "ff888888")
    for i, (est, tr) in enumerate(tracks.items()):
        st = ET.SubElement(doc, f"{k}Style", id=f"s{i}")
        ls = ET.SubElement(st, f"{k}LineStyle")
        ET.SubElement(ls, f"{k}color").text = colors[i % len(colors)]
        ET.SubElement(ls, f"{k}width").text = "2"
        folder = ET.SubElement(doc, f"{k}Folder")
        ET.SubElement(folder, f"{k}name").text = est
        pm = ET.SubElement(folder, f"{k}Placemark")
        ET.SubElement(pm, f"{k}name").text = est
        ET.SubElement(pm, f"{k}styleUrl").text = f"#s{i}"
        lat, lon, alt = georef.ned_to_geodetic(tr.pos_n)
        iso = _iso_times(tr.t, georef)
        ext = ET.SubElement(pm, f"{k}ExtendedData")
        d = ET.SubElement(ext, f"{k}Data", name="t_s")
        ET.SubElement(d, f"{k}value").text = " ".join(f"{t:.6f}" for t in tr.t)
        if iso is not None:
            trk = ET.SubElement(pm, f"{{{GX_NS}}}Track")
            ET.SubElement(trk, f"{k}altitudeMode").text = "absolute"
            for u in iso:
                ET.SubElement(trk, f"{k}when").text = u
            for a, b, c in zip(lon, lat, alt, strict=True):
                ET.SubElement(trk, f"{{{GX_NS}}}coord").text = f"{a:.10f} {b:.10f} {c:.4f}"
        else:
            line = ET.SubElement(pm, f"{k}LineString")
            ET.SubElement(line, f"{k}altitudeMode").text = "absolute"
            ET.SubElement(line, f"{k}coordinates").text = " ".join(
                f"{a:.10f},{b:.10f},{c:.4f}" for a, b, c in zip(lon, lat, alt, strict=True)
            )
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def read_kml_tracks(path: str | Path, georef: Georef) -> dict[str, tuple[F64, F64]]:
    """Read a track KML back: estimator name -> (times (N,) s, ``n``-frame positions (N, 3) m)."""
    path = Path(path)
    k, gx = f"{{{KML_NS}}}", f"{{{GX_NS}}}"
    try:
        root = ET.parse(path).getroot()
        out = {}
        for folder in root.iter(f"{k}Folder"):
            est = folder.findtext(f"{k}name")
            pm = folder.find(f"{k}Placemark")
            t = np.array(pm.find(f".//{k}Data[@name='t_s']/{k}value").text.split(), dtype=np.float64)
            trk = pm.find(f"{gx}Track")
            if trk is not None:
                c = np.array([e.text.split() for e in trk.findall(f"{gx}coord")], dtype=np.float64)
            else:
                txt = pm.find(f"{k}LineString/{k}coordinates").text.split()
                c = np.array([p.split(",") for p in txt], dtype=np.float64)
            out[str(est)] = (t, georef.geodetic_to_ned(c[:, 1], c[:, 0], c[:, 2]))
    except (OSError, ET.ParseError, ValueError, AttributeError) as exc:
        raise DataError(f"{path}: not an auvnav track KML ({exc})") from None
    return out


def format_tum_absolute(
    tr: Trajectory, georef: Georef, *, length_unit: str | None = None, start_heading: bool = False
) -> str:
    """TUM text with absolute Unix times when ``georef.start_unix_s`` is known (else mission times);
    ``length_unit`` (a scale-free track's) in a comment line, and ``start_heading`` (its north is its start
    heading) in another (:func:`tum_heading_comment`)."""
    from ..eval import format_tum

    off = None if georef.start_unix_s is None else float(georef.start_unix_s)
    text = format_tum(tr, time_offset_s=off, length_unit=length_unit)
    return tum_heading_comment(text) if start_heading else text


def tum_heading_comment(text: str) -> str:
    """TUM ``text`` with ``# heading: <START_HEADING_NOTE>`` after its first comment line (evo and
    :func:`auvnav.eval.read_tum` skip ``#`` lines)."""
    head, _, rest = text.partition("\n")
    return f"{head}\n# heading: {START_HEADING_NOTE}\n{rest}"


def format_kitti(tr: Trajectory) -> tuple[str, str]:
    """KITTI odometry pose text (``[R_nb | p_n]`` row-major, 12 numbers a line) and the times text."""
    R = tr.att.as_matrix() if tr.att is not None else np.tile(np.eye(3), (len(tr), 1, 1))
    M = np.concatenate([R, tr.pos_n[:, :, None]], axis=2).reshape(len(tr), 12)
    poses = "\n".join(" ".join(f"{v:.9e}" for v in row) for row in M) + "\n"
    times = "\n".join(f"{t:.9f}" for t in tr.t) + "\n"
    return poses, times


def write_tracks(
    tracks: Mapping[str, Trajectory],
    georef: Georef,
    folder: str | Path,
    *,
    formats: tuple[str, ...],
    include_diverged: bool = False,
    length_unit: str | None = None,
    metric: tuple[str, ...] = ("truth", "reference"),
    start_heading: bool = False,
) -> list[Path]:
    """Write the tracks in each of ``formats`` (``geojson``, ``kml``, ``tum``, ``kitti``) into ``folder``.

    File names: ``trajectory.geojson``, ``trajectory.kml``, ``tum/<estimator>.tum``,
    ``kitti/<estimator>.txt`` + ``kitti/<estimator>_times.txt``. KML is skipped without a geodetic origin. The
    GeoJSON and KML leave out the :func:`diverged_tracks` unless ``include_diverged``; TUM and KITTI hold every
    track. ``length_unit`` (a scale-free run's estimates; the tracks named in ``metric``, its reference, are in
    metres): the GeoJSON in the local engineering CRS saying the unit, no KML, the unit in the TUM files.
    ``start_heading`` (the estimates' north is their start heading): the same, saying that (module docstring).
    Returns the files written.
    """
    folder = Path(folder)
    if (length_unit is not None or start_heading) and georef.geodetic:
        georef = dataclasses.replace(georef, lat_deg=None, lon_deg=None)  # never scale-free units on the Earth
    out: list[Path] = []
    left = {} if include_diverged else diverged_tracks(tracks)
    on_map = {k: v for k, v in tracks.items() if k not in left}
    if "geojson" in formats:
        out.append(folder / "trajectory.geojson")
        text = format_geojson(
            on_map, georef, left_out=left, length_unit=length_unit, metric=metric, start_heading=start_heading
        )
        atomic_write_text(out[-1], text)
    if "kml" in formats and georef.geodetic:
        out.append(folder / "trajectory.kml")
        atomic_write_text(out[-1], format_kml(on_map, georef, left_out=left))
    for name, tr in tracks.items():
        if "tum" in formats:
            out.append(folder / "tum" / f"{name}.tum")
            unit = None if name in metric else length_unit
            relative = start_heading and name not in metric
            atomic_write_text(out[-1], format_tum_absolute(tr, georef, length_unit=unit, start_heading=relative))
        if "kitti" in formats:
            poses, times = format_kitti(tr)
            out += [folder / "kitti" / f"{name}.txt", folder / "kitti" / f"{name}_times.txt"]
            atomic_write_text(out[-2], poses)
            atomic_write_text(out[-1], times)
    return out
