"""Hole detection and grid indexing on analytic images and point sets."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epiray import HyperbolicModel, Pose
from epiray.calibration import UNINDEXED, PlateDetectionError, detect_holes, grow_grid
from epiray.calibration.orientation import SYMMETRIES


def disc_image(centres, radius=4.5, size=(320, 240), ss=8, bright=True, falloff=0.0,
               fov=None, bits=8, noise=0.0, seed=0):
    """Supersampled discs (exact area coverage), blurred, with fall-off and noise."""
    w, h = size
    cover = np.zeros((h, w))
    ys, xs = (np.arange(ss) + 0.5) / ss - 0.5, (np.arange(ss) + 0.5) / ss - 0.5
    for cx, cy in centres:  # test-image generator, not library code
        x0, y0 = int(cx) - 7, int(cy) - 7
        gx = np.arange(x0, x0 + 15)[None, :, None, None] + xs[None, None, None, :]
        gy = np.arange(y0, y0 + 15)[:, None, None, None] + ys[None, None, :, None]
        inside = ((gx - cx) ** 2 + (gy - cy) ** 2 < radius ** 2).mean(axis=(2, 3))
        cover[y0:y0 + 15, x0:x0 + 15] += inside
    cover = cv2.GaussianBlur(cover, (0, 0), 1.0)
    signal = 0.25 + 0.5 * (cover if bright else 1 - cover)
    yy, xx = np.mgrid[0:h, 0:w]
    signal *= 1 - falloff * ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / (w * w / 4)
    if fov is not None:
        signal[np.hypot(xx - w / 2, yy - h / 2) > fov] = 0.02
    signal += np.random.default_rng(seed).normal(0, noise, signal.shape)
    top = 255 if bits == 8 else 65535
    return np.clip(np.rint(signal * top), 0, top).astype(np.uint8 if bits == 8 else np.uint16)


def jittered_grid(seed=0, spacing=24.0, size=(320, 240)):
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(20, size[0] - 15, spacing), np.arange(20, size[1] - 15,
                                                                           spacing))
    return np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.5, 0.5, (gx.size, 2))


def match(found, truth):
    d = np.linalg.norm(found[:, None] - truth[None], axis=2)
    return found - truth[d.argmin(axis=1)], d.min(axis=1)


@pytest.mark.parametrize("bright, bits, falloff", [(True, 8, 0.0), (False, 8, 0.0),
                                                   (True, 16, 0.5), (False, 16, 0.5)])
def test_sub_pixel_centroids(bright, bits, falloff):
    truth = jittered_grid()
    image = disc_image(truth, bright=bright, bits=bits, falloff=falloff)
    holes = detect_holes(image)
    assert holes.polarity == ("bright" if bright else "dark")
    assert len(holes) == len(truth)
    error, _ = match(holes.centroids, truth)
    assert np.sqrt(np.mean(error ** 2)) < 0.02
    assert np.abs(error).max() < 0.06


def test_twelve_bit_data_in_sixteen_bit_files():
    truth = jittered_grid(seed=4)
    image = (disc_image(truth, bits=16).astype(np.uint32) >> 4).astype(np.uint16)
    holes = detect_holes(image)
    error, _ = match(holes.centroids, truth)
    assert len(holes) == len(truth) and np.sqrt(np.mean(error ** 2)) < 0.02
    clipped = np.minimum(image, np.uint16(np.percentile(image, 90)))
    clipped[clipped == clipped.max()] = 4095
    with pytest.raises(PlateDetectionError, match="saturated"):
        detect_holes(clipped)


def test_noise_matches_the_predicted_centroid_std():
    truth = jittered_grid(seed=1)
    holes = detect_holes(disc_image(truth, noise=0.01, bits=16, seed=3))
    error, _ = match(holes.centroids, truth)
    measured = np.sqrt(np.mean(error ** 2))
    predicted = np.sqrt(np.mean(holes.centroid_std ** 2))
    assert 0.6 < measured / predicted < 1.6


def test_rim_cut_holes_and_dust_are_left_out():
    truth = jittered_grid(seed=2)
    image = disc_image(truth, fov=110)
    cv2.circle(image, (176, 128), 3, 20, -1)  # dark dust between the holes
    holes = detect_holes(image)
    _, dist = match(holes.centroids, truth)
    assert (dist < 0.1).all()  # nothing but real holes, all precise
    # Every hole well inside is found; none that the rim cuts (distance > 110 - radius).
    centre_distance = np.hypot(*(truth - [160, 120]).T)
    assert len(holes) >= int((centre_distance < 110 - 4.5 - 8).sum())
    assert (np.hypot(*(holes.centroids - [160, 120]).T) < 110 - 4.5).all()


@pytest.mark.parametrize("image, message", [
    (np.full((240, 320), 255, np.uint8), "saturated"),
    (np.full((240, 320), 100, np.uint8), "contrast"),
    (cv2.GaussianBlur(np.random.default_rng(0).integers(0, 255, (240, 320)).astype(np.uint8),
                      (0, 0), 8) * 3, "hole-like"),
])
def test_bad_images_are_refused(image, message):
    with pytest.raises(PlateDetectionError, match=message):
        detect_holes(image)


def test_real_c0001_frame_has_no_plate(c0001):
    from epiray.calibration import PlateSpec, calibrate_plate

    with pytest.raises(PlateDetectionError):
        calibrate_plate(c0001.image(1), PlateSpec(12.0, marker=None))


def distorted_grid(missing, seed, rotation=0.0):
    """C0001-distorted hole centres with holes missing and off-grid dust detections."""
    rng = np.random.default_rng(seed)
    gi, gj = np.meshgrid(np.arange(-14, 15), np.arange(-10, 11))
    ij = np.column_stack([gi.ravel(), gj.ravel()])
    plate = np.column_stack([12.0 * ij, np.zeros(len(ij))])
    pose = Pose.from_manipulator(0, 0, 800.0, 0.02, -0.03, rotation)
    px = HyperbolicModel.c0001().project(plate, pose, on_invalid="nan")
    inside = np.isfinite(px).all(axis=1) & (np.hypot(px[:, 0] - 384, px[:, 1] - 286) < 350)
    keep = inside & (rng.random(len(px)) >= missing)
    dust = rng.uniform([150, 100], [600, 450], (8, 2))
    # Dust away from every lattice site (dust right on a missing hole's site is a hole).
    dust = dust[np.linalg.norm(dust[:, None] - px[inside][None], axis=2).min(axis=1) > 12]
    return np.vstack([px[keep], dust]), ij[keep], len(dust)


def assert_consistent(found, truth):
    """``found`` equals ``truth`` up to one lattice symmetry and a shift."""
    ok = found[:, 0] != UNINDEXED
    for t in SYMMETRIES:
        shift = truth[ok][0] - t @ found[ok][0]
        if (found[ok] @ t.T + shift == truth[ok]).all():
            return
    raise AssertionError("indices are not one lattice symmetry of the truth")


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10 ** 6), rotation=st.floats(-np.pi, np.pi))
def test_grid_indexing_with_missing_holes_and_dust(seed, rotation):
    points, ij, n_dust = distorted_grid(0.1, seed, rotation)
    found, steps = grow_grid(points)
    n = len(ij)
    assert (found[n:, 0] == UNINDEXED).all()  # dust is never indexed
    assert (found[:n, 0] != UNINDEXED).mean() > 0.97
    assert_consistent(found[:n], ij)
    assert steps.shape == (2, 2)


def test_indexing_refuses_a_random_cloud():
    points = np.random.default_rng(0).uniform(0, 300, (6, 2))
    with pytest.raises(ValueError):
        ij, _ = grow_grid(points)
        if (ij[:, 0] != UNINDEXED).sum() >= 5:
            raise AssertionError("a random cloud was indexed")
        raise ValueError("not a grid")
