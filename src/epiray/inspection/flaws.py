"""From accepted tracks to the flaws an inspection reports: the tracks of one flaw merged,
one 3-D point per flaw, its box in every view it is detected in, and the boxes predicted in
the views of its gaps."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from .appearance import AppearanceFit, appearance_point
from .features import boxes_around, clip_boxes, region_features
from .parameters import InspectionParameters
from .potential import FrameEvidence
from .sizing import flaw_diameter
from .structures import symmetric_copies
from .tracking import Track, inside_mask
from .verification import joint_refit
from .views import ViewSet

APPEARANCE_MARGIN_PX = 4.0  # background beyond a flaw's box, for its appearance's template
# Another flaw's image reaches this far beyond its half-contrast radius, px: masked out of a
# flaw's appearance windows, unless its centre is this close to the flaw's own (the same image).
NEIGHBOUR_MARGIN_PX = 4.0


@dataclass
class Flaw:
    """An accepted flaw: a 3-D point and its detections.

    Attributes
    ----------
    id : int
    position_mm : ndarray, (3,)
    frames : list of int
        Frame numbers where it is detected.
    pixels : ndarray, (V, 2)
        Its detected centre in those frames, px.
    boxes : ndarray, (V, 4)
    reprojection_rms_px : float
    score : float
        Accumulated evidence along the track.
    position_sigma_mm : ndarray, (3,)
        Standard deviation of the position along X, Y, Z from the views' geometry and the
        residuals (:meth:`~epiray.inspection.views.ViewSet.position_sigma`), mm.
    predicted_frames : list of int
        Frames between its first and last detection where it was not detected but lies in
        the casting (``params.fill_gaps``): its box there is the projection of its point.
    predicted_boxes : ndarray, (P, 4)
    size_mm : float
        Its equivalent diameter (:func:`~epiray.inspection.sizing.flaw_diameter`), mm; NaN
        without flaw-free references, or where fewer than three views gave a width.
    size_spread_mm : float
        Half the interquartile range of that diameter over the views, mm.
    appearance : AppearanceFit or None
        The appearance its point was registered on, where it was accepted
        (``params.appearance_point``): its image in any view.
    """

    id: int
    position_mm: np.ndarray
    frames: list
    pixels: np.ndarray
    boxes: np.ndarray
    reprojection_rms_px: float
    score: float
    position_sigma_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    predicted_frames: list = field(default_factory=list)
    predicted_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    size_mm: float = float("nan")
    size_spread_mm: float = float("nan")
    appearance: AppearanceFit | None = field(default=None, repr=False)


def merge_tracks(tracks: Sequence[Track], merge_px: float, viewset: ViewSet | None = None, *,
                 same_px: float = 0.0, max_rms_px: float = np.inf, robust_px: float = 1.0
                 ) -> list[list[int]]:
    """Group accepted tracks that follow the same flaw.

    A large flaw can hold several response maxima, and depth is weakly determined when the
    rotation axis is nearly parallel to the beam, so one flaw may yield several tracks at
    different 3-D points with almost the same images. Two tracks are the same flaw when their
    detections in the views they share are at most ``merge_px`` apart (median) in at least
    two views. Tracks at most ``same_px`` apart have the same images and are joined as they
    are; further apart (with ``viewset``) they must fit one point, since two pores a few
    millimetres apart can come that close in most images, but no point between them fits
    both where one is seen and the other not. Pairs are joined closest first, such a join
    only if the robust point of the joined group's per-view centres (:func:`view_centres`)
    leaves an RMS residual of at most ``max_rms_px``.

    Parameters
    ----------
    tracks : sequence of Track
    merge_px : float
        Largest median distance of two tracks' detections in their shared views, px.
    viewset : ViewSet, optional
        The views the tracks' ``views`` index; without it no join is tested for one point.
    same_px : float
        Tracks at most this far apart (median, px) are joined without that test.
    max_rms_px : float
        Largest RMS residual of a joined group's point, px.
    robust_px : float
        Scale of the robust fit of that point (:meth:`ViewSet.robust_refine`), px.

    Returns
    -------
    list of list of int
        Groups of indices into ``tracks`` (each group sorted, strongest track first when the
        tracks are given strongest first), ordered by their first index.

    Examples
    --------
    >>> merge_tracks([], 10.0)
    []
    """
    n = len(tracks)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    refused: set[tuple[int, int]] = set()  # groups that fit no point, until one grows
    for dist, i, j in _close_pairs(tracks, merge_px):
        a, b = sorted((root(i), root(j)))
        if a == b or (a, b) in refused:
            continue
        if viewset is not None and dist > same_px:
            joined = [tracks[k] for k in range(n) if root(k) in (a, b)]
            _, residuals = _merged_point(viewset, *view_centres(joined), robust_px)
            if np.sqrt(np.nanmean(residuals ** 2)) > max_rms_px:
                refused.add((a, b))
                continue
        parent[b] = a
        refused.clear()
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


def _close_pairs(tracks: Sequence[Track], merge_px: float) -> list[tuple[float, int, int]]:
    """The pairs ``(distance, i, j)``, ``i < j``, of tracks that share at least two views
    and whose detections there lie at most ``merge_px`` apart (median, px), closest first."""
    if len(tracks) < 2:
        return []
    # Every track's detection per view (NaN where it has none), so that all pairs are
    # compared at once: their distances are NaN outside the views they share.
    grid = np.full((len(tracks), max(int(t.views.max()) for t in tracks) + 1, 2), np.nan)
    for k, t in enumerate(tracks):
        grid[k, t.views] = t.pixels
    first, second = np.triu_indices(len(tracks), 1)
    offsets = grid[first] - grid[second]
    dist = np.hypot(offsets[..., 0], offsets[..., 1])
    shared = np.isfinite(dist).sum(axis=1) >= 2
    median = np.full(len(first), np.inf)
    if shared.any():
        median[shared] = np.nanmedian(dist[shared], axis=1)
    close = median <= merge_px
    return sorted(zip(median[close].tolist(), first[close].tolist(), second[close].tolist(),
                      strict=True))


def view_centres(members: Sequence[Track]) -> tuple[np.ndarray, np.ndarray]:
    """The centre of tracks merged into one flaw in each view any of them is detected in:
    their detections there, weighted by their evidence.

    Parameters
    ----------
    members : sequence of Track

    Returns
    -------
    views : ndarray of int, (V,)
        Sorted.
    pixels : ndarray, (V, 2)
        px.
    """
    views = np.concatenate([t.views for t in members])
    pixels = np.concatenate([t.pixels for t in members])
    weights = np.concatenate([t.evidence for t in members]).astype(np.float64)
    views, index = np.unique(views, return_inverse=True)
    total = np.bincount(index, weights, len(views))
    centres = np.stack([np.bincount(index, weights * pixels[:, c], len(views))
                        for c in range(2)], axis=1)
    return views, centres / total[:, None]


def _merged_point(viewset: ViewSet, views: np.ndarray, pixels: np.ndarray, robust_px: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The robust point (3,) mm of merged tracks' per-view centres (V, 2) px in ``views``
    (V,), and its residuals (V,) px: what a merged flaw's point starts from, and what
    :func:`merge_tracks` asks to fit."""
    start, _ = viewset.triangulate(views, pixels)
    return viewset.robust_refine(views, pixels, start, robust_px)


