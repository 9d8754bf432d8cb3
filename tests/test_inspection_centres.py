"""Sub-pixel blob centres: against a reference beside an edge, batched, and the stacked
least squares under them."""

from __future__ import annotations

import numpy as np

from epiray.inspection.centres import _least_squares, fit_blob_centre, fit_blob_centres
from epiray.inspection.potential import LOG_UNITS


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
    rng = np.random.default_rng(11)
    a = rng.normal(size=(6, 300, 8))
    a[:, :, 0] *= 1e3  # badly scaled columns (a reference in log units beside offsets)
    a[:, :, 1] *= 1e-3
    a[0, :, 3] = 0.0  # a reference without gradient over the window
    a[1, :, 5] = a[1, :, 4]  # two equal columns
    b = rng.normal(size=(6, 300))
    expected = np.array([np.linalg.lstsq(m, v, rcond=None)[0] for m, v in zip(a, b, strict=True)])
    np.testing.assert_allclose(_least_squares(a, b), expected, rtol=1e-8, atol=1e-12)
