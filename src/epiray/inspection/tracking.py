"""Tracking by accumulated evidence (track-before-detect), refinement and 3-D verification.

Each 3-D hypothesis is projected into every view within ``window_angle_deg`` of its seed
view, and the evidence of the frame's response at the projection (see
:mod:`epiray.inspection.potential`) is accumulated: ``score = sum(max(e - floor, 0))``. A flaw
seen faintly in fifteen views scores far above a noise blob that happened to be seen in two:
the decision is taken on the whole trajectory, never on one image. Hypotheses are then taken
strongest first and refined into tracks:

1. predict the point in each window view, look for the strongest response within
   ``search_radius_px`` and keep the views where its evidence reaches ``look_evidence`` (this
   is also the "look again" in views where single-view detection missed the flaw);
2. triangulate the kept points through the full model, drop views whose residual exceeds
   ``outlier_px`` (twice ``max_rms_px``) and repeat (twice);
3. accept the track as a flaw when it has ``min_views`` views, an RMS residual of at most
   ``max_rms_px``, and a 3-D point inside the casting volume;
4. suppress every weaker hypothesis whose trajectory follows the track's within
   ``duplicate_px``;
5. with a known symmetry, reject structures (their rotated copies show evidence too); fit
   the final sub-pixel centres and reject a track whose centres then fit no point
   (``max_final_rms_px``; against references ``max_final_median_px``, dropping the views
   whose fit failed). Against references, a track scoring from ``weak_score`` up to
   ``min_score`` (a flaw seen in only five to nine views, at an end of the sequence) is kept
   when its detections look like one round blob brighter than its ring. An accepted
   track's centres are fitted again on the raw images against the mean references, and its
   point fitted to all its views' windows at once (:mod:`epiray.inspection.multiview_fit`).
   Last, against references, a track is dropped as the ghost of a stronger and brighter flaw
   that is still accepted then.

The cost is (hypotheses) x (window views): linear in the number of frames.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .features import (
    FIT_RADIUS_PX,
    fit_blob_centres,
    fit_radius,
    region_features,
    scale_space_centre,
)
from .matching import Hypotheses
from .multiview_fit import blob_scale, fit_blob_point
from .parameters import InspectionParameters
from .potential import FrameEvidence, log_grey
from .structures import contrast_beside_copies, copy_evidence_ratio, ghost_of
from .views import ViewSet


@dataclass
class Track:
    """A refined track of one hypothesised flaw.

    Attributes
    ----------
    position : ndarray, (3,)
        Triangulated point, casting coordinates, mm.
    views : ndarray of int, (V,)
        Indices of the views where it is detected.
    pixels : ndarray, (V, 2)
        The detected peak in each of those views, px.
    evidence : ndarray, (V,)
    residuals : ndarray, (V,)
        Reprojection residuals, px.
    score : float
        Accumulated evidence over the detected views.
    accepted : bool
    reason : str
        Why it was rejected ("" if accepted).
    """

    position: np.ndarray
    views: np.ndarray
    pixels: np.ndarray
    evidence: np.ndarray
    residuals: np.ndarray
    score: float
    accepted: bool = False
    reason: str = ""
    completeness: float = 0.0
    features: dict = field(default_factory=dict)

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.residuals ** 2))) if len(self.residuals) else np.nan


def view_weights(angles: np.ndarray, unit_deg: float) -> np.ndarray:
    """The rotation each view stands for, in units of ``unit_deg``, shape (F,).

    Half the angle to the previous view plus half to the next (the whole step at the ends),
    so that accumulated evidence means the same for 5 and 10 degree sequences.

    Examples
    --------
    >>> a = np.abs(np.subtract.outer([0.0, 5.0, 10.0], [0.0, 5.0, 10.0]))
    >>> view_weights(a, 5.0).tolist()
    [1.0, 1.0, 1.0]
    """
    f = len(angles)
    if f < 2:
        return np.ones(f)
    steps = angles[np.arange(f - 1), np.arange(1, f)]
    prev = np.concatenate([steps[:1], steps])
    nxt = np.concatenate([steps, steps[-1:]])
    return (prev + nxt) / (2.0 * unit_deg)


def score_hypotheses(views: ViewSet, frames: Sequence[FrameEvidence], hypotheses: Hypotheses,
                     angles: np.ndarray, params: InspectionParameters) -> np.ndarray:
    """Accumulated evidence of every hypothesis over its window of views, shape (P,).

    Each view's excess evidence ``max(e - evidence_floor, 0)`` at the projection is weighted
    by :func:`view_weights`; only views within ``window_angle_deg`` of the hypothesis' seed
    view count.
    """
    score = np.zeros(len(hypotheses))
    if len(hypotheses) == 0:
        return score
    weights = view_weights(angles, params.score_unit_deg)
    inside = angles[hypotheses.views[:, 0]] <= params.window_angle_deg  # (P, F)
    for k in range(len(views)):
        rows = np.nonzero(inside[:, k])[0]
        if rows.size:
            e = frames[k].sample(views.project(hypotheses.points[rows], [k])[0])
            score[rows] += weights[k] * np.maximum(e - params.evidence_floor, 0.0)
    return score


def _search_peaks(frames: Sequence[FrameEvidence], centres: np.ndarray, radius: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Strongest response within ``radius`` of each centre, in its own frame.

    Parameters
    ----------
    frames : sequence of FrameEvidence, length V
    centres : ndarray, (V, 2)
        Where to search in each, px.
    radius : float, px

    Returns
    -------
    pixels : ndarray, (V, 2)
        The peak (the centroid of the response over the 3x3 around the maximum: steady on
        the broad, noisy peaks of real flaws; see _precise_centre for the final estimate);
        NaN where nothing positive lies within ``radius``.
    evidence : ndarray, (V,)
        Its evidence; NaN where no peak.
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    n = len(centres)
    pixels, evidence = np.full((n, 2), np.nan), np.full(n, np.nan)
    finite = np.isfinite(centres).all(axis=1)
    if not finite.any():
        return pixels, evidence
    r = int(np.ceil(radius))
    # The search square and a ring around it for the 3x3; the ring lies more than
    # ``radius`` from the centre (r + 1 px from its rounding), so it is never searched.
    offsets = np.arange(-r - 1, r + 2)
    corner = np.zeros((n, 2), np.intp)
    corner[finite] = np.rint(centres[finite]).astype(np.intp)
    xs = corner[:, 0, None, None] + offsets[None, None, :]  # (V, 1, S)
    ys = corner[:, 1, None, None] + offsets[None, :, None]  # (V, S, 1)
    h, w = frames[0].shape
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    inside &= (xs - centres[:, 0, None, None]) ** 2 + (ys - centres[:, 1, None, None]) ** 2 \
        <= radius ** 2
    rows, cols = np.clip(ys, 0, h - 1), np.clip(xs, 0, w - 1)
    patch = np.stack([frames[k].response[rows[k], cols[k]] for k in range(n)])  # (V, S, S)
    patch = np.where(inside & finite[:, None, None], patch, -1.0)
    size = len(offsets)
    best = np.argmax(patch.reshape(n, -1), axis=1)
    py, px = np.divmod(best, size)
    peak = patch.reshape(n, -1)[np.arange(n), best]
    hit = peak > 0
    # 3x3 around the maximum (never beyond the ring of -1 that pads the search square)
    d = np.array([-1, 0, 1])
    ny = np.clip(py[:, None, None] + d[None, :, None], 0, size - 1)
    nx = np.clip(px[:, None, None] + d[None, None, :], 0, size - 1)
    wgt = np.clip(patch[np.arange(n)[:, None, None], ny, nx], 0, None)  # (V, 3, 3)
    gx = xs[np.arange(n)[:, None, None], 0, nx]
    gy = ys[np.arange(n)[:, None, None], ny, 0]
    total = wgt.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.stack([(gx * wgt).sum(axis=(1, 2)), (gy * wgt).sum(axis=(1, 2))],
                            axis=1) / total[:, None]
    pixels[hit] = centroid[hit]
    evidence[hit] = [frames[k].evidence(peak[k]) for k in np.nonzero(hit)[0]]
    return pixels, evidence


def _precise_centre(frame: FrameEvidence, pixel: np.ndarray) -> np.ndarray:
    """Centroid of the response above half its maximum over the 5x5 around ``pixel``:
    unbiased for a symmetric blob on a sloping background (the 3x3 centroid is pulled
    towards the slope), used for the final 3-D position."""
    h, w = frame.shape
    gx, gy = int(round(pixel[0])), int(round(pixel[1]))
    ys, xs = slice(max(gy - 2, 0), min(gy + 3, h)), slice(max(gx - 2, 0), min(gx + 3, w))
    window = frame.response[ys, xs]
    if window.size == 0:
        return np.asarray(pixel, dtype=np.float64)
    weight = np.clip(window - 0.5 * window.max(), 0.0, None)
    if weight.sum() <= 0:
        return np.asarray(pixel, dtype=np.float64)
    wy, wx = np.mgrid[ys, xs]
    return np.array([(wx * weight).sum(), (wy * weight).sum()]) / weight.sum()


def _look(views: ViewSet, frames, position, window, radius, params):
    """Peaks near the predicted point in the window views with enough evidence."""
    predicted = views.project(position[None], window)[:, 0]
    pixels, evidence = _search_peaks([frames[k] for k in window], predicted, radius)
    with np.errstate(invalid="ignore"):
        found = evidence >= params.look_evidence  # (NaN: no peak)
    return np.asarray(window, dtype=int)[found], pixels[found], evidence[found]


def _trim_tails(seen: np.ndarray, min_run: int = 3) -> np.ndarray:
    """Mask dropping short runs (< ``min_run`` views) cut off by a gap at either end of a
    track: a sighting beyond a gap that its neighbours do not confirm. Gaps inside the
    track are kept.

    Examples
    --------
    >>> _trim_tails(np.array([1, 2, 3, 4, 6, 7, 9])).tolist()
    [True, True, True, True, False, False, False]
    """
    order = np.argsort(seen)
    runs = np.split(order, np.nonzero(np.diff(seen[order]) > 1)[0] + 1)
    while len(runs) > 1 and len(runs[0]) < min_run:
        runs = runs[1:]
    while len(runs) > 1 and len(runs[-1]) < min_run:
        runs = runs[:-1]
    keep = np.zeros(len(seen), bool)
    keep[np.concatenate(runs)] = True
    return keep


def refine_track(views: ViewSet, frames: Sequence[FrameEvidence], point: np.ndarray,
                 seed_view: int, angles: np.ndarray, volume,
                 params: InspectionParameters, min_score: float | None = None) -> Track:
    """Refine one hypothesis into a :class:`Track` and decide whether it is a flaw.

    Parameters
    ----------
    views : ViewSet
        The sequence's views (F).
    frames : sequence of FrameEvidence, length F
    point : ndarray, (3,)
        Hypothesised point, mm.
    seed_view : int
    angles : ndarray, (F, F)
        Rotation angles between views, degrees.
    volume : Box or Cylinder
    params : InspectionParameters
    min_score : float, optional
        The score to reach (default ``params.min_score``).

    Returns
    -------
    Track
        With ``accepted`` and, if rejected, the ``reason``.
    """
    min_score = params.min_score if min_score is None else min_score
    position = np.asarray(point, dtype=np.float64)
    window = np.nonzero(angles[seed_view] <= params.window_angle_deg)[0]
    seen = np.zeros(0, int)
    pixels, evidence, residuals = np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    for iteration in range(3):
        radius = params.search_radius_px * (1.0 if iteration == 0 else 0.75)
        seen, pixels, evidence = _look(views, frames, position, window, radius, params)
        if len(seen) < 2:
            return Track(position, seen, pixels, evidence, residuals, 0.0, False,
                         "too few views")
        estimate, residuals = views.triangulate(seen, pixels)
        for _ in range(2):  # drop outlying views and re-triangulate
            keep = residuals <= params.outlier_px
            if keep.all() or keep.sum() < 2:
                break
            seen, pixels, evidence = seen[keep], pixels[keep], evidence[keep]
            estimate, residuals = views.triangulate(seen, pixels)
        if not np.isfinite(estimate).all():
            return Track(position, seen, pixels, evidence, residuals, 0.0, False, "no point")
        position = estimate
        # Let the window follow the track: views near any detected view.
        window = np.nonzero((angles[seen] <= params.window_angle_deg).any(axis=0))[0]
    keep = _trim_tails(seen)
    seen, pixels, evidence, residuals = seen[keep], pixels[keep], evidence[keep], residuals[keep]
    weights = view_weights(angles, params.score_unit_deg)
    score = float((weights[seen] * np.maximum(evidence - params.evidence_floor, 0.0)).sum())
    track = Track(position, seen, pixels, evidence, residuals, score)
    track.completeness = completeness(views, frames, track, params.completeness_margin_px)
    if len(seen) < params.min_views:
        track.reason = f"seen in {len(seen)} views (< {params.min_views})"
    elif track.rms_px > params.max_rms_px:
        track.reason = f"residual {track.rms_px:.2f} px (> {params.max_rms_px})"
    elif not volume.contains(position[None], margin=params.volume_margin_mm)[0]:
        track.reason = "outside the casting volume"
    elif track.completeness < params.min_completeness:
        track.reason = (f"seen in {track.completeness:.0%} of the views it crosses "
                        f"(< {params.min_completeness:.0%})")
    elif score < min_score:
        track.reason = f"score {score:.1f} (< {min_score})"
    else:
        track.accepted = True
    return track


def completeness(views: ViewSet, frames: Sequence[FrameEvidence], track: Track,
                 margin_px: float = 0.0) -> float:
    """Fraction of the views between a track's first and last detection, among those where
    its point projects into the casting mask, in which it is detected.

    Real flaws are seen in (nearly) every such view; a coincidental alignment of noise or
    structure is patchy. A view counts only when the point lies at least ``margin_px`` inside
    the mask (the mask holds the projection and the four points that far from it along x and
    y): a flaw at the mask's edge is half cut off and need not be detected there.
    """
    span = np.arange(int(track.views.min()), int(track.views.max()) + 1)
    x = views.project(track.position[None], span)[:, 0]
    probes = np.array([[0.0, 0.0], [margin_px, 0.0], [-margin_px, 0.0], [0.0, margin_px],
                       [0.0, -margin_px]])
    visible = sum(bool(frames[k].in_mask(p + probes).all()) for k, p in zip(span, x, strict=True))
    return float(min(len(track.views) / max(visible, 1), 1.0))


def trajectory_distance(views: ViewSet, track: Track, points: np.ndarray) -> np.ndarray:
    """Median distance (px) between a track's detections and the projections of points.

    Parameters
    ----------
    views : ViewSet
    track : Track
    points : ndarray, (N, 3)

    Returns
    -------
    ndarray, (N,)
        ``inf`` for points seen in none of the track's views.
    """
    x = views.project(points, track.views)  # (V, N, 2)
    dist = np.linalg.norm(x - track.pixels[:, None, :], axis=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        out = np.nanmedian(dist, axis=0)
    return np.where(np.isfinite(out), out, np.inf)


def track_flaws(views: ViewSet, frames: Sequence[FrameEvidence], hypotheses: Hypotheses,
                scores: np.ndarray, angles: np.ndarray, volume,
                params: InspectionParameters, images: Sequence[np.ndarray] | None = None,
                with_references: bool = False,
                raw_images: Sequence[np.ndarray] | None = None,
                mean_references: Sequence[np.ndarray | None] | None = None,
                backgrounds: Sequence | None = None) -> list[Track]:
    """Greedy refinement of the hypotheses, strongest first, with duplicate suppression.

    Accepted tracks get final sub-pixel centres (a Gaussian-on-a-plane fit to the image when
    ``images``, aligned with ``views``, are given) and a triangulation minimising the pixel
    reprojection error through the full model. ``with_references``: the evidence (and the
    ``images``) are differences to references from symmetric copy views, so the final
    centres are judged on their median residual, each detection's own size is searched
    over ``params.background_sigmas_px`` (else ``params.centre_sigmas_px``) and, last, the
    ghosts (:func:`~epiray.inspection.structures.ghost_of`) of the tracks still accepted
    then are rejected too. With
    ``raw_images`` and ``mean_references`` (per view the mean of its aligned copies, or
    None; :class:`~epiray.inspection.background.SymmetricBackground`) and
    ``params.reference_centres``, an accepted track's centres are then fitted again on the
    raw images against those references and its point triangulated from them, then (with
    ``params.joint_point``) fitted to all its views' windows at once; what decided its
    acceptance is left as it was. With ``raw_images`` and ``backgrounds`` (every view's
    :class:`~epiray.inspection.background.SymmetricBackground` or None), a track at a
    stronger flaw's symmetric place that keeps its contrast against the copies free of that
    flaw (:func:`~epiray.inspection.structures.contrast_beside_copies`) is no ghost.

    Returns
    -------
    list of Track
        Every refined track (accepted or not), in the order they were refined.
    """
    alive = np.nonzero(scores >= params.candidate_fraction * params.min_score)[0]
    alive = alive[np.argsort(-scores[alive], kind="stable")]
    # Against references, weak tracks are kept for the blob test after their final centres.
    min_score = min(params.weak_score, params.min_score) if with_references else None
    tracks: list[Track] = []
    while alive.size:
        best = alive[0]
        track = refine_track(views, frames, hypotheses.points[best],
                             int(hypotheses.views[best, 0]), angles, volume, params,
                             min_score)
        tracks.append(track)
        alive = alive[1:]
        if len(track.views) >= 2 and alive.size:
            near = trajectory_distance(views, track, hypotheses.points[alive])
            alive = alive[near > params.duplicate_px]
    if params.symmetry_order > 1:  # regular structures of a symmetric part
        for track in tracks:
            if track.accepted:
                ratio = copy_evidence_ratio(views, frames, track, params.symmetry_order,
                                            params.evidence_floor)
                if ratio >= params.symmetry_ratio:
                    track.accepted = False
                    track.reason = (f"repeats every {360 / params.symmetry_order:.0f} deg "
                                    f"(copy evidence {ratio:.0%}): a structure of the part")
    centre_sigmas = (params.background_sigmas_px if with_references
                     else params.centre_sigmas_px)
    for track in tracks:  # final sub-pixel centres and non-linear triangulation
        if track.accepted:
            track.pixels = np.array([_precise_centre(frames[k], x)
                                     for k, x in zip(track.views, track.pixels, strict=True)])
            sigma, window = params.fit_sigma_px, FIT_RADIUS_PX
            if images is not None and centre_sigmas:
                # The flaw's own scale (the strongest blob over scales near the detection,
                # median over the track) sets the Gaussian fitted for the final centre: a
                # small fixed one on a large flaw is pulled by the background's gradient.
                found = [scale_space_centre(images[k], x, centre_sigmas,
                                            params.centre_search_px)
                         for k, x in zip(track.views, track.pixels, strict=True)]
                sigma = max(params.fit_sigma_px, float(np.median([f[1] for f in found])))
                window = fit_radius(sigma, 20)
                track.pixels = fit_blob_centres([images[k] for k in track.views],
                                                [f[0] for f in found], sigma, window)
            elif images is not None:
                track.pixels = fit_blob_centres([images[k] for k in track.views],
                                                track.pixels, sigma, window)
            _final_point(views, track, params, with_references)
            if track.accepted and track.score < params.min_score:
                _weak_track_test(track, images, params)
            if (track.accepted and params.reference_centres and raw_images is not None
                    and mean_references is not None):
                _reference_position(views, track, raw_images, mean_references, sigma, window,
                                    params)
    if with_references and params.symmetry_order > 1:
        _reject_ghosts(views, tracks, params, raw_images, backgrounds)
    return tracks


def _reject_ghosts(views: ViewSet, tracks: Sequence[Track], params: InspectionParameters,
                   raw_images: Sequence[np.ndarray] | None = None,
                   backgrounds: Sequence | None = None) -> None:
    """Reject the accepted tracks that are a stronger flaw's ghost in the references.

    Taken strongest first, after the final centres and their tests: only a track that is a
    flaw in the end leaves a ghost (a real flaw beside the symmetric copy of a track that
    then fails its final test is no ghost of anything), and its final point is the better
    one to rotate. With the raw images and the references, a track that keeps at least
    ``ghost_min_contrast_ratio`` of its contrast against the copies free of stronger flaws
    is a real flaw at another's symmetric place, and is kept.
    """
    kept: list[Track] = []
    logs: list[np.ndarray] = []  # computed only if a track is suspected
    for track in sorted((t for t in tracks if t.accepted), key=lambda t: -t.score):
        ghost = ghost_of(views, track, kept, params.symmetry_order, params.ghost_px) is not None
        if ghost and raw_images is not None and backgrounds is not None:
            logs = logs or [log_grey(image) for image in raw_images]
            ratio = contrast_beside_copies(views, track, logs, backgrounds,
                                           np.array([t.position for t in kept]),
                                           params.symmetry_order, params.ghost_px)
            track.features["contrast_beside_copies"] = ratio
            ghost = not ratio >= params.ghost_min_contrast_ratio  # NaN: no copy to judge by
        if not ghost:
            kept.append(track)
        else:
            track.accepted = False
            track.reason = "a stronger flaw's symmetric copy (its ghost in the references)"


def _reference_position(views: ViewSet, track: Track, raw_images: Sequence[np.ndarray],
                        mean_references: Sequence[np.ndarray | None], sigma: float,
                        window: int, params: InspectionParameters) -> None:
    """Fit an accepted track's centres on the raw images against the mean references, then
    (``params.joint_point``) its point to all those views' windows at once.

    The positive part of the difference to the dilated reference clips the part of a flaw
    that lies over a seam along an edge; measured on simulated wheels, that moved centres
    1-4 px away from the edge and the 3-D point by up to 2.7 mm. Views without a reference
    keep their centre. On a faint flaw each per-view centre is still off by a pixel or two,
    which is millimetres of depth; the joint fit (:mod:`epiray.inspection.multiview_fit`)
    explains every window with one point and one blob scale, chosen over all views.
    """
    track.pixels = fit_blob_centres([raw_images[k] for k in track.views], track.pixels,
                                    sigma, window,
                                    references=[mean_references[k] for k in track.views])
    track.position, track.residuals = views.robust_refine(track.views, track.pixels,
                                                          track.position, params.robust_px)
    if params.joint_point:
        track.position, track.residuals = joint_refit(
            views, raw_images, mean_references, track.views, track.pixels, track.position,
            track.residuals, params)


def joint_refit(views: ViewSet, raw_images: Sequence[np.ndarray],
                mean_references: Sequence[np.ndarray | None], view_indices: np.ndarray,
                pixels: np.ndarray, position: np.ndarray, residuals: np.ndarray,
                params: InspectionParameters) -> tuple[np.ndarray, np.ndarray]:
    """:func:`joint_point` from a flaw's per-view point, and the residuals of its per-view
    centres ``pixels`` (V, 2) against it (V,), px; the per-view ``position`` and
    ``residuals`` unchanged where the joint fit is refused."""
    joint = joint_point(views, raw_images, mean_references, view_indices, position, params)
    if joint is None:
        return position, residuals
    return joint, np.linalg.norm(views.project(joint[None], view_indices)[:, 0] - pixels,
                                 axis=1)


def joint_point(views: ViewSet, raw_images: Sequence[np.ndarray],
                mean_references: Sequence[np.ndarray | None], view_indices: np.ndarray,
                start: np.ndarray, params: InspectionParameters) -> np.ndarray | None:
    """A flaw's 3-D point fitted to the windows of all its views at once.

    The blob's scale is chosen first, from ``params.background_sigmas_px`` (but at least
    ``params.fit_sigma_px``), by the likelihood ratio summed over the views
    (:func:`~epiray.inspection.multiview_fit.blob_scale`); then the point is fitted
    (:func:`~epiray.inspection.multiview_fit.fit_blob_point`).

    Parameters
    ----------
    views : ViewSet
    raw_images : sequence of ndarray (H, W)
        The images, aligned with ``views``.
    mean_references : sequence of ndarray (H, W) or None
        Per view the mean log image of its aligned copies (None: a plane background only).
    view_indices : ndarray of int, (V,)
        The views the flaw is detected in.
    start : ndarray, (3,)
        The point triangulated from the per-view centres, casting coordinates, mm.
    params : InspectionParameters

    Returns
    -------
    ndarray (3,) or None
        The fitted point, mm; None when there are too few usable windows or the fit moved
        the projections further than ``params.joint_max_move_px`` (median over the views):
        then it has slid onto something else and the per-view point stands.
    """
    sigmas = sorted({max(float(s), params.fit_sigma_px) for s in params.background_sigmas_px})
    common = int(np.ceil(3.0 * sigmas[-1]))  # every candidate's blob fits in these windows
    scale = blob_scale(views, raw_images, mean_references, view_indices, start, sigmas,
                       common)
    if scale is None:
        return None
    fit = fit_blob_point(views, raw_images, mean_references, view_indices, start, scale,
                         fit_radius(scale, common))
    if fit is None or fit.moved_px > params.joint_max_move_px:
        return None
    return fit.position


def _weak_track_test(track: Track, images: Sequence[np.ndarray] | None,
                     params: InspectionParameters) -> None:
    """Accept a track scoring under ``min_score`` only if its detections look like one blob.

    Its regions in the difference images (``images``) must be round (median elongation at
    most ``weak_max_elongation``) and brighter than their ring (median relative contrast at
    least ``weak_min_contrast``): a short track of a flaw at an end of the sequence is, what
    the references leave of the part's edges is not.
    """
    if images is None:
        track.accepted = False
        track.reason = f"score {track.score:.1f} (< {params.min_score})"
        return
    regions = [region_features(images[k], x[None]) for k, x in
               zip(track.views, track.pixels, strict=True)]
    elongation = float(np.median([r["elongation"][0] for r in regions]))
    contrast = float(np.median([r["relative_contrast"][0] for r in regions]))
    track.features.update(elongation=elongation, relative_contrast=contrast)
    if elongation > params.weak_max_elongation or contrast < params.weak_min_contrast:
        track.accepted = False
        track.reason = (f"score {track.score:.1f} (< {params.min_score}) and not one blob: "
                        f"elongation {elongation:.2f}, contrast {contrast:.3f}")


def _final_point(views: ViewSet, track: Track, params: InspectionParameters,
                 with_references: bool) -> None:
    """Triangulate a track from its final centres and decide whether they fit one point.

    On the raw images the RMS residual decides (``max_final_rms_px``). On differences to
    flaw-free references the centres of a real blob fit one 3-D point but in the odd view
    where the fit was pulled away (by a neighbouring flaw, or a seam); those of a
    coincidence fit none. So there the median residual decides
    (``max_final_median_px``), and views off by more than ``outlier_px`` are then dropped
    as failed fits and the point refined without them.
    """
    start, _ = views.triangulate(track.views, track.pixels)
    track.position, track.residuals = views.robust_refine(track.views, track.pixels, start,
                                                          params.robust_px)
    if not with_references:
        if track.rms_px > params.max_final_rms_px:
            track.accepted = False
            track.reason = (f"residual {track.rms_px:.2f} px after the final centres "
                            f"(> {params.max_final_rms_px})")
        return
    median = float(np.median(np.abs(track.residuals)))
    if median > params.max_final_median_px:
        track.accepted = False
        track.reason = (f"median residual {median:.2f} px after the final centres "
                        f"(> {params.max_final_median_px})")
        return
    keep = np.abs(track.residuals) <= params.outlier_px
    if keep.all():
        return
    if keep.sum() < params.min_views:
        track.accepted = False
        track.reason = f"{keep.sum()} views fit the final point (< {params.min_views})"
        return
    track.views, track.pixels = track.views[keep], track.pixels[keep]
    track.evidence = track.evidence[keep]
    track.position, track.residuals = views.robust_refine(track.views, track.pixels,
                                                          track.position, params.robust_px)


def merge_tracks(tracks: Sequence[Track], merge_px: float) -> list[list[int]]:
    """Group accepted tracks that follow the same flaw.

    A large flaw can hold several response maxima, and depth is weakly determined when the
    rotation axis is nearly parallel to the beam, so one flaw may yield several tracks at
    different 3-D points with almost the same images. Two tracks are the same flaw when their
    detections in the views they share are at most ``merge_px`` apart (median) in at least
    two views.

    Parameters
    ----------
    tracks : sequence of Track
    merge_px : float

    Returns
    -------
    list of list of int
        Groups of indices into ``tracks`` (each group sorted, strongest track first when the
        tracks are given strongest first).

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

    for i in range(n):
        for j in range(i + 1, n):
            common, ia, ib = np.intersect1d(tracks[i].views, tracks[j].views,
                                            return_indices=True)
            if len(common) < 2:
                continue
            dist = np.hypot(*(tracks[i].pixels[ia] - tracks[j].pixels[ib]).T)
            if np.median(dist) <= merge_px:
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])
