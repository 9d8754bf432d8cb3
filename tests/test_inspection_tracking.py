"""Matching, tracking and 3-D verification on a synthetic sequence with known 3-D flaws."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import CubicModel, HyperbolicModel
from epiray.geometry.triangulation import triangulate
from epiray.geometry.volume import Box
from epiray.inspection import C0001_VOLUME, evaluate_boxes, inspect_sequence
from epiray.inspection.flaws import merge_tracks
from epiray.inspection.matching import match_pairs, rotation_angles
from epiray.inspection.parameters import InspectionParameters
from epiray.inspection.potential import LOG_UNITS
from epiray.inspection.tracking import (
    Track,
    _search_peaks,
    completeness,
    view_weights,
)
from epiray.inspection.verification import _final_points, _reject_ghosts, _weak_track_test
from epiray.inspection.views import ViewSet
from inspection_synth import TRUE_POINTS, synthetic_poses, synthetic_sequence


@pytest.fixture(scope="module")
def sequence():
    return synthetic_sequence()


@pytest.fixture(scope="module")
def inspected(sequence):
    images, poses, model, _ = sequence
    return inspect_sequence(images, poses, model, C0001_VOLUME)


def test_viewset_projection_matches_the_model():
    model = HyperbolicModel.c0001()
    poses = synthetic_poses(5)
    views = ViewSet(model, poses)
    rng = np.random.default_rng(1)
    points = rng.uniform([-120, -120, -40], [0, 40, 10], (50, 3))
    x = views.project(points)
    for k, pose in enumerate(poses):
        expected = model.project(points, pose, on_invalid="nan")
        assert np.allclose(x[k], expected, equal_nan=True, atol=1e-9)


def test_viewset_triangulation_agrees_with_the_nonlinear_one():
    model = HyperbolicModel.c0001()
    poses = synthetic_poses(6)
    views = ViewSet(model, poses)
    x = views.project(TRUE_POINTS)  # (V, N, 2), exact
    points, residuals = views.triangulate(np.arange(6), x)
    assert np.abs(points - TRUE_POINTS).max() < 1e-6 and np.nanmax(residuals) < 1e-6
    noisy = x + np.random.default_rng(2).normal(0, 0.5, x.shape)
    linear, _ = views.triangulate(np.arange(6), noisy)
    full, _ = triangulate(model, poses, noisy)
    assert np.abs(linear - full).max() < 2.0  # both estimates of the same point


def test_rotation_angles_and_weights():
    poses = synthetic_poses(4, step_deg=5.0)
    a = rotation_angles(poses)
    assert np.allclose(np.diag(a), 0.0, atol=1e-5)
    assert np.allclose(a[0, 1:], [5.0, 10.0, 15.0], atol=1e-6)
    assert np.allclose(view_weights(a, 5.0), 1.0)
    assert np.allclose(view_weights(rotation_angles(synthetic_poses(4, step_deg=10.0)), 5.0),
                       2.0)


def test_pairs_triangulate_to_the_true_points():
    model = HyperbolicModel.c0001()
    poses = synthetic_poses(3)
    seeds = [model.project(TRUE_POINTS, p) for p in poses]
    seeds = [np.concatenate([s, [[300.0, 300.0]]]) for s in seeds]  # one unmatched seed each
    hyp = match_pairs(model, poses, seeds, C0001_VOLUME, pair_angle_deg=11.0,
                      tolerance_px=1.0)
    # three true points in each of the 3 pairs (0-1, 0-2, 1-2)
    found = np.min(np.linalg.norm(hyp.points[:, None] - TRUE_POINTS[None], axis=2), axis=1)
    assert (found < 1e-3).sum() == 9
    # a volume that excludes everything yields nothing
    empty = match_pairs(model, poses, seeds, Box([500, 500, 500], [501, 501, 501]),
                        pair_angle_deg=11.0, tolerance_px=1.0)
    assert len(empty) == 0


def test_tracking_finds_the_flaws_and_drops_single_view_blobs(sequence, inspected):
    _, _, _, truth = sequence
    tracked = evaluate_boxes(inspected.detections, truth)
    single = evaluate_boxes(inspected.single_view, truth)
    assert tracked.recall == 1.0 and tracked.precision == 1.0
    assert single.recall == 1.0 and single.precision < 0.3  # the false blobs are there
    assert len(inspected.flaws) == len(TRUE_POINTS)
    error = np.min(np.linalg.norm(np.array([f.position_mm for f in inspected.flaws])[:, None]
                                  - TRUE_POINTS[None], axis=2), axis=0)
    assert error.max() < 1.0  # mm
    assert all(f.reprojection_rms_px < 0.5 for f in inspected.flaws)


def test_views_15_degrees_apart_are_still_paired():
    # No two of these views lie within the 11 degrees set for 5 and 10 degree steps: the
    # pairing angle follows the sequence's step, and the flaws seen in at least five views
    # are found where they are.
    images, poses, model, truth = synthetic_sequence(8, step_deg=15.0)
    result = inspect_sequence(images, poses, model, C0001_VOLUME)
    assert result.parameters.pair_angle_deg == pytest.approx(16.5)
    positions = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    error = np.linalg.norm(positions[:, None] - TRUE_POINTS[None], axis=2).min(axis=0)
    assert len(result.flaws) == 2
    assert np.sort(error)[:2].max() < 0.5  # mm
    assert evaluate_boxes(result.detections, truth).precision > 0.9


def test_gaps_of_missed_detections_are_tolerated_and_predicted():
    # Frame 6 without the flaws' blobs (hidden, say): the tracks bridge the gap, and the
    # flaws get their predicted boxes there, at the projections of their points.
    images, poses, model, truth = synthetic_sequence(seed=4, false_blobs=0)
    blank, _, _, _ = synthetic_sequence(seed=5, false_blobs=0, points=np.zeros((0, 3)))
    images[6] = blank[6]
    r = inspect_sequence(images, poses, model, C0001_VOLUME)
    assert len(r.flaws) == len(TRUE_POINTS)
    long = max(r.flaws, key=lambda f: len(f.frames))
    assert {5, 7}.issubset(long.frames) and len(long.frames) == 11 and 6 not in long.frames
    bridged = [f for f in r.flaws if f.predicted_frames]
    assert len(bridged) == 2 and all(f.predicted_frames == [6] for f in bridged)
    assert r.detection_predicted[6].all() and len(r.detections[6]) == 2
    centres = (r.detections[6][:, :2] + r.detections[6][:, 2:]) / 2
    true = model.project(TRUE_POINTS, poses[6])
    assert np.linalg.norm(centres[:, None] - true[None], axis=2).min(axis=1).max() < 0.5  # px
    # The third, short track ends at frame 5: its lone sighting beyond the gap is dropped,
    # and with it its boxes of frames 6 and 7.
    scores = evaluate_boxes(r.detections, truth)
    assert scores.precision == 1.0 and scores.found == len(np.concatenate(list(
        truth.values()))) - 2
    plain = inspect_sequence(images, poses, model, C0001_VOLUME,
                             InspectionParameters(fill_gaps=False))
    assert len(plain.detections[6]) == 0
    assert evaluate_boxes(plain.detections, truth).found == scores.found - 2


def test_outside_the_volume_is_rejected(sequence):
    images, poses, model, _ = sequence
    # A box that holds only the first flaw: the others are no flaws of this casting.
    box = Box([-55, -8, -30], [-40, 5, -10])
    r = inspect_sequence(images, poses, model, box, InspectionParameters())
    assert len(r.flaws) == 1 and np.linalg.norm(r.flaws[0].position_mm - TRUE_POINTS[0]) < 1


def test_merge_groups_tracks_following_one_flaw():
    views = np.arange(5)
    base = np.stack([np.linspace(100, 140, 5), np.full(5, 50.0)], axis=1)

    def track(offset):
        return Track(np.zeros(3), views, base + offset, np.ones(5), np.zeros(5), 1.0, True)

    groups = merge_tracks([track([0, 0]), track([60, 0]), track([5, 3])], merge_px=16.0)
    assert groups == [[0, 2], [1]]
    # on the same detection, but in one shared view only: not enough to be one flaw
    lone = Track(np.zeros(3), np.array([4, 7, 8]), np.array([base[4], [0, 0], [0, 0]]),
                 np.ones(3), np.zeros(3), 1.0, True)
    assert merge_tracks([track([0, 0]), lone], merge_px=16.0) == [[0], [1]]


def test_merge_keeps_apart_two_flaws_no_point_fits():
    # Two pores 3 mm apart, 12 px apart in every image (within merge_px), each seen in its
    # own part of the sequence: their merged centres switch from one to the other and fit
    # no point (4.7 px RMS). Two maxima of one flaw, 0.5 mm apart, still merge.
    viewset = ViewSet(HyperbolicModel.c0001(), synthetic_poses(20))
    rng = np.random.default_rng(3)

    def track(point, views, evidence):
        pixels = viewset.project(point[None], views)[:, 0] + rng.normal(0, 0.3, (len(views), 2))
        return Track(point, views, pixels, np.full(len(views), evidence), np.zeros(len(views)),
                     evidence * len(views), True)

    first = track(TRUE_POINTS[0], np.arange(0, 14), 2.0)
    second = track(TRUE_POINTS[0] + [3.0, 0.0, 0.0], np.arange(6, 20), 1.5)
    maximum = track(TRUE_POINTS[0] + [0.2, 0.0, 0.5], np.arange(6, 20), 1.5)
    apart = np.linalg.norm(second.pixels[:8] - first.pixels[6:], axis=1)
    assert 10 < apart.min() and apart.max() < 16
    assert merge_tracks([first, second], 16.0) == [[0, 1]]  # the images alone
    assert merge_tracks([first, second], 16.0, viewset, max_rms_px=3.0) == [[0], [1]]
    assert merge_tracks([first, maximum], 16.0, viewset, max_rms_px=3.0) == [[0, 1]]
    # as close as the images of one flaw: joined whatever their points
    assert merge_tracks([first, second], 16.0, viewset, same_px=13.0, max_rms_px=3.0) == [[0, 1]]


def test_cost_is_linear_in_the_number_of_frames():
    # Hypotheses per frame stay bounded when the sequence grows (no combinatorial growth).
    counts = []
    for n in (8, 16):
        images, poses, model, _ = synthetic_sequence(n_frames=n, seed=6)
        counts.append(inspect_sequence(images, poses, model, C0001_VOLUME).hypotheses / n)
    assert counts[1] < 1.6 * counts[0]


def test_viewset_refinement_matches_the_geometry_triangulation():
    # The pixel-error minimum found by ViewSet.refine equals epiray.geometry's LM result.
    model = HyperbolicModel.c0001()
    poses = synthetic_poses(8)
    views = ViewSet(model, poses)
    x = views.project(TRUE_POINTS[:1])[:, 0] + np.random.default_rng(7).normal(0, 0.7, (8, 2))
    start, _ = views.triangulate(np.arange(8), x)
    point, residuals = views.refine(np.arange(8), x, start)
    oracle, oracle_res = triangulate(model, poses, x)
    assert np.abs(point - oracle).max() < 1e-3
    assert np.allclose(residuals, oracle_res, atol=1e-4)


def _final_track(views, pixels):
    n = len(pixels)
    return Track(np.zeros(3), np.arange(n), pixels, np.full(n, 3.0), np.zeros(n), 20.0, True)


@pytest.mark.parametrize("kind", ["hyperbolic", "cubic", "linear"])
def test_viewset_jacobian_in_closed_form_matches_central_differences(kind):
    hyperbolic = HyperbolicModel.c0001()
    model = {"hyperbolic": hyperbolic,
             "cubic": CubicModel.fit_to_model(hyperbolic, (572, 768)),
             "linear": hyperbolic.linearized(image_size=(572, 768))}[kind]
    views = ViewSet(model, synthetic_poses(6))
    step = 1e-4  # mm
    for point in TRUE_POINTS:
        pixels, jac = views.project_with_jacobian(point, np.arange(6))
        probes = views.project(point + np.concatenate([step * np.eye(3), -step * np.eye(3)]))
        numeric = ((probes[:, :3] - probes[:, 3:]) / (2 * step)).transpose(0, 2, 1)
        assert np.allclose(pixels, views.project(point[None])[:, 0], rtol=0, atol=1e-9)
        assert np.allclose(jac, numeric.reshape(-1, 3), rtol=1e-6, atol=1e-6)


def test_robust_refinement_of_many_points_is_each_one_refined_alone():
    # One batched Gauss-Newton over tracks of different lengths, one with a view that has
    # no centre, gives each point exactly what a call of its own gives it, and each is a
    # stationary point of its Cauchy loss (converged, not stopped after a number of rounds).
    model = HyperbolicModel.c0001()
    views = ViewSet(model, synthetic_poses(12))
    rng = np.random.default_rng(3)
    exact = views.project(TRUE_POINTS)
    seen = [np.arange(12), np.arange(2, 9), np.array([0, 3, 5, 7, 9, 11])]
    centres = [exact[v, t] + rng.normal(0.0, 0.4, (len(v), 2)) for t, v in enumerate(seen)]
    centres[0][[1, 6]] += [[5.0, -4.0], [-3.0, 6.0]]  # two views pulled off
    centres[1][3] = np.nan  # a view without a centre
    starts = TRUE_POINTS[:3] + rng.normal(0.0, 2.0, (3, 3))
    points, residuals = views.robust_refine_many(seen, centres, starts, scale_px=1.0)
    for t, v in enumerate(seen):
        point, r = views.robust_refine(v, centres[t], starts[t], scale_px=1.0)
        assert np.array_equal(point, points[t]) and np.array_equal(r, residuals[t], equal_nan=True)
        x, jac = views.project_with_jacobian(point, v)
        ok = np.isfinite(x - centres[t]).all(axis=1)
        weight = np.repeat(1.0 / (1.0 + r ** 2), 2)[np.repeat(ok, 2)]
        gradient = (jac[np.repeat(ok, 2)] * weight[:, None]).T @ (x - centres[t])[ok].ravel()
        assert np.abs(gradient).max() < 1e-5  # px^2 per mm
        assert np.isnan(residuals[1][3]) if t == 1 else np.isfinite(r).all()
    # the two pulled views overruled, as plain least squares does not
    plain, _ = views.refine(seen[0], centres[0], starts[0])
    error = np.linalg.norm(points[0] - TRUE_POINTS[0])
    assert error < 1.0 and error < 0.5 * np.linalg.norm(plain - TRUE_POINTS[0])


def test_view_scales_weigh_each_view_by_how_well_its_centre_is_known():
    # Five views along a short arc, the depth weakly determined: one view's centre pulled
    # off by a pixel and a half, as an edge beside a flaw pulls it, moves the point by
    # millimetres when it counts as much as the others.
    model = HyperbolicModel.c0001()
    views = ViewSet(model, synthetic_poses(5))
    rng = np.random.default_rng(5)
    truth = TRUE_POINTS[1]
    ids = np.arange(5)
    centres = views.project(truth[None])[:, 0] + rng.normal(0.0, 0.1, (5, 2))
    centres[0] += [1.2, -0.9]
    start = truth + [0.5, -0.5, 3.0]
    same, r_same = views.robust_refine(ids, centres, start)
    ones, r_ones = views.robust_refine(ids, centres, start, view_scales=np.ones(5))
    assert np.array_equal(same, ones) and np.array_equal(r_same, r_ones)
    # Cauchy's weights out of the way, the scales are those of weighted least squares
    scales = np.array([3.0, 1.0, 0.8, 1.2, 1.0])
    point, _ = views.robust_refine(ids, centres, start, scale_px=1e9, view_scales=scales)
    weighted, _ = views.refine(ids, centres, start, iterations=50, weights=1.0 / scales ** 2)
    assert np.allclose(point, weighted, atol=1e-6)
    # the pulled view known four times less well: its pull is mostly gone
    told, _ = views.robust_refine(ids, centres, start, view_scales=[4.0, 1, 1, 1, 1])
    error, unweighted = (np.linalg.norm(p - truth) for p in (told, same))
    assert unweighted > 1.0 and error < 0.25 * unweighted


def test_final_centres_one_failed_view_is_dropped_a_scatter_is_rejected():
    model = HyperbolicModel.c0001()
    poses = synthetic_poses(12)
    views = ViewSet(model, poses)
    params = InspectionParameters()
    rng = np.random.default_rng(11)
    truth = TRUE_POINTS[0]
    exact = views.project(truth[None])[:, 0]
    pulled = exact + rng.normal(0.0, 0.3, exact.shape)
    pulled[4] += [9.0, -6.0]  # one view's centre fit pulled away by a neighbour
    scattered = exact + rng.normal(0.0, 4.0, exact.shape)  # a seam followed along its length
    less_pulled = pulled.copy()
    less_pulled[4] -= [4.5, -3.0]
    # Against flaw-free references, all tracks in one call as the pipeline makes it: the
    # failed view is dropped, the point is unharmed; centres that fit no point are rejected.
    track, seam = _final_track(views, pulled), _final_track(views, scattered)
    _final_points(views, [track, seam], params, with_references=True)
    assert track.accepted and 4 not in track.views and len(track.views) == 11
    assert np.linalg.norm(track.position - truth) < 0.5
    assert np.abs(track.residuals).max() < 1.5
    assert not seam.accepted and "after the final centres" in seam.reason
    # On the raw images the RMS decides: 11 px in one of 12 views is over 3 px RMS, and the
    # same centres less pulled pass with all their views; the scatter is rejected again.
    raw, less, seam = (_final_track(views, x) for x in (pulled, less_pulled, scattered))
    _final_points(views, [raw, less, seam], params, with_references=False)
    assert not raw.accepted and raw.reason.startswith("residual")
    assert less.accepted and len(less.views) == 12
    assert not seam.accepted and "after the final centres" in seam.reason
    # One call over several tracks gives each what a call of its own gives it.
    alone = _final_track(views, pulled)
    _final_points(views, [alone], params, with_references=True)
    assert np.array_equal(alone.views, track.views)
    assert np.allclose(alone.position, track.position, rtol=0, atol=1e-9)


def _difference_images(n, shape, centre, sigma_xy, amplitude, seed):
    """Fit images as the pipeline makes them against references: exp(positive log diff)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    blob = amplitude * np.exp(-((xx - centre[0]) ** 2 / (2 * sigma_xy[0] ** 2)
                                + (yy - centre[1]) ** 2 / (2 * sigma_xy[1] ** 2)))
    return [np.exp(np.maximum(blob + rng.normal(0.0, 0.5, shape), 0.0) / LOG_UNITS)
            for _ in range(n)]


