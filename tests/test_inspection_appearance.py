"""A flaw's point registered on its own appearance (epiray.inspection.appearance), on synthetic
log views with known 3-D points: a round blob, and two voids of unequal contrast whose
centroid one Gaussian does not find."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

from epiray import HyperbolicModel
from epiray.inspection.appearance import _drift, _extent_px, appearance_point
from epiray.inspection.flaws import _Group, _subtract_ghosts, _without_neighbours
from epiray.inspection.multiview_fit import fit_blob_point
from epiray.inspection.potential import LOG_UNITS
from epiray.inspection.radiometry import CameraResponse, ContrastGain
from epiray.inspection.structures import symmetric_copies
from epiray.inspection.views import ViewSet
from inspection_synth import synthetic_poses

TRUTH = np.array([-60.0, -40.0, -15.0])
START = TRUTH + [0.5, -0.5, 3.0]  # a per-view triangulation's typical depth error


def _views(n: int = 10) -> ViewSet:
    return ViewSet(HyperbolicModel.c0001(), synthetic_poses(n))


def _scene(views: ViewSet, blobs, sigma: float, noise: float, seed: int):
    """Log images (``log_grey`` units) of Gaussian blobs at 3-D points ``blobs`` [(point,
    amplitude)] over a ramp with an edge of the part beside them, and the flaw-free log
    images (the references)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:572, :768].astype(np.float64)
    centre = views.project(TRUTH[None])[:, 0]
    images, references = [], []
    for k in range(len(views)):
        edge = 12.0 * np.tanh((xx - centre[k, 0] - 10.0) / 2.0)
        background = 225.0 + 0.1 * xx + 0.05 * yy + edge
        flaw = np.zeros_like(xx)
        for point, amplitude in blobs:
            x, y = views.project(np.asarray(point)[None], [k])[0, 0]
            flaw += amplitude * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma ** 2))
        images.append((background + flaw + rng.normal(0.0, noise, xx.shape)).astype(np.float32))
        references.append(background.astype(np.float32))
    return images, references


def test_a_round_flaw_is_placed_on_its_point_from_a_start_3_mm_off_in_depth():
    views = _views()
    ids = np.arange(len(views))
    for seed in range(3):
        images, references = _scene(views, [(TRUTH, 6.0)], 3.0, 0.5, seed)
        fit = appearance_point(views, images, references, ids, START, 12.0)
        # a tenth of a pixel of noise in the centres is 0.15 mm of depth in these views
        assert np.linalg.norm(fit.position - TRUTH) < 0.25
        assert fit.views.tolist() == ids.tolist()
        projected = views.project(fit.position[None], fit.views)[:, 0]
        assert np.median(np.hypot(*(fit.pixels - projected).T)) < 0.3
        assert 1.0 < fit.moved_px < 3.0  # 3 mm of depth is 1-2 px in these views


def test_two_voids_are_placed_on_their_centroid_where_one_gaussian_follows_the_brighter():
    """Two voids 3 mm apart in the casting's X-Y plane, one twice the contrast of the other:
    their mass centroid is a third of the way from the brighter one. Their image turns with
    the part from view to view."""
    views = _views()
    ids = np.arange(len(views))
    bright, faint = TRUTH + [1.5, 0.0, 0.0], TRUTH - [1.5, 0.0, 0.0]
    centroid = (2.0 * bright + faint) / 3.0
    errors, gaussian = [], []
    for seed in range(3):
        images, references = _scene(views, [(bright, 8.0), (faint, 4.0)], 2.5, 0.5, seed)
        fit = appearance_point(views, images, references, ids, START, 14.0)
        errors.append(np.linalg.norm(fit.position - centroid))
        one = fit_blob_point(views, images, references, ids, START, 4.0, 10)
        gaussian.append(np.linalg.norm(one.position - centroid))
    assert max(errors) < 0.3
    assert min(gaussian) > 3.0 * max(errors)  # it lies 1.0-1.3 mm off


