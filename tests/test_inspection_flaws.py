"""From accepted tracks to flaws (epiray.inspection.flaws.collect_flaws): against references a
flaw must be one void, its appearance registered or at least its centres fitting one point."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from epiray import HyperbolicModel
from epiray.inspection.flaws import collect_flaws
from epiray.inspection.parameters import InspectionParameters
from epiray.inspection.tracking import Track
from epiray.inspection.views import ViewSet
from inspection_synth import TRUE_POINTS, synthetic_poses

SHAPE = (572, 768)


def _collect(offset_px: float, with_references: bool, tracks: int = 1):
    """Accepted tracks of 10 views on flat images (so that no appearance registers), their
    centres moved ``offset_px`` off the projections of their point, alternately up and down
    (an RMS residual of ``offset_px``): one flaw."""
    model, poses = HyperbolicModel.c0001(), synthetic_poses(10)
    point = TRUE_POINTS[1]
    views = np.arange(10)
    projected = ViewSet(model, poses).project(point[None], views)[:, 0]
    members = []
    for k in range(tracks):
        off = np.where(views % 2 == 0, offset_px, -offset_px)
        members.append(Track(point, views, projected + np.column_stack([np.zeros(10), off]),
                             np.full(10, 3.0), np.abs(off), 20.0 - k, accepted=True))
    flat = np.full(SHAPE, 128, np.uint8)
    log = np.full(SHAPE, 200.0, np.float32)
    references = [log] * 10 if with_references else None
    params = replace(InspectionParameters(), fill_gaps=False)
    flaws, *_ = collect_flaws(model, poses, list(range(1, 11)), dict.fromkeys(range(1, 11), flat),
                              members, [SimpleNamespace(shape=SHAPE)] * 10, params,
                              references, [log] * 10, [np.ones(SHAPE, bool)] * 10)
    return flaws, members[0]


def test_a_flaw_whose_appearance_fails_and_whose_centres_fit_no_point_is_refused():
    # The residue a copy's misalignment leaves along an edge: the seven false flaws of the
    # 52 simulated series had no appearance, their joint points 2.1-3.8 px RMS off.
    flaws, track = _collect(3.0, with_references=True)
    assert flaws == [] and not track.accepted
    assert track.reason == "residual 3.00 px of the flaw's final point (> 2.0)"


@pytest.mark.parametrize("offset_px, with_references", [(1.0, True), (3.0, False)])
def test_a_flaw_whose_centres_fit_one_point_or_without_references_is_kept(offset_px,
                                                                          with_references):
    flaws, track = _collect(offset_px, with_references)
    assert len(flaws) == 1 and track.accepted and flaws[0].appearance is None
    assert flaws[0].reprojection_rms_px == pytest.approx(offset_px, rel=1e-6)


def test_a_merged_flaw_is_not_refused_for_its_residual():
    # Two tracks of one flaw, or of two flaws the merge joined (two pores 6 mm apart in
    # depth, of seed 133: 4.5 px): a wrong merge is no false flaw, and its boxes are right.
    flaws, track = _collect(3.0, with_references=True, tracks=2)
    assert len(flaws) == 1 and track.accepted and flaws[0].appearance is None
    assert flaws[0].reprojection_rms_px > 2.0