def test_weak_tracks_are_kept_only_when_their_detections_look_like_one_blob():
    params = InspectionParameters()
    n, centre = 6, np.array([40.0, 30.0])
    pixels = np.tile(centre, (n, 1))

    def judged(images):
        track = Track(np.zeros(3), np.arange(n), pixels.copy(), np.full(n, 2.6), np.zeros(n),
                      params.weak_score + 0.5, True)
        _weak_track_test(track, images, params)
        return track

    # A round flaw, 3 px sigma, 4 log units (about 8 % contrast): kept.
    round_flaw = judged(_difference_images(n, (60, 80), centre, (3.0, 3.0), 4.0, 1))
    assert round_flaw.accepted, round_flaw.reason
    assert round_flaw.features["elongation"] < 1.2
    assert round_flaw.features["relative_contrast"] > 0.05
    # What references leave of an edge: a bright strip as strong, 12 px by 1.5 px.
    strip = judged(_difference_images(n, (60, 80), centre, (12.0, 1.5), 4.0, 2))
    assert not strip.accepted and "not one blob" in strip.reason
    assert strip.features["elongation"] > 2.0
    # Noise only: nothing brighter than its ring.
    noise = judged(_difference_images(n, (60, 80), centre, (3.0, 3.0), 0.0, 3))
    assert not noise.accepted and noise.features["relative_contrast"] < 0.01
    # A strong track in as few views as weak_max_views is judged the same way, and says why.
    short = Track(np.zeros(3), np.arange(params.weak_max_views),
                  np.tile(centre, (params.weak_max_views, 1)),
                  np.full(params.weak_max_views, 3.9), np.zeros(params.weak_max_views),
                  params.background_min_score + 4.0, True)
    _weak_track_test(short, _difference_images(params.weak_max_views, (60, 80), centre,
                                               (12.0, 1.5), 4.0, 4), params)
    assert not short.accepted
    assert short.reason.startswith(f"seen in {params.weak_max_views} views")
    # Without images there is nothing to judge the shape on: a weak track stays rejected.
    assert not judged(None).accepted


