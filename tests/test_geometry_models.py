"""Imaging models: design-note test vectors, round trips, OpenCV as the oracle for the linear."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epiray import (
    CubicModel,
    HyperbolicModel,
    LinearModel,
    OutsideModelError,
    OutsideModelWarning,
    Pose,
)
from epiray.geometry.example_system import example_pose

# ARCHITECTURE.md, section 2: (casting point, frame, epiray pixel).
TEST_VECTORS = [
    ((-48.1, -0.9, -20.0), 7, (221.9183, 11.3122)),
    ((-48.1, -0.9, -20.0), 25, (481.5466, 89.8160)),
    ((-96.9, -109.6, -25.9), 4, (116.1463, 458.5049)),
    ((-96.9, -109.6, -25.9), 15, (673.3457, 456.6191)),
    ((-45.9, 52.1, -12.9), 16, (135.1079, 33.8411)),
    ((-45.9, 52.1, -12.9), 30, (410.4557, 205.0485)),
    ((-45.9, 52.1, -12.9), 36, (543.4623, 150.6227)),
]
# C0001's ManipulatorPosition.txt rows of those frames (copied numbers, not images).
C0001_ROWS = {
    4: (1.2677528, 88.005380, 510.00017, 0.031939525, 0.0, 0.27094491),
    7: (1.2677528, 88.005380, 510.00017, 0.031939525, 0.0, 0.52656584),
}
SIZE = (768, 572)


def models():
    hyperbolic = HyperbolicModel.c0001()
    return {
        "hyperbolic": hyperbolic,
        "linear": hyperbolic.linearized(image_size=SIZE),
        "cubic": CubicModel.fit_to_model(hyperbolic, SIZE),
    }


@pytest.mark.parametrize(("point", "frame", "expected"), TEST_VECTORS)
def test_design_note_vectors_on_real_poses(c0001, point, frame, expected):
    pixel = c0001.model.project(point, c0001.pose(frame))
    np.testing.assert_allclose(pixel[0], expected, atol=1e-4)


@pytest.mark.parametrize("frame", sorted(C0001_ROWS))
def test_design_note_vectors_without_data(frame):
    # The same vectors from the built-in calibration, so they are checked on a fresh clone too.
    pose = Pose.from_manipulator(*C0001_ROWS[frame])
    for point, f, expected in TEST_VECTORS:
        if f == frame:
            pixel = HyperbolicModel.c0001().project(point, pose)
            np.testing.assert_allclose(pixel[0], expected, atol=1e-4)


@settings(max_examples=60, deadline=None)
@given(x=st.floats(0, SIZE[0] - 1), y=st.floats(0, SIZE[1] - 1),
       frame=st.integers(1, 72), depth=st.floats(300.0, 900.0),
       name=st.sampled_from(["hyperbolic", "linear", "cubic"]))
def test_project_backproject_round_trip(x, y, frame, depth, name):
    model = MODELS[name]
    pose = example_pose(frame)
    origin, direction = model.backproject([[x, y]], pose)
    np.testing.assert_allclose(np.linalg.norm(direction, axis=1), 1.0, atol=1e-12)
    pixel = model.project(origin + depth * direction, pose)
    np.testing.assert_allclose(pixel, [[x, y]], atol=1e-9, rtol=0)


MODELS = models()


def test_round_trip_over_whole_image_grid():
    gx, gy = np.meshgrid(np.linspace(0, SIZE[0] - 1, 60), np.linspace(0, SIZE[1] - 1, 45))
    pixels = np.column_stack([gx.ravel(), gy.ravel()])
    for name, model in MODELS.items():
        pose = example_pose(9)
        origin, directions = model.backproject(pixels, pose)
        back = model.project(origin + 600.0 * directions, pose)
        assert np.abs(back - pixels).max() < 1e-9, name


def test_hyperbolic_inverse_is_closed_form_and_distortion_grows_outwards():
    model = HyperbolicModel.c0001()
    ideal = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 150.0]])
    back = model.pixels_to_ideal(model.ideal_to_pixels(ideal))
    np.testing.assert_allclose(back, ideal, atol=1e-12)
    # c = 1/sqrt(1 - x²/a² - y²/b²) >= 1: the screen magnifies more away from the centre.
    linear = model.linearized(image_size=SIZE)
    error = np.linalg.norm(linear.ideal_to_pixels(ideal) - model.ideal_to_pixels(ideal), axis=1)
    assert error[2] > error[1]


def test_outside_the_ellipse_and_behind_the_source_give_nan():
    model = HyperbolicModel.c0001()
    pose = Pose.identity()
    points = [[0.0, 0.0, 500.0], [400.0, 0.0, 500.0], [0.0, 0.0, -500.0]]
    with pytest.warns(OutsideModelWarning, match="2 of 3"):
        pixels = model.project(points, pose)
    assert np.isfinite(pixels[0]).all() and np.isnan(pixels[1:]).all()
    with pytest.raises(OutsideModelError):
        model.project(points, pose, on_invalid="raise")
    assert np.isnan(model.project(points, pose, on_invalid="nan")[1:]).all()


def test_bad_input_is_refused_clearly():
    model = HyperbolicModel.c0001()
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        model.project(np.zeros((4, 2)), Pose.identity())
    with pytest.raises(ValueError, match="NaN"):
        model.project([[np.nan, 0.0, 500.0]], Pose.identity())
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        model.backproject(np.zeros((2, 3)), Pose.identity())
    with pytest.raises(ValueError, match="must be > 0"):
        HyperbolicModel(4.7, 280, 379, -884, 332, 363, 2.05, 2.13)
    with pytest.raises(ValueError, match="orthonormal"):
        Pose(np.ones((3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="on_invalid"):
        model.project([[0.0, 0.0, 500.0]], Pose.identity(), on_invalid="ignore")


def test_pose_compose_inverse_and_manipulator_round_trip():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.normal(0, 100, 3), rng.uniform(-1.2, 1.2, 3)])
    pose = Pose.from_manipulator(*values)
    np.testing.assert_allclose(pose.to_manipulator(), values, atol=1e-12)
    points = rng.normal(0, 50, (5, 3))
    np.testing.assert_allclose(pose.inverse().apply(pose.apply(points)), points, atol=1e-12)
    other = Pose.from_manipulator(*rng.normal(0, 1, 6))
    np.testing.assert_allclose((pose @ other).apply(points), pose.apply(other.apply(points)),
                               atol=1e-12)
    np.testing.assert_allclose(pose.source_in_casting, pose.inverse().translation)
    # R = Rx(wx) Ry(wy) Rz(wz): a pure wz turns X towards Y.
    np.testing.assert_allclose(Pose.from_manipulator(0, 0, 0, 0, 0, np.pi / 2).apply([1, 0, 0]),
                               [[0, 1, 0]], atol=1e-15)


def test_linear_model_matches_opencv_project_points():
    rng = np.random.default_rng(2)
    # No skew: cv2.projectPoints ignores K[0, 1].
    k = np.array([[1800.0, 0.0, 390.0], [0.0, 1850.0, 280.0], [0.0, 0.0, 1.0]])
    rvec, tvec = np.array([0.1, -0.2, 0.3]), np.array([5.0, -3.0, 600.0])
    rotation = cv2.Rodrigues(rvec)[0]
    projection = k @ np.hstack([rotation, tvec[:, None]])
    model = LinearModel.from_projection_matrix(projection)
    points = rng.uniform(-80, 80, (200, 3))
    expected = cv2.projectPoints(points, rvec, tvec, k, None)[0][:, 0]
    np.testing.assert_allclose(model.project(points, Pose.identity()), expected, rtol=1e-9)
    np.testing.assert_allclose(model.projection_matrix(Pose.identity()) / projection[2, 3],
                               projection / projection[2, 3], rtol=1e-9, atol=1e-12)


def test_a_projection_matrix_of_no_finite_camera_is_refused():
    # Left block of rank 2, by exact zeros and by rounding: no camera centre in space.
    for left in ([[1, 0, 0], [0, 1, 0], [1, 1, 0]],
                 [[1, 0, 0], [0, 1, 0], [1, 1, 1e-14]]):
        with pytest.raises(ValueError, match=r"left \(3, 3\) block is singular"):
            LinearModel.from_projection_matrix(np.column_stack([left, [0, 0, 1]]))


def test_linearized_over_a_volume_fits_best_where_the_volume_is():
    hyperbolic = MODELS["hyperbolic"]
    poses = [example_pose(f) for f in (1, 3, 5)]
    rng = np.random.default_rng(4)
    volume = np.column_stack([rng.uniform(-30, 30, 500), rng.uniform(-110, -50, 500),
                              rng.uniform(-30, 0, 500)])
    local = hyperbolic.linearized(points=volume, poses=poses)
    pixels = np.concatenate([hyperbolic.project(volume, p) for p in poses])
    ideal = hyperbolic.pixels_to_ideal(pixels)
    local_error = np.abs(local.ideal_to_pixels(ideal) - pixels).max()
    global_error = np.abs(MODELS["linear"].ideal_to_pixels(ideal) - pixels).max()
    assert local_error < global_error / 2  # measured 4.7 px vs 12.9 px
    with pytest.raises(ValueError, match="exactly one"):
        hyperbolic.linearized(points=volume)


def test_linearized_of_a_linear_model_is_itself():
    linear = MODELS["linear"]
    again = linear.linearized(image_size=SIZE)
    np.testing.assert_allclose(again.homography, linear.homography, rtol=1e-7, atol=1e-9)


def test_cubic_fit_recovers_an_exact_cubic_and_inverts_it():
    rng = np.random.default_rng(3)
    coefficients = np.zeros((2, 10))
    coefficients[0, :3] = [380.0, 200.0, 3.0]
    coefficients[1, :3] = [290.0, -2.0, 210.0]
    coefficients[:, 3:] = rng.normal(0, 2.0, (2, 7))
    truth = CubicModel(884.0, coefficients, scale=100.0)
    ideal = rng.uniform(-150, 150, (300, 2))
    fitted = CubicModel.fit(ideal, truth.ideal_to_pixels(ideal), 884.0, scale=100.0)
    np.testing.assert_allclose(fitted.coefficients, coefficients, atol=1e-8)
    np.testing.assert_allclose(fitted.pixels_to_ideal(truth.ideal_to_pixels(ideal)), ideal,
                               atol=1e-9)


def test_cubic_approximates_the_hyperbolic_screen_far_better_than_a_line():
    truth = MODELS["hyperbolic"]
    gx, gy = np.meshgrid(np.arange(4.0, 764, 24), np.arange(4.0, 568, 24))
    pixels = np.column_stack([gx.ravel(), gy.ravel()])
    ideal = truth.pixels_to_ideal(pixels)
    def rms(name):
        error = np.linalg.norm(MODELS[name].ideal_to_pixels(ideal) - pixels, axis=1)
        return np.sqrt(np.mean(error ** 2))

    # Measured: cubic 0.69 px RMS (3.5 px in the corners), best linear 10.9 px RMS.
    assert rms("cubic") < 0.8
    assert rms("linear") > 10 * rms("cubic")


def test_jacobians_match_finite_differences():
    ideal = np.array([[10.0, -40.0], [150.0, 120.0], [-180.0, 60.0]])
    for name, model in MODELS.items():
        jac = model.ideal_jacobian(ideal)
        h = 1e-5
        for axis in range(2):
            step = np.zeros(2)
            step[axis] = h
            numeric = (model.ideal_to_pixels(ideal + step) -
                       model.ideal_to_pixels(ideal - step)) / (2 * h)
            np.testing.assert_allclose(jac[:, :, axis], numeric, rtol=1e-6, atol=1e-6,
                                       err_msg=name)


def test_model_dicts_are_json_ready():
    import json

    for model in MODELS.values():
        text = json.dumps(model.to_dict())
        assert json.loads(text)["type"] in ("hyperbolic", "linear", "cubic")
