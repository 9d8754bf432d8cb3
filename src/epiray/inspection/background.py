"""The flaw-free background of a view, predicted from other views through the part's symmetry.

Multiple-view consistency rejects noise, not the part's own features: a bolt seat or a
pocket corner is a real 3-D point that tracks as well as a flaw. A part that repeats every
``360 / n`` degrees about its axis (the spokes of a wheel) offers a better reference than any
image filter. Rotating the part by ``k 360 / n`` leaves it unchanged, so a view whose
manipulator rotation differs from this one's by about that angle shows *the same* material
at almost the same pixels, except for the flaws, which do not repeat.

For each view ``v`` and each available copy view ``c`` the pixel map is exact for points on
the plane ``z = plane_z_mm`` (casting coordinates): a pixel's beam meets the plane at ``p``;
the symmetric point ``S_k p`` is projected into view ``c`` (``R_c S_k ~ R_v``). When ``c`` is
exactly ``k`` steps of symmetry away the map is the identity of the part's image at every
depth; otherwise the misalignment grows with the copy's angular offset and the depth off the
plane (measured on C0001: about 0.8 px per degree for 50 mm). A real part is also not
exactly symmetric about the manipulator's axis: C0001's copy 0.04 degrees off the 144-degree
step is still 1-3 px off in places. So the map is corrected by the optical flow from the view
to the warped copy, smoothed far beyond a flaw's size so that it follows the part and cannot
move material onto a flaw. The reference is the pixelwise maximum, over the copies, of their
log images grey-dilated over a small square: a bright flaw must be brighter than every copy,
and an edge misaligned by a pixel in either direction is covered. The plain mean of the
copies is kept too: the background against which accepted flaws' centres are fitted, where
the dilation's seams along edges would pull them.

The dilation is as much as the copies need and no more. On a steep slope (the rim of a
wheel, seen along its wall) a pixel of dilation raises the reference by more than a faint
flaw's contrast, and the flaw vanishes from the difference. So each view's misalignment is
measured (:func:`misalignment_px`: the median, over the casting's steep pixels, of the
difference to the mean of the copies divided by the slope) and the reference tolerates
``tolerance_factor`` times it, up to ``dilation_px``: it is the brightest copy raised that
fraction of the way towards its dilation. A factor of 4.45 is three standard deviations of a
Gaussian misalignment whose median absolute value is the one measured. Measured: C0001's
views are off by 0.18-0.35 px (median 0.26), so they keep the full pixel nearly everywhere;
the simulated wheel's by 0.08-0.20 px, which is mostly the noise's share, and they get about
half a pixel.

The copies hold the part's flaws too: a copy view that shows a flaw puts it, bright, into
the reference of every view it is a copy for, where it hides whatever lies at the flaw's
symmetric place. Once the flaws are found, :func:`without_flaws` makes the references again
from copies out of which their images are taken, through the same maps.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose, rotation_z
from .concurrency import thread_map

_NONE = np.float32(-1e6)  # no copy here (far below any log image)
# Slope (log units a pixel) from which a difference to the copies is mostly misalignment: a
# quarter of a pixel there is twice the noise of a C0001 view (about 0.5).
_STEEP_SLOPE = 4.0
_MIN_STEEP_PIXELS = 200
_FLOWS = threading.local()  # an OpenCV flow object keeps buffers: one per thread


def _optical_flow(previous: np.ndarray, following: np.ndarray) -> np.ndarray:
    """DIS optical flow (fast preset) from one 8-bit image to another, (H, W, 2) px."""
    if not hasattr(_FLOWS, "dis"):
        _FLOWS.dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
    return _FLOWS.dis.calc(previous, following, None)


@dataclass
class SymmetricBackground:
    """A view's predicted flaw-free log image, kept as the view's difference to it.

    The reference itself (the brightest aligned copy, grey-dilated) is not kept: it is the
    view's log image minus ``difference`` where ``valid``, and a sequence holds one of these
    per view.

    Attributes
    ----------
    valid : ndarray of bool, (H, W)
        Pixels that at least one copy covers with casting material.
    copies : list of tuple (int, int, float)
        ``(view index, symmetry step k, angular offset in degrees)`` of each copy used.
    difference : ndarray, float32, (H, W)
        The view's log image minus the reference where ``valid``, 0 elsewhere, in the units
        of :func:`epiray.inspection.potential.log_grey`: flaws are positive, the part's
        structures are gone.
    mean_log_image : ndarray, float32, (H, W)
        The plain mean of the aligned copies (not dilated), NaN where none covers the
        pixel: what the view shows without flaws, edges where they are, for fitting centres.
    misalignment_px : float
        :func:`misalignment_px` of the view against ``mean_log_image``, px (NaN: too few
        steep pixels to tell).
    tolerance_px : float
        The misalignment the reference tolerates, px (the dilation where it is not known).
    maps : list of ndarray, float32, (Gy, Gx, 2)
        Per copy, where the view's pixels of a grid every ``grid_px`` lie in the copy view,
        px: the aligned map, kept so that the reference can be made again from other
        images of the copies (:func:`without_flaws`).
    grid_px : int
        The spacing of that grid, px.
    dilation_px : int
        The half-side of the square each copy was grey-dilated over, px.
    """

    valid: np.ndarray
    copies: list
    difference: np.ndarray
    mean_log_image: np.ndarray
    misalignment_px: float = float("nan")
    tolerance_px: float = 1.0
    maps: list = field(default_factory=list)
    grid_px: int = 16
    dilation_px: int = 1


def misalignment_px(log_image: np.ndarray, mean_reference: np.ndarray, mask: np.ndarray
                    ) -> float:
    """How far a view's aligned copies are off it along the part's slopes, where they are
    steep.

    Where the log image falls by ``g`` units a pixel, a copy off by ``e`` px along the slope
    differs from the view by about ``g e``; a flaw or the noise adds to that, so the median
    is taken. It is the part of the misalignment that matters: along an edge a copy may
    slide without changing anything.

    Parameters
    ----------
    log_image : ndarray, float32, (H, W)
        The view's :func:`~epiray.inspection.potential.log_grey`.
    mean_reference : ndarray, float32, (H, W)
        The mean of its aligned copies, NaN where none covers the pixel.
    mask : ndarray of bool, (H, W)
        The view's casting mask.

    Returns
    -------
    float
        The median over the casting pixels whose reference slope is at least
        ``_STEEP_SLOPE`` units a pixel of ``|view - reference| / slope``, px; NaN when fewer
        than ``_MIN_STEEP_PIXELS`` are that steep.

    Examples
    --------
    >>> xx = np.tile(np.arange(64, dtype=np.float32), (64, 1))
    >>> view = 6.0 * xx  # a slope of 6 units a pixel
    >>> copy = 6.0 * (xx - 0.3)  # the same, 0.3 px off
    >>> round(misalignment_px(view, copy, np.ones((64, 64), bool)), 2)
    0.3
    """
    covered = np.isfinite(mean_reference)
    reference = np.where(covered, mean_reference, log_image).astype(np.float32)
    # Sobel's 3x3 kernel weighs the central difference by 8: divided out, units a pixel.
    slope = np.hypot(cv2.Sobel(reference, cv2.CV_32F, 1, 0, ksize=3),
                     cv2.Sobel(reference, cv2.CV_32F, 0, 1, ksize=3)) / np.float32(8.0)
    steep = mask & covered & (slope >= _STEEP_SLOPE)
    steep[[0, -1], :] = steep[:, [0, -1]] = False  # Sobel's border is not a slope
    if steep.sum() < _MIN_STEEP_PIXELS:
        return float("nan")
    return float(np.median(np.abs(log_image - reference)[steep] / slope[steep]))


def copy_views(poses: Sequence[Pose], order: int, max_offset_deg: float
               ) -> list[list[tuple[int, int, float]]]:
    """For each view, the views that show the part rotated by a whole symmetry step.

    View ``c`` copies view ``v`` by step ``k`` when ``R_c S_k`` is within ``max_offset_deg``
    of ``R_v``, ``S_k`` the rotation by ``k 360 / order`` about the casting z axis. Only the
    closest view per step is kept.

    Parameters
    ----------
    poses : sequence of Pose, length F
    order : int
        The part's symmetry order (5 for a 5-spoke wheel).
    max_offset_deg : float

    Returns
    -------
    list (length F) of lists of ``(view, k, offset_deg)``

    Examples
    --------
    >>> poses = [Pose.from_manipulator(0, 0, 500, 0, 0, np.radians(a)) for a in (0, 10, 71)]
    >>> copy_views(poses, 5, 3.0)[0]
    [(2, -1, 1.0)]
    """
    rotations = np.stack([p.rotation for p in poses])  # (F, 3, 3)
    out: list[list[tuple[int, int, float]]] = [[] for _ in poses]
    if order < 2:
        return out
    for k in range(1, int(order)):
        step = k if k <= order // 2 else k - int(order)  # the shorter way round
        s = rotation_z(2.0 * np.pi * step / order)
        # Angle of the residual rotation R_v^T R_c S_k for every pair (v, c).
        rc_s = rotations @ s
        trace = np.einsum("vji,cji->vc", rotations, rc_s)
        offset = np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))
        best = np.argmin(offset, axis=1)
        for v, c in enumerate(best):
            if c != v and offset[v, c] <= max_offset_deg:
                out[v].append((int(c), step, round(float(offset[v, c]), 3)))
    return [sorted(copies) for copies in out]


@lru_cache(maxsize=4)
def _pixel_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel x and y coordinates of an image, float32 (H, W) each (read-only, cached)."""
    ys, xs = np.mgrid[: shape[0], : shape[1]].astype(np.float32)
    xs.flags.writeable = ys.flags.writeable = False
    return xs, ys


