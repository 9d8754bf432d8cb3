"""``epiray demo``: the main job on built-in defaults, from simulation to inspection report.

Each step is an ordinary ``epiray`` command line, run in this process, so the demo shows
exactly what a user would type and exercises the same code.
"""

from __future__ import annotations

import shlex
import time
from pathlib import Path

import typer

from ._app import app, console


def demo_steps(out: Path, gdxray: Path | None) -> list[tuple[str, list[str]]]:
    """The demo's steps: (title, command-line arguments of ``epiray``).

    Parameters
    ----------
    out : Path
        Folder for everything the steps write.
    gdxray : Path, optional
        Folder holding GDXray's C0001/; None: the simulated steps only.

    Returns
    -------
    list of (str, list of str)
        In the order they run.
    """
    sim, plate = out / "sim_wheel", out / "plate.png"
    steps = [
        # Half a turn in 5-degree steps: every view has a symmetric copy of the 5-spoke
        # wheel within 2.5 degrees of a 72-degree step, its flaw-free reference.
        ("simulate a 36-frame wheel sequence (5-degree steps) with 6 flaws of 2-8 mm",
         ["simulate", "wheel", "--out", sim, "--frames", "36", "--step-deg", "5", "--flaws",
          "6", "--seed", "0", "--size-min", "2", "--size-max", "8", "--overwrite"]),
        ("simulate a calibration plate: L marker, 5 % of holes missing, dust",
         ["simulate", "plate", "-o", plate, "--pitch", "12", "--rows", "21", "--cols", "29",
          "--thickness", "2", "--distance", "800", "--tilt-deg", "1.5", "-1.0", "3.0",
          "--marker", "--missing", "0.05", "--dust", "4", "--supersample", "3",
          "--seed", "0"]),
        ("calibrate the hyperbolic model from the plate",
         ["calibrate", plate, "--pitch", "12", "--rows", "21", "--cols", "29",
          "--plate-distance", "800", "-o", out / "calib.json", "--report", out / "calib.html"]),
        ("seed figure on the built-in example system",
         ["epipolar", "--frames", "3", "5", "-o", out / "epipolar_example.png"]),
        ("seed figure on the simulated sequence",
         ["epipolar", sim, "--frames", "3", "4", "-o", out / "epipolar_simulated.png"]),
        ("inspect the simulated sequence",
         ["inspect", sim, "-o", out / "results_simulated.json",
          "--report", out / "inspection_simulated.html"]),
        ("evaluate against the simulation's truth",
         ["evaluate", out / "results_simulated.json", sim]),
    ]
    if gdxray is not None:
        real = gdxray / "C0001"
        steps += [
            ("seed figure on GDXray C0001, frames 3 and 5",
             ["epipolar", real, "--frames", "3", "5", "-o", out / "epipolar_c0001.png"]),
            ("epipolar errors of C0001's ground truth",
             ["epipolar-table", real, "--gap", "1", "--gap", "2"]),
            ("inspect C0001",
             ["inspect", real, "-o", out / "results_c0001.json",
              "--report", out / "inspection_c0001.html"]),
            ("evaluate against C0001's ground truth",
             ["evaluate", out / "results_c0001.json", real]),
        ]
    return [(title, [str(a) for a in args]) for title, args in steps]


@app.command("demo")
def demo_command(
    out: Path = typer.Option(Path("demo-output"), "--out", help="Folder for everything made."),
    gdxray: Path | None = typer.Option(
        None, "--gdxray", help="Folder holding GDXray series (with C0001/): adds the seed "
        "experiment, its table and the inspection on the real wheel."),
):
    """Simulate a wheel sequence and a plate, calibrate, draw the seed figure, inspect."""
    if gdxray is not None and not (gdxray / "C0001").is_dir():
        raise ValueError(f"{gdxray}: no C0001/ series in this folder")
    out.mkdir(parents=True, exist_ok=True)
    steps = demo_steps(out, gdxray)
    start = time.perf_counter()
    for number, (title, args) in enumerate(steps, start=1):
        console.rule(f"[{number}/{len(steps)}] {title}")
        console.print(f"[dim]$ epiray {shlex.join(args)}[/dim]", highlight=False)
        began = time.perf_counter()
        app(args, standalone_mode=False)
        console.print(f"[dim]{time.perf_counter() - began:.1f} s[/dim]")
    console.rule(f"demo done in {time.perf_counter() - start:.1f} s: results in {out}/")
