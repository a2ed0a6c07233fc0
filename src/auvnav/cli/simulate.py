"""``auvnav simulate``: write a simulated mission bundle (with its world map) from the pool or survey scenario."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command("simulate")
def simulate_cmd(
    out: Path = typer.Option(
        ..., "--out", "-o", help="bundle folder to create (new or empty; --overwrite replaces an earlier auvnav one)"
    ),
    scenario: str = typer.Option("pool", "--scenario", help="pool or survey"),
    duration: float | None = typer.Option(None, "--duration", help="mission length, s (default: config, 300)"),
    seed: int = typer.Option(0, "--seed", help="random seed (same seed, same bundle)"),
    imu_grade: str | None = typer.Option(None, "--imu-grade", help="mems, tactical or navigation"),
    pattern: str | None = typer.Option(None, "--pattern", help="lawnmower, loops or figure8"),
    camera_fps: float | None = typer.Option(None, "--camera-fps", help="camera frame rate, frames/s"),
    no_camera: bool = typer.Option(False, "--no-camera", help="simulate no camera"),
    no_sonar: bool = typer.Option(False, "--no-sonar", help="simulate no imaging sonar"),
    config: Path | None = typer.Option(
        None, "--config", help="configuration TOML (its sim section is used; see auvnav config dump)"
    ),
    set_: list[str] = typer.Option([], "--set", help="override, e.g. --set sim.dvl.sigma_m_s=0.01 (repeatable)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an earlier auvnav bundle at --out"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar or summary"),
) -> None:
    """Simulate a mission with exact truth: IMU, DVL, depth, compass, MRU, altimeter, imaging sonar, camera."""
    import json

    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from ..config import load_config
    from ..io import BundleWriter
    from ..outputs import check_output_dir
    from ..sim import make_sim_config, simulate
    from ._progress import progress_bar

    check_output_dir(out, kind="bundle", inputs=(config,), overwrite=overwrite)
    overrides = list(set_)
    cli = {
        "scenario": scenario,
        "duration_s": duration,
        "imu.grade": imu_grade,
        "trajectory.pattern": pattern,
        "camera.fps": camera_fps,
        "camera.enabled": False if no_camera else None,
        "sonar.enabled": False if no_sonar else None,
    }
    base = load_config(config, overrides).sim.model_dump()
    for key, value in cli.items():
        if value is None:
            continue
        d = base
        *parents, last = key.split(".")
        for p in parents:
            d = d[p]
        d[last] = value
    cfg = make_sim_config(base)
    with (
        progress_bar(
            TextColumn("{task.description:<10}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            quiet=quiet,
        ) as bar,
        BundleWriter(out, overwrite=overwrite, command="auvnav simulate", inputs=(config,)) as w,
    ):
        task = bar.add_task("simulate", total=1.0)
        res = simulate(
            cfg,
            seed=seed,
            progress=lambda stage, f: bar.update(task, completed=f, description=stage),
            camera_dir=w.camera_dir,
        )
        bar.update(task, description="writing")
        w.write_all(res.bundle)
        root = w.camera_dir.parent
        res.world.save(root / "world.npz")
        info: dict = {"seed": seed, "timings_s": res.timings, "cpu_s": res.cpu_timings}
        e = res.imu_errors
        if e is not None:  # the realised IMU errors, for checking a filter's bias and scale estimates
            info["imu_errors"] = {
                "gyro_bias_b_start_rad_s": e.gyro_bias_b[0].tolist(),
                "gyro_bias_b_end_rad_s": e.gyro_bias_b[-1].tolist(),
                "accel_bias_b_start_m_s2": e.accel_bias_b[0].tolist(),
                "accel_bias_b_end_m_s2": e.accel_bias_b[-1].tolist(),
                "gyro_scale": e.gyro_scale.tolist(),
                "accel_scale": e.accel_scale.tolist(),
            }
        info["config"] = {"sim": cfg.model_dump(mode="json")}
        (root / "simulation.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    if not quiet:
        total = sum(res.timings.values())
        parts = ", ".join(f"{k} {v:.1f} s" for k, v in res.timings.items())
        n = {k: len(v) for k, v in res.bundle.streams().items()}
        typer.echo(f"simulated {cfg.scenario} {cfg.duration_s:g} s (seed {seed}): {parts} (total {total:.1f} s)")
        typer.echo("streams: " + ", ".join(f"{k} {v}" for k, v in n.items()))
        typer.echo(f"bundle: {out}  (world map: {out / 'world.png'})")
