"""The flaw-free reference of a view from the part's symmetric copies in the sequence."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from epiray.geometry import HyperbolicModel
from epiray.geometry.pose import Pose, rotation_z
from epiray.inspection.background import (
    copy_views,
    misalignment_px,
    symmetric_backgrounds,
    without_flaws,
)
from epiray.inspection.parameters import InspectionParameters
from epiray.inspection.potential import analyse_frame, casting_mask, log_grey
from epiray.inspection.structures import contrast_beside_copies
from epiray.inspection.views import ViewSet
from epiray.simulation import Detector, Wheel, render, rotation_poses
from epiray.simulation.flaws import FlawedPhantom, Void
from epiray.simulation.placement import Flaw, random_flaws


def _poses(degrees):
    return [Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, np.radians(a))
            for a in degrees]


def test_copy_views_find_the_nearest_view_per_symmetry_step():
    poses = _poses([0.0, 10.0, 70.5, 73.0, 145.0, 200.0])
    copies = copy_views(poses, 5, 3.0)
    # View 0: +72 deg is view 2 (1.5 deg off; view 3 is 1.0 deg off and wins), +144 view 4.
    assert copies[0] == [(3, -1, 1.0), (4, -2, 1.0)]
    # View 5 (200 deg): -72 is 128 (nothing within 3 deg), -144 is 56 (nothing): none.
    assert copies[5] == []
    # Symmetric relation: view 3 sees view 0 one step the other way.
    assert (0, 1, 1.0) in copies[3]
    assert copy_views(poses, 0, 3.0) == [[] for _ in poses]
    assert copy_views(poses, 5, 0.5)[0] == []


def test_a_sequence_must_span_about_two_symmetry_steps_for_every_view_to_have_a_copy():
    from epiray.inspection.pipeline import _copy_messages

    # 24 views 5 degrees apart (115 deg): a view has a copy when the sequence reaches 72 deg
    # from it (within 3) one way or the other, which the views at 50-65 deg do not.
    alone = [k for k, c in enumerate(copy_views(_poses(5.0 * np.arange(24)), 5, 3.0)) if not c]
    assert alone == [10, 11, 12, 13]
    assert all(copy_views(_poses(5.0 * np.arange(29)), 5, 3.0))  # 140 deg: every view
    frames = list(range(13, 37))
    notes = _copy_messages(frames, [None if k in alone else object() for k in range(24)], 5)
    assert len(notes) == 1 and "4 of 24 views (frames 23-26)" in notes[0]
    assert "144 deg" in notes[0]
    assert _copy_messages(frames, [None] * 24, 0) == []  # no symmetry declared


@pytest.fixture(scope="module")
def wheel_views():
    """A flawed wheel seen at 0, 72 and 144 degrees (exact symmetry steps) and at 74."""
    wheel, model, detector = Wheel(), HyperbolicModel.c0001(), Detector()
    poses = rotation_poses(3, step_deg=72.0) + [rotation_poses(2, step_deg=74.0)[1]]
    voids = random_flaws(wheel, 1, np.random.default_rng(3), model=model, poses=poses[:1],
                         detector=detector, size_mm=(4.0, 5.0), shrinkage_fraction=0.0)
    flaw = Flaw(1, tuple(voids[0].voids))
    part = FlawedPhantom(wheel, flaw.voids)
    images = [render(model, part, p, detector=detector, seed=k) for k, p in enumerate(poses)]
    clean = render(model, wheel, poses[0], detector=detector, noise=False)
    return model, poses, images, clean, flaw


def _difference(model, poses, images, order=5, **kwargs):
    params = InspectionParameters()
    logs = [log_grey(im) for im in images]
    masks = [casting_mask(im, params) for im in images]
    refs = symmetric_backgrounds(logs, masks, poses, model, order, **kwargs)
    return logs, masks, refs


def test_exact_copies_predict_the_view_but_its_flaw(wheel_views):
    model, poses, images, clean, flaw = wheel_views
    logs, masks, refs = _difference(model, poses[:3], images[:3], max_offset_deg=0.5,
                                    plane_z_mm=-15.0, align_px=0.0)
    ref = refs[0]
    assert [c[:2] for c in ref.copies] == [(1, -1), (2, -2)]
    inside = ref.valid & masks[0]
    assert inside.sum() > 0.9 * masks[0].sum()  # the copies cover the view's casting
    d = ref.difference  # the view minus its reference, as the pipeline sees it
    x, y = np.rint(model.project(flaw.position_mm[None], poses[0])[0]).astype(int)
    yy, xx = np.mgrid[: d.shape[0], : d.shape[1]]
    away = inside & ((xx - x) ** 2 + (yy - y) ** 2 > 30 ** 2)
    # Against the max of two noisy copies the difference is noise, a little below zero; the
    # flaw stands out of it with most of its own log contrast (the view minus the noise-free
    # render of the wheel without it), all seen at the flaw's scale.
    smooth = cv2.GaussianBlur(d, (0, 0), 2.0)
    own = cv2.GaussianBlur(logs[0] - log_grey(clean), (0, 0), 2.0)[y, x]
    assert np.quantile(np.abs(d[away]), 0.99) < 6 * np.std(d[away])
    # Measured: 5.37 at the flaw of its own 5.95; away from it 99.9 % below 0.12, robust
    # sigma 0.51.
    peak = smooth[y - 1:y + 2, x - 1:x + 2].max()
    spread = 1.4826 * np.median(np.abs(smooth[away] - np.median(smooth[away])))
    assert peak > 0.8 * own and own > 8 * spread
    assert peak > np.quantile(smooth[away], 0.999) + 8 * spread
    # The plain mean of the copies (for fitting centres) covers the same pixels but the
    # dilation's one-pixel rim and, not being a max of noisy copies, shows the view without
    # its flaw without a bias.
    mean = ref.mean_log_image
    covered = np.isfinite(mean)
    assert not (covered & ~ref.valid).any() and (covered & inside).sum() > 0.98 * inside.sum()
    rest = (logs[0] - mean)[away & covered]
    # Measured: median 0.00, robust sigma 0.57 (the noise of the view and of two copies).
    assert abs(np.median(rest)) < 0.1 and 1.4826 * np.median(np.abs(rest)) < 0.8


def test_exact_step_is_independent_of_the_plane(wheel_views):
    model, poses, images, _, _ = wheel_views
    a = _difference(model, poses[:2], images[:2], max_offset_deg=0.5, plane_z_mm=-15.0,
                    align_px=0.0)[2][0]
    b = _difference(model, poses[:2], images[:2], max_offset_deg=0.5, plane_z_mm=-60.0,
                    align_px=0.0)[2][0]
    both = a.valid & b.valid
    assert both.sum() > 0.9 * a.valid.sum()
    # the same view minus either reference: the references agree
    assert np.abs(a.difference - b.difference)[both].max() < 0.05


def test_a_copy_two_degrees_off_leaves_edges_that_the_blob_response_ignores(wheel_views):
    # 0 vs 74 deg: exact only on the plane; the wheel's structures elsewhere are misaligned
    # by about a pixel, yet the flaw stands out far better than in the image alone.
    model, poses, images, _, flaw = wheel_views
    views = [poses[0], poses[3]]
    _, _, refs = _difference(model, views, [images[0], images[3]], max_offset_deg=3.0,
                             plane_z_mm=-15.0, align_px=4.0)
    assert refs[0].copies == [(1, -1, 2.0)]
    frame = analyse_frame(images[0], InspectionParameters(), refs[0])
    plain = analyse_frame(images[0], InspectionParameters())
    x = model.project(flaw.position_mm[None], poses[0])
    # Measured: evidence 2.66 against the copy, 0.39 in the image alone (the hub's bolt
    # seats and pockets outrank the flaw there).
    assert frame.sample(x)[0] >= 2.5
    assert frame.sample(x)[0] > plain.sample(x)[0] + 2.0


def test_misalignment_is_measured_along_the_slope():
    # A copy off by (0.3, 0.4) px over a slope along x alone differs by 0.3 px of it; over
    # the same slope with noise the median still gives it (the noise's own share is small
    # where the slope is steep); a flat image has no steep pixel to tell by.
    yy, xx = np.mgrid[:120, :160].astype(np.float32)
    view = 8.0 * xx + 0.5 * np.sin(yy / 7.0)
    copy = 8.0 * (xx - 0.3) + 0.5 * np.sin((yy - 0.4) / 7.0)
    mask = np.ones(view.shape, bool)
    assert misalignment_px(view, copy, mask) == pytest.approx(0.3, abs=0.01)
    noisy = view + np.random.default_rng(0).normal(0.0, 0.5, view.shape).astype(np.float32)
    assert misalignment_px(noisy, copy, mask) == pytest.approx(0.3, abs=0.03)
    assert np.isnan(misalignment_px(np.zeros_like(view), np.zeros_like(view), mask))
    copy[:, :80] = np.nan  # only where a copy covers the view and the mask holds
    assert misalignment_px(view, copy, mask) == pytest.approx(0.3, abs=0.01)
    assert np.isnan(misalignment_px(view, copy, mask & (xx < 78)))


def test_the_reference_tolerates_the_misalignment_measured(wheel_views):
    # Exact copies are off by the noise alone: the reference tolerates a fraction of a
    # pixel, and the flaw keeps more of its contrast than under the whole pixel's dilation.
    # A copy 2 degrees off, not aligned by the flow, is off by almost half a pixel along the
    # slopes: the whole dilation.
    model, poses, images, _, flaw = wheel_views
    x, y = np.rint(model.project(flaw.position_mm[None], poses[0])[0]).astype(int)
    peaks, refs = [], []
    for factor in (4.45, 0.0):
        _, masks, (ref, *_) = _difference(model, poses[:3], images[:3], max_offset_deg=0.5,
                                          plane_z_mm=-15.0, align_px=0.0,
                                          tolerance_factor=factor)
        peaks.append(cv2.GaussianBlur(ref.difference, (0, 0), 2.0)[y - 1:y + 2, x - 1:x + 2]
                     .max())
        refs.append(ref)
    # Measured: 0.053 px, tolerance 0.235 px, peak 5.67 against 5.37; the difference away
    # from the flaw is biased by the max over copies: median -0.44 against -0.96.
    tolerant, dilated = refs
    assert tolerant.misalignment_px < 0.1 and tolerant.tolerance_px < 0.5
    assert dilated.tolerance_px == 1.0
    assert peaks[0] > peaks[1] + 0.2
    inside = tolerant.valid & masks[0]
    assert np.median(tolerant.difference[inside]) > np.median(dilated.difference[inside]) + 0.3
    off, aligned = [_difference(model, [poses[0], poses[3]], [images[0], images[3]],
                          max_offset_deg=3.0, plane_z_mm=-15.0, align_px=align)[2][0]
              for align in (0.0, 4.0)]
    # Measured: 0.42 px without the flow (tolerance 1), 0.13 px with it (0.57).
    assert off.misalignment_px > 0.3 and off.tolerance_px == 1.0
    assert aligned.misalignment_px < 0.2 and aligned.tolerance_px < 0.8


def test_without_symmetry_there_is_no_reference(wheel_views):
    model, poses, images, _, _ = wheel_views
    assert _difference(model, poses[:3], images[:3], order=1, max_offset_deg=3.0,
                       plane_z_mm=-15.0)[2] == [None, None, None]


def test_references_on_threads_equal_those_of_one_thread(wheel_views):
    # Each thread has its own optical-flow object (OpenCV's keeps buffers between calls).
    model, poses, images, _, _ = wheel_views
    one = _difference(model, poses, images, max_offset_deg=3.0, plane_z_mm=-15.0,
                      threads=1)[2]
    two = _difference(model, poses, images, max_offset_deg=3.0, plane_z_mm=-15.0,
                      threads=2)[2]
    assert sum(r is not None for r in one) == 4
    for a, b in zip(one, two, strict=True):
        assert a.copies == b.copies
        np.testing.assert_array_equal(a.difference, b.difference)
        np.testing.assert_array_equal(a.mean_log_image, b.mean_log_image)


def test_a_real_flaw_at_another_flaws_symmetric_place_keeps_its_contrast(wheel_views):
    # The second (and larger) flaw lies where copy view 1 (one step away) shows the first:
    # the reference of view 0 (the brightest copy) holds the first flaw right on the
    # second, as for a ghost, and leaves little of it in the difference. Against the other
    # copy, free of the first flaw, the second keeps its whole contrast; at the same place
    # without the second flaw there is nothing to keep. (Under the whole pixel of dilation:
    # with the tolerance measured on these exact copies, 0.24 px, the difference keeps none
    # of the second flaw's contrast, -0.18 against 0.19, and there is no ratio to take.)
    model, poses, _, _, _ = wheel_views
    detector, wheel = Detector(), Wheel()
    pore = random_flaws(wheel, 1, np.random.default_rng(12), model=model, poses=poses[1:2],
                        detector=detector, size_mm=(4.0, 5.0), shrinkage_fraction=0.0)
    first = pore[0].voids[0]
    second = rotation_z(2.0 * np.pi / 5.0) @ first.centre  # copy 1 (step -1) shows S_-1 p
    views = ViewSet(model, poses[:3])
    track = SimpleNamespace(views=np.array([0]), position=second,
                            pixels=views.project(second[None], [0])[:, 0])
    ratios = []
    for voids in ([first, Void(second, 1.5 * first.size_mm)], [first]):
        part = FlawedPhantom(wheel, voids)
        images = [render(model, part, p, detector=detector, seed=k)
                  for k, p in enumerate(poses[:3])]
        logs, _, refs = _difference(model, poses[:3], images, max_offset_deg=0.5,
                                    plane_z_mm=-15.0, align_px=0.0, tolerance_factor=0.0)
        assert [c[:2] for c in refs[0].copies] == [(1, -1), (2, -2)]
        ratios.append(contrast_beside_copies(views, track, logs, refs, first.centre[None], 5,
                                             16.0))
    # Measured: 25.5 with the second flaw (its contrast against the free copy over the
    # little the difference keeps); without it no positive contrast at all (NaN).
    assert ratios[0] > 5.0
    assert np.isnan(ratios[1])


def test_references_are_made_again_without_a_copy_views_flaw(wheel_views):
    # Copy view 1 shows a pore, and puts it into view 0's and view 2's references at its
    # point turned back by their steps: a dark ghost there. Its image taken out of view 1,
    # those references are what copies without it give, through the same maps; view 1's
    # own difference (its copies hold no flaw) and the mean of the copies stay as they were.
    model, poses, _, _, _ = wheel_views
    detector, wheel = Detector(), Wheel()
    pore = random_flaws(wheel, 1, np.random.default_rng(12), model=model, poses=poses[1:2],
                        detector=detector, size_mm=(4.0, 5.0), shrinkage_fraction=0.0)
    part = FlawedPhantom(wheel, pore[0].voids)
    images = [render(model, part, p, detector=detector, seed=k) for k, p in enumerate(poses[:3])]
    logs, masks, refs = _difference(model, poses[:3], images, max_offset_deg=0.5,
                                    plane_z_mm=-15.0, align_px=0.0, tolerance_factor=0.0)
    image = (log_grey(render(model, part, poses[1], detector=detector, noise=False))
             - log_grey(render(model, wheel, poses[1], detector=detector, noise=False)))
    rows, cols = np.nonzero(np.abs(image) > 1e-3)
    window = image[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
    cleaned = without_flaws(refs, logs, masks, {1: [(rows.min(), cols.min(), window)]})
    without = list(logs)
    without[1] = logs[1] - image.astype(np.float32)
    expected = symmetric_backgrounds(without, masks, poses[:3], model, 5, max_offset_deg=0.5,
                                     plane_z_mm=-15.0, align_px=0.0, tolerance_factor=0.0)
    assert cleaned[1] is refs[1]
    for v in (0, 2):
        assert cleaned[v].mean_log_image is refs[v].mean_log_image
        np.testing.assert_array_equal(cleaned[v].valid, expected[v].valid)
        np.testing.assert_allclose(cleaned[v].difference, expected[v].difference, atol=1e-5)
    # The ghost in view 0: the pore turned back by copy 1's step (-1).
    ghost = rotation_z(2.0 * np.pi / 5.0) @ pore[0].voids[0].centre
    x, y = np.rint(model.project(ghost[None], poses[0])[0]).astype(int)
    centre = (slice(y - 1, y + 2), slice(x - 1, x + 2))
    typical = np.median(refs[0].difference[refs[0].valid & masks[0]])
    # Measured: -6.75 log units before, -0.73 after, where the difference is -0.96 in the
    # median (the dilated max of two noisy copies lies above the view).
    assert refs[0].difference[centre].mean() < typical - 5.0
    assert abs(cleaned[0].difference[centre].mean() - typical) < 0.3
    assert without_flaws(refs, logs, masks, {}) == refs