def test_views_without_a_reference_are_left_out_and_too_few_give_none():
    views = _views()
    ids = np.arange(len(views))
    images, references = _scene(views, [(TRUTH, 6.0)], 3.0, 0.5, seed=4)
    references[0] = None
    references[1] = np.full_like(references[1], np.nan)  # nothing known there
    fit = appearance_point(views, images, references, ids, START, 12.0)
    assert fit.views.tolist() == list(range(2, len(views)))
    assert np.linalg.norm(fit.position - TRUTH) < 0.25
    assert appearance_point(views, images, references, [0, 1, 2, 3], START, 12.0) is None
    far = TRUTH + [2000.0, 0.0, 0.0]  # off every image
    assert appearance_point(views, images, references, ids, far, 12.0) is None


def test_a_dark_blob_registers_in_no_view():
    views = _views()
    images, references = _scene(views, [(TRUTH, -6.0)], 3.0, 0.5, seed=2)  # more metal
    assert appearance_point(views, images, references, np.arange(len(views)), START,
                            12.0) is None


def test_a_view_whose_reference_misses_an_edge_beside_the_flaw_weighs_less():
    """Five views along a short arc (depth weakly determined), the first with an edge of the
    part passing 5 px from the flaw that its reference does not have, as where a symmetric
    copy's edge is misaligned. Its registration explains its window worse, so its centre
    weighs less: over eight noise seeds the edge costs the point under 0.2 mm on average
    (counted like the others, 1.0 mm)."""
    views = ViewSet(HyperbolicModel.c0001(), synthetic_poses(5))
    ids = np.arange(5)
    yy, xx = np.mgrid[:572, :768].astype(np.float64)
    centre = views.project(TRUTH[None], [0])[0, 0]
    edge = 3.0 * (1.0 + np.tanh((yy - centre[1] - 5.0 + 0.3 * (xx - centre[0])) / 1.5))
    clean, edged = [], []
    for seed in range(8):
        images, references = _scene(views, [(TRUTH, 6.0)], 3.0, 0.5, seed)
        clean.append(appearance_point(views, images, references, ids, START, 12.0).position)
        images[0] = (images[0] + edge).astype(np.float32)
        edged.append(appearance_point(views, images, references, ids, START, 12.0).position)
    clean_error, edged_error = (np.linalg.norm(np.array(p) - TRUTH, axis=1).mean()
                                for p in (clean, edged))
    assert clean_error < 0.5
    assert edged_error < clean_error + 0.2


