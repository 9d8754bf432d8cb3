"""A flaw's size from the width of its images: the dome table, the magnification, and
pores rendered by the simulator (its own ray casting and detector chain)."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import Pose
from epiray.geometry import HyperbolicModel, LinearModel
from epiray.inspection.potential import log_grey
from epiray.inspection.sizing import (
    dome_radius,
    dome_width,
    fit_widths,
    flaw_diameter,
    magnification,
)
from epiray.inspection.views import ViewSet
from epiray.simulation import Detector, Wheel, render, rotation_poses
from epiray.simulation.flaws import FlawedPhantom
from epiray.simulation.placement import random_flaws


def test_dome_width_is_the_blur_for_a_point_and_proportional_for_a_large_dome():
    radii = np.geomspace(0.5, 15.0, 12)
    for blur in (0.0, 1.5):
        width = dome_width(radii, blur)
        assert np.all(np.diff(width) >= 0)
        # A dome much larger than the blur: the fitted Gaussian scales with it.
        assert dome_width(12.0, blur) / 12.0 == pytest.approx(0.56, abs=0.02)
    # A dome much smaller than the blur is the blur's own Gaussian.
    assert dome_width(0.5, 1.5) == pytest.approx(1.5, rel=0.03)
    assert dome_width(0.5, 2.5) == pytest.approx(2.5, rel=0.03)


def test_dome_radius_inverts_dome_width_and_refuses_what_is_no_wider_than_the_blur():
    radii = np.array([1.5, 3.0, 6.0, 12.0])
    np.testing.assert_allclose(dome_radius(dome_width(radii, 1.5), 1.5), radii, rtol=1e-6)
    assert np.isnan(dome_radius(1.0, 1.5))  # narrower than the blur alone
    assert np.isnan(dome_radius(50.0, 1.5))  # wider than any window measures


def test_fit_widths_of_gaussians_on_a_sloping_background():
    yy, xx = np.mgrid[:120, :160]
    images, centres = [], [(40.3, 60.2), (100.7, 55.1)]
    for (cx, cy), s in zip(centres, (2.0, 5.0), strict=True):
        images.append(100 * np.exp(0.004 * xx + 0.15 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2)
                                                              / (2 * s * s))))
    # Started at half and at twice the true width: both come back to it.
    np.testing.assert_allclose(fit_widths(images, np.array(centres), np.array([1.0, 10.0])),
                               [2.0, 5.0], rtol=0.01)


def test_magnification_of_a_pinhole_camera_is_focal_length_over_depth():
    k = np.array([[1500.0, 0.0, 400.0], [0.0, 1500.0, 300.0], [0.0, 0.0, 1.0]])
    model = LinearModel.from_projection_matrix(k @ np.hstack([np.eye(3), np.zeros((3, 1))]))
    views = ViewSet(model, [Pose.identity()])
    for depth in (300.0, 600.0):
        assert magnification(views, np.array([0.0, 0.0, depth]), np.array([0]))[0] == \
            pytest.approx(1500.0 / depth, rel=1e-6)


@pytest.fixture(scope="module")
def rendered_pores():
    """Eight 2-7 mm pores in the simulated wheel, three views rendered with and without them
    (the noise-free flaw-free renders are the references)."""
    model, wheel, detector = HyperbolicModel.c0001(), Wheel(), Detector()
    poses = rotation_poses(36)[10:13]
    flaws = random_flaws(wheel, 8, np.random.default_rng(1), model=model, poses=poses,
                         detector=detector, size_mm=(2.0, 7.0), shrinkage_fraction=0.0)
    phantom = FlawedPhantom(wheel, [v for f in flaws for v in f.voids])
    images = [render(model, phantom, p, detector=detector, seed=k)
              for k, p in enumerate(poses)]
    references = [log_grey(render(model, wheel, p, detector=detector, noise=False))
                  for p in poses]
    return ViewSet(model, poses), flaws, images, references


def test_rendered_pores_are_sized_within_a_few_percent(rendered_pores):
    views, flaws, images, references = rendered_pores
    errors = []
    for flaw in flaws:
        pixels = views.project(flaw.position_mm[None])[:, 0]
        size, spread = flaw_diameter(views, images, references, np.arange(3), pixels,
                                     flaw.position_mm, 2.0, Detector().intensifier_sigma_px)
        errors.append(size / flaw.size_mm.mean() - 1.0)
        assert np.isnan(size) or spread < 0.1 * size
    errors = np.array(errors)
    # Measured (noisy renders): six within 3.5 %, a 2.6 x 4.3 x 3.7 mm pore -10 % (its mean
    # extent is no sphere's diameter), and a 6.0 x 4.5 x 3.5 mm one not measured.
    sized = errors[np.isfinite(errors)]
    assert sized.size >= 7
    assert np.median(np.abs(sized)) < 0.04 and np.max(np.abs(sized)) < 0.12


def test_no_size_without_a_flaw_free_reference(rendered_pores):
    # On a plane the wheel's own structure biases the width by 10-30 %: no size is given.
    views, flaws, images, _ = rendered_pores
    pixels = views.project(flaws[0].position_mm[None])[:, 0]
    size, spread = flaw_diameter(views, images, None, np.arange(3), pixels,
                                 flaws[0].position_mm, 2.0, 1.5)
    assert np.isnan(size) and np.isnan(spread)


def test_a_large_rim_pore_is_sized_on_its_direct_light_where_the_camera_is_known():
    """On the rim beside the open beam glare is much of the signal: in the log grey values
    it flattens a large void's dome (a 5 mm pore measured 4.72 mm, a 7.4 mm one not at
    all); in the log of the direct light the void adds exactly its chord."""
    from epiray.inspection.radiometry import CameraResponse, ContrastGain
    from epiray.simulation.flaws import Void

    model, wheel, detector = HyperbolicModel.c0001(), Wheel(), Detector()
    poses = [rotation_poses(36)[k] for k in (9, 13, 17)]
    views = ViewSet(model, poses)
    centre = np.array([-143.19, -60.87, 55.61])  # on the rim, next to the open beam
    pixels = views.project(centre[None])[:, 0]
    references = [log_grey(render(model, wheel, p, detector=detector, noise=False))
                  for p in poses]
    response = CameraResponse.from_dict(detector.camera_response())
    for diameter in (7.4, 5.0):
        phantom = FlawedPhantom(wheel, [Void(centre, [diameter] * 3)])
        images = [render(model, phantom, p, detector=detector, noise=False) for p in poses]
        gains = [ContrastGain(image, response).against(reference)
                 for image, reference in zip(images, references, strict=True)]
        args = (views, images, references, np.arange(3), pixels, centre, 2.0,
                detector.intensifier_sigma_px)
        grey, _ = flaw_diameter(*args)
        direct, spread = flaw_diameter(*args, gains=gains)
        assert direct == pytest.approx(diameter, rel=0.02) and spread < 0.02 * diameter
        assert not abs(grey - diameter) <= abs(direct - diameter)  # NaN: not measured
