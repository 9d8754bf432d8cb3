"""Box- and flaw-level evaluation: the matching rule and the counts, on hand-made cases; the
matched-filter SNR of known flaw images on analytic ones; the errors of measured sizes; the
combined evidence of points against SciPy's Fisher method."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import combine_pvalues

from epiray import HyperbolicModel
from epiray.inspection.evaluation import (
    box_matches,
    combined_evidence,
    evaluate_boxes,
    evaluate_flaws,
    ignored_flaws,
    matched_filter_snr,
    size_errors,
    split_by_size,
    without_boxes,
)
from epiray.inspection.potential import MAX_EVIDENCE, FrameEvidence
from epiray.inspection.views import ViewSet
from inspection_synth import synthetic_poses


def test_iou_and_centre_rules():
    truth = np.array([[10.0, 10.0, 30.0, 30.0]])
    # IoU 1: same box; IoU 0.36 (12x12 inside 20x20 ... offset): overlap rule
    assert box_matches([[10, 10, 30, 30]], truth)[0, 0]
    # centre of the detection inside the truth although IoU is tiny
    assert box_matches([[19, 19, 21, 21]], truth)[0, 0]
    # centre of the truth (20, 20) inside a large detection
    assert box_matches([[0, 0, 100, 100]], truth)[0, 0]
    # disjoint
    assert not box_matches([[40, 40, 50, 50]], truth)[0, 0]
    # IoU exactly computable: boxes [0,0,10,10] and [5,0,15,10]: 50 / 150 = 0.333 >= 0.3,
    # neither centre inside the other (5, 5) vs (10, 5): (10, 5) is inside [0, 10] -> match
    # anyway; shift so that only IoU decides: [0,0,10,10] vs [6,0,16,10]: IoU 40/160 = 0.25
    assert not box_matches([[0, 0, 10, 10]], [[6.0, 0.0, 16.0, 10.0]], iou_min=0.3)[0, 0]
    assert box_matches([[0, 0, 10, 10]], [[6.0, 0.0, 16.0, 10.0]], iou_min=0.25)[0, 0]


def test_counts_recall_precision():
    detections = {1: np.array([[0, 0, 10, 10], [100, 100, 110, 110]]),
                  2: np.array([[50, 50, 60, 60]])}
    truth = {1: np.array([[2, 2, 12, 12]]), 2: np.array([[52, 52, 62, 62]]),
             3: np.array([[0, 0, 5, 5]])}
    s = evaluate_boxes(detections, truth)
    assert (s.truth, s.found, s.detections, s.correct) == (3, 2, 3, 2)
    assert s.recall == 2 / 3 and s.precision == 2 / 3
    # restricted to frame 1 only
    s1 = evaluate_boxes(detections, truth, frames=[1])
    assert (s1.truth, s1.found, s1.detections, s1.correct) == (1, 1, 2, 1)


def test_empty_cases_are_nan_not_errors():
    s = evaluate_boxes({}, {})
    assert np.isnan(s.recall) and np.isnan(s.precision)
    f = evaluate_flaws(np.zeros((0, 3)), [[0, 0, 0]])
    assert f.found == 0 and f.recall == 0.0 and np.isnan(f.precision)


def test_flaw_level_distances():
    s = evaluate_flaws([[0, 0, 0.4], [30, 0, 0], [31, 0, 0]], [[0, 0, 0], [30, 2, 0]],
                       max_distance_mm=3.0)
    assert (s.truth, s.found, s.flaws, s.correct) == (2, 2, 3, 3)
    assert np.allclose(sorted(s.errors_mm), [0.4, 2.0])


boxes = st.lists(st.tuples(st.floats(0, 500), st.floats(0, 400), st.floats(2, 40),
                           st.floats(2, 40)), min_size=1, max_size=6)


@settings(max_examples=40, deadline=None)
@given(boxes)
def test_truth_against_itself_is_perfect(items):
    b = np.array([[x, y, x + w, y + h] for x, y, w, h in items])
    s = evaluate_boxes({1: b}, {1: b})
    assert s.recall == 1.0 and s.precision == 1.0


@settings(max_examples=40, deadline=None)
@given(boxes)
def test_matching_is_symmetric(items):
    b = np.array([[x, y, x + w, y + h] for x, y, w, h in items])
    shifted = b + 7.0
    assert (box_matches(b, shifted) == box_matches(shifted, b).T).all()


def test_matched_filter_snr_of_gaussian_blobs_in_white_noise():
    # sum of g**2 over a Gaussian of amplitude a and scale s is pi (a s)**2, so the matched
    # filter's SNR in white noise of standard deviation n is sqrt(pi) a s / n.
    yy, xx = np.mgrid[:200, :300]
    blobs = [(60.0, 70.0, 1.5, 2.0), (150.0, 120.0, 0.6, 4.0), (240.0, 60.0, 3.0, 6.0)]
    signal = sum(a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * s * s))
                 for x, y, a, s in blobs)
    noise = np.random.default_rng(3).normal(0.0, 0.4, signal.shape)
    radii = [max(30.0, 8 * s) for *_, s in blobs]  # a MAD over fewer pixels is off by > 3 %
    snr = matched_filter_snr(signal, noise, [b[:2] for b in blobs], radii)
    expected = [np.sqrt(np.pi) * a * s / 0.4 for _, _, a, s in blobs]
    np.testing.assert_allclose(snr, expected, rtol=0.06)


def test_matched_filter_snr_counts_only_the_mask_and_needs_pixels():
    yy, xx = np.mgrid[:100, :100]
    signal = np.exp(-((xx - 50.0) ** 2 + (yy - 50.0) ** 2) / 8.0)
    noise = np.random.default_rng(4).normal(0.0, 0.2, signal.shape)
    mask = xx < 60
    wild = np.where(mask, noise, 1e3)  # outside the mask the clutter must not count
    inside = matched_filter_snr(signal, noise, [[50, 50]], 20, mask)
    np.testing.assert_allclose(matched_filter_snr(signal, wild, [[50, 50]], 20, mask), inside)
    assert abs(inside[0] / (np.sqrt(np.pi) * 2.0 / 0.2) - 1) < 0.1
    # a window off the image, or over too few clutter pixels, has no SNR
    far = matched_filter_snr(signal, noise, [[500, 500], [99, 50]], [10, 1], mask)
    assert np.isnan(far).all()


def test_size_errors_against_the_mean_extent_of_each_found_flaw():
    truth = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [40.0, 0.0, 0.0]])
    extents = np.array([[2.0, 3.0, 4.0], [5.0, 5.0, 5.0], [3.0, 3.0, 3.0]])
    # Found within 3 mm: the first (measured 3.3 mm), the second (not measured); the third
    # has no flaw near it.
    errors = size_errors([[0.5, 0.0, 0.0], [21.0, 1.0, 0.0], [60.0, 0.0, 0.0]],
                         [3.3, np.nan, 3.0], truth, extents)
    assert errors[0] == pytest.approx(0.1) and np.isnan(errors[1]) and np.isnan(errors[2])
    assert np.isnan(size_errors(np.zeros((0, 3)), [], truth, extents)).all()


def _flat_frame(shape, evidence: float, mask=None) -> FrameEvidence:
    """A frame whose evidence is ``evidence`` at every pixel: its response levels are the
    evidence steps themselves (0 to ``MAX_EVIDENCE`` by 0.05)."""
    mask = np.ones(shape, bool) if mask is None else mask
    dilated = np.full(shape, evidence, np.float32)
    levels = np.linspace(0.0, MAX_EVIDENCE, 81)
    return FrameEvidence(mask, dilated, dilated, levels, np.zeros((0, 2)), np.zeros(0))


def test_combined_evidence_is_fishers_method_over_the_views_in_the_casting():
    views = ViewSet(HyperbolicModel.c0001(), synthetic_poses(6))
    shape = (572, 768)
    values = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    frames = [_flat_frame(shape, e) for e in values]
    point = np.array([[-60.0, -40.0, -15.0]])
    x = views.project(point)[:, 0]
    # the last two views do not see the point's casting: they must not count
    for k in (4, 5):
        xi, yi = np.rint(x[k]).astype(int)
        frames[k].mask[yi - 3:yi + 4, xi - 3:xi + 4] = False
    evidence, n = combined_evidence(views, frames, np.vstack([point, [[1e4, 0, 0]]]))
    oracle = combine_pvalues(10.0 ** -np.array(values[:4]), method="fisher").pvalue
    assert n.tolist() == [4, 0]
    np.testing.assert_allclose(evidence[0], -np.log10(oracle), rtol=1e-9)
    assert np.isnan(evidence[1])  # off every view
    # one view gives back its own evidence
    one, _ = combined_evidence(ViewSet(views.model, views.poses[:1]), frames[:1], point)
    np.testing.assert_allclose(one, [0.5], rtol=1e-9)


def test_flaws_under_a_size_do_not_count_either_way():
    """A 2 mm size class, counted by hand: the small flaw's boxes leave the truth, and the
    detections on it are neither correct nor false; a detection elsewhere is still false,
    and a missed large flaw's box still missed. In 3-D, what lies within 3 mm of it."""
    big = {"id": 1, "position_mm": [0.0, 0.0, 0.0], "equivalent_diameter_mm": 3.1,
           "frames": [1, 2], "boxes": [[0, 0, 10, 10], [2, 0, 12, 10]]}
    small = {"id": 2, "position_mm": [40.0, 0.0, 0.0], "equivalent_diameter_mm": 1.7,
             "frames": [1, 2], "boxes": [[50, 50, 56, 56], [52, 50, 58, 56]]}
    missed = {"id": 3, "position_mm": [0.0, 40.0, 0.0], "equivalent_diameter_mm": 2.0,
              "frames": [2], "boxes": [[90, 90, 99, 99]]}
    counted, smaller, ignore = split_by_size([big, small, missed], 2.0)
    assert [r["id"] for r in counted] == [1, 3] and [r["id"] for r in smaller] == [2]
    truth = {1: np.array([[0, 0, 10, 10], [50, 50, 56, 56], [200, 200, 210, 210]]),
             2: np.array([[2, 0, 12, 10], [52, 50, 58, 56], [90, 90, 99, 99]])}
    kept = without_boxes(truth, ignore)
    assert kept[1].tolist() == [[0, 0, 10, 10], [200, 200, 210, 210]]  # a real flaw's box stays
    detections = {1: np.array([[1, 1, 10, 10], [50, 51, 56, 56], [300, 300, 309, 309]]),
                  2: np.array([[2, 1, 12, 10], [52, 50, 57, 56]])}
    plain = evaluate_boxes(detections, truth)
    assert (plain.truth, plain.found, plain.detections, plain.correct) == (6, 4, 5, 4)
    by_size = evaluate_boxes(detections, kept, ignore=ignore)
    assert (by_size.truth, by_size.found, by_size.detections, by_size.correct) == (4, 2, 3, 2)
    near_small = ignored_flaws([[0.5, 0, 0], [40.5, 0, 0], [80, 0, 0], [41, 1, 1]],
                               [r["position_mm"] for r in smaller])
    assert near_small.tolist() == [False, True, False, True]


def test_a_size_class_needs_the_equivalent_diameters_and_boxes():
    old = {"id": 4, "position_mm": [0.0, 0.0, 0.0], "size_mm": [3, 3, 3], "frames": [1]}
    with pytest.raises(ValueError, match=r"S0001/flaws.json: flaw 4 .*older epiray"):
        split_by_size([old], 2.0, "S0001/flaws.json")
