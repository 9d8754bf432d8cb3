"""Plate calibration: speed on a ~300-hole image, and a comparison with cv2.findCirclesGrid.

Run: .venv/bin/python benchmarks/calibration.py
Prints the time per stage (median of repeated runs), then for each test image whether
epiray and OpenCV's findCirclesGrid find the grid, how many holes, and the RMS error of the
centres against the simulator's truth.
"""

from __future__ import annotations

import cv2
import numpy as np

from epiray import HyperbolicModel, Pose
from epiray.calibration import PlateSpec, calibrate_plate, detect_holes, grow_grid
from epiray.calibration.synthetic import synthetic_plate_image
from timing import median_time

TRUTH = HyperbolicModel.c0001()
POSE = Pose.from_manipulator(3.0, -2.0, 800.0, 0.03, -0.02, 0.05)


def speed():
    spec = PlateSpec(12.0, 21, 29)
    image = synthetic_plate_image(TRUTH, POSE, spec, missing=0.1, dust=6, seed=3).image
    holes = detect_holes(image)
    t_detect = median_time(lambda: detect_holes(image))
    t_index = median_time(lambda: grow_grid(holes.centroids))
    t_total = median_time(lambda: calibrate_plate(image, spec, plate_distance=800.0))
    cal = calibrate_plate(image, spec, plate_distance=800.0)
    print(f"speed, {len(cal.holes)} holes in a 768x572 image (median of 7):")
    print(f"  detection {1e3 * t_detect:7.1f} ms")
    print(f"  indexing  {1e3 * t_index:7.1f} ms")
    print(f"  fits (hyperbolic + cubic + linear) {1e3 * (t_total - t_detect - t_index):7.1f} ms")
    print(f"  total     {1e3 * t_total:7.1f} ms   (budget 1000 ms)")
    inverted = 255 - image
    t_cv = median_time(lambda: cv2.findCirclesGrid(inverted, (29, 21),
                                                   flags=cv2.CALIB_CB_SYMMETRIC_GRID), 3)
    print(f"  cv2.findCirclesGrid on the same image {1e3 * t_cv:7.1f} ms "
          f"(ratio epiray total / OpenCV {t_total / t_cv:.2f})")


def tuned_blob_detector():
    """OpenCV's blob detector opened up for small, slightly elliptical holes."""
    params = cv2.SimpleBlobDetector_Params()
    params.minArea, params.maxArea = 10, 2000
    params.filterByInertia = params.filterByConvexity = params.filterByCircularity = False
    params.minThreshold, params.maxThreshold, params.thresholdStep = 10, 250, 5
    return cv2.SimpleBlobDetector_create(params)


def opencv(image, spec, truth, detector=None):
    kwargs = {} if detector is None else {"blobDetector": detector}
    found, centres = cv2.findCirclesGrid(255 - image, (spec.cols, spec.rows),
                                         flags=cv2.CALIB_CB_SYMMETRIC_GRID, **kwargs)
    if not found:
        return "fails (no full grid)"
    return f"{len(centres):3d} holes, {centre_error(centres.reshape(-1, 2), truth):.3f} px"


def centre_error(found, truth):
    d = np.linalg.norm(found[:, None] - truth[None], axis=2)
    return float(np.sqrt(np.mean(d.min(axis=1) ** 2)))


def compare():
    cases = [
        ("small plate, all inside FOV", PlateSpec(12.0, 11, 15), POSE, 0.0, 0),
        ("same, 10 % holes missing", PlateSpec(12.0, 11, 15), POSE, 0.1, 0),
        ("same, 6 dust specks", PlateSpec(12.0, 11, 15), POSE, 0.0, 6),
        ("large plate cut by the FOV rim", PlateSpec(12.0, 21, 29), POSE, 0.0, 0),
        ("large plate, rim + missing + dust", PlateSpec(12.0, 21, 29), POSE, 0.1, 6),
        ("small plate tilted 25 deg", PlateSpec(12.0, 11, 15),
         Pose.from_manipulator(0, 0, 780.0, 0.44, 0.0, 0.1), 0.0, 0),
    ]
    print("\nepiray vs cv2.findCirclesGrid (OpenCV given the inverted image: dark blobs)")
    print("  (RMS distance of the returned centres to the nearest true hole centre)")
    print(f"  {'case':34s} {'epiray':>22s} {'OpenCV default':>22s} {'OpenCV tuned blobs':>22s}")
    for name, spec, pose, missing, dust in cases:
        sim = synthetic_plate_image(TRUTH, pose, spec, missing=missing, dust=dust, seed=4)
        truth = TRUTH.project(spec.plate_points(sim.present), pose, on_invalid="nan")
        truth = truth[np.isfinite(truth).all(axis=1)]
        try:
            cal = calibrate_plate(sim.image, spec, plate_distance=pose.translation[2])
            ours = (f"{len(cal.holes):3d} holes, "
                    f"{centre_error(cal.holes.pixel, truth):.3f} px")
        except ValueError as error:
            ours = f"fails ({str(error)[:30]})"
        theirs = opencv(sim.image, spec, truth)
        tuned = opencv(sim.image, spec, truth, tuned_blob_detector())
        print(f"  {name:34s} {ours:>22s} {theirs:>22s} {tuned:>22s}")


if __name__ == "__main__":
    speed()
    compare()
