"""Speed of the X-ray simulator: one 768 x 572 frame of the wheel and of the hole plate.

Prints the median of several runs of each stage and the ratio to the 1 s target. With gvxr
installed, also times gVirtualXray (an independent, GPU/OpenGL mesh renderer, here on Mesa's
software EGL) on a 768 x 572 box-with-void scene as a reference.

Run: ``.venv/bin/python benchmarks/simulation.py``
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
import time

import numpy as np

from epiray import HyperbolicModel, Pose
from epiray.simulation import (
    Assembly,
    Detector,
    FlawedPhantom,
    HolePlate,
    Wheel,
    default_spectrum,
    detect,
    random_dust,
    random_flaws,
    render,
    rotation_poses,
    transmission,
)
from epiray.simulation.render import pixel_grid
from timing import median_time

REPEATS = 7


def gvxr_reference() -> float | None:
    if importlib.util.find_spec("gvxrPython3") is None:
        return None
    script = textwrap.dedent("""
        import time
        import numpy as np
        from gvxrPython3 import gvxr
        gvxr.createWindow(-1, 0, "EGL")
        gvxr.setSourcePosition(0.0, 0.0, 0.0, "mm"); gvxr.usePointSource()
        gvxr.setMonoChromatic(60, "keV", 1000)
        gvxr.setDetectorPosition(0.0, 0.0, 1000.0, "mm"); gvxr.setDetectorUpVector(0, -1, 0)
        gvxr.setDetectorNumberOfPixels(768, 572); gvxr.setDetectorPixelSize(0.5, 0.5, "mm")
        gvxr.makeCuboid("box", 150.0, 120.0, 20.0, "mm")
        gvxr.translateNode("box", 0.0, 0.0, 500.0, "mm")
        gvxr.makeSphere("void", 200, 200, 8.0, "mm")
        gvxr.translateNode("void", 5.0, 5.0, 500.0, "mm")
        gvxr.addPolygonMeshAsOuterSurface("box"); gvxr.setElement("box", "Al")
        gvxr.addPolygonMeshAsInnerSurface("void"); gvxr.setElement("void", "N")
        gvxr.setDensity("void", 1e-9, "g/cm3")
        gvxr.computeXRayImage()
        times = []
        for _ in range(5):
            t = time.perf_counter(); np.array(gvxr.computeXRayImage())
            times.append(time.perf_counter() - t)
        print("GVXR", np.median(times))
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300)
    for line in run.stdout.splitlines():
        if line.startswith("GVXR"):
            return float(line.split()[1])
    return None


def centroid_convergence(model, plate, pose) -> None:
    """Noise-free hole centroids (C0001 detector chain, epiray's detector) against the
    projected true centres, for s x s beams per pixel."""
    from epiray.calibration import detect_holes

    truth = model.project(plate.hole_centres(), pose, on_invalid="nan")
    truth = truth[np.isfinite(truth).all(axis=1)]
    print("noise-free centroid error of a 21 x 29 plate frame (C0001 model and detector; "
          "detect_holes vs projected centres):")
    for s in (1, 2, 3, 4):
        start = time.perf_counter()
        image = render(model, plate, pose, detector=Detector(bits=16), noise=False,
                       supersample=s)
        seconds = time.perf_counter() - start
        found = detect_holes(image).centroids
        gap = np.linalg.norm(found[:, None] - truth[None], axis=2).min(axis=1)
        print(f"  supersample {s}: {len(found)} holes, rms {np.sqrt(np.mean(gap ** 2)):.4f} px, "
              f"max {gap.max():.4f} px   (render {seconds:.2f} s)")


def main() -> None:
    model = HyperbolicModel.c0001()
    pose = rotation_poses(1)[0]
    wheel = Wheel()
    flaws = random_flaws(wheel, 10, np.random.default_rng(0), model=model, poses=[pose])
    flawed = FlawedPhantom(wheel, [v for f in flaws for v in f.voids])
    plate = HolePlate(10.0, 4.0, 5.0, 15, 19)
    plate_pose = Pose.from_manipulator(0.0, 0.0, 500.0, 0.07, -0.05, 0.17)
    cal_plate = HolePlate(12.0, 4.0, 2.0, 21, 29)
    cal_pose = Pose.from_manipulator(3.0, -2.0, 800.0, 0.03, -0.02, 0.05)
    rng = np.random.default_rng(0)
    diameters = np.full((21, 29), 4.0)
    diameters[10, 14:17] = diameters[11, 14] = 6.5
    marked = HolePlate(12.0, 4.0, 2.0, 21, 29, present=(rng.random((21, 29)) > 0.1)
                       | (diameters > 4), hole_diameters_mm=diameters)
    dusty = Assembly([marked, random_dust(marked, 20, rng, (0.5, 2.0))])
    pixels = pixel_grid((768, 572))
    origin, directions = model.backproject(pixels, pose)
    lengths = wheel.path_lengths(origin, directions).reshape(572, 768)
    spectrum = default_spectrum()
    t_map = transmission(lengths, wheel.material, spectrum)

    rows = [
        ("beams of 439k pixels (backproject)", lambda: model.backproject(pixels, pose)),
        ("wheel path lengths", lambda: wheel.path_lengths(origin, directions)),
        ("10 flaws' chords", lambda: flawed.void_lengths(origin, directions)),
        ("polychromatic transmission", lambda: transmission(lengths, wheel.material, spectrum)),
        ("detector chain", lambda: detect(t_map, Detector(), focal_sigma_px=0.6,
                                          rng=np.random.default_rng(0))),
        ("wheel frame, render()", lambda: render(model, wheel, pose, seed=0)),
        ("wheel + 10 flaws, render()", lambda: render(model, flawed, pose, seed=0)),
        ("plate 15 x 19 holes, render()", lambda: render(model, plate, plate_pose, seed=0)),
        ("calibration plate 21 x 29, render()", lambda: render(model, cal_plate, cal_pose,
                                                              seed=0)),
        ("  same, supersample=3", lambda: render(model, cal_plate, cal_pose, seed=0,
                                                 supersample=3)),
        ("  + marker, 10 % missing, 20 dust, s=3", lambda: render(model, dusty, cal_pose,
                                                                  seed=0, supersample=3)),
    ]
    print(f"epiray simulator, 768 x 572 frame, median of {REPEATS} runs")
    for label, function in rows:
        seconds = median_time(function, REPEATS, warmup=True)
        print(f"  {label:36s} {seconds * 1000:8.1f} ms   ({seconds / 1.0:5.2f} x the 1 s target)")
    centroid_convergence(model, cal_plate, cal_pose)
    reference = gvxr_reference()
    if reference is None:
        print("  gVirtualXray reference: gvxr not installed (skipped)")
    else:
        ours = median_time(lambda: render(model, flawed, pose, seed=0), 3, warmup=True)
        print(f"  gVirtualXray box + sphere, 768 x 572 (Mesa EGL): {reference * 1000:8.1f} ms;"
              f" epiray wheel + flaws / gvxr = {ours / reference:.2f}")


if __name__ == "__main__":
    main()
