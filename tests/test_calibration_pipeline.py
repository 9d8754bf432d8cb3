"""End-to-end plate calibration on simulated plates of the C0001 system (the issue's criteria)."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import HyperbolicModel, Pose
from epiray.calibration import PlateDetectionError, PlateSpec, calibrate_plate
from epiray.calibration.synthetic import synthetic_plate_image
from epiray.geometry import epipolar_distances

TRUTH = HyperbolicModel.c0001()
SPEC = PlateSpec(12.0, 21, 29, hole_diameter=4.0, marker_diameter=6.5)
POSE = Pose.from_manipulator(3.0, -2.0, 800.0, 0.03, -0.02, 0.05)


@pytest.fixture(scope="module")
def plate():
    """A plate with 10 % of its holes missing, the L marker and six dust specks."""
    return synthetic_plate_image(TRUTH, POSE, SPEC, missing=0.1, dust=6, seed=3)


@pytest.fixture(scope="module")
def calibration(plate):
    return calibrate_plate(plate.image, SPEC, plate_distance=800.0)


def test_holes_are_indexed_as_on_the_plate(plate, calibration):
    holes = calibration.holes
    assert len(holes) > 250
    truth_px = TRUTH.project(SPEC.plate_points(holes.grid), POSE)
    # Every index is right: the hole at that index projects within 0.5 px of the detection.
    assert np.linalg.norm(holes.pixel - truth_px, axis=1).max() < 0.5
    present = {tuple(p) for p in plate.present.tolist()}
    assert all(tuple(g) in present for g in holes.grid.tolist())


def test_model_matches_truth_between_the_holes(calibration):
    # Points between the holes (cell corners), over the region the holes cover.
    g = calibration.holes.grid
    lo, hi = g.min(axis=0), g.max(axis=0)
    gi, gj = np.meshgrid(np.arange(lo[0], hi[0]) + 0.5, np.arange(lo[1], hi[1]) + 0.5)
    between = SPEC.plate_points(np.column_stack([gi.ravel(), gj.ravel()]))
    truth = TRUTH.project(between, POSE, on_invalid="nan")
    fitted = calibration.model.project(between, calibration.plate_pose, on_invalid="nan")
    inside = np.isfinite(truth).all(axis=1) & calibration.fits["cubic"].model.ideal_domain(
        TRUTH.project_to_ideal(between, POSE))
    error = np.linalg.norm(fitted[inside] - truth[inside], axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 0.05


def test_residuals_are_what_the_centroid_errors_explain(calibration):
    holes = calibration.holes
    centroid_error = holes.pixel - TRUTH.project(holes.plate_mm, POSE)
    n, p = len(holes), 12  # 7 intrinsics + 5 pose parameters (tz fixed)
    expected = np.sqrt(np.mean(np.sum(centroid_error ** 2, axis=1)) * (1 - p / (2 * n)))
    assert abs(calibration.fit.rms / expected - 1) < 0.10


def test_linear_model_shows_the_curved_screen(calibration):
    fits = calibration.fits
    assert fits["linear"].max > 5.0  # pixels: the pinhole cannot bend straight rows
    assert fits["linear"].rms > 10 * fits["hyperbolic"].rms
    assert fits["hyperbolic"].rms < fits["cubic"].rms < fits["linear"].rms
    # Linear residuals are systematic, not noise: radial (the screen's curvature), and
    # largest at the edge of the field.
    r = fits["linear"].residuals
    radial = calibration.holes.pixel - np.median(calibration.holes.pixel, axis=0)
    radius = np.linalg.norm(radial, axis=1)
    cosine = np.abs(np.sum(r * radial, axis=1)) / (np.linalg.norm(r, axis=1) * radius + 1e-9)
    assert np.median(cosine) > 0.8
    assert np.linalg.norm(r, axis=1)[radius > np.percentile(radius, 90)].mean() > 1.5 * \
        fits["linear"].rms


def test_parameters_within_their_reported_uncertainty(calibration):
    params = calibration.fit.parameters
    for name in ("alpha", "u0", "v0", "a", "b", "kx", "ky"):
        value, std = params[name]["value"], params[name]["std"]
        assert abs(value - getattr(TRUTH, name)) < 5 * std + 1e-12, name


@pytest.fixture(scope="module")
def squared_calibration(plate):
    """The plate's rotation about the beam known (mounted square), distance known."""
    return calibrate_plate(plate.image, SPEC, plate_distance=800.0,
                           plate_angle=POSE.to_manipulator()[5])


def test_epipolar_distances_match_the_shipped_calibration(c0001, squared_calibration):
    calibration = squared_calibration
    shipped = c0001.model
    frames = [f for f in c0001.frames if len(c0001.ground_truth(f))][:12]
    worst = 0.0
    for fa, fb in zip(frames[:-1], frames[1:], strict=True):
        ca = c0001.ground_truth(fa)
        cb = c0001.ground_truth(fb)
        pa = (ca[:, :2] + ca[:, 2:]) / 2
        pb = (cb[:, :2] + cb[:, 2:]) / 2
        args = (c0001.pose(fa), c0001.pose(fb), pa, pb)
        d_ship = epipolar_distances(shipped, *args)
        d_cal = epipolar_distances(calibration.model, *args)
        worst = max(worst, float(np.abs(d_cal - d_ship)[d_ship < 20].max(initial=0.0)))
    assert worst < 0.05


def test_sixteen_bit_image_calibrates_the_same():
    from epiray.simulation import Detector

    sim = synthetic_plate_image(TRUTH, POSE, SPEC, missing=0.0, dust=0, seed=5,
                                detector=Detector(bits=16))
    assert sim.image.dtype == np.uint16
    cal = calibrate_plate(sim.image, SPEC, plate_distance=800.0)
    assert cal.fit.rms < 0.15
    assert abs(cal.model.kx - TRUTH.kx) < 1e-3


@pytest.mark.parametrize("rotation, message", [
    (Pose.from_manipulator(0, 0, 0, np.pi, 0, 0), "upside down"),
    (Pose.from_manipulator(0, 0, 0, 0, 0, np.pi / 2), "rotated by about"),
])
def test_mis_mounted_plate_is_refused(rotation, message):
    pose = Pose.from_manipulator(0.0, 0.0, 800.0, 0.0, 0.0, 0.0) @ rotation
    sim = synthetic_plate_image(TRUTH, pose, SPEC, missing=0.0, dust=0, seed=7)
    with pytest.raises(PlateDetectionError, match=message):
        calibrate_plate(sim.image, SPEC, plate_distance=800.0)


def test_plate_distance_unknown_is_reported_as_a_gauge(plate):
    cal = calibrate_plate(plate.image, SPEC)
    assert any("plate distance fitted" in n for n in cal.notes)
    assert any("tz" in n and "kx" in n for n in cal.notes)  # the scale family
    assert cal.fit.rms < 0.15  # the pixels are still fitted
    # What one plate does determine: the scale-free combinations, at their stated accuracy.
    tz, f = POSE.translation[2], TRUTH.f
    truth = {"a_at_plate": TRUTH.a * tz / f, "b_at_plate": TRUTH.b * tz / f,
             "kx_at_plate": TRUTH.kx * f / tz, "ky_at_plate": TRUTH.ky * f / tz,
             "a_over_b": TRUTH.a / TRUTH.b, "kx_over_ky": TRUTH.kx / TRUTH.ky}
    determined = cal.fit.parameters["determined"]
    for name, value in truth.items():
        assert abs(determined[name]["value"] - value) < 5 * determined[name]["std"], name
