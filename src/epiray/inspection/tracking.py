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
5. verify the accepted tracks in 3-D (:mod:`epiray.inspection.verification`): structures of
   a symmetric part, final sub-pixel centres and their point, the weak-track test, the fit
   on the raw images, ghosts.

The cost is (hypotheses) x (window views): linear in the number of frames.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .matching import Hypotheses, consecutive_steps
from .parameters import InspectionParameters
from .potential import FrameEvidence
from .verification import verify_tracks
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
        """RMS of :attr:`residuals`, px; NaN without views."""
        return float(np.sqrt(np.mean(self.residuals ** 2))) if len(self.residuals) else np.nan


def view_weights(angles: np.ndarray, unit_deg: float) -> np.ndarray:
    """The rotation each view stands for, in units of ``unit_deg``, shape (F,).

    Half the angle to the previous view plus half to the next (the whole step at the ends),
    so that accumulated evidence means the same for 5 and 10 degree sequences.

    Parameters
    ----------
    angles : ndarray, (F, F)
        Rotation between every two views, degrees
        (:func:`~epiray.inspection.matching.rotation_angles`), in frame order.
    unit_deg : float
        Rotation of weight 1, degrees (``score_unit_deg``).

    Returns
    -------
    ndarray, (F,)
        Ones for fewer than two views.

    Examples
    --------
    >>> a = np.abs(np.subtract.outer([0.0, 5.0, 10.0], [0.0, 5.0, 10.0]))
    >>> view_weights(a, 5.0).tolist()
    [1.0, 1.0, 1.0]
    """
    f = len(angles)
    if f < 2:
        return np.ones(f)
    steps = consecutive_steps(angles)
    prev = np.concatenate([steps[:1], steps])
    nxt = np.concatenate([steps, steps[-1:]])
    return (prev + nxt) / (2.0 * unit_deg)


def score_hypotheses(views: ViewSet, frames: Sequence[FrameEvidence], hypotheses: Hypotheses,
                     angles: np.ndarray, params: InspectionParameters) -> np.ndarray:
    """Accumulated evidence of every hypothesis over its window of views, shape (P,).

    Each view's excess evidence ``max(e - evidence_floor, 0)`` at the projection is weighted
    by :func:`view_weights`; only views within ``window_angle_deg`` of the hypothesis' seed
    view count.

    Parameters
    ----------
    views : ViewSet
        The sequence's views (F).
    frames : sequence of FrameEvidence, length F
    hypotheses : Hypotheses
        P hypotheses (:func:`~epiray.inspection.matching.match_pairs`).
    angles : ndarray, (F, F)
        Rotation angles between views, degrees.
    params : InspectionParameters
        ``evidence_floor``, ``score_unit_deg`` and ``window_angle_deg``.

    Returns
    -------
    ndarray, (P,)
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
        the broad, noisy peaks of real flaws; the final estimate is
        ``verification._precise_centre``); NaN where nothing positive lies within ``radius``.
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
    the mask (see :func:`inside_mask`): a flaw at the mask's edge is half cut off and need
    not be detected there.

    Parameters
    ----------
    views : ViewSet
        The sequence's views (F).
    frames : sequence of FrameEvidence, length F
    track : Track
        With at least one view.
    margin_px : float
        As :func:`inside_mask`, px.

    Returns
    -------
    float
        In [0, 1].
    """
    span = np.arange(int(track.views.min()), int(track.views.max()) + 1)
    x = views.project(track.position[None], span)[:, 0]
    visible = inside_mask(frames, span, x, margin_px)
    if not visible.any():  # every view cuts the flaw off: none it must be seen in
        return 1.0
    # A detection where the flaw is cut off counts as little as a miss there would.
    detected = np.isin(span, track.views)
    return float((detected & visible).sum() / visible.sum())


def inside_mask(frames: Sequence[FrameEvidence], view_indices: np.ndarray, pixels: np.ndarray,
                margin_px: float = 0.0) -> np.ndarray:
    """Whether each pixel lies at least ``margin_px`` inside its view's casting mask.

    Parameters
    ----------
    frames : sequence of FrameEvidence
    view_indices : ndarray of int, (V,)
    pixels : ndarray, (V, 2)
        One pixel per view, px.
    margin_px : float
        The mask must hold the pixel and the four points this far from it along x and y.

    Returns
    -------
    ndarray of bool, (V,)
    """
    probes = np.array([[0.0, 0.0], [margin_px, 0.0], [-margin_px, 0.0], [0.0, margin_px],
                       [0.0, -margin_px]])
    return np.array([bool(frames[k].in_mask(p + probes).all())
                     for k, p in zip(view_indices, pixels, strict=True)], dtype=bool)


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
                log_images: Sequence[np.ndarray] | None = None,
                backgrounds: Sequence | None = None,
                known_flaws: np.ndarray | None = None) -> list[Track]:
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
    acceptance is left as it was. With ``log_images`` (every view's
    :func:`~epiray.inspection.potential.log_grey`) and ``backgrounds`` (every view's
    :class:`~epiray.inspection.background.SymmetricBackground` or None), a track at a
    stronger flaw's symmetric place that keeps its contrast against the copies free of that
    flaw (:func:`~epiray.inspection.structures.contrast_beside_copies`) is no ghost. A
    track's symmetric copy at one of ``known_flaws`` (points, mm) does not make it a
    structure.

    Parameters
    ----------
    views : ViewSet
        The sequence's views (F).
    frames : sequence of FrameEvidence, length F
    hypotheses : Hypotheses
        P hypotheses (:func:`~epiray.inspection.matching.match_pairs`).
    scores : ndarray, (P,)
        Their :func:`score_hypotheses`; those under ``params.candidate_fraction`` of the
        score a track needs are not refined.
    angles : ndarray, (F, F)
        Rotation angles between views, degrees.
    volume : Box or Cylinder
        The casting, casting coordinates, mm.
    params : InspectionParameters
    images : sequence of ndarray (H, W), length F, optional
        The images the final centres are fitted in.
    with_references : bool
        The evidence and ``images`` are differences to references from symmetric copies;
        the score needed is ``params.background_min_score``.
    raw_images, mean_references : sequence of ndarray (H, W), length F, optional
        The images as read, and per view the mean log image of its aligned copies (or None).
    log_images, backgrounds : sequence, length F, optional
        Every view's log image and SymmetricBackground (or None), for the ghost test.
    known_flaws : ndarray, (K, 3), optional
        Points of flaws found before, mm. This and the six above go on to
        :func:`~epiray.inspection.verification.verify_tracks`.

    Returns
    -------
    list of Track
        Every refined track (accepted or not), in the order they were refined.
    """
    needed = params.min_score_for(with_references)
    alive = np.nonzero(scores >= params.candidate_fraction * needed)[0]
    alive = alive[np.argsort(-scores[alive], kind="stable")]
    # Against references, weak tracks are kept for the blob test after their final centres.
    min_score = min(params.weak_score, needed) if with_references else None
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
    verify_tracks(views, frames, tracks, params, images, with_references=with_references,
                  raw_images=raw_images, mean_references=mean_references,
                  log_images=log_images, backgrounds=backgrounds, known_flaws=known_flaws)
    return tracks
