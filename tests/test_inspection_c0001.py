"""The inspection on the real C0001 frames (skipped without the data): global parameters."""

from __future__ import annotations

import numpy as np
import pytest

from epiray.inspection import C0001_VOLUME, InspectionParameters, evaluate_boxes, inspect_series
from epiray.inspection.ground_truth import link_ground_truth


@pytest.fixture(scope="module")
def c0001_result(c0001):
    result, skipped, source = inspect_series(c0001)
    assert not skipped and "C0001" in source
    return result


def test_box_level_targets_after_tracking(c0001, c0001_result):
    truth = {f: c0001.ground_truth(f) for f in c0001.frames}
    tracked = evaluate_boxes(c0001_result.detections, truth)
    single = evaluate_boxes(c0001_result.single_view, truth)
    # Measured 0.980 / 0.960 (single view: 0.879 / 0.130).
    assert tracked.recall >= 0.95 and tracked.precision >= 0.95
    assert single.precision < 0.2  # what tracking removes


def test_every_physical_flaw_is_found_once(c0001, c0001_result):
    _assert_each_physical_flaw_found_once(c0001, c0001_result)


def _assert_each_physical_flaw_found_once(series, result):
    physical = link_ground_truth(series)
    assert len(physical) == 6
    found = np.array([f.position_mm for f in result.flaws])
    assert len(found) == len(physical)
    for flaw in physical:
        # one of the found points follows this flaw's boxes (hand drawn, up to 38 px wide)
        gaps = [np.nanmedian(np.hypot(*(_projections(series, p, flaw.frames) - flaw.centres).T))
                for p in found]
        assert min(gaps) < 8.0


def _projections(series, point, frames):
    return np.array([series.model.project(point[None], series.pose(f), on_invalid="nan")[0]
                     for f in frames])


def test_flaws_lie_inside_the_documented_volume(c0001_result):
    p = np.array([f.position_mm for f in c0001_result.flaws])
    assert C0001_VOLUME.contains(p).all()
    # the published test-vector flaw (-48.1, -0.9, -20) is among them, to a few mm
    assert np.min(np.linalg.norm(p - [-48.1, -0.9, -20.0], axis=1)) < 3.0


def test_refused_tracks_and_the_misses_they_explain(c0001, c0001_result):
    from epiray.inspection.evaluation import evaluate_series
    from epiray.io.results import results_to_dict

    refused = c0001_result.refused()
    # Measured: 25 refused (17 under the score, 8 in fewer than 5 views), none accepted.
    assert len(refused) >= 10 and all(t.reason and not t.accepted for t in refused)
    assert [t.score for t in refused] == sorted((t.score for t in refused), reverse=True)
    listed = results_to_dict(c0001_result)["refused"]
    assert [t["frames"] for t in listed] == [[c0001_result.frames[k] for k in t.views]
                                             for t in refused]
    # On frames 1-18 two physical flaws are seen only in their last 2-3 frames (they enter
    # the field at 16-18): too few views for a track, and nothing tracked comes near them.
    result, _, _ = inspect_series(c0001, frames=list(range(1, 19)))
    document = results_to_dict(result)
    (row,) = [r for r in evaluate_series(document, c0001) if r["level"] == "physical flaws"]
    assert row["truth"] - row["found"] == len(row["missed"]) == 2
    assert all(m["nearest"] is None and m["frames"][0] >= 16 for m in row["missed"])
    # The report lists the refused tracks and the misses.
    from epiray.report.inspection_report import inspection_report_html

    page = inspection_report_html(c0001, result, volume=C0001_VOLUME, evaluation=[row],
                                  views=1)
    assert f"Refused tracks ({min(15, len(result.refused()))} strongest of" in page
    assert page.count("nothing tracked near it") == 2


def test_holdout_halves(c0001):
    # Same parameters on the odd and on the even frames (10 degree steps).
    for frames in ([f for f in c0001.frames if f % 2], [f for f in c0001.frames if not f % 2]):
        result, _, _ = inspect_series(c0001, frames=frames)
        truth = {f: c0001.ground_truth(f) for f in frames}
        s = evaluate_boxes(result.detections, truth, frames)
        # Measured: odd 1.000 / 0.980, even 0.918 / 0.849.
        assert s.recall >= 0.9 and s.precision >= 0.8


