"""Single-view potential flaws: mask, blob response, evidence calibration, features."""

from __future__ import annotations

import numpy as np

from epiray.inspection.features import (
    boxes_around,
    fit_blob_centre,
    fit_blob_centres,
    region_features,
)
from epiray.inspection.parameters import InspectionParameters
from epiray.inspection.potential import (
    LOG_UNITS,
    MAX_EVIDENCE,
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


def _flaw_beside_an_edge(edge_x: float):
    """A wheel-like log image: a blurred step edge at ``edge_x`` and a flaw 3 px beside it.

    Returns the grey image, its flaw-free reference (the same edge 0.5 px away, as an
    imperfectly aligned copy shows it, in the pipeline's ``LOG_UNITS``) and the
    flaw's true centre.
    """
    yy, xx = np.mgrid[:64, :64].astype(float)
    centre = (edge_x + 3.0, 31.6)
    edge = 0.5 * np.tanh((xx - edge_x) / 3.0)
    flaw = 0.12 * np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * 3.0 ** 2))
    noise = np.random.default_rng(5).normal(0.0, 0.004, xx.shape)
    image = np.exp(4.0 + edge + flaw + noise) - 1.0
    reference = LOG_UNITS * (4.0 + 0.5 * np.tanh((xx - edge_x - 0.5) / 3.0))
    return image, reference, np.array(centre)


def test_blob_centre_against_a_reference_is_not_pulled_by_an_edge():
    image, reference, centre = _flaw_beside_an_edge(30.2)
    start = centre + (0.8, -0.6)
    alone = fit_blob_centre(image, start, 3.0, 8)
    # The plane cannot follow the edge: the fit is pulled off the flaw (measured 0.97 px);
    # with the reference (and its shift) as the background it is not (0.04 px).
    assert np.linalg.norm(alone - centre) > 0.7
    with_ref = fit_blob_centre(image, start, 3.0, 8, reference=reference)
    assert np.linalg.norm(with_ref - centre) < 0.12
    # Where the reference does not cover the window the start is returned unchanged.
    reference[25, 35] = np.nan
    assert fit_blob_centre(image, start, 3.0, 8, reference=reference).tolist() == \
        start.tolist()


def test_blob_centres_fitted_together_are_those_fitted_one_by_one():
    # A batch mixes blobs that converge, one too near the border (start returned), one
    # with no reference (start kept) and one whose reference has a hole (start returned):
    # each blob's result must not depend on the others in the batch.
    image, reference, centre = _flaw_beside_an_edge(30.2)
    holed = reference.copy()
    holed[25, 35] = np.nan
    starts = np.array([centre + (0.8, -0.6), centre + (-1.0, 0.5), (3.0, 3.0),
                       centre + (0.3, 0.3), centre + (0.5, 0.0)])
    refs = [reference, reference, reference, None, holed]
    together = fit_blob_centres([image] * 5, starts, 3.0, 8, references=refs)
    alone = [x if r is None else fit_blob_centre(image, x, 3.0, 8, reference=r)
             for x, r in zip(starts, refs, strict=True)]
    np.testing.assert_allclose(together, alone, atol=1e-9)
    assert np.linalg.norm(together[:2] - centre, axis=1).max() < 0.12
    assert together[2:].tolist() == starts[2:].tolist()
    # Without references, blobs of different images and widths, fitting the width too.
    yy, xx = np.mgrid[:50, :50]
    truth = np.array([[24.3, 25.6], [20.8, 27.1], [27.5, 22.2]])
    images = [100 * np.exp(0.01 * yy + 0.15 * np.exp(-((xx - x) ** 2 + (yy - y) ** 2)
                                                      / (2 * s ** 2)))
              for (x, y), s in zip(truth, (2.0, 3.5, 5.0), strict=True)]
    fitted = fit_blob_centres(images, np.rint(truth) + 1.0, 3.0, 14, fit_sigma=True)
    assert np.abs(fitted - truth).max() < 0.02


def test_stacked_least_squares_is_numpy_lstsq_even_when_rank_deficient():
    from epiray.inspection.features import _least_squares

    rng = np.random.default_rng(11)
    a = rng.normal(size=(6, 300, 8))
    a[:, :, 0] *= 1e3  # badly scaled columns (a reference in log units beside offsets)
    a[:, :, 1] *= 1e-3
    a[0, :, 3] = 0.0  # a reference without gradient over the window
    a[1, :, 5] = a[1, :, 4]  # two equal columns
    b = rng.normal(size=(6, 300))
    expected = np.array([np.linalg.lstsq(m, v, rcond=None)[0] for m, v in zip(a, b, strict=True)])
    np.testing.assert_allclose(_least_squares(a, b), expected, rtol=1e-8, atol=1e-12)
