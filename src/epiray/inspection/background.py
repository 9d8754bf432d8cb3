"""The flaw-free background of a view, predicted from other views through the part's symmetry.

Multiple-view consistency rejects noise, not the part's own features: a bolt seat or a
pocket corner is a real 3-D point that tracks as well as a flaw. A part that repeats every
``360 / n`` degrees about its axis (the spokes of a wheel) offers a better reference than any
image filter. Rotating the part by ``k 360 / n`` leaves it unchanged, so a view whose
manipulator rotation differs from this one's by about that angle shows *the same* material
at almost the same pixels, except for the flaws, which do not repeat.

For each view ``v`` and each available copy view ``c`` the pixel map is exact for points on
the plane ``z = plane_z_mm`` (casting coordinates): a pixel's beam meets the plane at ``p``;
the symmetric point ``S_k^-1 p`` is projected into view ``c``. When ``c`` is exactly ``k``
steps of symmetry away the map is the identity of the part's image at every depth; otherwise
the misalignment grows with the copy's angular offset and the depth off the plane (measured on
C0001: about 0.8 px per degree for 50 mm). A real part is also not exactly symmetric about the
manipulator's axis: C0001's copy 0.04 degrees off the 144-degree step is still 1-3 px off in
places. So the map is corrected by the optical flow from the view to the warped copy, smoothed
far beyond a flaw's size so that it follows the part and cannot move material onto a flaw.
The reference is the pixelwise maximum, over the copies, of their log images grey-dilated
over a small square: a bright flaw must be brighter than every copy, and an edge misaligned
by a pixel in either direction is covered.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose, rotation_z

_NONE = np.float32(-1e6)  # no copy here (far below any log image)
_FLOW = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)


@dataclass
class SymmetricBackground:
    """A view's predicted flaw-free log image.

    Attributes
    ----------
    log_image : ndarray, float32, (H, W)
        The reference in the units of :func:`epiray.inspection.potential.log_grey`.
    valid : ndarray of bool, (H, W)
        Pixels that at least one copy covers with casting material.
    copies : list of tuple (int, int, float)
        ``(view index, symmetry step k, angular offset in degrees)`` of each copy used.
    """

    log_image: np.ndarray
    valid: np.ndarray
    copies: list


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


def _copy_map(model: ProjectionModel, pose: Pose, copy_pose: Pose, step: int, order: int,
              shape: tuple[int, int], plane_z_mm: float, grid_px: int) -> np.ndarray:
    """Where each pixel of a view lies in the copy view, shape (H, W, 2) float32 (NaN: none).

    Computed exactly on a coarse grid and interpolated: the map is smooth.
    """
    h, w = shape
    gx = np.arange(0, w + grid_px, grid_px, dtype=np.float64)
    gy = np.arange(0, h + grid_px, grid_px, dtype=np.float64)
    xx, yy = np.meshgrid(gx, gy)
    pixels = np.stack([xx.ravel(), yy.ravel()], axis=1)
    origin, directions = model.backproject(pixels, pose)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (plane_z_mm - origin[2]) / directions[:, 2]
        points = origin + depth[:, None] * directions
        points[~(depth > 0)] = np.nan
    # S_k^-1 p lies where p lies once the part has turned by k steps.
    points = points @ rotation_z(-2.0 * np.pi * step / order)
    coarse = model.project(points, copy_pose, on_invalid="nan").astype(np.float32)
    coarse = np.nan_to_num(coarse, nan=-1e4).reshape(len(gy), len(gx), 2)  # NaN: off-image
    xs, ys = _pixel_grid(shape)
    scale = np.float32(1.0 / grid_px)
    return cv2.remap(coarse, xs * scale, ys * scale, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _aligned(xy: np.ndarray, grey: np.ndarray, copy_grey: np.ndarray, align_px: float,
             smooth_px: float) -> np.ndarray:
    """The map ``xy`` corrected by the smoothed optical flow from the view to the warped copy."""
    warped = cv2.remap(copy_grey, xy[..., 0], xy[..., 1], cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    # At half resolution: four times cheaper, and the flow is smoothed far more than that.
    flow = _FLOW.calc(cv2.pyrDown(grey), cv2.pyrDown(warped), None)
    flow = 2.0 * cv2.GaussianBlur(flow, (0, 0), smooth_px / 2.0)
    flow = cv2.resize(flow, (grey.shape[1], grey.shape[0]), interpolation=cv2.INTER_LINEAR)
    norm = np.sqrt((flow ** 2).sum(axis=2, keepdims=True))
    flow *= np.minimum(1.0, align_px / np.maximum(norm, 1e-6))
    xs, ys = _pixel_grid(grey.shape)
    return cv2.remap(xy, xs + flow[..., 0], ys + flow[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def symmetric_backgrounds(log_images: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                          poses: Sequence[Pose], model: ProjectionModel, order: int, *,
                          max_offset_deg: float, plane_z_mm: float, dilation_px: int = 1,
                          align_px: float = 4.0, smooth_px: float = 12.0, grid_px: int = 16
                          ) -> list[SymmetricBackground | None]:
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
        Half-side of the square over which each copy is grey-dilated (tolerated
        misalignment, px).
    align_px : float
        Largest correction of the map by the optical flow between the view and the warped
        copy, px (0: no correction). The part's axis is never exactly the manipulator's
        and a cast part is not exactly symmetric: a pixel or three of misalignment remains.
    smooth_px : float
        Gaussian scale of the smoothing of that flow, px: much larger than a flaw, so that
        the correction follows the part and cannot move a copy's material onto a flaw.
    grid_px : int
        Spacing of the grid on which the map is computed exactly, px.

    Returns
    -------
    list of SymmetricBackground or None
        ``None`` for a view without any copy in the sequence (and for all when ``order < 2``):
        such a view is judged on its own. A sequence that spans at least one symmetry step
        plus the step between views gives every view a copy.
    """
    if order < 2:
        return [None] * len(poses)
    shape = np.shape(log_images[0])
    size = 2 * int(dilation_px) + 1
    kernel = np.ones((size, size), np.uint8)
    # A copy pixel counts only where the copy view shows casting material there.
    sources = [np.where(m, im, np.float32(np.nan)).astype(np.float32)
               for im, m in zip(log_images, masks, strict=True)]
    # 8-bit versions for the optical flow, all on one scale (brightness constancy).
    low = min(float(im.min()) for im in log_images)
    high = max(float(im.max()) for im in log_images)
    scale = 255.0 / max(high - low, 1e-6)
    grey = [cv2.convertScaleAbs(im, alpha=scale, beta=-low * scale) for im in log_images]
    out: list[SymmetricBackground | None] = []
    for v, copies in enumerate(copy_views(poses, order, max_offset_deg)):
        if not copies:
            out.append(None)
            continue
        reference = np.full(shape, _NONE, np.float32)
        for c, step, _ in copies:
            xy = _copy_map(model, poses[v], poses[c], step, order, shape, plane_z_mm, grid_px)
            if align_px > 0:
                xy = _aligned(xy, grey[v], grey[c], align_px, smooth_px)
            warped = cv2.remap(sources[c], xy[..., 0], xy[..., 1], cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
            # NaN (off the copy's casting) must not win the max.
            warped[np.isnan(warped)] = _NONE
            reference = np.maximum(reference, cv2.dilate(warped, kernel))
        valid = reference > _NONE / 2
        reference[~valid] = 0.0
        out.append(SymmetricBackground(reference, valid, copies))
    return out