def gap_views(views: ViewSet, frames: Sequence[FrameEvidence], point: np.ndarray,
              detected: np.ndarray, margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The views between a flaw's first and last detection in which it was not detected
    although its point projects at least ``margin_px`` inside the casting mask, and the
    point's projections there.

    Parameters
    ----------
    views : ViewSet
    frames : sequence of FrameEvidence
        Aligned with ``views``.
    point : ndarray, (3,)
        The flaw's point, mm.
    detected : ndarray of int, (V,)
        The views it is detected in.
    margin_px : float

    Returns
    -------
    gaps : ndarray of int, (G,)
        Sorted view indices.
    pixels : ndarray, (G, 2)
        The point's projection in each, px.
    """
    detected = np.asarray(detected, dtype=int)
    span = np.setdiff1d(np.arange(detected.min(), detected.max() + 1), detected)
    x = views.project(np.asarray(point, dtype=np.float64)[None], span)[:, 0]
    inside = inside_mask(frames, span, x, margin_px)
    return span[inside], x[inside]


def collect_flaws(model: ProjectionModel, poses: Sequence[Pose], order: Sequence[int],
                  images: Mapping[int, np.ndarray], tracks: list[Track],
                  evidence: Sequence[FrameEvidence], params: InspectionParameters,
                  mean_references: Sequence[np.ndarray | None] | None = None,
                  log_images: Sequence[np.ndarray] | None = None,
                  masks: Sequence[np.ndarray] | None = None,
                  copies: Sequence[list | None] | None = None,
                  gains: Sequence[np.ndarray | None] | None = None):
    """Merge accepted tracks into flaws; boxes per view (union over merged tracks), and
    (``params.fill_gaps``) the predicted boxes of the flaws' gaps.

    A merged flaw's point is triangulated from its per-view centres (weighted by the members'
    evidence) and then, with ``mean_references`` and ``params.joint_point``, fitted to the
    windows of all its views at once, as its members' were. With ``mean_references`` and
    ``params.appearance_point`` every flaw's point is then registered on its own appearance
    (:mod:`epiray.inspection.appearance`), with the other flaws' images masked out of its
    windows, and its size measured on the images as read against them; without references
    it has no size. The flaws are taken strongest first, and with ``copies`` each flaw's
    ghosts (its image in the copy views the references are the mean of) are taken out of
    the references the fainter flaws are fitted and measured against, once its appearance's
    point is accepted. Against references a flaw of one track whose appearance's point is not
    accepted and whose point leaves an RMS residual over ``params.max_rms_px`` is no flaw:
    its track is refused, with the reason.

    Parameters
    ----------
    model : ProjectionModel
    poses : sequence of Pose
        One per view, aligned with ``order``.
    order : sequence of int
        The frame numbers of the views, in view order.
    images : mapping frame -> ndarray (H, W)
        The images as read.
    tracks : list of Track
        Every refined track; the accepted ones become flaws. Their ``views`` index ``order``.
    evidence : sequence of FrameEvidence
        Aligned with ``order``.
    params : InspectionParameters
    mean_references : sequence of ndarray (H, W) or None, optional
        Per view the mean log image of its aligned copies (None: no reference), for the
        joint fit of a merged flaw's point.
    log_images, masks : sequence of ndarray (H, W), optional
        Per view its :func:`~epiray.inspection.potential.log_grey` and
        :func:`~epiray.inspection.potential.casting_mask`, for the appearance's point
        (without log images, there is none).
    copies : sequence of list or None, optional
        Per view the copy views its reference is the mean of,
        :attr:`~epiray.inspection.background.SymmetricBackground.copies` (None: none).
    gains : sequence of ContrastGain or ndarray (H, W), optional
        Per view the contrast gain of the camera's response
        (:class:`~epiray.inspection.radiometry.ContrastGain`), for the appearance's point
        and the flaw's size.

    Returns
    -------
    flaws : list of Flaw
        Strongest first, numbered from 1.
    detections, flaw_of, predicted : dict frame -> ndarray
        Per frame the boxes (K, 4), their flaw ids (K,) and whether each is predicted (K,).
    """
    accepted = sorted((t for t in tracks if t.accepted), key=lambda t: -t.score)
    shape = evidence[0].shape
    viewset = ViewSet(model, poses)
    fit_joint = mean_references is not None and params.reference_centres and params.joint_point
    fit_appearance = (mean_references is not None and log_images is not None
                      and params.appearance_point)
    raw = [images[f] for f in order]
    # the references as the fainter flaws see them, the stronger ones' ghosts taken out
    references = None if mean_references is None else list(mean_references)
    private: set[int] = set()  # views whose reference is already a copy of its own
    # Every flaw's views and point first: its appearance is fitted with the others' images
    # masked out of its windows.
    groups = [_merge_group([accepted[i] for i in group], viewset, raw, shape, mean_references,
                           params, fit_joint)
              for group in merge_tracks(accepted, params.merge_px, viewset,
                                        same_px=params.duplicate_px,
                                        max_rms_px=params.max_final_rms_px,
                                        robust_px=params.robust_px)]
    flaws = []
    for index, group in enumerate(groups):
        members, views, pixels, boxes = group.members, group.views, group.pixels, group.boxes
        position, residuals = group.position, group.residuals
        appearance = None
        if fit_appearance:
            # the flaw's image with a margin for the background around it
            radius = float(np.median(np.ptp(boxes.reshape(-1, 2, 2), axis=1).max(
                axis=1))) / 2.0 + APPEARANCE_MARGIN_PX
            own_masks = _without_neighbours(masks, shape, viewset, group,
                                            groups[:index] + groups[index + 1:])
            fit = appearance_point(viewset, log_images, references, views, position,
                                   radius, masks=own_masks, robust_px=params.robust_px,
                                   gains=gains, blur_px=params.system_blur_px)
            # With the camera's response the point also leaves the lean the response gives
            # a large flaw's image on a steep gradient, which the joint fit kept (4.8 px for
            # the demo's 7.4 mm rim pore): it must stay within half its image's radius.
            move_px = params.joint_max_move_px
            if gains is not None and fit is not None:
                move_px = max(move_px, fit.disc_radius_px / 2)
            if (fit is not None and fit.moved_px <= move_px
                    and np.linalg.norm(fit.position - position) <= params.appearance_max_move_mm):
                position, appearance = fit.position, fit
                pixels = pixels.copy()
                pixels[np.searchsorted(views, fit.views)] = fit.pixels
                residuals = np.linalg.norm(viewset.project(position[None], views)[:, 0]
                                           - pixels, axis=1)
        rms = float(np.sqrt(np.nanmean(residuals ** 2)))
        if (mean_references is not None and appearance is None and len(members) == 1
                and rms > params.max_rms_px):
            # Against references a flaw is one void: its appearance registers on its views,
            # or at least its centres fit one point as a track's peaks must. The residue of a
            # copy's misalignment along an edge passed the median test of its final centres
            # (verification), but it does neither. A merged flaw is not tested: its tracks'
            # images are the same, or their centres fit one point within max_final_rms_px
            # (merge_tracks).
            members[0].accepted = False
            members[0].reason = (f"residual {rms:.2f} px of the flaw's final point "
                                 f"(> {params.max_rms_px})")
            continue
        if appearance is not None and copies is not None and params.symmetry_order > 1:
            _subtract_ghosts(references, private, viewset, appearance, copies,
                             params.symmetry_order)
        flaw = Flaw(0, position, [order[k] for k in views], pixels, boxes, rms,
                    max(t.score for t in members), viewset.position_sigma(views, position,
                                                                          residuals),
                    appearance=appearance)
        # The width's first guess: the members' scale, or a Gaussian of the detections'
        # half-contrast radius (1.18 widths), whichever is larger.
        start = max(float(np.median([t.features.get("scale", params.fit_sigma_px)
                                     for t in members])), float(np.median(group.radii)) / 1.18)
        flaw.size_mm, flaw.size_spread_mm = flaw_diameter(
            viewset, raw, references, views, pixels, position, start,
            params.system_blur_px, gains=gains)
        if params.fill_gaps:
            _predict_gaps(viewset, evidence, order, views, flaw, params.completeness_margin_px)
        flaws.append(flaw)
    flaws.sort(key=lambda f: -f.score)
    boxes: dict[int, list] = {f: [] for f in order}
    owner: dict[int, list] = {f: [] for f in order}
    predicted: dict[int, list] = {f: [] for f in order}
    for number, flaw in enumerate(flaws, start=1):
        flaw.id = number
        for frames, flaw_boxes, guess in ((flaw.frames, flaw.boxes, False),
                                          (flaw.predicted_frames, flaw.predicted_boxes, True)):
            for f, b in zip(frames, flaw_boxes, strict=True):
                boxes[f].append(b)
                owner[f].append(number)
                predicted[f].append(guess)
    detections = {f: np.array(boxes[f]).reshape(-1, 4) for f in order}
    flaw_of = {f: np.array(owner[f], dtype=int) for f in order}
    guessed = {f: np.array(predicted[f], dtype=bool) for f in order}
    return flaws, detections, flaw_of, guessed


@dataclass
class _Group:
    """Accepted tracks merged into one flaw, before its appearance: the views (V,) it is
    detected in, its centre (V, 2) px, box (V, 4) and half-contrast radius (V,) px in each,
    its point (3,) mm and the point's residuals (V,) px."""

    members: list
    views: np.ndarray
    pixels: np.ndarray
    boxes: np.ndarray
    radii: np.ndarray
    position: np.ndarray
    residuals: np.ndarray


