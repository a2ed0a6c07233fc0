"""Benchmark the camera-image check of ``auvnav validate`` / ``run`` against decoding every frame.

``auvnav.io.summary.check_camera_images`` reads each image's header (its size against ``[camera]``) and its last
64 bytes (a JPEG or PNG cut short, :func:`auvnav.io._files.image_truncation`). Its CPU time per frame is printed
beside, in the same run, the header read alone (Pillow ``Image.open``, what the check did before the tail was read)
and the peers that would find a cut frame by decoding it: ``cv2.imread`` and Pillow ``Image.load``. A second
bundle of the same frames with 4.4 kB appended after each end marker (as some cameras write) times the walk over
the JPEG segments that finds a marker not at the end (before, such a frame was decoded in full by Pillow).

Data: the SUBVO pool frames (``../shared/data/subvo_pool/images``, 40 JPEG 1280x720) imported as a bundle without
the mask (so the frames stay JPEG), each frame hard-linked ``--copies`` times (default 25: 1,000 frames).
Run: ``python benchmarks/bench_images.py [--copies N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "subvo_pool"


def _bundle(root: Path, copies: int, trailer: bytes = b"") -> Path:
    """The SUBVO frames as a bundle, every frame hard-linked ``copies`` times (one frame a second), each frame with
    ``trailer`` appended after its end marker."""
    from auvnav.io.images import read_image_folder, write_image_bundle

    bundle, _ = read_image_folder(DATA / "images", ground_truth=False)
    out = root / ("subvo_trailer" if trailer else "subvo")
    write_image_bundle(bundle, out)
    cam = out / "camera"
    names = sorted(p.name for p in cam.iterdir())
    for n in names:
        with (cam / n).open("ab") as fh:
            fh.write(trailer)
    rows = ["t_s,file"]
    for k in range(copies):
        for n in names:
            name = f"c{k:03d}_{n}"
            os.link(cam / n, cam / name)
            rows.append(f"{len(rows) - 1:.1f},{name}")
    for n in names:
        (cam / n).unlink()
    (out / "camera.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    return out


TRAILER = b"\x00camera vendor data\xff\xd8\x00" * 200
"""What the trailer frames carry after their end marker (4.4 kB: more than the 64 bytes read first)."""


def _cpu(fn: Callable[[], object], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=25, help="hard links of each of the 40 frames (default 25)")
    ap.add_argument("--repeat", type=int, default=3, help="best of R (default 3)")
    ap.add_argument("--decode", type=int, default=100, help="frames the peers decode (default 100)")
    args = ap.parse_args()
    if not (DATA / "images").is_dir():
        print(f"skipped: {DATA / 'images'} not found (the shared data set is not beside the repository)")
        return 0
    import cv2
    from PIL import Image

    from auvnav.io import read_bundle
    from auvnav.io.summary import check_camera_images

    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        b = read_bundle(_bundle(Path(tmp), args.copies))
        bt = read_bundle(_bundle(Path(tmp), args.copies, TRAILER))
        n = len(b.camera.t)
        paths = [b.camera.path(i) for i in range(n)]
        k = min(args.decode, n)

        def header_only() -> None:
            for p in paths:
                with Image.open(p) as im:
                    _ = im.size

        def pil_load() -> None:
            for p in paths[:k]:
                with Image.open(p) as im:
                    im.load()

        def cv2_decode() -> None:
            for p in paths[:k]:
                cv2.imread(str(p), cv2.IMREAD_UNCHANGED)

        rows = [
            ("auvnav check_camera_images (header + tail)", _cpu(lambda: check_camera_images(b), args.repeat) / n),
            ("  the same, frames with 4 kB after FF D9", _cpu(lambda: check_camera_images(bt), args.repeat) / n),
            ("Pillow Image.open (header only)", _cpu(header_only, args.repeat) / n),
            ("cv2.imread (full decode)", _cpu(cv2_decode, args.repeat) / k),
            ("Pillow Image.load (full decode)", _cpu(pil_load, args.repeat) / k),
        ]
    w, h = b.meta.camera.width, b.meta.camera.height
    print(f"{n} JPEG frames {w}x{h} (SUBVO, {args.copies} hard links each); CPU time per frame, best of {args.repeat}")
    print(f"{'':44s} {'ms/frame':>9s} {'x auvnav':>9s}")
    for name, t in rows:
        print(f"{name:44s} {1e3 * t:9.3f} {t / rows[0][1]:9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