def _grid_pixels(shape: tuple[int, int], grid_px: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Pixels ``(x, y)`` of a coarse grid every ``grid_px`` covering an image, and its shape."""
    gx = np.arange(0, shape[1] + grid_px, grid_px, dtype=np.float64)
    gy = np.arange(0, shape[0] + grid_px, grid_px, dtype=np.float64)
    xx, yy = np.meshgrid(gx, gy)
    return np.stack([xx.ravel(), yy.ravel()], axis=1), (len(gy), len(gx))


def _plane_map(model: ProjectionModel, pose: Pose, copy_pose: Pose, step: int, order: int,
               pixels: np.ndarray, plane_z_mm: float) -> np.ndarray:
    """Where pixels ``(N, 2)`` of a view lie in the copy view, exact on the plane (N, 2).

    Off the copy's image: far outside it (-1e4), so that a remap reads nothing there.
    """
    origin, directions = model.backproject(pixels, pose)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (plane_z_mm - origin[2]) / directions[:, 2]
        points = origin + depth[:, None] * directions
        points[~(depth > 0)] = np.nan
    # R_c S_k = R_v: the copy S_k p of p is where p is, seen from view c (rows: p S_k^T).
    points = points @ rotation_z(2.0 * np.pi * step / order).T
    mapped = model.project(points, copy_pose, on_invalid="nan").astype(np.float32)
    return np.nan_to_num(mapped, nan=-1e4)


def _expand(coarse: np.ndarray, shape: tuple[int, int], spacing: float) -> np.ndarray:
    """A map sampled every ``spacing`` px (rows, cols, 2) interpolated to every pixel."""
    xs, ys = _pixel_grid(shape)
    scale = np.float32(1.0 / spacing)
    return cv2.remap(coarse, xs * scale, ys * scale, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _flow_at(grey_half: np.ndarray, copy_half: np.ndarray, coarse: np.ndarray,
             pixels: np.ndarray, grid_px: int, align_px: float, smooth_px: float
             ) -> np.ndarray:
    """The smoothed optical flow from the view to the warped copy at the grid pixels, (N, 2).

    All at half resolution (four times cheaper, and the flow is smoothed far more than
    that): pixel ``u`` of a half image stands for pixel ``2 u`` of the full one.
    """
    half_map = _expand(coarse, grey_half.shape, grid_px / 2.0) * np.float32(0.5)
    warped = cv2.remap(copy_half, half_map[..., 0], half_map[..., 1], cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    flow = cv2.GaussianBlur(_optical_flow(grey_half, warped), (0, 0), smooth_px / 2.0)
    at = (pixels / 2.0).astype(np.float32).reshape(-1, 1, 2)
    sampled = 2.0 * cv2.remap(flow, at[..., 0], at[..., 1], cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE).reshape(-1, 2)
    norm = np.sqrt((sampled ** 2).sum(axis=1, keepdims=True))
    return sampled * np.minimum(1.0, align_px / np.maximum(norm, 1e-6))


def _sources(log_images: Sequence[np.ndarray], masks: Sequence[np.ndarray]
             ) -> list[np.ndarray]:
    """The log images as copies: NaN off the casting (a copy pixel counts only where the
    copy view shows casting material there), float32 (H, W) each."""
    return [np.where(m, im, np.float32(np.nan)).astype(np.float32)
            for im, m in zip(log_images, masks, strict=True)]


def _warp(source: np.ndarray, coarse: np.ndarray, grid_px: int) -> np.ndarray:
    """A copy's source resampled onto the view's pixels through its map (H, W), NaN where
    the copy shows no casting."""
    xy = _expand(coarse, source.shape, grid_px)
    return cv2.remap(source, xy[..., 0], xy[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)


def _difference(log_image: np.ndarray, warped: Sequence[np.ndarray], dilation_px: int,
                tolerance_px: float) -> tuple[np.ndarray, np.ndarray]:
    """A view's reference from its warped copies, as its valid pixels and its difference
    to the view (:class:`SymmetricBackground`)."""
    size = 2 * int(dilation_px) + 1
    kernel = np.ones((size, size), np.uint8)
    reference = np.full(log_image.shape, _NONE, np.float32)
    brightest = np.full(log_image.shape, _NONE, np.float32)
    for copy in warped:
        copy = np.where(np.isnan(copy), _NONE, copy)  # off the copy's casting: never the max
        reference = np.maximum(reference, cv2.dilate(copy, kernel))
        brightest = np.maximum(brightest, copy)
    if tolerance_px < dilation_px:
        # The brightest copy raised that fraction of the way to its dilation (the dilation
        # alone where the copy's own casting ends within the square).
        share = np.float32(tolerance_px / dilation_px)
        reference = np.where(brightest > _NONE / 2,
                             brightest + share * (reference - brightest), reference)
    valid = reference > _NONE / 2
    difference = np.where(valid, log_image - reference,
                          np.float32(0.0)).astype(np.float32, copy=False)
    return valid, difference


def symmetric_backgrounds(log_images: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                          poses: Sequence[Pose], model: ProjectionModel, order: int, *,
                          max_offset_deg: float, plane_z_mm: float, dilation_px: int = 1,
                          tolerance_factor: float = 4.45, align_px: float = 4.0,
                          smooth_px: float = 12.0, grid_px: int = 16,
                          threads: int | None = None) -> list[SymmetricBackground | None]:
    """The flaw-free reference of every view from its symmetric copies in the sequence.

    Parameters
    ----------
    log_images : sequence of ndarray, float32, (H, W)
        The views' log images (:func:`epiray.inspection.potential.log_grey`).
    masks : sequence of ndarray of bool, (H, W)
        Their casting masks.
    poses : sequence of Pose
    model : ProjectionModel
    order : int
        Symmetry order of the part about the casting z axis.
    max_offset_deg : float
        Largest angular offset of a copy view from the exact symmetry step, degrees.
    plane_z_mm : float
        Depth (casting z, mm) of the plane on which the pixel map is exact.
    dilation_px : int
        Half-side of the square over which each copy is grey-dilated: the most misalignment
        tolerated, px.
    tolerance_factor : float
        Each view's reference tolerates this many times its :func:`misalignment_px`, up to
        ``dilation_px`` (0: always the whole dilation).
    align_px : float
        Largest correction of the map by the optical flow between the view and the warped
        copy, px (0: no correction). The part's axis is never exactly the manipulator's
        and a cast part is not exactly symmetric: a pixel or three of misalignment remains.
    smooth_px : float
        Gaussian scale of the smoothing of that flow, px: much larger than a flaw, so that
        the correction follows the part and cannot move a copy's material onto a flaw.
    grid_px : int
        Spacing of the grid on which the map is computed exactly, px.
    threads : int, optional
        Threads over the views (:func:`~epiray.inspection.concurrency.thread_map`);
        the result does not depend on it.

    Returns
    -------
    list of SymmetricBackground or None
        ``None`` for a view without any copy in the sequence (and for all when ``order < 2``):
        such a view is judged on its own. A view has a copy when the sequence reaches a
        whole symmetry step (within ``max_offset_deg``) from it one way or the other; a
        sequence spanning two symmetry steps gives every view one (one step is not
        enough: in 24 frames of 5 degrees, the middle views are less than a step from
        either end).
    """
    if order < 2:
        return [None] * len(poses)
    shape = np.shape(log_images[0])
    sources = _sources(log_images, masks)
    # 8-bit versions for the optical flow, all on one scale (brightness constancy).
    low = min(float(im.min()) for im in log_images)
    high = max(float(im.max()) for im in log_images)
    scale = 255.0 / max(high - low, 1e-6)
    grey = [cv2.pyrDown(cv2.convertScaleAbs(im, alpha=scale, beta=-low * scale))
            for im in log_images]
    pixels, grid_shape = _grid_pixels(shape, grid_px)

    def background_of(v: int, copies: list) -> SymmetricBackground | None:
        if not copies:
            return None
        maps, warped = [], []
        for c, step, _ in copies:
            mapped = _plane_map(model, poses[v], poses[c], step, order, pixels, plane_z_mm)
            if align_px > 0:  # pixel x of the view shows what x + flow(x) shows in the copy
                flow = _flow_at(grey[v], grey[c], mapped.reshape(*grid_shape, 2), pixels,
                                grid_px, align_px, smooth_px)
                mapped = _plane_map(model, poses[v], poses[c], step, order, pixels + flow,
                                    plane_z_mm)
            maps.append(mapped.reshape(*grid_shape, 2))
            warped.append(_warp(sources[c], maps[-1], grid_px))
        covered = [~np.isnan(w) for w in warped]
        total = sum(np.where(cov, w, np.float32(0.0))
                    for w, cov in zip(warped, covered, strict=True))
        count = sum(cov.astype(np.float32) for cov in covered)
        mean = np.divide(total, count, out=np.full(shape, np.nan, np.float32), where=count > 0)
        off = misalignment_px(log_images[v], mean, masks[v])
        tolerance = float(dilation_px)
        if tolerance_factor > 0 and np.isfinite(off):
            tolerance = min(tolerance, tolerance_factor * off)
        valid, difference = _difference(log_images[v], warped, dilation_px, tolerance)
        return SymmetricBackground(valid, copies, difference, mean, off, tolerance, maps,
                                   grid_px, int(dilation_px))

    copies_of = copy_views(poses, order, max_offset_deg)
    return thread_map(background_of, range(len(copies_of)), copies_of, threads=threads)


def without_flaws(backgrounds: Sequence[SymmetricBackground | None],
                  log_images: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                  flaw_images: dict[int, list], *, threads: int | None = None
                  ) -> list[SymmetricBackground | None]:
    """The references made again from copies out of which known flaws' images are taken.

    A copy view that shows a flaw puts its image, bright, into the reference of every view
    it is a copy for: there it is dark in the difference, a ghost, at the flaw's point turned
    back by the symmetry step, and it covers whatever that view shows at that place. Once the
    flaws are known, their images are subtracted from the copies and the references of the
    views they are copies for are made again through the same maps
    (:attr:`SymmetricBackground.maps`), with the same dilation and tolerance. The views' own
    images are not changed: a flaw stays as bright in its own view's difference as it was.

    Parameters
    ----------
    backgrounds : sequence of SymmetricBackground or None
        Per view, from :func:`symmetric_backgrounds`.
    log_images, masks : sequence of ndarray (H, W)
        The views' log images and casting masks they were made from.
    flaw_images : dict int -> list of (int, int, ndarray)
        Per view index, the flaws' images in it: ``(row, column, image)`` of each window's
        top-left pixel and its image (h, w), log units, to subtract.
    threads : int, optional
        Threads over the views; the result does not depend on it.

    Returns
    -------
    list of SymmetricBackground or None
        The backgrounds, those with a copy among the views of ``flaw_images`` with a new
        ``difference`` (the rest, the mean of the copies included, as they were).
    """
    sources = _sources(log_images, masks)  # new arrays: ours to write
    cleaned = {k for k, windows in flaw_images.items() if windows}
    for k in cleaned:
        for row, column, image in flaw_images[k]:
            h, w = image.shape
            sources[k][row:row + h, column:column + w] -= image.astype(np.float32)
    if not cleaned:
        return list(backgrounds)

    def again(v: int, background: SymmetricBackground | None) -> SymmetricBackground | None:
        if background is None or not any(c in cleaned for c, _, _ in background.copies):
            return background
        warped = [_warp(sources[c], coarse, background.grid_px)
                  for (c, _, _), coarse in zip(background.copies, background.maps,
                                                strict=True)]
        valid, difference = _difference(log_images[v], warped, background.dilation_px,
                                        background.tolerance_px)
        return replace(background, valid=valid, difference=difference)

    return thread_map(again, range(len(backgrounds)), backgrounds, threads=threads)
