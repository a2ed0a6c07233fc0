"""Importer for a folder of camera images (e.g. the SUBVO pool sequence) into a camera-only mission bundle.

SUBVO (Neyestani et al., IEEE I2MTC 2025, CC BY 4.0) ships JPEG frames named ``frame_HH_MM_SS.mmm.jpg`` (video time),
a ``ground_truth.csv`` with one row per frame in file-name order, ``"X Position (cm),Z Position (cm)"``, and an
OpenCV FileStorage ``camera_calibration.yaml``.

Conventions chosen here (see ``docs/importers.md``)

* Frame time = the ``HH_MM_SS.mmm`` of the file name in seconds (video time), unless a times file is given.
* Ground truth (cm -> m) becomes the ``reference`` trajectory, planar, with **north = -Z and east = +X**: the
  positions are those of a camera frame with x right and z backwards (the OpenGL/Unity camera convention: the
  camera looks along -Z), so -Z is forward at the start, +X to the right, down = 0. In SUBVO the vehicle
  moves forward: Z decreases from -3.5 to -118 cm over the 40 frames while X stays within 0.5 cm.
* The burnt-in date/time overlay is removed by an optional mask ``(x, y, w, h)`` in pixels: masked pixels are
  filled by inpainting (Telea, OpenCV ``cv2.inpaint``) rather than a flat colour, so that the mask leaves no
  corners of its own for a feature detector; masked frames are written as PNG (lossless). The mask is recorded in
  ``mission.toml`` (``mission.description``) and in the import report.
* The calibration file is judged before it is used (:func:`judge_calibration`): a focal length giving a field of
  view outside [20, 170] deg, an aspect ratio fx/fy outside [0.8, 1.25], a principal point outside the middle
  half of the image, or a distortion model that folds over inside the image disqualify it; the camera then gets
  a nominal pinhole of ``nominal_hfov_deg`` with no distortion, and the report says why.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import DataError
from ..types import CameraFrames, CameraSpec, MissionBundle, MissionInfo, MissionMeta, Trajectory
from ._files import image_truncation, read_input_bytes
from .report import ImportReport, ReportBuilder, mission_errors

__all__ = [
    "IMAGE_SUFFIXES",
    "CalibrationVerdict",
    "apply_mask",
    "frame_time_from_name",
    "judge_calibration",
    "read_calibration",
    "read_ground_truth_cm",
    "read_image_folder",
    "read_times_file",
    "write_image_bundle",
]

F64 = NDArray[np.float64]
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".pnm")
_NAME_TIME = re.compile(r"(\d{1,3})_(\d{2})_(\d{2}(?:\.\d+)?)(?=\.[A-Za-z]+$)")


def imread_quiet(path: str | Path) -> NDArray | None:
    """``cv2.imread(path, IMREAD_UNCHANGED)`` with OpenCV's own warnings held back (libtiff prints
    ``TIFFReadDirectoryCheckOrder: Invalid TIFF directory; tags are not sorted`` on stderr for each of the Skerki
    pair's frames, which it reads correctly; what cannot be decoded is None, said by the caller in one line)."""
    import cv2

    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    finally:
        cv2.utils.logging.setLogLevel(level)


def frame_time_from_name(name: str) -> float | None:
    """Seconds from a ``..._HH_MM_SS[.mmm].ext`` file name (``frame_00_01_08.000.jpg`` -> 68.0), else None."""
    m = _NAME_TIME.search(name)
    if m is None:
        return None
    h, mi, s = int(m.group(1)), int(m.group(2)), float(m.group(3))
    if mi >= 60 or s >= 60:
        return None
    return round(3600.0 * h + 60.0 * mi + s, 6)


@dataclass(frozen=True)
class CalibrationVerdict:
    """Outcome of :func:`judge_calibration`: truthy when the calibration is plausible.

    Attributes
    ----------
    ok : bool
        Plausible.
    reasons : tuple of str
        Why not (empty when ``ok``).
    hfov_deg : float
        Horizontal field of view implied by fx, degrees.
    """

    ok: bool
    reasons: tuple[str, ...]
    hfov_deg: float

    def __bool__(self) -> bool:
        return self.ok


