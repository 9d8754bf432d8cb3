"""The inspection pipeline: potential flaws per image, matching, tracking, 3-D verification."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from ..geometry.volume import Box, Cylinder
from .background import SymmetricBackground, symmetric_backgrounds, without_flaws
from .concurrency import thread_map
from .features import boxes_around, region_features
from .flaws import collect_flaws, flaw_images
from .matching import match_pairs, pairing_angle, rotation_angles
from .parameters import InspectionParameters
from .potential import LOG_UNITS, FrameEvidence, analyse_frame, casting_mask, log_grey
from .radiometry import CameraResponse, ContrastGain
from .tracking import Track, score_hypotheses, track_flaws
from .views import ViewSet


@dataclass
class InspectionResult:
    """What :func:`inspect_sequence` finds.

    Attributes
    ----------
    frames : list of int
        The frames inspected (readable ones), in sequence order.
    flaws : list of :class:`~epiray.inspection.flaws.Flaw`
    detections : dict frame -> ndarray (K, 4)
        Final (tracked) boxes per frame.
    detection_flaw : dict frame -> ndarray (K,) of int
        The flaw id of each box.
    detection_predicted : dict frame -> ndarray (K,) of bool
        Whether each box is a flaw's predicted one (:attr:`Flaw.predicted_frames`), not a
        detection.
    single_view : dict frame -> ndarray (K, 4)
        Potential flaws before tracking (evidence >= ``single_evidence``).
    tracks : list of Track
        Every refined track, accepted or rejected (diagnostics).
    evidence : dict frame -> FrameEvidence
        The single-view analysis (kept for the report); where the references were made
        again without the flaws found (``params.clean_references``), the one against them.
    timings : dict
        Seconds per stage; ``without_flaws`` is all of the second pass against references
        made without the flaws found, where there was one.
    messages : list of str
        Notes for the user (views without a symmetric copy, a widened pairing angle,
        skipped frames).
    parameters : InspectionParameters
        The parameters used: as given, but ``pair_angle_deg`` widened to the sequence's
        step where the views are further apart (:func:`~epiray.inspection.matching.pairing_angle`).
    hypotheses : int
        Number of 3-D hypotheses from matched pairs.
    single_view_features : dict frame -> dict
        Features of the single-view potential flaws.
    references : dict frame -> dict
        For each view with a flaw-free reference from symmetric copies: ``copies`` (their
        frames), ``misalignment_px`` (how far they are off the view, measured; NaN where
        it cannot be) and ``tolerance_px`` (how much of it the reference tolerates; see
        :mod:`epiray.inspection.background`).
    camera_response : CameraResponse or None
        The camera's response the flaws' points were placed with
        (:mod:`epiray.inspection.radiometry`), where one was given and the views have
        references.
    volume : Box or Cylinder or None
        The casting volume (mm, casting coordinates) the tracks' points were checked against.
    """

    frames: list
    flaws: list
    detections: dict
    detection_flaw: dict
    single_view: dict
    tracks: list = field(repr=False, default_factory=list)
    evidence: dict = field(repr=False, default_factory=dict)
    timings: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    parameters: InspectionParameters = field(default_factory=InspectionParameters)
    hypotheses: int = 0
    single_view_features: dict = field(repr=False, default_factory=dict)
    detection_predicted: dict = field(repr=False, default_factory=dict)
    references: dict = field(repr=False, default_factory=dict)
    camera_response: CameraResponse | None = None
    volume: Box | Cylinder | None = None

    def is_predicted(self, frame: int) -> np.ndarray:
        """Whether each of a frame's boxes is predicted, bool (K,) (all False where
        :attr:`detection_predicted` has no entry for the frame).

        Parameters
        ----------
        frame : int
            One of :attr:`frames`.

        Returns
        -------
        ndarray of bool, (K,)
            Aligned with ``detections[frame]``.
        """
        return self.detection_predicted.get(frame, np.zeros(len(self.detections[frame]), bool))

    def refused(self) -> list[Track]:
        """The refined tracks that were not accepted, strongest first: what the multiple-view
        verification took for false alarms, each with its ``reason``. Only tracks with a
        3-D point and at least two views; their ``views`` index :attr:`frames`.

        Returns
        -------
        list of Track
        """
        refused = [t for t in self.tracks if not t.accepted and len(t.views) >= 2
                   and np.isfinite(t.position).all()]
        return sorted(refused, key=lambda t: -t.score)


def view_references(log_images: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                    poses: Sequence[Pose], model: ProjectionModel,
                    params: InspectionParameters, *, threads: int | None = None
                    ) -> list[SymmetricBackground | None] | None:
    """Each view's flaw-free reference from its symmetric copies, as the parameters ask.

    Parameters
    ----------
    log_images, masks : sequence of ndarray (H, W)
        :func:`~epiray.inspection.potential.log_grey` and
        :func:`~epiray.inspection.potential.casting_mask` of each view.
    poses : sequence of Pose
    model : ProjectionModel
    params : InspectionParameters
        ``symmetry_order`` and ``copy_offset_deg`` (no references unless both are set) and
        the ``background_*`` parameters.
    threads : int, optional
        Threads over the views (:func:`~epiray.inspection.concurrency.thread_map`).

    Returns
    -------
    list of SymmetricBackground or None, or None
        One per view (None where a view has no copy;
        :func:`~epiray.inspection.background.symmetric_backgrounds`); None when the
        parameters ask for no references.
    """
    if params.symmetry_order <= 1 or params.copy_offset_deg <= 0:
        return None
    return symmetric_backgrounds(
        log_images, masks, poses, model, params.symmetry_order,
        max_offset_deg=params.copy_offset_deg, plane_z_mm=params.background_plane_z_mm,
        dilation_px=params.background_dilation_px,
        tolerance_factor=params.background_tolerance_factor,
        align_px=params.background_align_px,
        threads=threads)


def _copy_messages(order: Sequence[int], backgrounds: Sequence[SymmetricBackground | None],
                   symmetry_order: int) -> list[str]:
    """A note naming the views that have no symmetric copy in the sequence, if any."""
    alone = [f for f, bg in zip(order, backgrounds, strict=True) if bg is None]
    if symmetry_order < 2 or not alone:
        return []
    consecutive = alone[-1] - alone[0] == len(alone) - 1
    named = f"{alone[0]}-{alone[-1]}" if consecutive and len(alone) > 2 else \
        ", ".join(map(str, alone))
    return [f"{len(alone)} of {len(order)} views (frames {named}) have no view of the part "
            "turned by a whole symmetry step in the sequence and are judged on their own: a "
            f"sequence spanning two symmetry steps ({720 / symmetry_order:.0f} deg) gives "
            "every view one"]


def prepare_frames(images: Sequence[np.ndarray], poses: Sequence[Pose], model: ProjectionModel,
                   params: InspectionParameters, *, threads: int | None = None
                   ) -> tuple[list[np.ndarray], list[np.ndarray], list[SymmetricBackground | None]]:
    """The first stage of the inspection: each frame's log image, casting mask and reference.

    Parameters
    ----------
    images : sequence of ndarray (H, W)
        The frames, in sequence order.
    poses : sequence of Pose
        Their manipulator poses.
    model : ProjectionModel
    params : InspectionParameters
    threads : int, optional
        Threads over the frames (:func:`~epiray.inspection.concurrency.thread_map`).

    Returns
    -------
    logs : list of ndarray, float32 (H, W)
        :func:`~epiray.inspection.potential.log_grey` of each frame.
    masks : list of ndarray of bool (H, W)
        :func:`~epiray.inspection.potential.casting_mask` of each frame.
    backgrounds : list of SymmetricBackground or None
        Each frame's flaw-free reference (:func:`view_references`); all None when the
        parameters ask for none.
    """
    prepared = thread_map(lambda image: (log_grey(image), casting_mask(image, params)),
                          images, threads=threads)
    logs, masks = [log for log, _ in prepared], [mask for _, mask in prepared]
    backgrounds = view_references(logs, masks, poses, model, params, threads=threads)
    return logs, masks, [None] * len(logs) if backgrounds is None else backgrounds


def single_view_boxes(image: np.ndarray, frame: FrameEvidence,
                      params: InspectionParameters) -> tuple[np.ndarray, dict]:
    """Boxes and features of the potential flaws of one frame.

    Parameters
    ----------
    image : ndarray, (H, W)
        The grey image (as read).
    frame : FrameEvidence
        Its single-view analysis (:func:`~epiray.inspection.potential.analyse_frame`).
    params : InspectionParameters
        ``single_evidence``: the peaks kept.

    Returns
    -------
    boxes : ndarray, (K, 4)
        ``[x1, y1, x2, y2]``, px (:func:`~epiray.inspection.features.boxes_around`).
    features : dict of ndarray (K, ...)
        See :func:`epiray.inspection.features.region_features`, plus ``evidence``.
    """
    keep = frame.peak_evidence >= params.single_evidence
    centres = frame.peaks[keep]
    features = region_features(image, centres)
    features["evidence"] = frame.peak_evidence[keep]
    return boxes_around(centres, features["radius_px"], frame.shape), features


def inspect_sequence(images: Mapping[int, np.ndarray], poses: Mapping[int, Pose],
                     model: ProjectionModel, volume, params: InspectionParameters | None = None,
                     *, threads: int | None = None, response: CameraResponse | None = None
                     ) -> InspectionResult:
    """Find the flaws of a casting in an X-ray sequence.

    With references from the part's symmetry (``params.symmetry_order``), the flaws found
    are then taken out of the copy views, and the potential flaws are found, matched and
    tracked once more against the references made again (``params.clean_references``).

    Parameters
    ----------
    images : mapping frame -> ndarray (H, W)
        The images (all of one size).
    poses : mapping frame -> Pose
        The manipulator pose of every frame in ``images``.
    model : ProjectionModel
        The imaging model (calibration).
    volume : Box or Cylinder
        The casting in casting coordinates: flaws must lie inside, and epipolar curves are
        cut to it.
    params : InspectionParameters, optional
    threads : int, optional
        Threads for the per-frame stages (references, potential flaws); default one per
        available core, 1 for none. The result does not depend on it.
    response : CameraResponse, optional
        The camera's response (:mod:`epiray.inspection.radiometry`): with references, each
        flaw's views are registered to its missing metal, as their contrast gain times it,
        and its point is placed on the missing metal's centroid
        (:func:`~epiray.inspection.appearance.appearance_point`). Without it, on the
        centroid of its image.

    Returns
    -------
    InspectionResult

    Raises
    ------
    ValueError
        When images differ in size or a frame has no pose.

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> from epiray.inspection.parameters import C0001_VOLUME
    >>> poses = {f: Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.087 * f) for f in (1, 2)}
    >>> images = {f: np.full((64, 64), 100, np.uint8) for f in poses}
    >>> r = inspect_sequence(images, poses, HyperbolicModel.c0001(), C0001_VOLUME)
    >>> r.flaws
    []
    """
    params = params or InspectionParameters()
    order = sorted(images)
    sizes = {np.shape(images[f]) for f in order}
    if len(sizes) > 1:
        raise ValueError(f"images of different sizes in one sequence: {sorted(sizes)}")
    missing = [f for f in order if f not in poses]
    if missing:
        raise ValueError(f"no manipulator pose for frame(s) {missing}")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    pose_list = [poses[f] for f in order]
    frame_images = [images[f] for f in order]
    logs, masks, backgrounds = prepare_frames(frame_images, pose_list, model, params,
                                              threads=threads)
    with_reference = any(bg is not None for bg in backgrounds)
    messages = _copy_messages(order, backgrounds, params.symmetry_order)
    alignment = {f: {"copies": [order[c] for c, _, _ in bg.copies],
                     "misalignment_px": bg.misalignment_px, "tolerance_px": bg.tolerance_px}
                 for f, bg in zip(order, backgrounds, strict=True) if bg is not None}
    if with_reference:
        timings["references"] = time.perf_counter() - t0
        t0 = time.perf_counter()

    def potential_flaws(image, background, log, mask):
        frame = analyse_frame(image, params, background, log_image=log, mask=mask)
        return (frame, *single_view_boxes(image, frame, params))

    analysed = thread_map(potential_flaws, frame_images, backgrounds, logs, masks,
                          threads=threads)
    evidence = [frame for frame, _, _ in analysed]
    single = {f: boxes for f, (_, boxes, _) in zip(order, analysed, strict=True)}
    single_features = {f: feats for f, (_, _, feats) in zip(order, analysed, strict=True)}
    timings["potential_flaws"] = time.perf_counter() - t0

    angles = rotation_angles(pose_list)
    widened = pairing_angle(angles, params.pair_angle_deg)
    if widened > params.pair_angle_deg:  # recorded as used, and said
        messages.append(f"the views are further apart than the {params.pair_angle_deg:g} "
                        "deg the parameters were set for (5 and 10 deg steps): potential "
                        f"flaws are paired up to {widened:.1f} deg, and fewer views per "
                        "flaw mean fewer found and more false")
        params = replace(params, pair_angle_deg=widened)
    views = ViewSet(model, pose_list)
    # the views' contrast gains, if the camera's response is known: their glare once for both
    # passes, their references those of each
    gains = ([ContrastGain(image, response) for image in frame_images]
             if response is not None and with_reference else None)
    found = _track_and_collect(views, order, images, volume, params, evidence, backgrounds,
                               logs, masks, timings, gains=gains)
    first_flaws = found[0]
    if (with_reference and params.clean_references
            and any(flaw.appearance is not None for flaw in first_flaws)):
        # Again, against references made without the flaws found: where a copy view shows
        # one, its ghost covers whatever the views it is a copy for show at its place.
        t0 = time.perf_counter()
        cleaned = without_flaws(backgrounds, logs, masks,
                                flaw_images(views, first_flaws, evidence[0].shape),
                                threads=threads)
        # Each frame on the scale it had (its normalisers and evidence table): only what
        # is near the ghosts changes, not every borderline detection a little. A frame
        # whose reference is the one it had (no copy of it shows a flaw) would be analysed
        # into the same bits: it keeps its analysis.
        evidence = thread_map(
            lambda image, background, earlier, log, mask, before: before
            if background is earlier else analyse_frame(
                image, params, background, log_image=log, mask=mask, like=before),
            frame_images, cleaned, backgrounds, logs, masks, evidence, threads=threads)
        backgrounds = cleaned
        found = _track_and_collect(views, order, images, volume, params, evidence,
                                   backgrounds, logs, masks, {},
                                   np.array([flaw.position_mm for flaw in first_flaws]),
                                   gains=gains)
        timings["without_flaws"] = time.perf_counter() - t0
    flaws, detections, owner, predicted, tracks, hypotheses = found
    return InspectionResult(order, flaws, detections, owner, single, tracks,
                            dict(zip(order, evidence, strict=True)), timings, messages, params,
                            hypotheses, single_features, predicted, alignment,
                            response if gains is not None else None, volume)


def _track_and_collect(views: ViewSet, order: Sequence[int], images: Mapping[int, np.ndarray],
                       volume, params: InspectionParameters, evidence: list[FrameEvidence],
                       backgrounds: Sequence[SymmetricBackground | None],
                       logs: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                       timings: dict[str, float], known_flaws: np.ndarray | None = None,
                       *, gains: Sequence[ContrastGain] | None = None) -> tuple:
    """The potential flaws matched, tracked and verified, and the flaws collected from the
    accepted tracks (:func:`inspect_sequence`'s stages after the first two; seconds in
    ``timings``): ``(flaws, detections, flaw_of, predicted, tracks, hypotheses)``.
    ``known_flaws`` (K, 3), mm: the points of the flaws found before, for the structure test
    (:func:`~epiray.inspection.tracking.track_flaws`); ``gains``: the views' contrast gains
    of the camera's response, for the flaws' points (taken at the references of this
    pass)."""
    t0 = time.perf_counter()
    pose_list, model = views.poses, views.model
    frame_images = [images[f] for f in order]
    angles = rotation_angles(pose_list)
    seeds = [ev.peaks[: params.seeds_per_frame] for ev in evidence]
    hyp = match_pairs(model, pose_list, seeds, volume, pair_angle_deg=params.pair_angle_deg,
                      tolerance_px=params.epipolar_tolerance_px,
                      margin_mm=params.volume_margin_mm)
    timings["matching"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with_reference = any(bg is not None for bg in backgrounds)
    scores = score_hypotheses(views, evidence, hyp, angles, params)
    # Centres are fitted to the positive part of the difference to the flaw-free reference
    # where there is one: no edge of the part pulls them there, nor the dark seams that a
    # copy's residual misalignment leaves (exp: the fit works on the log of what it gets).
    fit_images = [image if bg is None else np.exp(np.maximum(bg.difference, 0.0) / LOG_UNITS)
                  for image, bg in zip(frame_images, backgrounds, strict=True)]
    references = [None if bg is None else bg.mean_log_image for bg in backgrounds]
    tracks = track_flaws(views, evidence, hyp, scores, angles, volume, params, fit_images,
                         with_references=with_reference,
                         raw_images=frame_images, mean_references=references,
                         log_images=logs, backgrounds=backgrounds, known_flaws=known_flaws)
    timings["tracking"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if gains is not None:
        gains = [None if reference is None else gain.against(reference)
                 for gain, reference in zip(gains, references, strict=True)]
    collected = collect_flaws(
        model, pose_list, order, images, tracks, evidence, params,
        references if with_reference else None, logs, masks,
        [None if bg is None else bg.copies for bg in backgrounds], gains)
    timings["collect_flaws"] = time.perf_counter() - t0
    return (*collected, tracks, len(hyp))