def test_every_third_frame_15_degrees_apart(c0001):
    # No two of these views lie within the 11 degrees set for 5 and 10 degree steps: they
    # are paired up to 1.1 times their step (before, nothing was found at all).
    frames = c0001.frames[0::3]
    result, _, _ = inspect_series(c0001, frames=frames)
    assert result.parameters.pair_angle_deg == pytest.approx(16.5, abs=0.2)
    s = evaluate_boxes(result.detections, {f: c0001.ground_truth(f) for f in frames}, frames)
    # Measured 0.727 / 0.667 (every third frame from the 2nd: 0.697 / 0.885; from the 3rd:
    # 0.909 / 0.833): fewer views a flaw, fewer found and more false.
    assert s.recall >= 0.65 and s.precision >= 0.6


@pytest.fixture(scope="module")
def c0001_symmetric(c0001):
    """C0001 inspected with its five spokes declared: all frames, and the even ones."""
    params = InspectionParameters(symmetry_order=5)
    even = [f for f in c0001.frames if not f % 2]
    return (inspect_series(c0001, params)[0],
            inspect_series(c0001, params, frames=even)[0], even)


def test_with_the_five_spokes_declared(c0001, c0001_symmetric):
    # Each view judged against its symmetric copies (--symmetry 5), same global parameters.
    result = c0001_symmetric[0]
    truth = {f: c0001.ground_truth(f) for f in c0001.frames}
    s = evaluate_boxes(result.detections, truth)
    # Measured 0.980 / 0.990 (0.980 / 0.980 under a whole pixel of dilation in every
    # view). With the plain local mean as the normaliser of the response
    # (background_local_clip 0) the precision is 0.808: a faint blob beside an opening,
    # not in the ground truth, is tracked through 21 views.
    assert s.recall >= 0.95 and s.precision >= 0.95
    _assert_each_physical_flaw_found_once(c0001, result)
    # The copies are off the views by 0.18-0.35 px along the slopes (median 0.26): the
    # references tolerate the whole pixel in all but a few views (0.81 the least).
    off = [n["misalignment_px"] for n in result.references.values()]
    tolerated = [n["tolerance_px"] for n in result.references.values()]
    assert len(off) == len(c0001.frames)
    assert 0.2 < np.median(off) < 0.32 and min(off) > 0.12 and max(off) < 0.45
    assert np.median(tolerated) == 1.0 and min(tolerated) > 0.6
    from epiray.io.results import results_to_dict

    listed = results_to_dict(result)["references"]
    assert [r["frame"] for r in listed] == c0001.frames
    assert all(r["copies"] and r["misalignment_px"] > 0 for r in listed)


def test_with_the_five_spokes_declared_on_the_even_frames(c0001, c0001_symmetric):
    # 10 degree steps: a view weighs twice as much, and five views of a residue of the part
    # reach the score of a flaw; tracks that short must also look like one blob.
    _, result, frames = c0001_symmetric
    s = evaluate_boxes(result.detections, {f: c0001.ground_truth(f) for f in frames}, frames)
    # Measured 0.980 / 1.000; 0.980 / 0.787 with weak_max_views 0.
    assert s.recall >= 0.95 and s.precision >= 0.95
    refused = [t for t in result.refused() if t.reason.startswith("seen in 5 views")
               and np.linalg.norm(t.position - [-122.0, 84.0, -46.0]) < 6.0]
    assert len(refused) == 2 and all("not one blob" in t.reason for t in refused)


def test_the_real_flaws_sizes_agree_between_all_frames_and_the_even_ones(c0001_symmetric):
    # No true sizes for C0001; what can be checked is that views half as many (and half of
    # them others) measure the same. Measured: all frames 1.83, 2.33, 6.16, 2.19, 4.16, 3.82
    # mm; even frames within 4 % of each (odd frames too: 1.86 ... 3.76).
    everything, even, _ = c0001_symmetric
    assert len(everything.flaws) == 6
    found = np.array([f.position_mm for f in even.flaws])
    for flaw in everything.flaws:
        other = even.flaws[int(np.linalg.norm(found - flaw.position_mm, axis=1).argmin())]
        assert 1.0 < flaw.size_mm < 8.0 and flaw.size_spread_mm < 0.15 * flaw.size_mm
        assert other.size_mm == pytest.approx(flaw.size_mm, rel=0.08)