def _merge_group(members: list[Track], viewset: ViewSet, raw: Sequence[np.ndarray],
                 shape: tuple[int, int], mean_references: Sequence[np.ndarray | None] | None,
                 params: InspectionParameters, fit_joint: bool) -> _Group:
    """One flaw's views, boxes and point from its merged tracks (the strongest first), in
    the images as read ``raw`` (one per view)."""
    views, pixels = view_centres(members)
    boxes, radii = [], []
    for k in views:
        points = np.array([t.pixels[t.views == k][0] for t in members if k in t.views])
        radius = region_features(raw[k], points)["radius_px"]
        radii.append(radius.max())
        b = boxes_around(points, radius, shape)
        boxes.append([b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()])
    position, residuals = members[0].position, members[0].residuals
    if len(members) > 1:  # one point for the merged flaw, from the per-view centres
        position, residuals = _merged_point(viewset, views, pixels, params.robust_px)
        if fit_joint:
            position, residuals = joint_refit(viewset, raw, mean_references, views,
                                              pixels, position, residuals, params)
    return _Group(members, views, pixels, np.array(boxes, dtype=np.float64).reshape(-1, 4),
                  np.array(radii, dtype=np.float64), position, residuals)


def _without_neighbours(masks: Sequence[np.ndarray] | None, shape: tuple[int, int],
                        viewset: ViewSet, group: _Group, others: Sequence[_Group]
                        ) -> list[np.ndarray] | None:
    """The casting masks of the views, with the images of the other flaws ``others`` (discs
    of their half-contrast radius plus ``NEIGHBOUR_MARGIN_PX`` around their centres) taken
    out of the views ``group`` is seen in; ``masks`` itself where no other flaw is there.

    A neighbour 5-7 mm across the beam lies in a flaw's windows, and its template and
    background then take part of it for the flaw's.
    """
    own = viewset.project(np.asarray(group.position)[None], group.views)[:, 0]
    discs: dict[int, list] = {}
    for other in others:
        shared, at_own, at_other = np.intersect1d(group.views, other.views,
                                                  return_indices=True)
        if shared.size == 0:
            continue
        centres = other.pixels[at_other]
        apart = np.hypot(*(centres - own[at_own]).T) >= NEIGHBOUR_MARGIN_PX  # not the same image
        for k, c, r in zip(shared[apart], centres[apart], other.radii[at_other][apart],
                           strict=True):
            discs.setdefault(int(k), []).append((c, r + NEIGHBOUR_MARGIN_PX))
    if not discs:
        return masks
    out = list(masks) if masks is not None else [np.ones(shape, bool)] * len(viewset)
    for k, view_discs in discs.items():
        mask = out[k].copy()
        for (cx, cy), r in view_discs:
            y0, y1 = max(int(cy - r) - 1, 0), min(int(cy + r) + 2, shape[0])
            x0, x1 = max(int(cx - r) - 1, 0), min(int(cx + r) + 2, shape[1])
            if y0 >= y1 or x0 >= x1:
                continue
            yy, xx = np.ogrid[y0:y1, x0:x1]
            mask[y0:y1, x0:x1] &= (xx - cx) ** 2 + (yy - cy) ** 2 > r * r
        out[k] = mask
    return out


