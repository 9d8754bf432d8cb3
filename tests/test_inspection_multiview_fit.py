"""One blob fitted to all views at once (epiray.inspection.multiview_fit), on synthetic views
with a known 3-D point."""

from __future__ import annotations

import numpy as np
import pytest

from epiray import HyperbolicModel
from epiray.inspection.centres import fit_blob_centre
from epiray.inspection.multiview_fit import blob_scale, fit_blob_point
from epiray.inspection.views import ViewSet
from inspection_synth import synthetic_poses

TRUTH = np.array([-60.0, -40.0, -15.0])
SIGMAS = (2.0, 2.5, 4.0, 6.0, 9.0)


def _views(n: int = 8) -> ViewSet:
    return ViewSet(HyperbolicModel.c0001(), synthetic_poses(n))


def _scene(views: ViewSet, sigma: float, amplitude: float, noise: float, seed: int):
    """Grey images of a blob at TRUTH over a structured background, and the background's
    log (the flaw-free reference): a ramp and a seam-like ridge, the same in every view."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:572, :768].astype(np.float64)
    images, references = [], []
    for x, y in views.project(TRUTH[None])[:, 0]:
        ridge = 0.25 * np.exp(-((xx - x - 9.0) ** 2) / 20.0)  # an edge of the part beside it
        background = 90.0 * np.exp(0.002 * xx + 0.001 * yy + ridge)
        flaw = amplitude * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma ** 2))
        images.append(background * np.exp(flaw) + rng.normal(0.0, noise, xx.shape))
        references.append(np.log1p(background))
    return images, references


def test_the_point_is_recovered_from_a_start_3_mm_off_in_depth():
    views = _views()
    start = TRUTH + [0.5, -0.5, 3.0]  # a per-view triangulation's typical depth error
    for seed in range(3):
        images, references = _scene(views, 4.0, 0.1, 1.0, seed)
        fit = fit_blob_point(views, images, references, np.arange(len(views)), start, 4.0, 10)
        assert np.linalg.norm(fit.position - TRUTH) < 0.2
        assert fit.sigma_px == 4.0 and len(fit.views) == len(views)
        assert (fit.amplitudes > 0).all() and fit.statistic > 0
        assert 1.0 < fit.moved_px < 3.0  # 3 mm of depth is 1-2 px in these views


def test_a_faint_blob_is_located_as_well_as_by_triangulated_per_view_centres():
    """In white noise with the right scale given, both are efficient: the joint point must not
    be worse (on the wheels it is better, where per-view fits lock onto structured noise)."""
    views = _views()
    ids = np.arange(len(views))
    start = TRUTH + [0.5, -0.5, 3.0]
    joint_errors, per_view_errors = [], []
    for seed in range(6):
        images, references = _scene(views, 4.0, 0.03, 2.0, seed)
        fit = fit_blob_point(views, images, references, ids, start, 4.0, 10)
        joint_errors.append(np.linalg.norm(fit.position - TRUTH))
        first = views.project(start[None])[:, 0]
        centres = np.array([fit_blob_centre(im, x, 4.0, 10, reference=ref)
                            for im, x, ref in zip(images, first, references, strict=True)])
        point, _ = views.robust_refine(ids, centres, start)
        per_view_errors.append(np.linalg.norm(point - TRUTH))
    assert np.mean(joint_errors) < 1.1 * np.mean(per_view_errors)
    assert max(joint_errors) < 1.5


@pytest.mark.parametrize("sigma", [2.5, 4.0, 9.0])
def test_the_scale_is_the_blobs_own_over_all_views(sigma):
    views = _views()
    images, references = _scene(views, sigma, 0.04, 2.0, seed=5)
    near = TRUTH + [0.2, 0.2, 1.0]
    assert blob_scale(views, images, references, np.arange(len(views)), near, SIGMAS,
                      27) == sigma


def test_views_without_a_window_are_left_out_and_too_few_give_none():
    views = _views()
    images, references = _scene(views, 4.0, 0.1, 1.0, seed=1)
    ids = np.arange(len(views))
    references[0] = None  # no reference for this view
    references[1] = np.where(np.arange(768) < 400, np.nan, references[1])  # half covered
    fit = fit_blob_point(views, images, references, ids, TRUTH, 4.0, 10)
    assert fit.views.tolist() == list(range(2, len(views)))
    assert np.linalg.norm(fit.position - TRUTH) < 0.2
    assert fit_blob_point(views, images, references, [0, 1, 2, 3], TRUTH, 4.0, 10) is None
    far = TRUTH + [2000.0, 0.0, 0.0]  # off every image
    assert blob_scale(views, images, references, ids, far, SIGMAS, 27) is None


def test_a_dark_blob_is_no_blob():
    views = _views()
    images, references = _scene(views, 4.0, -0.1, 1.0, seed=2)  # more material, not less
    assert fit_blob_point(views, images, references, np.arange(len(views)), TRUTH, 4.0,
                          10) is None


def test_the_pipelines_joint_point_chooses_the_scale_and_refuses_a_slide():
    """``verification.joint_point``, which the pipeline calls for tracks and merged flaws: the
    scale from the parameters' candidates, then the point; None when the fit would move the
    projections further than ``joint_max_move_px``."""
    from epiray.inspection.parameters import InspectionParameters
    from epiray.inspection.verification import joint_point

    views = _views()
    ids = np.arange(len(views))
    images, references = _scene(views, 6.0, 0.1, 1.0, seed=7)
    start = TRUTH + [0.5, -0.5, 3.0]
    params = InspectionParameters()
    point = joint_point(views, images, references, ids, start, params)
    assert np.linalg.norm(point - TRUTH) < 0.2
    strict = InspectionParameters(joint_max_move_px=0.5)  # the start is 1-2 px off
    assert joint_point(views, images, references, ids, start, strict) is None
