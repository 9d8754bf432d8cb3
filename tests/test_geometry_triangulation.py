"""Triangulation and three-view transfer against analytic truth, scipy and OpenCV."""

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from epiray import (
    Box,
    Cylinder,
    HyperbolicModel,
    predict_in_view,
    triangulate,
    triangulate_linear,
)
from epiray.geometry.example_system import example_points, example_pose

MODEL = HyperbolicModel.c0001()
POSES = [example_pose(f) for f in (1, 2, 3, 4, 6)]


def test_noise_free_points_triangulate_exactly():
    truth = example_points()
    pixels = np.stack([MODEL.project(truth, p) for p in POSES])
    points, residuals = triangulate(MODEL, POSES, pixels)
    np.testing.assert_allclose(points, truth, atol=1e-7)
    assert residuals.shape == (len(truth), len(POSES)) and residuals.max() < 1e-6


def test_noisy_points_reach_the_least_squares_optimum():
    rng = np.random.default_rng(20)
    truth = example_points()
    pixels = np.stack([MODEL.project(truth, p) for p in POSES])
    pixels += rng.normal(0, 1.0, pixels.shape)
    points, residuals = triangulate(MODEL, POSES, pixels)
    for n in range(len(truth)):
        def reprojection(x, n=n):
            return np.concatenate([MODEL.project(x, p)[0] - pixels[k, n]
                                   for k, p in enumerate(POSES)])
        reference = least_squares(reprojection, truth[n], xtol=1e-14, ftol=1e-14).x
        np.testing.assert_allclose(points[n], reference, atol=1e-5)
        np.testing.assert_allclose(residuals[n],
                                   np.linalg.norm(reprojection(points[n]).reshape(-1, 2), axis=1),
                                   atol=1e-9)


def test_missing_views_are_left_out():
    truth = example_points()[:2]
    pixels = np.stack([MODEL.project(truth, p) for p in POSES])
    pixels[1, 0] = np.nan
    pixels[2:, 1] = np.nan  # point 1 only in views 0 and 1
    points, residuals = triangulate(MODEL, POSES, pixels)
    np.testing.assert_allclose(points, truth, atol=1e-7)
    assert np.isnan(residuals[0, 1]) and np.isnan(residuals[1, 2:]).all()
    pixels[1:, 1] = np.nan  # now seen once: no point
    points, _ = triangulate(MODEL, POSES, pixels)
    assert np.isnan(points[1]).all() and np.isfinite(points[0]).all()


def test_linear_triangulation_matches_opencv():
    rng = np.random.default_rng(21)
    linear = MODEL.linearized(image_size=(768, 572))
    pa, pb = linear.projection_matrix(POSES[0]), linear.projection_matrix(POSES[3])
    truth = example_points()
    xa = linear.project(truth, POSES[0]) + rng.normal(0, 0.8, (len(truth), 2))
    xb = linear.project(truth, POSES[3]) + rng.normal(0, 0.8, (len(truth), 2))
    theirs = cv2.triangulatePoints(pa, pb, xa.T.copy(), xb.T.copy())
    theirs = (theirs[:3] / theirs[3]).T
    ours = triangulate_linear([pa, pb], np.stack([xa, xb]))
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)


def test_prediction_in_a_third_view():
    truth = example_points()
    a, b, c = POSES[0], POSES[1], POSES[4]
    predicted = predict_in_view(MODEL, (a, MODEL.project(truth, a)),
                                (b, MODEL.project(truth, b)), c)
    np.testing.assert_allclose(predicted, MODEL.project(truth, c), atol=1e-6)


def test_c0001_flaws_triangulate_to_the_design_note_points(c0001):
    from epiray.inspection.ground_truth import link_ground_truth

    flaws = link_ground_truth(c0001)
    found = np.array([f.position_mm for f in flaws])
    for point in ([-48.1, -0.9, -20.0], [-96.9, -109.6, -25.9], [-45.9, 52.1, -12.9]):
        assert np.linalg.norm(found - point, axis=1).min() < 1.5


def test_bad_triangulation_input():
    with pytest.raises(ValueError, match="at least 2 views"):
        triangulate(MODEL, POSES[:1], np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"\(5, 2\)"):
        triangulate(MODEL, POSES, np.zeros((4, 2)))


def test_volumes_contain_and_intersect():
    box = Box([-10, -10, -10], [10, 10, 10])
    depth = box.ray_interval([0, 0, -100], [[0, 0, 1], [1, 0, 0]])
    np.testing.assert_allclose(depth[0], [90, 110])
    assert np.isnan(depth[1]).all()
    cylinder = Cylinder(50.0, -20.0, 20.0, inner_radius=10.0)
    assert cylinder.contains([[30, 0, 0], [5, 0, 0], [30, 0, 25]]).tolist() == [True, False,
                                                                                 False]
    # beams from one source (3,) across the axis: chords of the outer cylinder
    depth = cylinder.ray_interval([-100, 0, 0], [[1, 0, 0], [0.96, 0.28, 0], [0, 1, 0]])
    np.testing.assert_allclose(depth[0], [50, 150])
    half = np.sqrt(50.0**2 - 28.0**2)  # the beam passes 28 mm from the axis
    np.testing.assert_allclose(depth[1], [96 - half, 96 + half])
    assert np.isnan(depth[2]).all()
    with pytest.raises(ValueError):
        Box([0, 0, 0], [0, 1, 1])