def test_a_faint_flaw_entering_the_field_late_is_kept_only_as_a_weak_track():
    # One faint blob that enters the image in the 8th of 12 views: five views, score ~10.
    from epiray.inspection.potential import analyse_frame
    from epiray.inspection.tracking import score_hypotheses, track_flaws

    point = TRUE_POINTS[:1]
    images, poses, model, truth = synthetic_sequence(12, seed=3, amplitude=2.5, false_blobs=0,
                                                     points=point, first_deg=0.0)
    assert sum(len(t) for t in truth.values()) == 5
    order = sorted(images)
    pose_list = [poses[f] for f in order]
    views, angles = ViewSet(model, pose_list), rotation_angles(pose_list)

    def track_of(params, with_references):
        frames = [analyse_frame(images[f], params) for f in order]
        hyp = match_pairs(model, pose_list, [f.peaks[: params.seeds_per_frame] for f in frames],
                          C0001_VOLUME, pair_angle_deg=params.pair_angle_deg,
                          tolerance_px=params.epipolar_tolerance_px)
        scores = score_hypotheses(views, frames, hyp, angles, params)
        tracks = track_flaws(views, frames, hyp, scores, angles, C0001_VOLUME, params,
                             [images[f] for f in order], with_references=with_references)
        return min(tracks, key=lambda t: np.linalg.norm(t.position - point[0]))

    params = InspectionParameters()
    weak = track_of(params, with_references=True)
    assert params.weak_score <= weak.score < params.background_min_score
    assert len(weak.views) == 5
    assert weak.accepted and np.linalg.norm(weak.position - point[0]) < 1.0
    assert weak.features["elongation"] < 1.3
    # On raw images (no references) the score alone decides, and so does it with the tier off.
    raw = track_of(params, with_references=False)
    assert not raw.accepted and raw.reason.startswith("score")
    off = track_of(InspectionParameters(weak_score=params.background_min_score),
                   with_references=True)
    assert not off.accepted and off.reason.startswith("score")


