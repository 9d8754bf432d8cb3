"""Epipolar curves and distances against brute force; linear parts against OpenCV."""

import cv2
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from epiray import (
    CubicModel,
    HyperbolicModel,
    epipolar_curve,
    epipolar_distances,
    epipolar_lines,
    fundamental_matrix,
    point_line_distances,
)
from epiray.geometry.example_system import example_points, example_pose

SIZE = (768, 572)
HYPERBOLIC = HyperbolicModel.c0001()
MODELS = {
    "hyperbolic": HYPERBOLIC,
    "linear": HYPERBOLIC.linearized(image_size=SIZE),
    "cubic": CubicModel.fit_to_model(HYPERBOLIC, SIZE),
}


def brute_force_distance(model, pose_a, pose_b, x_a, x_b, near, far):
    """Dense sampling of the beam, then a bounded scalar minimisation: an independent path."""
    origin, direction = model.backproject(x_a[None], pose_a)

    def distance(depth):
        pixel = model.project(origin + depth * direction, pose_b, on_invalid="nan")[0]
        return np.hypot(*(pixel - x_b)) if np.isfinite(pixel).all() else 1e9

    depths = np.linspace(near, far, 4001)
    samples = model.project(origin + depths[:, None] * direction, pose_b, on_invalid="nan")
    values = np.nan_to_num(np.linalg.norm(samples - x_b, axis=1), nan=1e9)
    k = int(np.argmin(values))
    lo, hi = depths[max(k - 1, 0)], depths[min(k + 1, len(depths) - 1)]
    best = minimize_scalar(distance, bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-9})
    return min(best.fun, values[k])


@pytest.mark.parametrize("name", sorted(MODELS))
def test_distances_are_exact_against_brute_force(name):
    model = MODELS[name]
    rng = np.random.default_rng(10)
    pose_a, pose_b = example_pose(3), example_pose(5)
    x_a = rng.uniform([20, 20], [748, 552], (30, 2))
    x_b = rng.uniform([0, 0], [767, 571], (400, 2))
    near, far = 350.0, 750.0
    d = epipolar_distances(model, pose_a, pose_b, x_a, x_b, (near, far))
    rows, cols = np.nonzero(d < 10.0)
    assert rows.size > 20
    for i, j in list(zip(rows, cols, strict=True))[:60]:
        expected = brute_force_distance(model, pose_a, pose_b, x_a[i], x_b[j], near, far)
        assert abs(d[i, j] - expected) < 1e-3, (i, j, d[i, j], expected)


def test_true_correspondences_lie_on_the_curve():
    points = example_points()
    for gap in (1, 2, 4):
        pose_a, pose_b = example_pose(3), example_pose(3 + gap)
        x_a, x_b = HYPERBOLIC.project(points, pose_a), HYPERBOLIC.project(points, pose_b)
        d = epipolar_distances(HYPERBOLIC, pose_a, pose_b, x_a, x_b)
        assert np.abs(np.diag(d)).max() < 1e-6
        # and other points are not on it
        off = d[~np.eye(len(points), dtype=bool)]
        assert np.median(off) > 5.0


def test_depth_range_clips_the_curve_to_the_casting():
    pose_a, pose_b = example_pose(3), example_pose(5)
    point = example_points()[:1]
    x_a, x_b = HYPERBOLIC.project(point, pose_a), HYPERBOLIC.project(point, pose_b)
    origin, direction = HYPERBOLIC.backproject(x_a, pose_a)
    depth = float(np.linalg.norm(point - origin))
    inside = epipolar_distances(HYPERBOLIC, pose_a, pose_b, x_a, x_b, (depth - 50, depth + 50))
    beyond = epipolar_distances(HYPERBOLIC, pose_a, pose_b, x_a, x_b, (depth + 50, depth + 150))
    assert inside[0, 0] < 1e-6
    # The distance to the clipped arc is the distance to its nearest end.
    end = HYPERBOLIC.project(origin + (depth + 50) * direction, pose_b)
    np.testing.assert_allclose(beyond[0, 0], np.linalg.norm(end - x_b), atol=1e-6)


