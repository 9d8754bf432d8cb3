"""Model fitting: exact recovery, the gauge, covariance against Monte Carlo, several views."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import HyperbolicModel, Pose
from epiray.calibration import (
    ViewObservation,
    calibrate_views,
    fit_cubic_plate,
    fit_hyperbolic_points,
    fit_linear_plate,
    nominal_plate_pose,
)
from epiray.calibration.pipeline import initial_intrinsics

TRUTH = HyperbolicModel.c0001()
POSE = Pose.from_manipulator(3.0, -2.0, 800.0, 0.03, -0.02, 0.05)


def plate_points(pose=POSE, model=TRUTH, pitch=12.0):
    gi, gj = np.meshgrid(np.arange(-14, 15), np.arange(-10, 11))
    plate = np.column_stack([pitch * gi.ravel(), pitch * gj.ravel(), np.zeros(gi.size)])
    px = model.project(plate, pose, on_invalid="nan")
    ok = np.isfinite(px).all(axis=1) & (np.hypot(px[:, 0] - 384, px[:, 1] - 275) < 355)
    ok &= (px[:, 1] > 5) & (px[:, 1] < 566)
    return plate[ok], px[ok]


def fit(pixels, plate, fixed=("tz",), distance=800.0):
    start = initial_intrinsics(pixels, plate[:, :2], TRUTH.f, distance, None)
    return fit_hyperbolic_points(pixels, plate, f=TRUTH.f, initial=start,
                                 initial_pose=nominal_plate_pose(distance), fixed=fixed)


def test_noise_free_plate_recovers_every_parameter():
    plate, px = plate_points()
    result = fit(px, plate)
    model = HyperbolicModel(**result.intrinsics)
    assert np.allclose(model.parameters, TRUTH.parameters, rtol=1e-7, atol=1e-7)
    assert np.allclose(result.pose.as_matrix(), POSE.as_matrix(), atol=1e-6)
    assert np.abs(result.residuals).max() < 1e-6


def test_scale_gauge_is_reported_not_hidden():
    # Scaling f, a, b and 1/kx, 1/ky changes no pixel: with f fixed it is gone; but with the
    # plate distance free and a (nearly) fronto-parallel plate, tz joins that family.
    pose = Pose.from_manipulator(0.0, 0.0, 800.0, 0.0, 0.0, 0.0)
    plate, px = plate_points(pose)
    scaled = HyperbolicModel(TRUTH.alpha, TRUTH.u0, TRUTH.v0, 2 * TRUTH.f, 2 * TRUTH.a,
                             2 * TRUTH.b, TRUTH.kx / 2, TRUTH.ky / 2)
    assert np.allclose(scaled.project(plate, pose), px, atol=1e-9)
    result = fit(px + np.random.default_rng(0).normal(0, 0.03, px.shape), plate, fixed=())
    std = dict(zip(result.names, result.std, strict=True))
    assert not np.isfinite(std["tz"]) or std["tz"] > 20.0  # mm: not determined
    assert any("tz" in n and "kx" in n for n in result.notes)
    known = fit(px + np.random.default_rng(0).normal(0, 0.03, px.shape), plate)
    assert dict(zip(known.names, known.std, strict=True))["kx"] < 1e-3


def test_covariance_agrees_with_monte_carlo():
    plate, px = plate_points()
    sigma = 0.05
    runs = [fit(px + np.random.default_rng(seed).normal(0, sigma, px.shape), plate)
            for seed in range(25)]
    values = np.array([r.values for r in runs])
    spread = values.std(axis=0, ddof=1)
    predicted = np.median([r.std for r in runs], axis=0)
    ratio = spread / predicted
    assert np.all((ratio > 0.6) & (ratio < 1.5)), dict(zip(runs[0].names, ratio.round(2),
                                                          strict=True))
    assert abs(np.median([r.sigma for r in runs]) / sigma - 1) < 0.1


def test_robust_loss_ignores_a_wrong_hole():
    plate, px = plate_points()
    noisy = px + np.random.default_rng(1).normal(0, 0.03, px.shape)
    noisy[10] += [3.0, -2.0]  # a dust speck on one hole
    result = fit(noisy, plate)
    assert not result.inliers[10]
    assert abs(result.intrinsics["kx"] - TRUTH.kx) < 5e-4


def test_linear_and_cubic_models_on_the_same_plate():
    plate, px = plate_points()
    cubic = fit_cubic_plate(px, plate, POSE, TRUTH.f)
    linear = fit_linear_plate(px, plate, POSE, TRUTH.f)
    assert linear.max > 5.0 and cubic.max < 2.0
    assert cubic.rms < linear.rms / 10
    # The cubic model is a pure linear least-squares fit: same as numpy's lstsq.
    assert np.allclose(cubic.model.ideal_to_pixels(POSE.apply(plate)[:, :2] * TRUTH.f
                                                   / POSE.apply(plate)[:, 2:]),
                       px - cubic.residuals, atol=1e-9)


@pytest.mark.parametrize("three_d", [False, True])
def test_several_views_recover_the_mount(three_d):
    mount = Pose.from_manipulator(4.0, -6.0, 30.0, 0.02, -0.015, 0.03)
    truth = HyperbolicModel(*TRUTH.parameters, mount=mount)
    rng = np.random.default_rng(2)
    if three_d:  # a 3-D object: holes on two perpendicular faces plus a top plane
        g = np.stack(np.meshgrid(np.arange(-5, 6), np.arange(-5, 6)), -1).reshape(-1, 2) * 15.0
        obj = np.vstack([np.column_stack([g, np.zeros(len(g))]),
                         np.column_stack([g[:, 0], np.full(len(g), 80.0), 40 + g[:, 1] / 3]),
                         np.column_stack([np.full(len(g), 80.0), g[:, 0], 40 + g[:, 1] / 3])])
    else:
        g = np.stack(np.meshgrid(np.arange(-8, 9), np.arange(-6, 7)), -1).reshape(-1, 2) * 14.0
        obj = np.column_stack([g, np.zeros(len(g))])
    poses = [Pose.from_manipulator(tx, ty, tz, wx, wy, wz) for tx, ty, tz, wx, wy, wz in (
        (0, 0, 500, 0.0, 0.0, 0.0), (10, -5, 560, 0.35, 0.1, 0.5),
        (-10, 5, 620, -0.3, 0.2, 1.2), (5, 10, 460, 0.1, -0.35, 2.0))]
    views = []
    for pose in poses:
        px = truth.project(obj, pose, on_invalid="nan")
        ok = np.isfinite(px).all(axis=1) & (px > 5).all(axis=1) & (px[:, 0] < 760)
        ok &= px[:, 1] < 565
        views.append(ViewObservation(px[ok] + rng.normal(0, 0.05, (ok.sum(), 2)), obj[ok], pose))
    model, result = calibrate_views(views, f=TRUTH.f)
    assert result.sigma < 0.07
    assert np.allclose(model.mount.translation, mount.translation, atol=1.0)
    assert np.allclose(model.mount.rotation, mount.rotation, atol=2e-3)
    # The whole model predicts a new view to a small fraction of a pixel.
    new = Pose.from_manipulator(-5, 5, 530, 0.2, -0.1, 3.0)
    test = np.column_stack([rng.uniform(-60, 60, (200, 2)), rng.uniform(-10, 40, 200)])
    a, b = model.project(test, new, on_invalid="nan"), truth.project(test, new, on_invalid="nan")
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    assert np.sqrt(np.mean(np.sum((a[ok] - b[ok]) ** 2, axis=1))) < 0.05


def test_several_rendered_plate_images_recover_model_and_mount():
    from epiray.calibration import PlateSpec, observe_plate
    from epiray.calibration.synthetic import synthetic_plate_image

    mount = Pose.from_manipulator(3.0, -4.0, 20.0, 0.01, -0.02, 0.015)
    truth = HyperbolicModel(*TRUTH.parameters, mount=mount)
    spec = PlateSpec(12.0, 15, 21)
    poses = [Pose.from_manipulator(0, 0, 700, 0.0, 0.0, 0.0),
             Pose.from_manipulator(5, -5, 760, 0.3, 0.05, 0.2),
             Pose.from_manipulator(-5, 5, 640, -0.25, 0.3, -0.3)]
    views = [observe_plate(synthetic_plate_image(truth, p, spec, missing=0.1, dust=3,
                                                 seed=k).image, p, spec)
             for k, p in enumerate(poses)]
    model, result = calibrate_views(views, f=TRUTH.f)
    assert sum(len(v.pixels) for v in views) > 400
    assert np.allclose(model.mount.translation, mount.translation, atol=2.0)
    assert np.allclose(model.mount.rotation, mount.rotation, atol=3e-3)
    new = Pose.from_manipulator(0, 0, 600, 0.1, -0.1, 1.0)
    test = np.column_stack([np.random.default_rng(0).uniform(-80, 80, (300, 2)),
                            np.zeros(300)])
    a, b = model.project(test, new, on_invalid="nan"), truth.project(test, new, on_invalid="nan")
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    assert np.sqrt(np.mean(np.sum((a[ok] - b[ok]) ** 2, axis=1))) < 0.05