def test_completeness_counts_only_views_where_the_flaw_lies_wholly_in_the_mask():
    class Views:  # the point's projection in five views; in view 3 it is 3 px inside
        def project(self, points, indices):
            x = np.array([[40.0, 30.0], [35.0, 30.0], [30.0, 30.0], [13.0, 30.0], [25.0, 30.0]])
            return x[np.asarray(indices)][:, None, :]

    from epiray.inspection.potential import FrameEvidence

    mask = np.zeros((60, 80), bool)
    mask[:, 10:] = True  # the casting's image starts at x = 10
    empty = np.zeros(mask.shape, np.float32)
    frame = FrameEvidence(mask, empty, empty, np.array([np.inf]), np.zeros((0, 2)), np.zeros(0))
    track = Track(np.zeros(3), np.array([0, 1, 2, 4]), np.zeros((4, 2)), np.full(4, 3.0),
                  np.zeros(4), 20.0)
    frames = [frame] * 5
    assert completeness(Views(), frames, track) == pytest.approx(0.8)
    # At the mask's edge the flaw is half cut off: that view is not one it must be seen in.
    assert completeness(Views(), frames, track, margin_px=6.0) == pytest.approx(1.0)
    assert completeness(Views(), frames, track, margin_px=2.0) == pytest.approx(0.8)
    # Nor does a detection there count: seen at the edge but missed in view 2, the track is
    # seen in three of the four views it must be seen in.
    edge = Track(np.zeros(3), np.array([0, 1, 3, 4]), np.zeros((4, 2)), np.full(4, 3.0),
                 np.zeros(4), 20.0)
    assert completeness(Views(), frames, edge, margin_px=6.0) == pytest.approx(0.75)
    assert completeness(Views(), frames, edge) == pytest.approx(0.8)


