"""Geometry benchmarks: projection, back-projection and epipolar distances.

Prints per-call times (best of several runs) and ratios against OpenCV doing comparable work:
``cv2.projectPoints`` with a 5-coefficient radial/tangential distortion for projection,
``cv2.undistortPoints`` (iterative) for back-projection.

    .venv/bin/python benchmarks/geometry.py
"""

from __future__ import annotations

import cv2
import numpy as np

from epiray import HyperbolicModel, epipolar_distances
from epiray.geometry.example_system import example_pose
from timing import best_time


def main() -> None:
    rng = np.random.default_rng(0)
    model = HyperbolicModel.c0001()
    pose = example_pose(5)
    n = 1_000_000
    points = np.column_stack([rng.uniform(-150, 150, n), rng.uniform(-220, 40, n),
                              rng.uniform(-60, 20, n)])
    pixels = rng.uniform([0, 0], [767, 571], (n, 2))

    ours = best_time(lambda: model.project(points, pose, on_invalid="nan"))
    k = np.array([[1800.0, 0, 384], [0, 1850.0, 286], [0, 0, 1]])
    dist = np.array([-0.25, 0.08, 0.001, -0.0005, 0.01])
    rvec = cv2.Rodrigues(pose.rotation)[0]
    tvec = pose.translation.copy()
    points32 = points.reshape(-1, 1, 3)
    theirs = best_time(lambda: cv2.projectPoints(points32, rvec, tvec, k, dist))
    print(f"project {n:,} points, hyperbolic model : {ours * 1e3:8.1f} ms "
          f"({ours / n * 1e9:6.1f} ns/point)")
    print(f"cv2.projectPoints, radial+tangential  : {theirs * 1e3:8.1f} ms "
          f"({theirs / n * 1e9:6.1f} ns/point)")
    print(f"  ratio epiray / OpenCV               : {ours / theirs:8.2f}x   (target <= 1.5x)")

    ours = best_time(lambda: model.backproject(pixels, pose), repeats=5)
    theirs = best_time(lambda: cv2.undistortPoints(pixels.reshape(-1, 1, 2), k, dist),
                       repeats=3)
    print(f"backproject {n:,} pixels (closed form): {ours * 1e3:8.1f} ms")
    print(f"cv2.undistortPoints (iterative)       : {theirs * 1e3:8.1f} ms")
    print(f"  ratio epiray / OpenCV               : {ours / theirs:8.2f}x")

    pose_a, pose_b = example_pose(3), example_pose(5)
    x_a = rng.uniform([0, 0], [767, 571], (1000, 2))
    x_b = rng.uniform([0, 0], [767, 571], (1000, 2))
    for depth_range, label in ((None, "whole beam"), ((350.0, 750.0), "casting depth")):
        elapsed = best_time(lambda dr=depth_range: epipolar_distances(model, pose_a, pose_b,
                                                                       x_a, x_b, dr), repeats=9)
        d = epipolar_distances(model, pose_a, pose_b, x_a, x_b, depth_range)
        print(f"epipolar_distances 1000 x 1000, {label:13s}: {elapsed * 1e3:6.1f} ms "
              f"({(d < 11).mean() * 100:.1f} % of pairs refined; target < 50 ms)")


if __name__ == "__main__":
    main()