def _dome_scene(views: ViewSet, domes, noise: float, seed: int):
    """Log images of voids, balls ``domes`` [(centre, radius_mm, tilt_per_mm, amplitude)]
    rendered ray by ray through the full model (the intensifier's distortion included): each
    pixel's contrast is its beam's chord through the ball over the diameter, tilted along
    casting X by ``tilt_per_mm`` at the chord's middle (as the metal's thickness around a pore
    tilts it), blurred by 1.5 px, over a ramp; and the flaw-free images."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:572, :768].astype(np.float64)
    pixels = np.column_stack([xx.ravel(), yy.ravel()])
    background = 225.0 + 0.1 * xx + 0.05 * yy
    images = []
    for pose in views.poses:
        source, beams = views.model.backproject(pixels, pose)
        flaw = np.zeros(pixels.shape[0])
        for centre, radius_mm, tilt_per_mm, amplitude in domes:
            along = beams @ (np.asarray(centre, dtype=np.float64) - source)
            middle = source + along[:, None] * beams  # the beam's point nearest the centre
            off = np.linalg.norm(middle - centre, axis=1)
            chord = np.sqrt(np.clip(1.0 - off ** 2 / radius_mm ** 2, 0.0, None))
            flaw += amplitude * chord * (1.0 + tilt_per_mm * (middle[:, 0] - centre[0]))
        images.append(background + gaussian_filter(flaw.reshape(xx.shape), 1.5)
                      + rng.normal(0.0, noise, xx.shape))
    return images, [background] * len(views)


def test_a_flaw_larger_than_the_radius_asked_for_is_measured_whole():
    """A 7 mm pore whose contrast the thickness tilts: its missing metal's centroid lies
    ``tilt R^2 / 5`` along X from its centre (a ball's chord weights x^2 by R^2 / 5). Asked
    for a template of 8 px, where its image reaches 13-14 px (3.8-4.0 px/mm), the appearance
    measures that extent and fits the flaw whole: the same point as asked for 24 px, on the
    centroid. Measured: 0.10 and 0.18 mm off (0.03 and 0.15 mm for 24 px: the noise's
    depth); with the radius as asked (8 and 12 px) it lands 0.6-2.1 mm off, the background
    fitted on the flaw's own edge."""
    views = _views(12)
    ids = np.arange(len(views))
    radius_mm, tilt = 3.5, 0.2
    centroid = TRUTH + [tilt * radius_mm ** 2 / 5.0, 0.0, 0.0]  # 0.49 mm from the centre
    for seed in range(2):
        images, references = _dome_scene(views, [(TRUTH, radius_mm, tilt, 8.0)], 0.5, seed)
        small = appearance_point(views, images, references, ids, TRUTH, 8.0)
        large = appearance_point(views, images, references, ids, TRUTH, 24.0)
        assert np.linalg.norm(small.position - centroid) < 0.25
        assert np.linalg.norm(small.position - large.position) < 0.12


def test_a_large_ball_s_depth_is_not_biased_by_the_intensifier_s_distortion():
    """A 7 mm ball rendered ray by ray through the hyperbolic model, noise-free, against its
    exact reference, in 12 views. The screen's distortion bends its image, and under the
    projection's Jacobian (a straight map) the image's centroid lies off the centre's
    projection: sampled so, the ball came out 0.20 mm off in depth (a 2 mm ball 0.02 mm),
    about as far as the 5-8 mm pores of the simulated series lay short on median (0.15-0.2
    mm). Sampled through the full model: 0.03 mm."""
    views = _views(12)
    ids = np.arange(len(views))
    for radius_mm, bound in ((1.0, 0.01), (3.5, 0.05)):
        images, references = _dome_scene(views, [(TRUTH, radius_mm, 0.0, 8.0)], 0.0, 0)
        fit = appearance_point(views, images, references, ids, START, 4.0 * radius_mm + 6.0)
        assert np.abs(fit.position - TRUTH).max() < bound


def test_a_flaw_s_extent_is_read_against_the_background_just_outside_it():
    """A 2.6 mm pore, its image 6 px in radius (blurred), with references whose error drifts
    by 0.4 grey levels from 12 to 22 px off it (a seventh of its contrast), as the copies'
    mean does near the image's top edge (sim22 #3). Its extent is measured the same with and
    without the drift: 6 px. Read against the profile's outer quarter, it came out at
    14-15 px, and the template was widened to fit the drift as the flaw's."""
    views = _views(12)
    ids = np.arange(len(views))
    centre = views.project(TRUTH[None], ids)[:, 0]
    yy, xx = np.mgrid[:572, :768].astype(np.float64)
    for seed in range(3):
        images, references = _dome_scene(views, [(TRUTH, 1.3, 0.0, 3.0)], 0.5, seed)
        drifted = [reference + 0.4 * np.clip((np.hypot(xx - x, yy - y) - 12.0) / 10.0, 0.0, 1.0)
                   for reference, (x, y) in zip(references, centre, strict=True)]
        assert _extent_px(images, references, None, ids, centre, 33.0) == 6.0
        assert _extent_px(images, drifted, None, ids, centre, 33.0) == 6.0


def test_a_neighbouring_flaw_is_masked_out_of_the_windows():
    """A 4 mm pore with a brighter 5 mm one beside it, 17-23 px away in the views: within
    the windows, where the template and its background take part of the neighbour for the
    flaw's own. With the neighbour's image masked out (a disc of its half-contrast radius,
    about 8 px, and the margin), the flaw is placed on its point. Measured: 0.07 mm off
    masked, 0.87 and 0.70 mm without."""
    views = _views(12)
    ids = np.arange(len(views))
    start = TRUTH + [0.3, -0.3, 2.0]
    for offset in ([5.0, 0.0, 8.0], [0.0, 5.0, -8.0]):
        neighbour = TRUTH + offset
        images, references = _dome_scene(views, [(TRUTH, 2.0, 0.0, 6.0),
                                                 (neighbour, 2.5, 0.0, 10.0)], 0.5, 0)
        own = _Group([], ids, views.project(start[None], ids)[:, 0], np.zeros((12, 4)),
                     np.full(12, 6.0), start, np.zeros(12))
        other = _Group([], ids, views.project(neighbour[None], ids)[:, 0], np.zeros((12, 4)),
                       np.full(12, 8.0), neighbour, np.zeros(12))
        masks = _without_neighbours(None, (572, 768), views, own, [other])
        masked = appearance_point(views, images, references, ids, start, 10.0, masks=masks)
        plain = appearance_point(views, images, references, ids, start, 10.0)
        assert np.linalg.norm(masked.position - TRUTH) < 0.15
        assert np.linalg.norm(plain.position - TRUTH) > 0.5


def test_only_other_flaws_in_shared_views_and_off_the_flaw_s_centre_are_masked():
    views = _views(6)
    shape = (572, 768)
    masks = [np.ones(shape, bool) for _ in range(6)]
    own_views = np.array([0, 1, 2, 3])
    own = _Group([], own_views, views.project(TRUTH[None], own_views)[:, 0],
                 np.zeros((4, 4)), np.full(4, 5.0), TRUTH, np.zeros(4))
    beside = np.array([2, 3, 4, 5])  # shares views 2 and 3
    centres = views.project(TRUTH[None], beside)[:, 0] + [[30.0, 0.0], [30.0, 0.0],
                                                          [30.0, 0.0], [30.0, 0.0]]
    other = _Group([], beside, centres, np.zeros((4, 4)), np.full(4, 6.0), TRUTH,
                   np.zeros(4))
    same = _Group([], own_views, own.pixels + [2.0, 1.0], np.zeros((4, 4)), np.full(4, 6.0),
                  TRUTH, np.zeros(4))  # its centre within the margin: the same image
    assert _without_neighbours(masks, shape, views, own, [same]) is masks
    out = _without_neighbours(masks, shape, views, own, [other, same])
    for k in (0, 1, 4, 5):
        assert out[k] is masks[k]
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    for k, (cx, cy) in zip((2, 3), centres[:2], strict=True):
        # a disc of the radius plus the margin, 10 px, and nothing else
        expected = (xx - cx) ** 2 + (yy - cy) ** 2 > 10.0 ** 2
        assert (out[k] == expected).all()
    assert all(m.all() for m in masks)  # the masks given are not written to


def test_a_flaw_beside_the_casting_s_edge_is_fitted_on_the_views_that_show_its_disc():
    """A pore 5 px inside the casting's edge in the images, as sim1 #3 lies: its windows
    are a third outside the casting (air, no reference), while its image is within it.
    Judged by the window's share (70 %), every view was refused and there was no fit (with
    the edge 6 px away, one view of ten); judged by the flaw's disc and the ring, every view
    is kept. Measured: 0.03 and 0.08 mm off."""
    views = _views()
    ids = np.arange(len(views))
    xx = np.arange(768)[None, :]
    centre = views.project(TRUTH[None])[:, 0]
    for seed in range(2):
        images, references = _scene(views, [(TRUTH, 6.0)], 2.0, 0.5, seed)
        masks = []
        for k in ids:
            edge = int(round(centre[k, 0])) - 5
            images[k][:, :edge] = 264.0  # no metal beyond the edge
            references[k] = references[k].copy()
            references[k][:, :edge] = np.nan
            masks.append(np.broadcast_to(xx >= edge, images[k].shape))
        fit = appearance_point(views, images, references, ids, START, 12.0, masks=masks)
        assert fit is not None
        assert fit.views.tolist() == ids.tolist()
        assert np.linalg.norm(fit.position - TRUTH) < 0.25


def test_a_stronger_flaw_s_ghost_is_taken_out_of_the_references():
    """Each of 12 views has for reference the view 72 degrees on (a copy one step of a
    5-fold symmetry away, its pixels those of the part turned back by the step). The copy
    shows a stronger 5 mm pore near where the view shows a 4 mm one, 8-12 mm deeper or
    shallower: its ghost, dark in the difference, lies 1-5 px from the flaw's centre or
    9-13 px beside it and moves across it from view to view, as the ghosts of C0001's own
    flaws lie on superimposed ones (sup32 #6: 2.08 mm off in depth). The stronger pore's
    appearance, fitted on its own views, renders its ghost, and with it taken out the fainter
    pore is placed on its point. Measured: 0.15 and 0.01 mm off (ghost on it and beside);
    with the ghost, no fit and 3.8 mm off. Of the ghost's 9.1-9.4 log units at its centre,
    under 0.2 are left."""
    poses = synthetic_poses(30, step_deg=4.0)  # view k + 18 is the part turned by 72 deg
    model = HyperbolicModel.c0001()
    views = ViewSet(model, poses)
    own, copy_views = np.arange(12), np.arange(18, 30)
    shown = np.concatenate([own, copy_views])
    for offset in ([0.5, 0.0, 12.0], [0.0, 2.5, -8.0]):
        # the copy view (step -1: R_c S_-1 = R_k) shows the stronger pore at TRUTH + offset
        stronger = symmetric_copies(TRUTH + offset, 5, steps=[-1])[0]
        images, backgrounds = _dome_scene(ViewSet(model, [poses[k] for k in shown]),
                                          [(TRUTH, 2.0, 0.0, 6.0), (stronger, 2.5, 0.0, 10.0)],
                                          0.5, 0)
        logs = [None] * 30
        for k, image in zip(shown, images, strict=True):
            logs[k] = image
        flawless = [None] * 18 + backgrounds[:12]
        fit = appearance_point(views, logs, flawless, copy_views, stronger, 16.0)
        references = [logs[k + 18] for k in own] + [None] * 18
        copies = [[(k + 18, -1, 0.0)] for k in own] + [None] * 18
        before = appearance_point(views, logs, references, own, START, 10.0)
        assert before is None or np.linalg.norm(before.position - TRUTH) > 1.0

        cleaned, private = list(references), set()
        _subtract_ghosts(cleaned, private, views, fit, copies, 5)
        assert private == set(own.tolist())
        assert all(cleaned[k] is references[k] for k in range(12, 30))
        after = appearance_point(views, logs, cleaned, own, START, 10.0)
        assert np.linalg.norm(after.position - TRUTH) < 0.25
        ghost = views.project((TRUTH + offset)[None], own)[:, 0]
        for k, (x, y) in zip(own, np.round(ghost).astype(int), strict=True):
            centre = (slice(y - 3, y + 4), slice(x - 3, x + 4))
            assert (references[k] - backgrounds[0])[centre].mean() > 8.0  # not written to
            assert abs((cleaned[k] - backgrounds[0])[centre].mean()) < 0.3


def _gain_scene(views: ViewSet, seed: int):
    """A round void under a contrast gain that falls across it along the casting's X axis
    (as the camera's response makes it beside a bright region, turning with the part):
    its log images, references and the gain maps."""
    images, references = _scene(views, [(TRUTH, 6.0)], 3.0, 0.3, seed)
    gains = []
    for k in range(len(views)):
        x, y = views.project(TRUTH[None], [k])[0, 0]
        rows, cols = np.mgrid[int(y) - 40:int(y) + 41, int(x) - 40:int(x) + 41]
        plane = views.back_project_to_plane(np.array([k]), np.stack(
            [cols.ravel(), rows.ravel()], axis=1)[None].astype(np.float64), TRUTH[2])[0]
        gain = np.ones(images[k].shape, np.float32)
        gain[rows, cols] = np.clip(0.5 + 0.25 * (plane[:, 0] - TRUTH[0]), 0.05, 1.0).reshape(
            rows.shape)
        # the void's contrast is the gain times its missing metal
        images[k] = (references[k] + gain * (images[k] - references[k])).astype(np.float32)
        gains.append(gain)
    return images, references, gains


def test_with_the_contrast_gain_a_void_is_placed_on_its_missing_metal_not_its_image():
    """The image's centroid leans to where the gain is high; divided by the gain, the
    void's missing metal is centred on its point again."""
    views = _views()
    ids = np.arange(len(views))
    plain, corrected = [], []
    for seed in range(3):
        images, references, gains = _gain_scene(views, seed)
        plain.append(appearance_point(views, images, references, ids, START, 12.0).position)
        corrected.append(appearance_point(views, images, references, ids, START, 12.0,
                                          gains=gains).position)
    plain, corrected = np.array(plain) - TRUTH, np.array(corrected) - TRUTH
    assert plain[:, 0].min() > 0.25  # towards the higher gain, +X (0.31-0.32 mm)
    assert np.abs(corrected[:, 0]).max() < 0.05  # 0.00-0.02 mm
    assert np.abs(corrected[:, 1]).max() < 0.05
    # the depth as noisy as without the gain: a tenth of a pixel is 0.15 mm of it here
    assert np.linalg.norm(corrected, axis=1).max() < 0.3


def test_a_gain_of_one_everywhere_changes_nothing_but_the_rounding():
    views = _views()
    ids = np.arange(len(views))
    images, references = _scene(views, [(TRUTH, 6.0)], 3.0, 0.5, 0)
    ones = [np.ones(image.shape, np.float32) for image in images]
    plain = appearance_point(views, images, references, ids, START, 12.0)
    same = appearance_point(views, images, references, ids, START, 12.0, gains=ones)
    assert np.abs(same.position - plain.position).max() < 1e-6
    assert same.views.tolist() == plain.views.tolist()


def _blurred_light_scene(views: ViewSet, falloff_per_mm: float):
    """A 4 mm ball whose beams' direct light ``D`` falls along casting X by
    ``falloff_per_mm`` (its log's slope), rendered ray by ray, noise-free, through a linear
    camera without glare: the system's blur (1.5 px) acts on the light, ``B (D exp(mu l))``,
    before the log. The log images, the exact references ``B D`` and the views' gains."""
    yy, xx = np.mgrid[:572, :768].astype(np.float64)
    pixels = np.column_stack([xx.ravel(), yy.ravel()])
    response = CameraResponse(dark_grey=0.0, gamma=1.0)
    images, references, gains = [], [], []
    for k, pose in enumerate(views.poses):
        source, beams = views.model.backproject(pixels, pose)
        along = beams @ (TRUTH - source)
        off = np.linalg.norm(source + along[:, None] * beams - TRUTH, axis=1)
        chord = 4.0 * np.sqrt(np.clip(1.0 - off ** 2 / 4.0, 0.0, None))  # mm
        plane = views.back_project_to_plane(np.array([k]), pixels[None], TRUTH[2])[0]
        light = 200.0 * np.exp(np.clip(-falloff_per_mm * (plane[:, 0] - TRUTH[0]), -4, 4))
        voided = light * np.exp(0.1 * chord)  # mu = 0.1 / mm
        images.append(LOG_UNITS * np.log1p(gaussian_filter(voided.reshape(xx.shape), 1.5)))
        references.append(LOG_UNITS * np.log1p(gaussian_filter(light.reshape(xx.shape), 1.5)))
        gains.append(ContrastGain(np.zeros(xx.shape, np.uint8), response, references[-1]))
    return images, references, gains


def test_the_blur_s_lean_towards_the_dark_side_is_taken_out():
    """Blurred after the light a void modulates, a void's image is ``B (D m) / B D``: to
    first order the blurred metal moved by ``blur^2 grad ln D`` towards the darker side
    (here +X). Given the system's blur, the point is read where its metal lies. Measured:
    0.09 mm along X and 0.05 mm in depth without (0.3 px of lean), 0.002 mm with."""
    views = _views()
    ids = np.arange(len(views))
    images, references, gains = _blurred_light_scene(views, 0.6)  # 15 % per px
    leaning = appearance_point(views, images, references, ids, START, 12.0, gains=gains)
    taken_out = appearance_point(views, images, references, ids, START, 12.0, gains=gains,
                                 blur_px=1.5)
    assert leaning.position[0] - TRUTH[0] > 0.07
    assert np.abs(taken_out.position - TRUTH).max() < 0.01
    flat = _blurred_light_scene(views, 0.0)  # no slope, no lean: the blur changes nothing
    assert np.abs(appearance_point(views, *flat[:2], ids, START, 12.0, gains=flat[2],
                                   blur_px=1.5).position - TRUTH).max() < 0.01


def test_the_blur_s_lean_is_blur_squared_times_the_slope_of_ln_d_and_bounded():
    rows, cols = np.mgrid[:31, :31].astype(np.float64)
    lean = _drift(0.1 * cols - 0.05 * rows, 1.5)  # ln D rising along x, falling along y
    np.testing.assert_allclose(lean[7:-7, 7:-7], np.broadcast_to([0.225, -0.1125], (17, 17, 2)),
                               atol=1e-9)
    # where D is almost all glare ln D is mostly noise, and unknown beyond: bounded by half
    # the blur, none where nothing is known
    noisy = np.random.default_rng(0).normal(0.0, 3.0, (31, 31))
    noisy[:, 20:] = np.nan
    lean = _drift(noisy, 1.5)
    assert np.hypot(*lean.transpose(2, 0, 1)).max() <= 0.75 + 1e-12
    assert (lean[:, 23:] == 0).all()