def test_structures_repeating_with_the_part_are_rejected():
    # Blobs at a point and at its copies every 72 degrees: a "structure" of a 5-fold part.
    from epiray.inspection.structures import symmetric_copies

    point = TRUE_POINTS[1]
    ring = np.concatenate([point[None], symmetric_copies(point, 5)])
    images, poses, model, _ = synthetic_sequence(n_frames=24, seed=8, false_blobs=0,
                                                 points=np.concatenate([ring,
                                                                        TRUE_POINTS[:1]]))
    plain = inspect_sequence(images, poses, model, C0001_VOLUME)
    # The copy-evidence test alone (no flaw-free reference from copy views: the synthetic
    # images draw blobs only inside a window, so they are not symmetric where it cuts them).
    known = inspect_sequence(images, poses, model, C0001_VOLUME,
                             InspectionParameters(symmetry_order=5, copy_offset_deg=0.0))
    near = [np.min(np.linalg.norm(np.array([f.position_mm for f in r.flaws]) - point, axis=1))
            for r in (plain, known)]
    assert near[0] < 1.0  # without knowledge of the part it is (wrongly) a flaw
    assert near[1] > 5.0  # with it, rejected as a structure
    # the lone flaw (no copies) survives
    assert np.min(np.linalg.norm(np.array([f.position_mm for f in known.flaws])
                                 - TRUE_POINTS[0], axis=1)) < 1.0


