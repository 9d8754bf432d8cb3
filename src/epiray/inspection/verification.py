"""3-D verification of refined tracks: structures, final centres and their point, ghosts.

A track accepted by :func:`~epiray.inspection.tracking.refine_track` has its evidence and
its rough detections. Here, in order, it is

1. rejected as a structure of a symmetric part when its rotated copies show evidence too
   (:func:`~epiray.inspection.structures.copy_evidence_ratio`);
2. given final sub-pixel centres (a Gaussian on a plane, or on the view's reference, at the
   flaw's own scale) and triangulated through the full model; it is rejected when those
   centres fit no point (``max_final_rms_px``; against references ``max_final_median_px``,
   dropping the views whose fit failed);
3. against references, when it scores from ``weak_score`` up to ``background_min_score``
   (a flaw seen in only five to nine views, at an end of the sequence) or is seen in at
   most ``weak_max_views`` views, kept only if its detections look like one round blob
   brighter than its ring;
4. with the raw images and the mean references, fitted again on the raw images, and its
   point fitted to all its views' windows at once (:mod:`epiray.inspection.multiview_fit`);
5. last, against references, dropped as the ghost of a stronger flaw that is still
   accepted then, unless it keeps its contrast against the copies free of that flaw.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .centres import FIT_RADIUS_PX, fit_blob_centres, fit_radius, scale_space_centre
from .features import region_features
from .multiview_fit import blob_scale, fit_blob_point
from .parameters import InspectionParameters
from .potential import FrameEvidence
from .structures import contrast_beside_copies, copy_evidence_ratio, ghost_of
from .views import ViewSet

if TYPE_CHECKING:  # tracking imports this module
    from .tracking import Track


def verify_tracks(views: ViewSet, frames: Sequence[FrameEvidence], tracks: Sequence[Track],
                  params: InspectionParameters, images: Sequence[np.ndarray] | None = None, *,
                  with_references: bool = False,
                  raw_images: Sequence[np.ndarray] | None = None,
                  mean_references: Sequence[np.ndarray | None] | None = None,
                  log_images: Sequence[np.ndarray] | None = None,
                  backgrounds: Sequence | None = None,
                  known_flaws: np.ndarray | None = None) -> None:
    """Verify the accepted tracks in place (steps 1-5 of this module); rejected ones get
    ``accepted = False`` and their ``reason``.

    Parameters
    ----------
    views : ViewSet
    frames : sequence of FrameEvidence
        Aligned with ``views``.
    tracks : sequence of Track
        As refined, strongest first.
    params : InspectionParameters
    images : sequence of ndarray (H, W), optional
        The images the final centres are fitted in (against references: the positive part
        of the difference); without them the response's centroid stands.
    with_references : bool
        The evidence and ``images`` are differences to references from symmetric copies.
    raw_images, mean_references : sequence of ndarray, optional
        The images as read, and per view the mean log image of its aligned copies (or
        None), for the fit on the raw images (``params.reference_centres``).
    log_images, backgrounds : optional
        Every view's :func:`~epiray.inspection.potential.log_grey` and its
        :class:`~epiray.inspection.background.SymmetricBackground` (or None), for the ghost
        test's copies.
    known_flaws : ndarray, (K, 3), optional
        Points of flaws found before (mm): a symmetric copy at one of them does not make a
        track a structure (:func:`~epiray.inspection.structures.copy_evidence_ratio`).
    """
    if params.symmetry_order > 1:  # regular structures of a symmetric part
        for track in tracks:
            if track.accepted:
                ratio = copy_evidence_ratio(views, frames, track, params.symmetry_order,
                                            params.evidence_floor, known=known_flaws,
                                            radius_px=params.ghost_px)
                if ratio >= params.symmetry_ratio:
                    track.accepted = False
                    track.reason = (f"repeats every {360 / params.symmetry_order:.0f} deg "
                                    f"(copy evidence {ratio:.0%}): a structure of the part")
    centre_sigmas = (params.background_sigmas_px if with_references
                     else params.centre_sigmas_px)
    checked = [track for track in tracks if track.accepted]
    scales = []  # each checked track's Gaussian and window for its final centres
    for track in checked:  # final sub-pixel centres
        track.pixels = np.array([_precise_centre(frames[k], x)
                                 for k, x in zip(track.views, track.pixels, strict=True)])
        sigma, window = params.fit_sigma_px, FIT_RADIUS_PX
        if images is not None and centre_sigmas:
            # The flaw's own scale (the strongest blob over scales near the detection,
            # median over the track) sets the Gaussian fitted for the final centre: a
            # small fixed one on a large flaw is pulled by the background's gradient.
            found = [scale_space_centre(images[k], x, centre_sigmas, params.centre_search_px)
                     for k, x in zip(track.views, track.pixels, strict=True)]
            sigma = max(params.fit_sigma_px, float(np.median([f[1] for f in found])))
            track.features["scale"] = sigma  # the start of its size's fit
            window = fit_radius(sigma, 20)
            track.pixels = fit_blob_centres([images[k] for k in track.views],
                                            [f[0] for f in found], sigma, window)
        elif images is not None:
            track.pixels = fit_blob_centres([images[k] for k in track.views],
                                            track.pixels, sigma, window)
        scales.append((sigma, window))
    # their points through the full model, all tracks' Gauss-Newton steps at once
    _final_points(views, checked, params, with_references)
    for track in checked:
        if track.accepted:
            _weak_track_test(track, images, params, with_references)
    if params.reference_centres and raw_images is not None and mean_references is not None:
        kept = [(track, scale) for track, scale in zip(checked, scales, strict=True)
                if track.accepted]
        _reference_positions(views, [t for t, _ in kept], [s for _, s in kept], raw_images,
                             mean_references, params)
    if with_references and params.symmetry_order > 1:
        _reject_ghosts(views, tracks, params, log_images, backgrounds)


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


def _reject_ghosts(views: ViewSet, tracks: Sequence[Track], params: InspectionParameters,
                   log_images: Sequence[np.ndarray] | None = None,
                   backgrounds: Sequence | None = None) -> None:
    """Reject the accepted tracks that are a stronger flaw's ghost in the references.

    Taken strongest first, after the final centres and their tests: only a track that is a
    flaw in the end leaves a ghost (a real flaw beside the symmetric copy of a track that
    then fails its final test is no ghost of anything), and its final point is the better
    one to rotate. With the log images and the references, a track that keeps at least
    ``ghost_min_contrast_ratio`` of its contrast against the copies free of stronger flaws
    is a real flaw at another's symmetric place, and is kept.
    """
    kept: list[Track] = []
    for track in sorted((t for t in tracks if t.accepted), key=lambda t: -t.score):
        ghost = ghost_of(views, track, kept, params.symmetry_order, params.ghost_px) is not None
        if ghost and log_images is not None and backgrounds is not None:
            ratio = contrast_beside_copies(views, track, log_images, backgrounds,
                                           np.array([t.position for t in kept]),
                                           params.symmetry_order, params.ghost_px)
            track.features["contrast_beside_copies"] = ratio
            ghost = not ratio >= params.ghost_min_contrast_ratio  # NaN: no copy to judge by
        if not ghost:
            kept.append(track)
        else:
            track.accepted = False
            track.reason = "a stronger flaw's symmetric copy (its ghost in the references)"


def _reference_positions(views: ViewSet, tracks: Sequence[Track],
                         scales: Sequence[tuple[float, int]], raw_images: Sequence[np.ndarray],
                         mean_references: Sequence[np.ndarray | None],
                         params: InspectionParameters) -> None:
    """Fit accepted tracks' centres on the raw images against the mean references, each with
    its ``(sigma, window)`` of ``scales``, then their points, and (``params.joint_point``)
    each point to all its views' windows at once.

    The positive part of the difference to the dilated reference clips the part of a flaw
    that lies over a seam along an edge; measured on simulated wheels, that moved centres
    1-4 px away from the edge and the 3-D point by up to 2.7 mm. Views without a reference
    keep their centre. On a faint flaw each per-view centre is still off by a pixel or two,
    which is millimetres of depth; the joint fit (:mod:`epiray.inspection.multiview_fit`)
    explains every window with one point and one blob scale, chosen over all views.
    """
    for track, (sigma, window) in zip(tracks, scales, strict=True):
        track.pixels = fit_blob_centres([raw_images[k] for k in track.views], track.pixels,
                                        sigma, window,
                                        references=[mean_references[k] for k in track.views])
    _robust_positions(views, tracks, [track.position for track in tracks], params)
    if params.joint_point:
        for track in tracks:
            track.position, track.residuals = joint_refit(
                views, raw_images, mean_references, track.views, track.pixels,
                track.position, track.residuals, params)


def _robust_positions(views: ViewSet, tracks: Sequence[Track], starts: Sequence[np.ndarray],
                      params: InspectionParameters) -> None:
    """Set each track's ``position`` and ``residuals`` to its centres' robust point
    (:meth:`~epiray.inspection.views.ViewSet.robust_refine_many`) from its start (3,) mm."""
    points, residuals = views.robust_refine_many(
        [track.views for track in tracks], [track.pixels for track in tracks],
        np.reshape(starts, (-1, 3)), params.robust_px)
    for track, point, r in zip(tracks, points, residuals, strict=True):
        track.position, track.residuals = point, r


def joint_refit(views: ViewSet, raw_images: Sequence[np.ndarray],
                mean_references: Sequence[np.ndarray | None], view_indices: np.ndarray,
                pixels: np.ndarray, position: np.ndarray, residuals: np.ndarray,
                params: InspectionParameters) -> tuple[np.ndarray, np.ndarray]:
    """:func:`joint_point` from a flaw's per-view point, and the residuals of its per-view
    centres ``pixels`` (V, 2) against it (V,), px; the per-view ``position`` and
    ``residuals`` unchanged where the joint fit is refused.

    Parameters
    ----------
    views : ViewSet
    raw_images, mean_references, view_indices, params
        As :func:`joint_point`.
    pixels : ndarray, (V, 2)
        The flaw's per-view centres, px.
    position : ndarray, (3,)
        The point triangulated from them, casting coordinates, mm (``joint_point``'s
        ``start``).
    residuals : ndarray, (V,)
        Their residuals against ``position``, px.

    Returns
    -------
    position : ndarray, (3,)
        Casting coordinates, mm.
    residuals : ndarray, (V,)
        Of ``pixels`` against it, px.
    """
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
                     params: InspectionParameters, with_references: bool = True) -> None:
    """Accept a track scoring under the score it needs
    (:meth:`~epiray.inspection.parameters.InspectionParameters.min_score_for`), or (against
    references) seen in at most ``weak_max_views`` views, only if its detections look like
    one blob; other tracks are left as they are.

    Its regions in the difference images (``images``) must be round (median elongation at
    most ``weak_max_elongation``) and brighter than their ring (median relative contrast at
    least ``weak_min_contrast``): a short track of a flaw at an end of the sequence is, what
    the references leave of the part's edges is not.
    """
    needed = params.min_score_for(with_references)
    weak = track.score < needed
    if not (weak or (with_references and len(track.views) <= params.weak_max_views)):
        return
    why = (f"score {track.score:.1f} (< {needed})" if weak else
           f"seen in {len(track.views)} views (<= {params.weak_max_views})")
    if images is None:
        if weak:
            track.accepted = False
            track.reason = why
        return
    regions = [region_features(images[k], x[None]) for k, x in
               zip(track.views, track.pixels, strict=True)]
    elongation = float(np.median([r["elongation"][0] for r in regions]))
    contrast = float(np.median([r["relative_contrast"][0] for r in regions]))
    track.features.update(elongation=elongation, relative_contrast=contrast)
    if elongation > params.weak_max_elongation or contrast < params.weak_min_contrast:
        track.accepted = False
        track.reason = (f"{why} and not one blob: elongation {elongation:.2f}, "
                        f"contrast {contrast:.3f}")


def _final_points(views: ViewSet, tracks: Sequence[Track], params: InspectionParameters,
                  with_references: bool) -> None:
    """Triangulate tracks from their final centres and decide whether each fits one point.

    On the raw images the RMS residual decides (``max_final_rms_px``). On differences to
    flaw-free references the centres of a real blob fit one 3-D point but in the odd view
    where the fit was pulled away (by a neighbouring flaw, or a seam); those of a
    coincidence fit none. So there the median residual decides
    (``max_final_median_px``), and views off by more than ``outlier_px`` are then dropped
    as failed fits and the point refined without them.
    """
    _robust_positions(views, tracks, [views.triangulate(track.views, track.pixels)[0]
                                      for track in tracks], params)
    trimmed = []  # tracks that lost views: their points refined again without them
    for track in tracks:
        if not with_references:
            if track.rms_px > params.max_final_rms_px:
                track.accepted = False
                track.reason = (f"residual {track.rms_px:.2f} px after the final centres "
                                f"(> {params.max_final_rms_px})")
            continue
        median = float(np.median(np.abs(track.residuals)))
        if median > params.max_final_median_px:
            track.accepted = False
            track.reason = (f"median residual {median:.2f} px after the final centres "
                            f"(> {params.max_final_median_px})")
            continue
        keep = np.abs(track.residuals) <= params.outlier_px
        if keep.all():
            continue
        if keep.sum() < params.min_views:
            track.accepted = False
            track.reason = f"{keep.sum()} views fit the final point (< {params.min_views})"
            continue
        track.views, track.pixels = track.views[keep], track.pixels[keep]
        track.evidence = track.evidence[keep]
        trimmed.append(track)
    _robust_positions(views, trimmed, [track.position for track in trimmed], params)
