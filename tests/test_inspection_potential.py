"""Single-view potential flaws: mask, blob response, evidence calibration, features."""

from __future__ import annotations

import numpy as np
import pytest

from epiray.inspection.features import boxes_around, region_features
from epiray.inspection.parameters import InspectionParameters
from epiray.inspection.potential import (
    MAX_EVIDENCE,
    _hypot_in_place,
    analyse_frame,
    blob_response,
    casting_mask,
    evidence_levels,
)
from inspection_synth import blob


def _scene(seed=0, noise=1.0):
    rng = np.random.default_rng(seed)
    h, w = 240, 320
    yy, xx = np.mgrid[:h, :w]
    image = 80.0 + 0.1 * xx  # a sloping wall thickness
    image[:, :20] = 10.0  # outside the field
    image[:, 280:] = 220.0  # open background
    image[120:, 20:280] += 40.0  # a straight step edge (thinner wall)
    blob(image, (80.0, 60.0), 10.0, 2.5)
    blob(image, (200.0, 60.0), 10.0, 2.5)
    image += rng.normal(0, noise, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def test_mask_excludes_dark_field_and_open_background():
    m = casting_mask(_scene())
    assert not m[:, :20].any() and not m[:, 280:].any()
    assert m[60, 80] and m[200, 200]
    # the erosion keeps the mask away from the field's border
    assert not m[:, 20:20 + InspectionParameters().mask_erosion_px].any()


def test_blob_response_peaks_on_blob_not_on_straight_edge():
    image = _scene(noise=0.0).astype(np.float32)
    r = blob_response(image, 2.0)
    inner = r[30:230, 60:250]  # away from the corners where the step meets the field
    peak = np.unravel_index(np.argmax(inner), inner.shape)
    assert abs(peak[0] + 30 - 60) <= 1 and min(abs(peak[1] + 60 - 80), abs(peak[1] + 60 - 200)) <= 1
    # a straight step: one Hessian eigenvalue is ~0, the response ~0 along it
    assert r[115:126, 60:230].max() < 0.15 * r[60, 80]  # only the grey-level rounding


def _at_offset(array, offset):
    """A copy of ``array`` that starts ``offset`` bytes past a 64-byte boundary."""
    buffer = np.empty(array.nbytes + 128, np.uint8)
    start = (-buffer.ctypes.data) % 64 + offset
    copy = buffer[start:start + array.nbytes].view(array.dtype).reshape(array.shape)
    copy[...] = array
    return copy


def test_hessian_root_is_plain_ieee_arithmetic_wherever_the_arrays_lie():
    # cv2.magnitude (OpenCV 5.1) differs from this at about a third of the pixels, and by
    # where its output lies: the response of one frame changed from process to process.
    rng = np.random.default_rng(7)
    x, y = rng.normal(size=(2, 572, 768)).astype(np.float32)
    expected = np.sqrt(x * x + y * y)  # numpy: each product, sum and root rounded once
    for offset in range(0, 64, 4):
        assert np.array_equal(_hypot_in_place(_at_offset(x, offset), _at_offset(y, 60 - offset)),
                              expected)


def test_potential_flaws_find_both_blobs_first():
    frame = analyse_frame(_scene())
    top = frame.peaks[:2]
    for target in ([80, 60], [200, 60]):
        assert np.min(np.hypot(*(top - target).T)) <= 1.0
    assert (frame.peak_evidence[:2] > 3.0).all()


def test_evidence_is_calibrated_on_noise():
    # On pure noise the evidence is -log10 of the tail probability: P(e >= 2) ~ 1 %.
    rng = np.random.default_rng(3)
    image = np.full((300, 300), 100.0)
    image[:, :10], image[:, -10:] = 5.0, 240.0
    image = np.clip(np.rint(image + rng.normal(0, 2.0, image.shape)), 0, 255).astype(np.uint8)
    frame = analyse_frame(image)
    ys, xs = np.nonzero(frame.mask)
    e = frame.sample(np.stack([xs, ys], axis=1).astype(float))
    assert 0.005 < np.mean(e >= 2.0) < 0.02
    assert 0.08 < np.mean(e >= 1.0) < 0.12
    # off the image: no evidence
    assert (frame.sample(np.array([[-5.0, 3.0], [np.nan, 1.0], [1e4, 1.0]])) == 0).all()


def test_evidence_tail_is_extrapolated_so_strong_flaws_do_not_rank_among_themselves():
    # Responses of a difference image: an exponential body (noise, residues) and 0.3 % of
    # pixels far beyond it (several strong flaws, each a few hundred pixels).
    rng = np.random.default_rng(5)
    body = rng.exponential(1.0, 99700)
    samples = np.concatenate([body, rng.uniform(20.0, 30.0, 300)]).astype(np.float32)
    tails = np.linspace(0.0, MAX_EVIDENCE, 81)
    ranks, fitted = evidence_levels(samples), evidence_levels(samples, extrapolate=True)
    # Ranked among themselves a response of 20 is one in 330 (evidence 2.5); the tail of
    # the body puts it at about 1e-9, beyond the cap.
    assert abs(np.interp(20.0, ranks, tails) - np.log10(1 / 0.003)) < 0.05
    assert np.interp(20.0, fitted, tails) == MAX_EVIDENCE
    # Up to one in a hundred nothing changes, and on the body alone (an exponential tail)
    # the extrapolation agrees with the ranks: ln(1000) is evidence 3.
    np.testing.assert_array_equal(fitted[:41], ranks[:41])
    plain = evidence_levels(body.astype(np.float32), extrapolate=True)
    assert abs(np.interp(np.log(1000.0), plain, tails) - 3.0) < 0.1


def test_region_features_of_an_analytic_blob():
    image = np.full((61, 61), 100.0)
    blob(image, (30.0, 30.0), 20.0, 3.0)
    f = region_features(image, np.array([[30.0, 30.0]]))
    # centre mean (r <= 2) of 20 exp(-r^2/18) minus the ring (7-11 px, ~0.5)
    assert 16.0 < f["contrast"][0] < 19.5
    # half contrast at r = 3 sqrt(2 ln 2) = 3.5 px: the profile crosses between 3 and 4
    assert f["radius_px"][0] in (3.0, 4.0)
    assert abs(f["elongation"][0] - 1.0) < 0.05
    assert f["profile"].shape == (1, 12) and f["profile"][0, 0] > f["profile"][0, 5]


def test_boxes_are_clipped_and_sized_by_radius():
    b = boxes_around(np.array([[2.0, 50.0], [50.0, 50.0]]), np.array([3.0, 30.0]), (100, 100))
    assert b[0].tolist() == [0.0, 44.0, 8.0, 56.0]
    assert b[1].tolist() == [30.0, 30.0, 70.0, 70.0]  # half-side capped at 20 px


def test_a_frame_analysed_again_like_before_changes_only_near_the_change():
    # The response is normalised by the casting's mean response, the evidence ranked among
    # the casting's pixels: a change anywhere moves both a little everywhere. Kept from the
    # analysis before (``like``), they change only within the normalising window of it.
    image = _scene()
    before = analyse_frame(image)
    again = analyse_frame(image, like=before)
    np.testing.assert_array_equal(again.response, before.response)
    np.testing.assert_array_equal(again.levels, before.levels)
    np.testing.assert_array_equal(again.peaks, before.peaks)
    assert len(before.normalisers) == len(InspectionParameters().sigmas_px)
    changed = image.copy()
    changed[180:200, 100:120] = np.clip(changed[180:200, 100:120].astype(int) + 25, 0, 255)
    like = analyse_frame(changed, like=before)
    plain = analyse_frame(changed)
    yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
    far = before.mask & ((np.abs(yy - 190) > 60) | (np.abs(xx - 110) > 60))
    np.testing.assert_array_equal(like.response[far], before.response[far])
    np.testing.assert_array_equal(like.levels, before.levels)
    assert np.abs(plain.response[far] - before.response[far]).max() > 1e-4
    with pytest.raises(ValueError, match="analysed at 2 scales"):
        analyse_frame(image, InspectionParameters(sigmas_px=(1.5,)), like=before)