def test_a_ghost_is_only_of_a_stronger_track_that_stays_a_flaw():
    # Against references from copy views, a flaw of a copy view leaves a ghost at the flaw's
    # symmetric copy. A track there is rejected when the stronger track is a flaw in the
    # end and brighter in its views, and kept when that track fails its own final test (it
    # then leaves no ghost) or when the track is the brighter of the two (a real flaw that
    # happens to lie beside the copy).
    from epiray.inspection.structures import symmetric_copies

    views = ViewSet(HyperbolicModel.c0001(), synthetic_poses(12))
    params = InspectionParameters(symmetry_order=5)
    source = TRUE_POINTS[0]
    copy = symmetric_copies(source, 5)[0]
    seen = np.arange(6)

    def track(point, score, evidence, shift=(0.0, 0.0)):
        pixels = views.project(point[None], seen)[:, 0] + shift
        return Track(point, seen, pixels, np.full(6, evidence), np.zeros(6), score, True)

    for source_stays in (True, False):
        strong, beside = track(source, 30.0, 3.0), track(copy, 10.0, 2.2, (6.0, -5.0))
        apart, brighter = track(copy, 10.0, 2.2, (30.0, 0.0)), track(copy, 9.0, 3.5, (6.0, 5.0))
        if not source_stays:
            strong.accepted, strong.reason = False, "median residual 3.1 px"
        _reject_ghosts(views, [beside, strong, apart, brighter], params)
        assert beside.accepted is not source_stays
        assert source_stays is ("ghost" in beside.reason)
        assert apart.accepted  # 30 px from the copy: no ghost of it
        assert brighter.accepted  # brighter than the flaw whose copy it lies beside
        assert strong.accepted is source_stays


