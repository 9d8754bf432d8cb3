"""``epiray simulate``: X-ray images and sequences with exactly known truth."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..io.atomic import write_text_atomic
from ._app import app, console
from .output import check_output_paths

simulate_app = typer.Typer(help="Simulate X-ray images: a calibration plate, a wheel sequence, "
                           "or synthetic flaws on a real series.", no_args_is_help=True)
app.add_typer(simulate_app, name="simulate")
# Flaws are drawn by extent; flaws.json records each one's equivalent diameter too, by which
# `epiray evaluate --min-size` counts them.
_SMALLEST = ("Smallest flaw, mm: its largest extent (a pore's diameter, a shrinkage "
             "cluster's span; its small voids lack far less metal).")


@contextlib.contextmanager
def progress_bar(label: str):
    """A rich progress bar; yields a ``progress(done, total)`` callback.

    Parameters
    ----------
    label : str
        Text before the bar.

    Yields
    ------
    callable
        ``progress(done: int, total: int) -> None``: sets the bar to ``done`` of ``total``.
    """
    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, transient=False) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


def _detector(bits: int, noise_free: bool):
    from ..simulation import Detector

    detector = Detector(bits=bits)
    return detector, not noise_free


@simulate_app.command("plate")
def plate_command(
    out: Path = typer.Option(Path("plate.png"), "-o", "--out", help="Image file (PNG/TIFF)."),
    pitch: float = typer.Option(10.0, help="Hole pitch, mm."),
    hole: float = typer.Option(4.0, help="Hole diameter, mm."),
    thickness: float = typer.Option(5.0, help="Plate thickness, mm."),
    rows: int = typer.Option(15, help="Holes along y."),
    cols: int = typer.Option(19, help="Holes along x."),
    distance: float = typer.Option(500.0, help="Source to plate centre, mm."),
    tilt_deg: tuple[float, float, float] = typer.Option(
        (4.0, -3.0, 10.0), help="Plate rotation wx wy wz, degrees."),
    energy: float | None = typer.Option(None, help="Monochromatic energy, keV "
                                        "(default: the 100 kVp tube spectrum)."),
    bits: int = typer.Option(8, help="Output bits: 8 or 16."),
    seed: int = typer.Option(0, help="Noise seed."),
    noise_free: bool = typer.Option(False, "--noise-free", help="No quantum or read noise."),
    # Annotated options keep plain defaults, so the command also runs as a Python function
    missing: Annotated[float, typer.Option(
        min=0.0, max=1.0, help="Fraction of the holes left out at random.")] = 0.0,
    dust: Annotated[int, typer.Option(
        min=0, help="Number of steel dust spheres on the source-side face.")] = 0,
    dust_size: Annotated[tuple[float, float], typer.Option(
        help="Range of the dust diameters, mm.")] = (0.2, 1.0),
    supersample: Annotated[int, typer.Option(
        min=1, max=8, help="S x S beams per pixel (3 removes the sampling error of the "
        "hole edges).")] = 1,
    marker: Annotated[bool, typer.Option(
        "--marker/--no-marker", help="An L of four larger holes at the centre (the "
        "orientation marker `epiray calibrate` looks for; needs odd rows and cols).")] = False,
    marker_hole: Annotated[float | None, typer.Option(
        help="Marker hole diameter, mm (default: 1.6 x --hole, below the pitch).")] = None,
):
    """Simulate an image of a hole plate through C0001's imaging model; writes a .json beside
    the image with the plate, the pose and the model (the calibration truth)."""
    from ..calibration.plate import DEFAULT_MARKER, PlateSpec
    from ..calibration.synthetic import plate_phantom
    from ..geometry import HyperbolicModel, Pose
    from ..io import write_image
    from ..simulation import Assembly, random_dust, render

    check_output_paths(out, out.with_suffix(".json"))
    big = min(1.6 * hole, 0.5 * (hole + pitch)) if marker_hole is None else marker_hole
    if marker and (rows % 2 == 0 or cols % 2 == 0):
        raise ValueError(f"--marker needs odd --rows and --cols, got {rows} x {cols}")
    rng = np.random.default_rng(seed)
    spec = PlateSpec(pitch, rows, cols, marker=DEFAULT_MARKER if marker else None)
    if rows % 2 and cols % 2:
        plate, _, _ = plate_phantom(spec, hole_diameter=hole, marker_diameter=big,
                                    thickness=thickness, missing=missing, rng=rng)
    else:  # no marker: any grid
        from ..simulation import HolePlate

        plate = HolePlate(pitch, hole, thickness, rows, cols,
                          present=rng.random((rows, cols)) >= missing)
    particles = random_dust(plate, dust, rng, tuple(dust_size))
    phantom = Assembly([plate, particles]) if dust else plate
    pose = Pose.from_manipulator(0.0, 0.0, distance, *np.deg2rad(tilt_deg))
    model = HyperbolicModel.c0001()
    detector, noise = _detector(bits, noise_free)
    image = render(model, phantom, pose, detector=detector, energy_kev=energy, seed=seed,
                   noise=noise, supersample=supersample)
    write_image(out, image)  # atomic itself
    truth = {"plate": {"pitch_mm": pitch, "hole_diameter_mm": hole, "thickness_mm": thickness,
                       "rows": rows, "cols": cols, "margin_mm": plate.margin_mm,
                       "marker": [list(m) for m in spec.marker] if marker else None,
                       "marker_diameter_mm": big if marker else None},
             "pose": pose.as_matrix().tolist(), "manipulator": pose.to_manipulator().tolist(),
             "model": model.to_dict(), "image": out.name, "supersample": supersample,
             "hole_centres_mm": plate.hole_centres().tolist(),
             "hole_present": plate.present.ravel().tolist(),
             "hole_diameters_mm": plate.hole_diameters_mm.ravel().tolist(),
             "dust": {"centres_mm": particles.centres.tolist(),
                      "diameters_mm": particles.diameters_mm.tolist(),
                      "material": particles.material.name,
                      "pixels": (model.project(particles.centres, pose, on_invalid="nan")
                                 .tolist() if dust else [])}}
    sidecar = out.with_suffix(".json")
    write_text_atomic(sidecar, json.dumps(truth, indent=1))
    console.print(f"wrote {out} ({image.shape[1]} x {image.shape[0]}, {image.dtype}) "
                  f"and {sidecar}")


@simulate_app.command("wheel")
def wheel_command(
    out: Path = typer.Option(Path("sim_wheel"), "-o", "--out", help="Series folder to create."),
    frames: int = typer.Option(12, help="Number of frames."),
    step_deg: float = typer.Option(5.0, help="Rotation between frames, degrees (C0001: ~5)."),
    flaws: int = typer.Option(6, help="Number of random flaws inside the metal."),
    seed: int = typer.Option(0, help="Seed of the flaws and the noise."),
    size_min: float = typer.Option(1.0, help=_SMALLEST),
    size_max: float = typer.Option(8.0, help="Largest flaw, mm."),
    shrinkage: float = typer.Option(0.25, help="Fraction of flaws that are shrinkage clusters."),
    name: str = typer.Option("S0001", help="Series name (images NAME_0001.png ...)."),
    bits: int = typer.Option(8, help="Output bits: 8 or 16."),
    overwrite: bool = typer.Option(False, help="Replace an existing series folder."),
):
    """Simulate a wheel rotating in steps (as in C0001) into a GDXray-layout folder."""
    from ..simulation import Detector, simulate_wheel_sequence

    with progress_bar("rendering") as progress:
        sim = simulate_wheel_sequence(out, n_frames=frames, step_deg=step_deg, n_flaws=flaws,
                                      seed=seed, size_mm=(size_min, size_max),
                                      shrinkage_fraction=shrinkage, name=name,
                                      detector=Detector(bits=bits), overwrite=overwrite,
                                      progress=progress)
    n_boxes = sum(len(b) for b in sim.boxes.values())
    console.print(f"wrote {sim.path}: {frames} frames, {len(sim.flaws)} flaws, "
                  f"{n_boxes} ground-truth boxes")


@simulate_app.command("superimpose")
def superimpose_command(
    series: Path = typer.Argument(..., help="Real GDXray series folder (e.g. C0001)."),
    out: Path = typer.Option(..., "-o", "--out", help="Series folder to create."),
    flaws: int = typer.Option(5, help="Number of synthetic flaws."),
    seed: int = typer.Option(0, help="Seed of the flaws."),
    size_min: float = typer.Option(2.0, help=_SMALLEST),
    size_max: float = typer.Option(6.0, help="Largest flaw, mm."),
    gamma: float = typer.Option(0.5, help="Camera gamma assumed to linearise the grey scale."),
    energy: float | None = typer.Option(None, help="Effective energy, keV (default: the "
                                        "effective mu of the 100 kVp spectrum at 20 mm Al)."),
    blur: float | None = typer.Option(None, min=0.0, help="Blur the flaws by the system's "
                                      "unsharpness (Gaussian sigma, px), as the real ones "
                                      "are; default the simulated system's (1.5 px), 0: "
                                      "sharp."),
    overwrite: bool = typer.Option(False, help="Replace an existing series folder."),
):
    """Add synthetic 3-D flaws to a real series, consistently in every view."""
    from ..simulation import Detector, superimpose_flaws

    if blur is None:  # sharp flaws stand out more than any real flaw of their size
        blur = Detector().intensifier_sigma_px
    with progress_bar("superimposing") as progress:
        sim = superimpose_flaws(series, out, n_flaws=flaws, seed=seed,
                                size_mm=(size_min, size_max), gamma=gamma, energy_kev=energy,
                                blur_px=blur, overwrite=overwrite, progress=progress)
    n_boxes = sum(len(b) for b in sim.boxes.values())
    console.print(f"wrote {sim.path}: {len(sim.flaws)} synthetic flaws, {n_boxes} new boxes "
                  "(ground truth = original + synthetic)")


@simulate_app.command("compare")
def compare_command(
    series: Path = typer.Argument(..., help="Real GDXray series folder (e.g. C0001)."),
    frame: int = typer.Option(1, help="Frame to compare."),
    out: Path = typer.Option(Path("real_vs_simulated.png"), "-o", "--out", help="PNG file."),
    seed: int = typer.Option(0, help="Noise seed."),
):
    """Write a real frame and the simulated wheel in the same pose side by side."""
    from ..io import load_gdxray, write_image
    from ..simulation import Wheel, render

    check_output_paths(out)
    real = load_gdxray(series)
    image = real.image(frame)
    simulated = render(real.model, Wheel(), real.pose(frame), real.image_size, seed=seed)
    if image.dtype != np.uint8:
        image = (image // 257).astype(np.uint8)
    gap = np.full((image.shape[0], 8), 255, dtype=np.uint8)
    write_image(out, np.hstack([image, gap, simulated]))
    console.print(f"wrote {out}: {real.name} frame {frame} (left) and the simulation (right)")