def test_curve_polyline_passes_through_the_match():
    pose_a, pose_b = example_pose(2), example_pose(4)
    points = example_points()
    x_a, x_b = HYPERBOLIC.project(points, pose_a), HYPERBOLIC.project(points, pose_b)
    curves = epipolar_curve(HYPERBOLIC, pose_a, pose_b, x_a, (300.0, 800.0), n=2001)
    assert curves.shape == (len(points), 2001, 2)
    gaps = np.linalg.norm(curves - x_b[:, None, :], axis=2).min(axis=1)
    assert gaps.max() < 0.2  # sample spacing ~0.3 px
    whole = epipolar_curve(HYPERBOLIC, pose_a, pose_b, x_a[0])
    assert whole.shape == (100, 2) and np.isfinite(whole).all()


def test_linear_model_distances_equal_point_line_distances():
    linear = MODELS["linear"]
    pose_a, pose_b = example_pose(3), example_pose(6)
    rng = np.random.default_rng(11)
    x_a = rng.uniform(100, 500, (40, 2))
    f = fundamental_matrix(linear.projection_matrix(pose_a), linear.projection_matrix(pose_b))
    lines = epipolar_lines(f, x_a)
    # Candidates: a point of each beam (positive depth) moved off the line by a known offset.
    origin, direction = linear.backproject(x_a, pose_a)
    on_line = linear.project(origin + rng.uniform(300, 800, (40, 1)) * direction, pose_b)
    offset = rng.uniform(-20, 20, 40)
    x_b = on_line + offset[:, None] * lines[:, :2]
    d = np.diag(epipolar_distances(linear, pose_a, pose_b, x_a, x_b, refine_below=np.inf))
    np.testing.assert_allclose(d, np.abs(offset), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(d, np.diag(point_line_distances(lines, x_b)), rtol=1e-9,
                               atol=1e-9)


def test_epipolar_lines_match_opencv():
    linear = MODELS["linear"]
    pa, pb = linear.projection_matrix(example_pose(1)), linear.projection_matrix(example_pose(3))
    f = fundamental_matrix(pa, pb)
    rng = np.random.default_rng(12)
    points = rng.uniform(0, 700, (100, 2))
    for which in (1, 2):
        ours = epipolar_lines(f, points, which)
        theirs = cv2.computeCorrespondEpilines(points.reshape(-1, 1, 2), which, f)[:, 0]
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12)


def test_fundamental_matrix_matches_opencv_eight_point():
    linear = MODELS["linear"]
    pose_a, pose_b = example_pose(1), example_pose(4)
    rng = np.random.default_rng(13)
    points = np.column_stack([rng.uniform(-150, 150, (60, 2)), rng.uniform(-60, 20, 60)])
    x_a, x_b = linear.project(points, pose_a), linear.project(points, pose_b)
    theirs, _ = cv2.findFundamentalMat(x_a, x_b, cv2.FM_8POINT)
    ours = fundamental_matrix(linear.projection_matrix(pose_a), linear.projection_matrix(pose_b))
    theirs = theirs / np.linalg.norm(theirs)
    theirs *= np.sign(np.sum(theirs * ours))
    np.testing.assert_allclose(ours, theirs, atol=1e-6)
    residual = np.abs(np.sum(np.c_[x_b, np.ones(60)] @ ours * np.c_[x_a, np.ones(60)], axis=1))
    assert residual.max() < 1e-9


def test_bad_arguments():
    a, b = example_pose(1), example_pose(2)
    with pytest.raises(ValueError, match="depth_range"):
        epipolar_distances(HYPERBOLIC, a, b, [[1.0, 2.0]], [[3.0, 4.0]], (500, 400))
    with pytest.raises(ValueError, match="points_b"):
        epipolar_distances(HYPERBOLIC, a, b, [[1.0, 2.0]], [[3.0, np.nan]])
    with pytest.raises(ValueError, match="zero baseline"):
        epipolar_distances(HYPERBOLIC, a, a, [[1.0, 2.0]], [[3.0, 4.0]])
    with pytest.raises(ValueError, match="projection"):
        fundamental_matrix(np.eye(3), np.eye(3))