def test_position_sigma_matches_the_spread_of_noisy_triangulations():
    # Monte Carlo: 0.7 px of noise on 8 views 5 deg apart; the first-order standard
    # deviation must match the empirical spread of the refined points (within 15 %), and
    # depth (Z, nearly along the beam) is the weak direction.
    model = HyperbolicModel.c0001()
    poses = synthetic_poses(8)
    views = ViewSet(model, poses)
    truth = TRUE_POINTS[0]
    clean = views.project(truth[None])[:, 0]
    rng = np.random.default_rng(11)
    points = []
    for _ in range(300):
        x = clean + rng.normal(0.0, 0.7, clean.shape)
        points.append(views.refine(np.arange(8), x, truth)[0])
    spread = np.std(points, axis=0)
    exact = np.full(8, 0.7 * np.sqrt((2 * 8 - 3) / 8))  # residuals whose estimate is 0.7 px
    sigma = views.position_sigma(np.arange(8), truth, exact)
    assert np.allclose(sigma, spread, rtol=0.15)
    assert sigma[2] > 3 * max(sigma[0], sigma[1])
    assert np.isnan(views.position_sigma(np.arange(1), truth, np.ones(1))).all()


def test_peak_search_matches_a_pixel_by_pixel_search():
    # Random responses with flat zero areas; centres inside, at the borders, outside and
    # NaN. The reference search visits every pixel within the radius in row order.
    from epiray.inspection.potential import FrameEvidence

    rng = np.random.default_rng(3)
    h, w = 40, 50
    frames = []
    for _ in range(6):
        response = rng.gamma(2.0, 1.0, (h, w)).astype(np.float32)
        response[rng.random((h, w)) < 0.3] = 0.0
        frames.append(FrameEvidence(np.ones((h, w), bool), response, response,
                                    np.linspace(0, 12, 81), np.zeros((0, 2)), np.zeros(0)))
    centres = np.array([[20.3, 17.8], [0.4, 2.2], [49.6, 39.1], [60.0, 20.0],
                        [np.nan, 5.0], [25.0, -3.2]])
    radius = 3.0
    pixels, evidence = _search_peaks(frames, centres, radius)
    for frame, c, x, e in zip(frames, centres, pixels, evidence, strict=True):
        best, at = 0.0, None
        if np.isfinite(c).all():
            for yy in range(h):
                for xx in range(w):
                    near = (abs(xx - round(c[0])) <= 3 and abs(yy - round(c[1])) <= 3
                            and (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= radius ** 2)
                    if near and frame.response[yy, xx] > best:
                        best, at = frame.response[yy, xx], (xx, yy)
        if at is None:
            assert np.isnan(x).all() and np.isnan(e)
            continue
        wsum = sx = sy = 0.0
        for yy in range(at[1] - 1, at[1] + 2):
            for xx in range(at[0] - 1, at[0] + 2):
                if 0 <= yy < h and 0 <= xx < w and abs(xx - round(c[0])) <= 3 and \
                        abs(yy - round(c[1])) <= 3 and \
                        (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= radius ** 2:
                    v = float(frame.response[yy, xx])
                    wsum, sx, sy = wsum + v, sx + v * xx, sy + v * yy
        np.testing.assert_allclose(x, [sx / wsum, sy / wsum], atol=1e-5)
        assert e == pytest.approx(float(frame.evidence(best)))


def test_a_copy_at_a_known_flaw_does_not_make_a_track_a_structure():
    # Two flaws, the second at the first's symmetric place (one step back): the first's
    # copy there shows the second's evidence, and the first is taken for a structure. Once
    # the second is a known flaw, that copy is ignored: the other copies show nothing.
    from epiray.inspection.potential import analyse_frame
    from epiray.inspection.structures import copy_evidence_ratio, symmetric_copies

    point = TRUE_POINTS[1]
    other = symmetric_copies(point, 5, steps=[-1])[0]
    images, poses, model, _ = synthetic_sequence(n_frames=24, seed=8, false_blobs=0,
                                                 points=np.stack([point, other]))
    order = sorted(images)
    views = ViewSet(model, [poses[f] for f in order])
    frames = [analyse_frame(images[f]) for f in order]
    seen = np.arange(len(order))
    pixels = views.project(point[None])[:, 0]
    evidence = np.array([frames[k].sample(pixels[k][None])[0] for k in seen])
    track = Track(point, seen, pixels, evidence, np.zeros(len(seen)), 20.0, True)
    ratio = {name: copy_evidence_ratio(views, frames, track, 5, 1.5, known=known)
             for name, known in (("none", None), ("other", other[None]),
                                 ("itself", point[None]), ("elsewhere", TRUE_POINTS[:1]))}
    # Measured: 1.62 (the second flaw is the brighter in these views), 0 once it is known.
    assert ratio["none"] > 1.0
    assert ratio["other"] == 0.0
    assert ratio["itself"] == ratio["elsewhere"] == ratio["none"]  # no copy lies there