def _subtract_ghosts(references: list, private: set[int], viewset: ViewSet,
                     fit: AppearanceFit, copies: Sequence[list | None], order: int) -> None:
    """Take a flaw's ghosts out of the references, in place.

    A view's reference is the mean of its aligned copy views
    (:mod:`epiray.inspection.background`). A copy view ``c``, ``step`` symmetry steps away,
    shows the part's point ``p`` of the view where it shows ``S_step p``; where it shows the
    flaw, the mean holds the flaw's image over the number of copies, dark in the difference,
    at the flaw's point turned back by the step. That image is rendered from the flaw's
    appearance ``fit`` (:meth:`~epiray.inspection.appearance.AppearanceFit.render`) and
    subtracted. The views in ``private`` hold copies of their own already; the others' are
    copied first (and added to it), so that the references given are not written to.

    Parameters
    ----------
    references : list of ndarray (H, W) or None
        Per view, log units.
    private : set of int
    viewset : ViewSet
    fit : AppearanceFit
    copies : sequence of list or None
        Per view its copies ``(view, step, offset_deg)``
        (:attr:`~epiray.inspection.background.SymmetricBackground.copies`).
    order : int
        The part's symmetry order.
    """
    point = fit.template_centre
    shape = next(r.shape for r in references if r is not None)
    seen = viewset.project(point[None])[:, 0]  # (V, 2): where each view shows the flaw
    visible = _inside(seen, shape)
    steps = sorted({step for view_copies in copies if view_copies for _, step, _ in view_copies})
    at, scale = {}, {}  # per step: the ghost's pixel in every view (V, 2), its px per mm (V,)
    for step, ghost in zip(steps, symmetric_copies(point, order, steps=[-s for s in steps]),
                           strict=True):
        at[step], scale[step] = _seen_with_scale(viewset, ghost)
    for k, view_copies in enumerate(copies):
        if not view_copies or references[k] is None:
            continue
        for c, step, _ in view_copies:
            if not visible[c]:
                continue
            window = _rendered(viewset, fit, k, at[step][k], scale[step][k],
                               2.0 * np.pi * step / order, shape)
            if window is None:
                continue
            row, column, image = window
            if k not in private:
                references[k] = references[k].copy()
                private.add(k)
            # every copy covers the flaw's image here, as a rule: the mean is over all
            references[k][row:row + image.shape[0], column:column + image.shape[1]] -= (
                image / len(view_copies)).astype(references[k].dtype)


