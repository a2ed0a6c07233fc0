"""``BundleWriter.write_all``: the meta and every stream of a bundle, as ``write_bundle`` writes them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from auvnav.errors import DataError
from auvnav.io import BundleWriter, read_bundle, write_bundle
from auvnav.types import CameraFrames, CameraSpec, DepthSamples, DepthSpec, MissionBundle, MissionMeta, Trajectory


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_write_all_is_write_bundle_with_images_made_inside_the_writer(tmp_path):
    """A producer that writes its camera images into ``camera_dir`` and then hands over the whole bundle gets the
    same files, byte for byte, as ``write_bundle`` of the bundle read back; each stream's path is returned."""
    import cv2

    t = np.array([0.0, 0.5, 1.0])
    meta = MissionMeta(camera=CameraSpec(width=8, height=8), depth=DepthSpec())
    with BundleWriter(tmp_path / "a") as w:
        for i in range(3):
            cv2.imwrite(str(w.camera_dir / f"{i:04d}.png"), np.full((8, 8), 10 * i, np.uint8))
        b = MissionBundle(
            meta,
            depth=DepthSamples(t, [1.0, 1.5, 2.0]),
            camera=CameraFrames(t, files=tuple(f"{i:04d}.png" for i in range(3))),
            truth=Trajectory(t, np.arange(9.0).reshape(3, 3), name="truth"),
        )
        paths = w.write_all(b)
    assert [p.relative_to(tmp_path / "a").as_posix() for p in paths] == ["depth.csv", "camera.csv", "truth.csv"]
    write_bundle(read_bundle(tmp_path / "a"), tmp_path / "b")
    a, c = _files(tmp_path / "a"), _files(tmp_path / "b")
    del a[".auvnav-output"], c[".auvnav-output"]  # the marker holds its creation time
    assert a == c and "camera/0002.png" in a
    with pytest.raises(DataError, match="write_all: expected a MissionBundle, got MissionMeta"):
        with BundleWriter(tmp_path / "x") as w:
            w.write_all(meta)  # type: ignore[arg-type]