def judge_calibration(K: F64, dist: F64, *, width: int, height: int) -> CalibrationVerdict:
    """Judge whether a pinhole + radial-tangential calibration is physically plausible for the image size.

    Parameters
    ----------
    K : ndarray, shape (3, 3)
        Intrinsic matrix, pixels.
    dist : ndarray, shape (k,)
        OpenCV distortion (k1, k2, p1, p2[, k3]).
    width, height : int
        Image size, pixels.

    Returns
    -------
    CalibrationVerdict
        Falsy with the reasons when implausible. The radial test checks that the distorted radius
        ``r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` grows monotonically out to the image corner (otherwise the model
        folds the image over; Hartley & Zisserman, 2nd ed., Sec. 7.4, the radial model of Eq. 7.18) and that the
        corner's radial factor stays within [0.3, 3].
    """
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    reasons = []
    hfov = math.degrees(2.0 * math.atan2(width / 2.0, fx)) if fx > 0 else float("nan")
    if not (fx > 0 and fy > 0):
        reasons.append(f"focal lengths must be positive (fx {fx:g}, fy {fy:g})")
    else:
        if not 20.0 <= hfov <= 170.0:
            reasons.append(f"fx {fx:.1f} px gives a horizontal field of view of {hfov:.1f} deg (expected 20-170)")
        if not 0.8 <= fx / fy <= 1.25:
            reasons.append(f"fx/fy = {fx / fy:.3f} (expected near 1 for square pixels)")
    if not (0.25 * width <= cx <= 0.75 * width and 0.25 * height <= cy <= 0.75 * height):
        reasons.append(f"principal point ({cx:.1f}, {cy:.1f}) is outside the middle half of a {width}x{height} image")
    d = np.zeros(5)
    flat = np.asarray(dist, dtype=np.float64).ravel()[:5]
    d[: flat.size] = flat
    k1, k2, k3 = d[0], d[1], d[4]
    if fx > 0 and fy > 0:
        r_max = math.hypot(max(cx, width - cx) / fx, max(cy, height - cy) / fy)
        r = np.linspace(0.0, r_max, 200)
        factor = 1 + k1 * r**2 + k2 * r**4 + k3 * r**6
        rd = r * factor
        if np.any(np.diff(rd) <= 0) or not 0.3 <= factor[-1] <= 3.0:
            reasons.append(
                f"radial distortion (k1 {k1:g}, k2 {k2:g}, k3 {k3:g}) folds over or scales the corner by "
                f"{factor[-1]:.3g} (expected a monotonic radius and a factor in [0.3, 3])"
            )
    return CalibrationVerdict(not reasons, tuple(reasons), hfov)


def read_calibration(path: str | Path) -> tuple[F64, F64]:
    """Read ``camera_matrix`` (or ``K``) and ``dist_coeff`` (or ``distortion_coefficients``) with cv2.FileStorage.

    Returns
    -------
    K : ndarray, shape (3, 3)
    dist : ndarray, shape (k,)

    Raises
    ------
    DataError
        The file cannot be parsed or lacks the matrices.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: calibration file not found")
    read_input_bytes(path, max_bytes=1 << 20, what="calibration file")  # a regular, small file
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise DataError(f"{path}: not an OpenCV FileStorage file ({msg[:120]})") from None
    try:
        if not fs.isOpened():
            raise DataError(f"{path}: not an OpenCV FileStorage file")

        def node(*names: str) -> F64 | None:
            for n in names:
                nd = fs.getNode(n)
                if not nd.empty():
                    if nd.isMap():  # a matrix declares rows x cols: bound it before OpenCV allocates it
                        rows, cols = nd.getNode("rows").real(), nd.getNode("cols").real()
                        if not (0 <= rows * cols <= 64):
                            raise DataError(f"{path}: {n}: {rows:g}x{cols:g} matrix, expected 3x3 or 1x(4..14)")
                    m = nd.mat()
                    if m is not None:
                        return np.asarray(m, dtype=np.float64)
            return None

        try:
            K = node("camera_matrix", "K", "cameraMatrix")
            dist = node("dist_coeff", "distortion_coefficients", "dist_coeffs", "D")
        except (cv2.error, SystemError, ValueError, TypeError) as exc:
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise DataError(f"{path}: not a readable OpenCV calibration ({msg[:120]})") from None
    finally:
        fs.release()
    if K is None or K.shape != (3, 3):
        raise DataError(f"{path}: no 3x3 'camera_matrix' found")
    if dist is None:
        dist = np.zeros(5)
    return K, dist.ravel()


def read_ground_truth_cm(path: str | Path) -> F64:
    """Read SUBVO ``ground_truth.csv``: header ``X Position (cm),Z Position (cm)``, then one ``x,z`` row per frame.

    Returns
    -------
    ndarray, shape (N, 2)
        (X, Z) in metres.

    Raises
    ------
    DataError
        ``"<file>:<line>: ..."`` for a bad header, a row that is not two numbers, or a non-finite value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read as text ({exc})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise DataError(f"{path}: empty file, expected a header 'X Position (cm),Z Position (cm)'")
    head = [h.strip().lower() for h in rows[0]]
    if len(head) != 2 or not ("x" in head[0] and "z" in head[1] and "cm" in head[0] and "cm" in head[1]):
        raise DataError(f"{path}:1: header {rows[0]!r}, expected 'X Position (cm),Z Position (cm)'")
    out = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 2:
            raise DataError(f"{path}:{lineno}: {len(row)} fields, expected 2 (x, z in cm)")
        try:
            x, z = float(row[0]), float(row[1])
        except ValueError:
            raise DataError(f"{path}:{lineno}: {row!r} is not two numbers") from None
        if not (math.isfinite(x) and math.isfinite(z)):
            raise DataError(f"{path}:{lineno}: NaN or infinite position")
        out.append((x / 100.0, z / 100.0))
    if not out:
        raise DataError(f"{path}: no data rows after the header")
    return np.array(out, dtype=np.float64)


