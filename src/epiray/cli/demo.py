"""``epiray demo``: the main job on built-in defaults, from simulation to inspection report.

The demo calls the same command functions a user would, so it also exercises them.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from ._app import app, console


@app.command("demo")
def demo_command(
    out: Path = typer.Option(Path("demo-output"), "--out", help="Folder for everything made."),
    gdxray: Path | None = typer.Option(
        None, "--gdxray", help="Folder holding GDXray series (with C0001/): adds the real "
        "seed experiment and its table."),
):
    """Simulate a plate and a wheel sequence, calibrate, draw the seed figure, inspect."""
    from . import calibrate as calibrate_cli
    from . import epipolar as epipolar_cli
    from . import simulate as simulate_cli

    out.mkdir(parents=True, exist_ok=True)
    steps = [
        ("simulate a 12-frame wheel sequence with 6 flaws",
         lambda: simulate_cli.wheel_command(out=out / "sim_wheel", frames=12, step_deg=5.0,
                                            flaws=6, seed=0, size_min=2.0, size_max=8.0,
                                            shrinkage=0.25, name="S0001", bits=8,
                                            overwrite=True)),
        ("simulate a calibration plate",
         lambda: simulate_cli.plate_command(out=out / "plate.png", pitch=12.0, hole=4.0,
                                            thickness=5.0, rows=21, cols=29, distance=800.0,
                                            tilt_deg=(1.5, -1.0, 3.0), energy=None, bits=8,
                                            seed=0, noise_free=False)),
        ("calibrate the hyperbolic model from the plate",
         lambda: calibrate_cli.calibrate(
             plate_image=out / "plate.png", pitch=12.0, output=out / "calib.json",
             model="hyperbolic", source_distance=883.82366, plate_distance=800.0,
             plate_angle=None, rows=21, cols=29, no_marker=True, polarity="auto",
             report=out / "calib.html", gdxray=None)),
        ("seed figure on the built-in example system",
         lambda: epipolar_cli.epipolar_command(series=None, frames=(3, 5), points=None,
                                               output=out / "epipolar_example.png")),
        ("seed figure on the simulated sequence",
         lambda: epipolar_cli.epipolar_command(series=out / "sim_wheel" , frames=(3, 5),
                                               points=None,
                                               output=out / "epipolar_simulated.png")),
    ]
    if gdxray is not None:
        real = gdxray / "C0001"
        steps += [
            ("seed figure on GDXray C0001, frames 3 and 5",
             lambda: epipolar_cli.epipolar_command(series=real, frames=(3, 5), points=None,
                                                   output=out / "epipolar_c0001.png")),
            ("epipolar errors of C0001's ground truth",
             lambda: epipolar_cli.epipolar_table_command(series=real, gap=[1, 2])),
        ]
    start = time.perf_counter()
    for number, (label, run) in enumerate(steps, start=1):
        console.rule(f"[{number}/{len(steps)}] {label}")
        began = time.perf_counter()
        run()
        console.print(f"[dim]{time.perf_counter() - began:.1f} s[/dim]")
    console.rule(f"demo done in {time.perf_counter() - start:.1f} s: results in {out}/")
