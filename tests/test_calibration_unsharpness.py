"""The system's blur measured on a plate's holes: the blurred-disc profile against a brute
convolution, and simulated plates of known detector blur."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from epiray import Pose
from epiray.calibration import PlateSpec, calibrate_plate
from epiray.calibration.detection import detect_holes
from epiray.calibration.unsharpness import blurred_disc, hole_unsharpness
from epiray.geometry import HyperbolicModel
from epiray.io.calibration_file import calibration_to_dict
from epiray.simulation import Detector, HolePlate, render
from epiray.simulation.render import focal_sigma

PLATE = HolePlate(12.0, 4.0, 2.0, 21, 29)
POSE = Pose.from_manipulator(0.0, 0.0, 800.0, 0.0, 0.0, 0.0)


def test_blurred_disc_is_the_disc_convolved_with_the_gaussian():
    # Brute force: a disc drawn on a fine grid (10 samples a pixel), blurred by OpenCV.
    step, radius, sigma = 0.1, 6.0, 1.5
    coords = (np.arange(400) - 199.5) * step
    disc = (np.hypot(*np.meshgrid(coords, coords)) <= radius).astype(np.float64)
    brute = cv2.GaussianBlur(disc, (0, 0), sigma / step)[200, 200:340]
    np.testing.assert_allclose(blurred_disc(coords[200:340], radius, sigma), brute, atol=3e-3)


@pytest.mark.parametrize("intensifier_px", [1.0, 2.5])
def test_simulated_plates_give_back_their_blur(intensifier_px):
    model, detector = HyperbolicModel.c0001(), Detector(intensifier_sigma_px=intensifier_px)
    image = render(model, PLATE, POSE, detector=detector, seed=0, supersample=3)
    holes = detect_holes(image)
    u = hole_unsharpness(image, holes.centroids, holes.areas)
    # The detector's blur and its focal spot's (0.04 px at 800 mm), in quadrature. Measured:
    # 0.997 for 1.001 px, 2.445 for 2.500 px.
    expected = np.hypot(intensifier_px, focal_sigma(model, PLATE, POSE, detector))
    assert u.holes == 40 and u.sigma_px == pytest.approx(expected, rel=0.03)
    assert u.spread_px < 0.05 * u.sigma_px


def test_calibration_records_the_blur():
    image = render(HyperbolicModel.c0001(), PLATE, POSE, seed=0, supersample=3)
    cal = calibrate_plate(image, PlateSpec(12.0, 21, 29, marker=None), plate_distance=800.0)
    record = calibration_to_dict(cal)["unsharpness"]
    # The simulator's default detector: 1.5 px (measured 1.495).
    assert record["holes"] == 40 and record["sigma_px"] == pytest.approx(1.5, rel=0.02)
