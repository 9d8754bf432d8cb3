"""The global parameters of the inspection pipeline, and the documented C0001 casting volume.

Every number of the pipeline lives here, with its unit and its reason. They are global: the
same values serve every frame and every series (real C0001 and simulated); nothing is tuned
per frame. The values were chosen on the odd frames of C0001 and checked on the even ones;
those of the symmetric references (``copy_offset_deg``, ``background_*``, ``ghost_px``,
``local_window_sigmas``, ``max_final_rms_px``, ``max_final_median_px``, ``weak_*``,
``completeness_margin_px``, ``reference_centres``) on simulated wheel sequences (seeds 0-8)
and C0001 with superimposed flaws (seeds 0-9), checked on eight more seeds of each (10-13,
20-23); ``reference_centres`` was measured on seeds 30-33, generated after it was written,
``background_local_clip`` and ``weak_score`` were set on all of those and 40-43 and
measured on 50-53, generated before them and not looked at until then, and the two
conditions of a ghost (see ``ghost_px``) likewise on 60-63; ``joint_point`` was written on
the failures of seeds 0-13, 20-23, 30-33 and 40-43, checked on 50-53 and 60-63 and
measured on 70-73, generated after it was written (``appearance_point`` was written on
one flaw of seed 41 whose point was 1.6 mm deep of the truth and checked on all the seeds
of the benchmark, ``appearance_max_move_mm`` set on the two flaws of seeds 120-127 that it
moved 3.7 and 11 mm away, and both measured on 128-135, generated afterwards);
``ghost_min_contrast_ratio`` was set on the ghost candidates of all of those and measured
on 80-85; ``background_min_score`` and ``weak_score`` (with the evidence tail extrapolated
against references, see :mod:`epiray.inspection.potential`) were set on C0001 and all of
those seeds and measured on 90-97, generated before; ``weak_max_views`` was set on
C0001's even frames with the symmetry declared, checked on all of those seeds and measured
on 100-107, generated before it; ``background_tolerance_factor`` was derived rather than
chosen (three standard deviations), written on the rim pores of those seeds and measured
on 110-117, generated before it; ``clean_references``, a switch without a number, was
written on two superimposed misses at another flaw's symmetric place (seeds 11 and 83) and
a pore placed under the ghost of C0001's largest flaw, and measured on all the seeds of the
benchmark and on 120-135; ``max_rms_px`` on the final centres of a flaw of one track whose
appearance's point is not accepted, a threshold kept from the tracks, was written on the
seven false flaws of the benchmark's simulated series, checked against C0001's flaws and
measured on 120-135, where it first refused a merge of two flaws (see
``docs/inspection.md``, ``benchmarks/inspection.py`` and the notes of issue 5).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..geometry.volume import Box, Cylinder


@dataclass(frozen=True)
class InspectionParameters:
    """Parameters of :func:`epiray.inspection.inspect_sequence`.

    Attributes
    ----------
    dark_fraction, bright_fraction : float
        The casting mask keeps pixels whose grey value lies between these fractions of the
        frame's range (1st to 99.5th percentile): darker is outside the intensifier's field,
        brighter is open background (no material) or a bore.
    mask_erosion_px : int
        The mask is eroded by this many pixels so that the edge of the material (a strong
        step) does not count as a flaw.
    sigmas_px : tuple of float
        Scales of the Hessian blob response (Gaussian sigma, px); the response is the best of
        them (flaws of 2-10 mm span about 5-30 px).
    local_window_px : int
        Side of the window whose mean response normalises the response (px): a flaw must stand
        out from its own neighbourhood, which damps textured regions and edges.
    local_window_sigmas : float
        The window is at least this many times the scale (px per px of sigma), so that a
        large flaw does not fill the window it is compared with (it matters only for the
        large scales of ``background_sigmas_px``: 12 x 2.5 px is still under 61 px).
    response_floor : float
        Added to the local mean, as a fraction of the frame's mean response, before
        dividing: where the neighbourhood is flat (noise only) a tiny local mean must not
        turn noise into strong responses.
    scale_quantile : float
        Each scale's response is divided by this quantile of it over the casting before
        the scales are combined (0: not), so that every scale has the same false-alarm
        rate and adding large scales for large flaws does not let fine noise win.
    tolerance_px : int
        Half-side of the square in which the response is maximised when sampled at a projected
        point (px): absorbs calibration error (about a pixel on C0001).
    single_evidence : float
        Evidence (``-log10`` of the frame's tail probability) a local maximum needs to be a
        single-view potential flaw.
    seed_evidence : float
        Evidence a local maximum needs to seed 3-D hypotheses (lower: high recall).
    seeds_per_frame : int
        At most this many seeds per frame (the strongest), which keeps the cost linear.
    pair_angle_deg : float
        Seeds of two views are paired when the views' rotation differs by at most this.
    epipolar_tolerance_px : float
        Largest distance of a paired seed to the epipolar curve of the other, px.
    window_angle_deg : float
        A hypothesis is scored on the views within this rotation of its seed views.
    evidence_floor : float
        Evidence below this counts as nothing when accumulated along a hypothesis (the noise
        of a random pixel has mean evidence 0.43).
    score_unit_deg : float
        Evidence is accumulated per this much rotation (each view weighted by the rotation
        it stands for), so scores mean the same for sequences of 5 or 10 degree steps.
    min_score : float
        Accumulated evidence (weighted sum of ``evidence - evidence_floor`` over the
        detected views) a track needs to be a flaw.
    background_min_score : float
        The same where the views have flaw-free references from copy views: there the
        evidence beyond one in a hundred is extrapolated from the body of the frame's
        distribution (see :mod:`epiray.inspection.potential`), so that a strong flaw is no
        longer ranked against the other flaws, and every score runs higher. 14 (with
        ``weak_score`` 7) keeps the C0001 frames with the symmetry declared at their
        precision (odd frames: 0.907 -> 1.000, the others unchanged); on 87 synthetic
        series 5 more flaws are found and none more false, on 16 generated before these
        values were measured on them 1 more; every one of them is seen in five to nine
        views.
    candidate_fraction : float
        Hypotheses scoring at least this fraction of the score a track needs (``min_score``,
        or ``background_min_score`` against references) are refined into tracks.
    min_completeness : float
        A flaw must be detected in at least this fraction of the views between its first and
        last detection in which it projects into the casting (gaps of missed detections are
        tolerated, patchy coincidences are not).
    completeness_margin_px : float
        Those views are the ones where the point lies at least this far inside the casting
        mask, px: a flaw at the edge of the field (entering it at an end of the sequence) is
        half cut off there and cannot be expected to be detected.
    search_radius_px : float
        When refining a track, the peak nearest the predicted point is searched within this
        radius in each view (px).
    look_evidence : float
        Evidence a refined peak needs in a view to be a detection of the track there
        ("look again" where single-view detection missed).
    fill_gaps : bool
        An accepted flaw gets a box in each view between its first and last detection where
        it was not detected but its point lies at least ``completeness_margin_px`` inside
        the casting mask: the box of its point's projection, of the median size of its
        detected boxes, marked as predicted (``"predicted": true`` in results.json). The
        flaw is verified in 3-D and crosses that view; it was too faint there, or its peak
        strayed beyond ``search_radius_px``. Views before its first and after its last
        detection get none: at an end of the track the flaw may be leaving the field or
        hidden, and on C0001 its annotators mark no box there.
    min_views : int
        A flaw must be detected in at least this many views.
    max_rms_px : float
        Largest RMS reprojection residual of a refined track (its peaks), px; against
        references also of its final centres where it is a flaw of its own (merged with no
        other) whose appearance's point was not accepted.
    max_final_rms_px : float
        Largest RMS residual once the final sub-pixel centres are fitted, px: the centres
        of a real blob fit one 3-D point; those fitted along an edge or a seam do not.
    max_final_median_px : float
        The same test where the views have flaw-free references, on the median residual:
        there a real blob's centres fit one point but in the odd view where the fit was
        pulled away (a neighbouring flaw, a seam), and that view is dropped instead.
    volume_margin_mm : float
        The 3-D point must lie inside the casting volume grown by this margin, mm.
    duplicate_px : float
        Two hypotheses whose projections are closer than this (median over views, px) are the
        same flaw; so are two accepted tracks whose detections are this close.
    merge_px : float
        Accepted tracks whose detections are closer than this (median over shared views, px)
        are one flaw (a large flaw holds several maxima) where one point fits their centres
        within ``max_final_rms_px``, or where they are within ``duplicate_px``.
    fit_sigma_px : float
        Smallest scale of the Gaussian fitted to each final detection for its sub-pixel
        centre, px (the flaw's own scale, see ``centre_sigmas_px``, when larger).
    centre_sigmas_px : tuple of float
        Scales searched for each accepted detection's own size before its final centre is
        fitted (px; empty: a Gaussian of ``fit_sigma_px`` at the detected peak).
    centre_search_px : float
        How far from the detected peak that scale's blob may lie, px.
    robust_px : float
        Scale of the Cauchy weights of the final triangulation, px: views whose centre is
        off by much more (pulled by a neighbouring edge) count little.
    reference_centres : bool
        Where the views have flaw-free references: once a track is accepted, fit its centres
        again on the raw image with the mean of the aligned copies (and its local shift) as
        the background, and triangulate those. The positive part of the difference to the
        dilated reference, on which the track was judged, loses the part of a flaw that
        overlaps a seam along an edge, and its centre moves away from the edge.
    joint_point : bool
        With ``reference_centres``: last, fit the track's 3-D point (and that of a flaw
        merged from several tracks, over all their views) to the windows of all its
        views at once (one Gaussian blob on each view's background and reference; its
        scale, from ``background_sigmas_px`` but at least ``fit_sigma_px``, chosen by the
        likelihood ratio over all views; see :mod:`epiray.inspection.multiview_fit`). The
        per-view centres of a faint flaw are each off by a pixel or two, and a pixel is
        about 2 mm of depth here (0.4-0.6 px per mm).
    joint_max_move_px : float
        The joint fit is kept only when it moves the point's projections by at most this
        (median over the views, px) from the per-view point: further, it has slid onto
        something else. The same holds for the appearance's point (``appearance_point``)
        from the point before it, except where the camera's response is known
        (:mod:`epiray.inspection.radiometry`): the appearance then also takes out the lean
        the response gives a large flaw's image, which the joint fit kept (4.8 px for the
        demo's 7.4 mm rim pore), and its point must stay within half the radius of the
        flaw's image (:attr:`~epiray.inspection.appearance.AppearanceFit.disc_radius_px`)
        when that is more.
    appearance_point : bool
        Where the views have flaw-free references: last, register every flaw's views on
        its own appearance, the mean of its windows resampled onto the casting's X-Y plane
        through its point, and triangulate the registered centres, moved onto the
        template's centroid (:mod:`epiray.inspection.appearance`). One Gaussian is no
        model of a large pore's tilted dome or of a cluster's voids, and its misfit shifts
        the centres differently in each view, millimetres of depth here.
    appearance_max_move_mm : float
        The appearance's point is kept only when it lies within this of the point before
        it (mm; and its projections within ``joint_max_move_px``): the misfit it corrects
        put the synthetic flaws 1-2.7 mm off, further it has slid onto a neighbour, or a
        flaw seen in a few views at an end of the sequence onto a depth they hardly fix.
    symmetry_order : int
        Knowledge of the part: it repeats every ``360 / symmetry_order`` degrees about the
        casting z axis (a 5-spoke wheel: 5). A track whose symmetric copies show evidence too
        is a structure, not a flaw, and each view is compared with its symmetric copies
        (see ``copy_offset_deg``). 0: unknown, no such knowledge used.
    symmetry_ratio : float
        A copy showing at least this fraction of the track's own evidence marks a structure.
    copy_offset_deg : float
        With a known symmetry, a view of the sequence whose rotation is within this of a
        whole symmetry step from a view's serves as that view's flaw-free reference (see
        :mod:`epiray.inspection.background`; 0: no such reference).
    background_plane_z_mm : float
        Casting depth (z, mm) on which the pixel map to a copy view is exact: the middle of
        the C0001 wheel's hub and spokes, where its flaws lie (it matters only for copies
        off the exact symmetry step).
    background_dilation_px : int
        The most misalignment of a copy tolerated, px (half-side of its grey dilation).
    background_tolerance_factor : float
        Each view's reference tolerates this many times the misalignment measured between
        it and its copies, up to ``background_dilation_px`` (0: always the whole dilation;
        :func:`epiray.inspection.background.misalignment_px`). 4.45 is three standard
        deviations of a Gaussian misalignment with the median measured; on a steep slope a
        pixel of dilation too many hides a faint flaw. Derived, not tuned: C0001's views
        (0.26 px) keep the whole pixel nearly everywhere, the simulated wheel's (0.11 px)
        get about half of it; on the 104 synthetic series 583 flaws instead of 574, 10
        false instead of 3 (docs/inspection.md, section 2).
    clean_references : bool
        With references from copy views and flaws found whose appearance was accepted
        (``appearance_point``): the potential flaws are found, matched and tracked once
        more, against references made again from copies out of which those flaws' images
        are taken (:func:`~epiray.inspection.background.without_flaws`). A copy view that
        shows a flaw puts it, bright, into the references of the views it is a copy for,
        and there it covers whatever lies at the flaw's symmetric place: another flaw at
        that place can be missed. About doubles the time of the stages after the
        references (C0001 with ``symmetry_order`` 5: 8.2 s instead of 4.3).
    background_align_px : float
        Largest correction of a copy's pixel map by the smoothed optical flow to the view, px
        (0: none). A real part is not exactly symmetric about the manipulator's axis.
    background_sigmas_px : tuple of float
        Scales of the blob response where a view has a flaw-free reference (px). The part's
        structures are gone from the difference, so the large scales that large, faint pores
        need (sigma 9 px: a pore of about 6 mm at C0001's 4.2 px/mm) no longer let them in.
    background_local_clip : float
        Where a view has a flaw-free reference, the local mean that normalises the response
        is taken over the response clipped at this many times the plain normaliser (its
        local mean plus the ``response_floor`` term; 0: the plain one). In the difference to
        the reference little is left but flaws and seams: a compact blob raises the mean it
        is divided by (its own, or that of a small flaw beside it) by little, while a seam
        spread over the window raises it as before, so a faint blob along a seam ranks lower
        than an isolated one. On the C0001 frames with the symmetry declared the tracked
        precision goes from 0.81 to 0.98 at the same recall, and the 15 false flaws of 22
        superimposed series (all one faint blob beside an opening) go; 2.5-4 measure the
        same (see the notes of issue 5).
    ghost_px : float
        With references from copy views, a track within this of the symmetric copy of a
        stronger flaw (median over its views, px), and fainter than that flaw (median
        evidence), is its ghost: the copy view's flaw, dark in the difference, can leave a
        bright strip beside it (a flaw's radius plus a margin). Only tracks that stay flaws
        after their final centres leave ghosts.
    ghost_min_contrast_ratio : float
        Unless it keeps at least this fraction of its contrast against the copy views in
        which no stronger flaw lies at its place
        (:func:`~epiray.inspection.structures.contrast_beside_copies`): then it is a real
        flaw at another's symmetric place. Measured on the 11 ghost candidates of 75
        synthetic series: the 3 ghosts -0.32 to 0.50, the 8 real flaws 0.80 to 2.9 (one a
        flaw of C0001 itself); the threshold lies between.
    weak_score : float
        With references from copy views, a track scoring from this up to
        ``background_min_score`` is a flaw too when its detections look like one blob: a
        flaw seen in only five to nine views (entering or leaving the field at an end of the
        sequence) cannot reach ``background_min_score``, and what remains of the part in the
        difference (residual edges and seams) is elongated or no brighter than its
        surroundings. ``background_min_score``: no such tier. It is the floor of the
        hypotheses refined at all (``candidate_fraction`` x ``background_min_score``): no
        lower score is ever looked at.
    weak_max_elongation : float
        Largest median elongation (:func:`~epiray.inspection.features.region_features`) of
        such a weak track's detections in the difference: flaws measure 1.1-1.4, residual
        edges 1.6-4.
    weak_min_contrast : float
        Smallest median relative contrast of its detections to their 7-11 px ring in the
        difference (flaws: 0.01-0.13; residues of the part: mostly 0).
    weak_max_views : int
        With references from copy views, a track seen in at most this many views must look
        like one blob too, whatever its score: views 10 degrees apart weigh twice as much
        (:func:`~epiray.inspection.tracking.view_weights`), and five of them can give a
        residue of the part the score of a flaw (C0001's even frames: two 5-view tracks
        near (-122, 84, -46) mm scoring 17-19, elongation 1.5-1.8). 0: the score alone
        decides.
    system_blur_px : float
        The imaging system's unsharpness as a Gaussian sigma, px: the blur a flaw's image
        has on top of its own shape, taken out when its size is measured
        (:mod:`epiray.inspection.sizing`). 1.5: the intensifier unsharpness the simulator
        gives its C0001-like system (``Detector.intensifier_sigma_px``); its focal spot's
        0.35 px at the wheel add 0.04 px in quadrature. A property of the system, not of a
        series: ``epiray calibrate`` measures it on a plate's holes (calib.json's
        ``unsharpness``, :mod:`epiray.calibration.unsharpness`).
    """

    dark_fraction: float = 0.06
    bright_fraction: float = 0.92
    mask_erosion_px: int = 5
    sigmas_px: tuple = (1.5, 2.5)
    local_window_px: int = 61
    local_window_sigmas: float = 12.0
    response_floor: float = 0.05
    scale_quantile: float = 0.0
    tolerance_px: int = 2
    single_evidence: float = 2.5
    seed_evidence: float = 1.0
    seeds_per_frame: int = 60
    pair_angle_deg: float = 11.0
    epipolar_tolerance_px: float = 2.0
    window_angle_deg: float = 65.0
    evidence_floor: float = 1.5
    score_unit_deg: float = 5.0
    min_score: float = 11.0
    background_min_score: float = 14.0
    candidate_fraction: float = 0.5
    min_completeness: float = 0.8
    completeness_margin_px: float = 6.0
    search_radius_px: float = 4.0
    look_evidence: float = 1.3
    fill_gaps: bool = True
    min_views: int = 5
    max_rms_px: float = 2.0
    max_final_rms_px: float = 3.0
    max_final_median_px: float = 1.8
    volume_margin_mm: float = 5.0
    duplicate_px: float = 8.0
    merge_px: float = 16.0
    fit_sigma_px: float = 2.0
    centre_sigmas_px: tuple = ()
    centre_search_px: float = 6.0
    robust_px: float = 1.0
    reference_centres: bool = True
    joint_point: bool = True
    joint_max_move_px: float = 4.0
    appearance_point: bool = True
    appearance_max_move_mm: float = 3.0
    symmetry_order: int = 0
    symmetry_ratio: float = 0.5
    copy_offset_deg: float = 3.0
    background_plane_z_mm: float = -15.0
    background_dilation_px: int = 1
    background_tolerance_factor: float = 4.45
    background_align_px: float = 4.0
    clean_references: bool = True
    background_sigmas_px: tuple = (1.5, 2.5, 4.0, 6.0, 9.0)
    background_local_clip: float = 3.0
    ghost_px: float = 16.0
    ghost_min_contrast_ratio: float = 0.65
    weak_score: float = 7.0
    weak_max_elongation: float = 1.5
    weak_min_contrast: float = 0.01
    weak_max_views: int = 5
    system_blur_px: float = 1.5

    @property
    def outlier_px(self) -> float:
        """A view whose residual exceeds this is an outlier of its track and is dropped, px
        (twice ``max_rms_px``): during refinement, and after the final centres against
        references."""
        return 2.0 * self.max_rms_px

    def min_score_for(self, with_references: bool) -> float:
        """The score a track needs: ``background_min_score`` against references from copy
        views, else ``min_score``.

        Parameters
        ----------
        with_references : bool
            Whether the views have flaw-free references from copy views.

        Returns
        -------
        float
            Accumulated excess evidence, each view weighted by the rotation it stands for
            in units of ``score_unit_deg``.
        """
        return self.background_min_score if with_references else self.min_score

    def to_dict(self) -> dict:
        """The parameters as a plain dict (for results.json).

        Returns
        -------
        dict
            Field name -> value.
        """
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> InspectionParameters:
        """Parameters from a dict; unknown keys raise ``ValueError``.

        Parameters
        ----------
        values : dict
            Field name -> value (:meth:`to_dict`'s output, or some of its entries); the
            fields left out keep their defaults.

        Returns
        -------
        InspectionParameters

        Raises
        ------
        ValueError
            Naming the unknown keys.
        """
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown inspection parameter(s): {sorted(unknown)}")
        return cls(**values)


# The C0001 wheel in its casting coordinates (the frame of ManipulatorPosition.txt). The
# manipulator turns the wheel about the casting Z axis through the origin, so the wheel is a
# cylinder on that axis. The six flaws of the ground truth triangulate to radii of 48-150 mm
# and Z from -30 to 0 mm (for instance (-48, -1, -20), (-97, -110, -26), (-46, 52, -13)); the
# images show the hub, spokes and rim of an aluminium wheel of about 16 inches (rim radius
# near 200 mm). The volume below is that wheel with a generous margin in depth, where the
# images constrain the triangulated depth only to a few millimetres (the rotation axis is
# almost parallel to the beam): radius 230 mm, Z from -90 to 50 mm.
C0001_VOLUME = Cylinder(radius=230.0, z_min=-90.0, z_max=50.0)
# The C0001 wheel has five spokes about the manipulator's z axis: a frame mapped through a
# rotation of 144 degrees onto the frame turned by that much matches it to the noise, but for
# a few pixels along edges (see epiray.inspection.background).
C0001_SYMMETRY_ORDER = 5


# The entries of a casting volume's JSON description: name -> (shape, required), in mm.
_VOLUME_FIELDS = {
    "box": {"lower": ((3,), True), "upper": ((3,), True)},
    "cylinder": {"radius": ((), True), "z_min": ((), True), "z_max": ((), True),
                 "centre": ((2,), False), "inner_radius": ((), False)},
}
# Entries of casting_volume.json besides the volume (read by epiray.inspection.series).
_VOLUME_FILE_EXTRAS = ("symmetry_order",)


def _volume_numbers(kind: str, name: str, value, shape: tuple):
    """A volume entry as finite floats of the given shape (float or tuple), or ValueError."""
    problem = (f"{kind} {name!r} must be {_shape_text(shape)}, "
               f"got {json.dumps(value, default=repr)}")
    if isinstance(value, (bool, str)) or (isinstance(value, list) and
                                          any(isinstance(v, (bool, str)) for v in value)):
        raise ValueError(problem)
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(problem) from None
    if array.shape != shape or not np.isfinite(array).all():
        raise ValueError(problem)
    return float(array) if shape == () else tuple(array.tolist())


def _shape_text(shape: tuple) -> str:
    return "a finite number (mm)" if shape == () else f"a list of {shape[0]} finite numbers (mm)"


def volume_from_dict(data: dict) -> Box | Cylinder:
    """A casting volume from its JSON description.

    Parameters
    ----------
    data : dict
        ``{"box": {"lower": [X, Y, Z], "upper": [X, Y, Z]}}`` or ``{"cylinder": {"radius",
        "z_min", "z_max"[, "centre": [X, Y]][, "inner_radius"]}}``, all in mm, casting
        coordinates; a ``"symmetry_order"`` entry beside it is allowed (and read elsewhere).

    Returns
    -------
    Box or Cylinder

    Raises
    ------
    ValueError
        Naming the entry that is missing, unknown, not a number or of the wrong length, or
        the volume that is empty.

    Examples
    --------
    >>> volume_from_dict({"box": {"lower": [0, 0, 0], "upper": [1, 1, 1]}})
    Box(lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    """
    if not isinstance(data, dict):
        raise ValueError(f"a casting volume is a JSON object, got {type(data).__name__}")
    kinds = [kind for kind in _VOLUME_FIELDS if kind in data]
    unknown = sorted(set(data) - set(_VOLUME_FIELDS) - set(_VOLUME_FILE_EXTRAS))
    if len(kinds) != 1 or unknown:
        raise ValueError("a casting volume needs one 'box' or one 'cylinder' entry"
                         + (f"; unknown entries {unknown}" if unknown else
                            f", got {sorted(data)}"))
    kind = kinds[0]
    entries, values = _VOLUME_FIELDS[kind], data[kind]
    if not isinstance(values, dict):
        raise ValueError(f"{kind} must be an object with {', '.join(entries)}, got {values!r}")
    missing = [name for name, (_, required) in entries.items() if required and name not in values]
    extra = sorted(set(values) - set(entries))
    if missing or extra:
        raise ValueError(f"{kind} " + "; ".join(
            ([f"lacks {', '.join(missing)}"] if missing else []) +
            ([f"has unknown entries {extra} (known: {', '.join(entries)})"] if extra else [])))
    numbers = {name: _volume_numbers(kind, name, value, entries[name][0])
               for name, value in values.items()}
    return Box(**numbers) if kind == "box" else Cylinder(**numbers)


def volume_to_dict(volume: Box | Cylinder) -> dict:
    """The inverse of :func:`volume_from_dict`.

    Parameters
    ----------
    volume : Box or Cylinder

    Returns
    -------
    dict
        ``{"box": {...}}`` or ``{"cylinder": {...}}``, mm; a cylinder's ``centre`` and
        ``inner_radius`` always written.
    """
    if isinstance(volume, Box):
        return {"box": {"lower": list(volume.lower), "upper": list(volume.upper)}}
    return {"cylinder": {"radius": volume.radius, "z_min": volume.z_min, "z_max": volume.z_max,
                         "centre": list(volume.centre), "inner_radius": volume.inner_radius}}