def read_times_file(path: str | Path, names: list[str]) -> F64:
    """Frame times from a text file: one time (s) per line in file-name order, or ``name,time`` lines.

    A first line that is not numeric is taken as a header. Returns the times of ``names`` in their order.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read as text ({exc})") from None
    single: list[float] = []
    by_name: dict[str, float] = {}
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        row = [c.strip() for c in row if c.strip()]
        if len(row) == 1 and " " in row[0]:
            row = row[0].split()
        if not row:
            continue
        try:
            if len(row) == 1:
                single.append(float(row[0]))
            elif len(row) == 2:
                by_name[Path(row[0]).name] = float(row[1])
            else:
                raise DataError(f"{path}:{lineno}: {len(row)} fields, expected 'time' or 'name,time'")
        except ValueError:
            if lineno == 1:
                continue
            raise DataError(f"{path}:{lineno}: time {row[-1]!r} is not a number") from None
    if single and by_name:
        raise DataError(f"{path}: mixes 'time' and 'name,time' lines")
    if by_name:
        missing = [n for n in names if n not in by_name]
        if missing:
            raise DataError(f"{path}: no time for image {missing[0]!r} ({len(missing)} images missing)")
        return np.array([by_name[n] for n in names])
    if len(single) != len(names):
        raise DataError(f"{path}: {len(single)} times for {len(names)} images")
    return np.array(single)


def apply_mask(image: NDArray[np.uint8], mask: tuple[int, int, int, int]) -> NDArray[np.uint8]:
    """Fill the rectangle ``(x, y, w, h)`` (pixels, x = column) by inpainting (OpenCV Telea), a new image.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3), uint8
    mask : tuple of int
        ``(x, y, w, h)``, clipped to the image.
    """
    import cv2

    x, y, w, h = mask
    m = np.zeros(image.shape[:2], dtype=np.uint8)
    m[max(y, 0) : max(y + h, 0), max(x, 0) : max(x + w, 0)] = 255
    return cv2.inpaint(np.ascontiguousarray(image), m, 3, cv2.INPAINT_TELEA)


def _list_images(folder: Path) -> tuple[Path, list[str]]:
    root = folder / "images" if (folder / "images").is_dir() else folder
    names = sorted(p.name for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not names:
        raise DataError(f"{root}: no image files ({', '.join(IMAGE_SUFFIXES)})")
    return root, names


@mission_errors
def read_image_folder(
    folder: str | Path,
    *,
    times: str | Path | F64 | None = None,
    mask: tuple[int, int, int, int] | None = None,
    ground_truth: str | Path | None | bool = True,
    calibration: str | Path | None | bool = True,
    trust_calibration: bool = False,
    nominal_hfov_deg: float = 70.0,
    name: str | None = None,
) -> tuple[MissionBundle, ImportReport]:
    """Read a folder of images into a camera-only :class:`~auvnav.types.MissionBundle`.

    Parameters
    ----------
    folder : str or Path
        Folder holding the images (or an ``images/`` subfolder), and optionally ``ground_truth.csv`` and
        ``camera_calibration.yaml``.
    times : path or ndarray, shape (N,), optional
        Frame times, s (a file for :func:`read_times_file`, or an array in file-name order). Default: from the
        file names (``HH_MM_SS.mmm``).
    mask : tuple of int, optional
        Overlay rectangle ``(x, y, w, h)`` in pixels to be inpainted when the bundle is written
        (:func:`write_image_bundle`); recorded in the mission description and the report.
    ground_truth : path, bool or None
        SUBVO ground-truth CSV (True: ``folder/ground_truth.csv`` when present; False/None: none).
    calibration : path, bool or None
        OpenCV FileStorage calibration (True: ``folder/camera_calibration.yaml`` when present).
    trust_calibration : bool
        Use the calibration even when :func:`judge_calibration` finds it implausible.
    nominal_hfov_deg : float
        Horizontal field of view of the nominal pinhole used when no plausible calibration exists, deg
        (an assumption, stated in the report).
    name : str, optional
        Mission name (default: the folder name).

    Returns
    -------
    bundle : MissionBundle
        ``camera`` (files relative to the source image folder), ``reference`` (ground truth, m) when available.
    report : ImportReport
        Counts, the calibration verdict and the conventions applied.

    Raises
    ------
    DataError
        Unreadable images, names without a time, non-increasing times, ground truth of the wrong length.
    """

    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: not a folder (expected a folder of images)")
    root, names = _list_images(folder)
    files: dict[str, str] = {"images": str(root)}
    rb = ReportBuilder("images")
    notes = rb.notes

    # times
    if times is None:
        t_list = [frame_time_from_name(n) for n in names]
        bad = [n for n, t in zip(names, t_list, strict=True) if t is None]
        if bad:
            raise DataError(f"{root / bad[0]}: no HH_MM_SS[.mmm] time in the file name; give a times file (--times)")
        t = np.array(t_list, dtype=np.float64)
        notes.append("frame times from the file names (HH_MM_SS.mmm, video time)")
    elif isinstance(times, str | Path):
        files["times"] = str(times)
        t = read_times_file(times, names)
    else:
        t = np.asarray(times, dtype=np.float64)
        if t.shape != (len(names),):
            raise DataError(f"times: shape {t.shape}, expected ({len(names)},) for {len(names)} images")

    # image size (and that every image decodes)
    size = None
    for n in names:
        # before OpenCV sees it: it decodes a cut JPEG (grey below the cut), and libjpeg says so on stderr
        cut = image_truncation(root / n)
        if cut is not None:
            raise DataError(f"{root / n}: {cut}")
        img = imread_quiet(root / n)
        if img is None:
            raise DataError(f"{root / n}: cannot decode the image (truncated or not an image)")
        hw = img.shape[:2]
        if size is None:
            size = hw
        elif hw != size:
            raise DataError(f"{root / n}: size {hw[1]}x{hw[0]}, expected {size[1]}x{size[0]} like the first image")
    assert size is not None
    height, width = int(size[0]), int(size[1])

    try:
        camera = CameraFrames(t, files=tuple(names), root=root)
    except DataError as exc:
        i = exc.index
        where = f"{root / names[i]}" if i is not None and 0 <= i < len(names) else f"{root}"
        raise DataError(f"{where}: frame time: {exc}", index=i) from None

    if mask is not None:
        x, y, w, h = (int(v) for v in mask)
        if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
            raise DataError(f"mask {x},{y},{w},{h}: expected x,y,w,h with w, h > 0 inside the {width}x{height} image")
        mask = (x, y, w, h)
        notes.append(f"overlay mask x,y,w,h = {x},{y},{w},{h} px: inpainted (OpenCV Telea) when written")

    # calibration
    fps = float(1.0 / np.median(np.diff(t))) if len(t) > 1 else 1.0
    spec = None
    settings = rb.settings
    settings.update({"mask": None if mask is None else list(mask), "calibration": "none"})
    cal_path = _optional(folder, calibration, "camera_calibration.yaml")
    if cal_path is not None:
        files["calibration"] = str(cal_path)
        K, dist = read_calibration(cal_path)
        verdict = judge_calibration(K, dist, width=width, height=height)
        settings["calibration"] = "plausible" if verdict else "implausible"
        settings["calibration_reasons"] = list(verdict.reasons)
        settings["calibration_hfov_deg"] = verdict.hfov_deg
        if verdict or trust_calibration:
            d5 = np.zeros(5)
            d5[: min(5, dist.size)] = dist[:5]
            spec = CameraSpec(
                width=width,
                height=height,
                fx=float(K[0, 0]),
                fy=float(K[1, 1]),
                cx=float(K[0, 2]),
                cy=float(K[1, 2]),
                dist=tuple(float(v) for v in d5),  # type: ignore[arg-type]
                fps=float(f"{fps:.6g}"),
            )
            notes.append(
                f"calibration {cal_path.name} used"
                + ("" if verdict else " although implausible: " + "; ".join(verdict.reasons))
            )
        else:
            notes.append(
                f"calibration {cal_path.name} rejected: "
                + "; ".join(verdict.reasons)
                + " (--trust-calibration / trust_calibration=True uses it anyway)"
            )
    if spec is None:
        f = (width / 2.0) / math.tan(math.radians(nominal_hfov_deg) / 2.0)
        spec = CameraSpec(
            width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0, fps=float(f"{fps:.6g}")
        )
        notes.append(
            f"camera: nominal pinhole, horizontal field of view {nominal_hfov_deg:g} deg (assumed, not measured), "
            f"fx = fy = {f:.1f} px, principal point at the image centre, no distortion"
        )

    # ground truth
    reference = None
    gt_path = _optional(folder, ground_truth, "ground_truth.csv")
    if gt_path is not None:
        files["ground_truth"] = str(gt_path)
        xz = read_ground_truth_cm(gt_path)
        if len(xz) != len(names):
            raise DataError(f"{gt_path}: {len(xz)} ground-truth rows for {len(names)} images (one row per frame)")
        pos = np.column_stack([-xz[:, 1], xz[:, 0], np.zeros(len(xz))])
        reference = Trajectory(t, pos, name="ground_truth")
        notes.append("ground truth (cm -> m): north = -Z, east = +X, down = 0 (planar)")
    elif ground_truth is True:
        notes.append(f"ground truth: none (no ground_truth.csv in {folder}; --truth FILE names one): no reference")

    desc = f"camera-only image sequence from {root}"
    if mask is not None:
        desc += f"; overlay mask x,y,w,h = {mask[0]},{mask[1]},{mask[2]},{mask[3]} px inpainted"
    meta = MissionMeta(
        mission=MissionInfo(name=name or folder.name, description=desc, source=f"images:{folder}"),
        camera=spec,
        reference={} if reference is not None else None,  # type: ignore[arg-type]
    )
    bundle = MissionBundle(meta=meta, camera=camera, reference=reference)
    rb.keep("camera", len(camera))
    if reference is not None:
        rb.keep("reference", len(reference))
    rb.files.update(files)
    return bundle, rb.build()


def _optional(folder: Path, arg: str | Path | None | bool, default: str) -> Path | None:
    if arg is None or arg is False:
        return None
    if arg is True:
        p = folder / default
        return p if p.is_file() else None
    p = Path(arg)
    if not p.is_file():
        raise DataError(f"{p}: file not found")
    return p


def write_image_bundle(
    bundle: MissionBundle,
    out: str | Path,
    *,
    mask: tuple[int, int, int, int] | None = None,
    overwrite: bool = True,
    progress: object | None = None,
    command: str | None = None,
    inputs: tuple[str | Path | None, ...] = (),
) -> Path:
    """Write an image bundle atomically, copying the images (or inpainting ``mask`` and writing PNG).

    Parameters
    ----------
    bundle : MissionBundle
        From :func:`read_image_folder` (camera files relative to ``bundle.camera.root``).
    out : str or Path
        Bundle folder.
    mask : tuple of int, optional
        ``(x, y, w, h)`` rectangle to inpaint in every frame.
    overwrite : bool
        Replace an existing bundle (only once the new one is complete).
    progress : callable, optional
        Called with no argument after each image (for a progress bar in the CLI).
    command, inputs
        As :class:`~auvnav.io.BundleWriter`; the images' folder is always an input (``out`` must stay clear of it).
    """
    import cv2

    from .bundle import BundleWriter

    cam = bundle.camera
    if cam is None or not cam.files:
        raise DataError("write_image_bundle: the bundle has no camera files")
    with BundleWriter(out, overwrite=overwrite, command=command, inputs=(cam.root, *inputs)) as w:
        w.write_meta(bundle.meta)
        names = []
        for i, f in enumerate(cam.files):
            src = cam.path(i)
            if mask is None:
                dest_name = f
                (w.camera_dir / dest_name).write_bytes(src.read_bytes())
            else:
                img = imread_quiet(src)
                if img is None:
                    raise DataError(f"{src}: cannot decode the image")
                dest_name = str(Path(f).with_suffix(".png"))
                if not cv2.imwrite(str(w.camera_dir / dest_name), apply_mask(img, mask)):
                    raise DataError(f"{w.path / 'camera' / dest_name}: cannot write the image")
            names.append(dest_name)
            if callable(progress):
                progress()
        w.write("camera", CameraFrames(cam.t, files=tuple(names)))
        for name, stream in bundle.streams().items():
            if name != "camera":
                w.write(name, stream)
    return Path(out)
