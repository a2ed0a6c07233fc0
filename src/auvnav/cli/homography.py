"""``auvnav homography IMG1 IMG2``: the paper's Section II chain on one image pair."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from . import app


def _masks(rects: list[str], shape: tuple[int, ...]):
    """Boolean (H, W) mask, False inside each ``x,y,w,h`` rectangle; None when there is none."""
    if not rects:
        return None
    import numpy as np

    from ..errors import ConfigError

    m = np.ones(shape[:2], dtype=bool)
    for r in rects:
        try:
            x, y, w, h = (int(v) for v in r.split(","))
        except ValueError:
            raise ConfigError(f"--mask {r!r}: expected x,y,w,h in integer pixels") from None
        if w <= 0 or h <= 0 or x < 0 or y < 0 or x >= shape[1] or y >= shape[0]:
            raise ConfigError(f"--mask {r!r}: expected w, h > 0 and x, y inside the {shape[1]}x{shape[0]} image")
        m[y : y + h, x : x + w] = False
    return m


def _refuse_cut(path: Path) -> None:
    """A JPEG or PNG cut short is refused naming it, before OpenCV decodes it grey below the cut (and libjpeg
    prints "Premature end of JPEG file" on stderr)."""
    from ..errors import DataError
    from ..io._files import image_truncation

    if path.is_file():
        cut = image_truncation(path)
        if cut is not None:
            raise DataError(f"{path}: {cut}")


@app.command("homography")
def homography(
    image1: Path = typer.Argument(..., help="first image (any format OpenCV reads)"),
    image2: Path = typer.Argument(..., help="second image"),
    as_json: bool = typer.Option(False, "--json", help="print the result as one JSON object"),
    plot: Path | None = typer.Option(None, "--plot", help="write a PNG of corners, putative and inlier matches"),
    config: Path | None = typer.Option(None, "--config", help="TOML configuration file (\\[vision] section)"),
    set_: list[str] = typer.Option([], "--set", help="override, e.g. --set vision.log_sigma_px=2.0"),
    seed: int | None = typer.Option(None, "--seed", help="RANSAC seed (default: vision.seed)"),
    mask: list[str] = typer.Option(
        [], "--mask", help="x,y,w,h pixel rectangle where no corner is taken (e.g. a burnt-in overlay); repeatable"
    ),
) -> None:
    """Estimate the homography H mapping IMG1 pixels to IMG2 pixels (LoG, Harris, NCC, RANSAC; or invariant).

    The \\[vision] matcher rule chooses the path (auto: the paper's Harris + NCC first, the rotation- and
    scale-invariant path when it declines). Prints H, the number of putative matches and of RANSAC inliers, the
    pipeline time in ms (the registration itself: reading the files and loading the compiled kernels come
    before it) and which path served the pair.
    Exit code 2 with one line when a file is missing or not an image; exit code 1 when no homography is found.
    """
    from ..vision import VisionConfig, read_image, register_images, warm_up_kernels

    if config is not None or set_:
        from ..config import load_config  # gathers every section: only when asked for

        cfg = load_config(config, set_).vision
    else:
        cfg = VisionConfig()
    for path in (image1, image2):
        _refuse_cut(path)
    im1 = read_image(image1)
    im2 = read_image(image2)
    m1, m2 = _masks(mask, im1.shape), _masks(mask, im2.shape)
    warm_up_kernels()  # numba's one-time cache load is not part of the reported registration time
    reg = register_images(im1, im2, cfg, rng=seed, mask1=m1, mask2=m2)
    out = reg.summary()
    if as_json:
        typer.echo(json.dumps(out))
    else:
        if reg:
            H = out["H"]
            assert isinstance(H, list)
            typer.echo("H (image 1 -> image 2 pixels):")
            for row in H:
                typer.echo("  " + "  ".join(f"{v: .6g}" for v in row))
        else:
            typer.echo(f"no homography: {out['reason']}")
        typer.echo(
            f"corners {out['corners'][0]} / {out['corners'][1]}, putative {out['putative']}, "  # type: ignore[index]
            f"inliers {out['inliers']}, {out['ms']:.1f} ms"
        )
        tried = " after " + ", ".join(reg.tried[:-1]) + " declined" if len(reg.tried) > 1 and reg else ""
        typer.echo(f"matcher {cfg.matcher}: {reg.path} path{tried} (polish: {reg.polish})")
    if plot is not None:
        from ..plot.vision import plot_registration

        plot_registration(
            plot,
            im1,
            im2,
            reg.features1.xy,
            reg.features2.xy,
            reg.matches.xy1,
            reg.matches.xy2,
            reg.fit.inliers,
            title=f"{image1.name} -> {image2.name}",
        )
    if not reg:
        raise typer.Exit(1)