def flaw_images(viewset: ViewSet, flaws: Sequence[Flaw], shape: tuple[int, int]
                ) -> dict[int, list[tuple[int, int, np.ndarray]]]:
    """The flaws' images in every view that shows them, rendered from their appearance.

    Parameters
    ----------
    viewset : ViewSet
    flaws : sequence of Flaw
        Those without an accepted appearance (:attr:`Flaw.appearance`) are left out.
    shape : tuple of int
        The images' (H, W).

    Returns
    -------
    dict int -> list of (int, int, ndarray)
        Per view index, ``(row, column, image)``: each flaw's window there, by its top-left
        pixel, and its image (h, w) in log units
        (:func:`~epiray.inspection.potential.log_grey`), bright positive; views where none
        is seen are left out.
    """
    windows: dict[int, list] = {}
    for flaw in flaws:
        fit = flaw.appearance
        if fit is None:
            continue
        at, scale = _seen_with_scale(viewset, fit.template_centre)
        for k in np.flatnonzero(_inside(at, shape)):
            window = _rendered(viewset, fit, int(k), at[k], scale[k], 0.0, shape)
            if window is not None:
                windows.setdefault(int(k), []).append(window)
    return windows


def _inside(pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Which pixels (N, 2) are finite and inside an image of ``shape`` (H, W), (N,)."""
    return (np.isfinite(pixels).all(axis=1) & (pixels[:, 0] >= 0) & (pixels[:, 0] < shape[1])
            & (pixels[:, 1] >= 0) & (pixels[:, 1] < shape[0]))


def _seen_with_scale(viewset: ViewSet, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A point's pixel in every view (V, 2) and the most px a mm across the beam moves it
    there (V,)."""
    at, jac = viewset.project_with_jacobian(point, np.arange(len(viewset)))
    return at, np.abs(jac.reshape(-1, 2, 3)[:, :, :2]).sum(axis=2).max(axis=1)


def _rendered(viewset: ViewSet, fit: AppearanceFit, view: int, centre: np.ndarray,
              px_per_mm: float, turn_rad: float, shape: tuple[int, int]
              ) -> tuple[int, int, np.ndarray] | None:
    """An appearance's image in a view, turned by ``turn_rad`` about the casting's axis,
    over the window its template covers about ``centre`` (px): ``(row, column, image)``, or
    None off the image."""
    if not np.isfinite([*centre, px_per_mm]).all():
        return None
    reach = int(np.ceil(fit.radius_mm * px_per_mm)) + 1  # the template's half side, px
    x0, x1 = max(int(centre[0]) - reach, 0), min(int(centre[0]) + reach + 2, shape[1])
    y0, y1 = max(int(centre[1]) - reach, 0), min(int(centre[1]) + reach + 2, shape[0])
    if x0 >= x1 or y0 >= y1:
        return None
    yy, xx = np.mgrid[y0:y1, x0:x1]
    image = fit.render(viewset, view, np.column_stack([xx.ravel(), yy.ravel()]), turn_rad)
    return y0, x0, image.reshape(xx.shape)


def _predict_gaps(viewset: ViewSet, evidence: Sequence[FrameEvidence], order: Sequence[int],
                  views: np.ndarray, flaw: Flaw, margin_px: float) -> None:
    """Give a flaw a box at its point's projection in the views of its gaps
    (:func:`gap_views`), of its detected boxes' median size."""
    gaps, centres = gap_views(viewset, evidence, flaw.position_mm, views, margin_px)
    if gaps.size == 0:
        return
    half = np.median(flaw.boxes[:, 2:] - flaw.boxes[:, :2], axis=0) / 2.0
    flaw.predicted_frames = [order[k] for k in gaps]
    flaw.predicted_boxes = clip_boxes(np.concatenate([centres - half, centres + half], axis=1),
                                      evidence[0].shape)
