"""Telling flaws from regular structures of the part by its rotational symmetry.

Multiple-view consistency rejects noise, not the part's own features: a pocket corner or a
small bore is a real 3-D point and tracks as well as a flaw. When the part is known to repeat
every ``360 / order`` degrees about its axis (the spokes of a wheel), a structure repeats
with it, a flaw does not. Each accepted track's point is rotated to its symmetric copies, the
copies are projected into the track's views, and the evidence found there is compared with
the track's own: a copy that shows at least ``ratio`` of it marks the track as a structure.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from .potential import FrameEvidence, evidence_in_casting
from .views import ViewSet


def symmetric_copies(point: np.ndarray, order: int, centre=(0.0, 0.0), steps=None
                     ) -> np.ndarray:
    """Copies of a point rotated about the axis through ``centre`` along z, (S, 3).

    ``steps``: the symmetry steps ``k`` to rotate by, ``k 360 / order`` degrees each
    (default ``1 .. order - 1``, all the other copies).

    Parameters
    ----------
    point : ndarray, (3,)
        Casting coordinates, mm.
    order : int
        The part repeats every ``360 / order`` degrees.
    centre : array_like, (2,)
        ``(X, Y)`` of the axis, mm.
    steps : sequence of int, length S, optional
        Symmetry steps, negative ones turning the other way.

    Returns
    -------
    ndarray, (S, 3)
        Casting coordinates, mm (``z`` that of ``point``).

    Examples
    --------
    >>> np.round(symmetric_copies(np.array([10.0, 0.0, 5.0]), 4), 6).tolist()
    [[0.0, 10.0, 5.0], [-10.0, 0.0, 5.0], [-0.0, -10.0, 5.0]]
    >>> np.round(symmetric_copies(np.array([10.0, 0.0, 5.0]), 4, steps=[-1]), 6).tolist()
    [[0.0, -10.0, 5.0]]
    """
    steps = np.arange(1, int(order)) if steps is None else np.asarray(steps, np.float64)
    angles = 2.0 * np.pi * steps / int(order)
    c, s = np.cos(angles), np.sin(angles)
    dx, dy = point[0] - centre[0], point[1] - centre[1]
    return np.stack([centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy,
                     np.full_like(c, point[2])], axis=1)


def copy_evidence_ratio(views: ViewSet, frames: Sequence[FrameEvidence], track, order: int,
                        floor: float, centre=(0.0, 0.0), min_views: int = 5,
                        known: np.ndarray | None = None, radius_px: float = 16.0) -> float:
    """Largest ratio of a symmetric copy's mean excess evidence to the track's own.

    The copies are projected into every view of the sequence; only views where a copy falls
    inside the casting mask count (at least ``min_views`` of them, else the copy is ignored).
    A copy at a flaw already known (its projections within ``radius_px`` of the flaw's,
    median over the views) is ignored too: the evidence there is that flaw's, and a flaw may
    lie at another's symmetric place; a structure repeats at its other copies as well.

    Parameters
    ----------
    views : ViewSet
    frames : sequence of FrameEvidence
        Aligned with ``views``.
    track : Track
    order : int
        The part's symmetry order.
    floor : float
        Evidence below this counts as none.
    centre : tuple of float, optional
        The symmetry axis (casting x, y), mm.
    min_views : int
    known : ndarray, (K, 3), optional
        Points of flaws already found, mm.
    radius_px : float

    Returns
    -------
    float
        0 when no copy is visible often enough.
    """
    own = np.maximum(track.evidence - floor, 0.0).mean()
    if own <= 0:
        return 0.0
    copies = symmetric_copies(track.position, order, centre)
    projected = views.project(copies)  # (F, C, 2)
    evidence = evidence_in_casting(frames, projected)  # (F, C)
    inside = np.isfinite(evidence)
    total = np.where(inside, np.maximum(evidence - floor, 0.0), 0.0).sum(axis=0)
    seen = inside.sum(axis=0)
    visible = seen >= min_views
    if known is not None and len(known):
        at = views.project(np.asarray(known, dtype=np.float64).reshape(-1, 3))  # (F, K, 2)
        distance = np.linalg.norm(projected[:, :, None] - at[:, None], axis=3)  # (F, C, K)
        with warnings.catch_warnings():  # pairs never both seen stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            median = np.nanmedian(distance, axis=0)
        visible &= ~(median < radius_px).any(axis=1)
    return float((total[visible] / seen[visible]).max() / own) if visible.any() else 0.0


def ghost_of(views: ViewSet, track, stronger: Sequence, order: int, radius_px: float,
             centre=(0.0, 0.0)) -> int | None:
    """The index of the stronger track whose symmetric copy this track follows, or None.

    With flaw-free references built from copy views (:mod:`epiray.inspection.background`), a
    flaw of a copy view is mapped into the view at its symmetric position, as a dark blob;
    its rim beside an edge can hold a faint bright response, and since the flaw is a 3-D
    point so is that ghost (the flaw rotated by a symmetry step). A track whose detections
    lie, median over its views, within ``radius_px`` of a stronger track's copy is that
    track's ghost, if it is also the fainter of the two in its views (median evidence): a
    rim is, a real flaw that happens to lie beside the copy need not be.

    Parameters
    ----------
    views : ViewSet
    track : Track
    stronger : sequence of Track
        Accepted tracks with a higher score.
    order : int
    radius_px : float
    centre : tuple of float, optional
        The symmetry axis (casting x, y), mm.

    Returns
    -------
    int or None
    """
    own = np.median(track.evidence)
    for index, other in enumerate(stronger):
        if np.median(other.evidence) <= own:
            continue
        copies = symmetric_copies(other.position, order, centre)
        x = views.project(copies, track.views)  # (V, C, 2)
        with np.errstate(invalid="ignore"):
            distance = np.linalg.norm(x - track.pixels[:, None, :], axis=2)
        seen = np.isfinite(distance).sum(axis=0) >= max(2, len(track.views) // 2)
        if seen.any():
            with warnings.catch_warnings():  # all-NaN columns (copies never seen) stay NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                median = np.nanmedian(np.where(seen[None], distance, np.nan), axis=0)
            if np.nanmin(median) < radius_px:
                return index
    return None


_DISC_PX, _RING_PX = 4.0, (7.0, 11.0)  # the contrast of a blob: disc mean - ring median
_HALF = int(_RING_PX[1]) + 1


@lru_cache(maxsize=1)
def _disc_and_ring() -> tuple[np.ndarray, np.ndarray]:
    """Flat masks of the central disc and the ring of a (2h+1, 2h+1) window (read-only)."""
    o = np.arange(-_HALF, _HALF + 1)
    r = np.hypot(*np.meshgrid(o, o, indexing="ij")).ravel()
    disc, ring = r <= _DISC_PX, (r >= _RING_PX[0]) & (r <= _RING_PX[1])
    disc.flags.writeable = ring.flags.writeable = False
    return disc, ring


def _disc_contrast(windows: np.ndarray) -> np.ndarray:
    """Mean over the central disc minus median over the ring, of windows (K, 2h+1, 2h+1)."""
    disc, ring = _disc_and_ring()
    flat = windows.reshape(len(windows), -1)
    return flat[:, disc].mean(axis=1) - np.median(flat[:, ring], axis=1)


def _window(image: np.ndarray, pixel: np.ndarray) -> np.ndarray:
    side = 2 * _HALF + 1
    return cv2.getRectSubPix(np.ascontiguousarray(image, np.float32), (side, side),
                             (float(pixel[0]), float(pixel[1])))


def contrast_beside_copies(views: ViewSet, track, log_images: Sequence[np.ndarray],
                           backgrounds: Sequence, stronger_points: np.ndarray, order: int,
                           radius_px: float) -> float:
    """How much of a track's contrast remains against the copies free of stronger flaws.

    A ghost (:func:`ghost_of`) is made by the one copy view whose flaw lies at the track's
    place; against the view's other copies there is nothing there. A real flaw that merely
    lies at another flaw's symmetric place is there against every copy. For each of the
    track's views with a reference, the copies in which no ``stronger_points`` projects
    within ``radius_px`` of the track's symmetric place are compared one by one: the
    contrast (mean of a 4 px disc minus the median of the 7-11 px ring) of the view's log
    image minus the copy's, each cut out at its own place. The result is its median over
    those views divided by the track's median contrast in the same views' differences to
    their references (:attr:`~epiray.inspection.background.SymmetricBackground.difference`).
    Measured on the 11 ghost candidates of 75 synthetic series: ghosts -0.32 to 0.50, real
    flaws 0.80 to 2.9 (above 1 where the stronger flaw's copy took most of the track's
    contrast out of the difference).

    Parameters
    ----------
    views : ViewSet
    track : Track
        With ``views``, ``pixels`` (V, 2) and ``position`` (3,), mm.
    log_images : sequence of ndarray (H, W)
        :func:`~epiray.inspection.potential.log_grey` of every view.
    backgrounds : sequence of SymmetricBackground or None
        Every view's reference (its ``copies`` and ``difference``).
    stronger_points : ndarray, (M, 3)
        The stronger flaws, mm.
    order : int
        The part's symmetry order.
    radius_px : float
        How near a stronger flaw's image must come to the track's place in a copy to make
        that copy unusable, px.

    Returns
    -------
    float
        NaN when no view has a usable copy or the track has no positive contrast.
    """
    stronger_points = np.asarray(stronger_points, dtype=np.float64).reshape(-1, 3)
    against, own = [], []
    for k, pixel in zip(track.views, track.pixels, strict=True):
        background = backgrounds[k]
        if background is None or not background.copies:
            continue
        copies = np.array([c for c, _, _ in background.copies])
        # R_c S_k = R_v: the copy view c shows the track's place at S_k p (S_k about z).
        symmetric = symmetric_copies(track.position, order,
                                     steps=[s for _, s, _ in background.copies])
        place = views.project(symmetric, copies)[np.arange(len(copies)), np.arange(len(copies))]
        ok = np.isfinite(place).all(axis=1)
        if len(stronger_points):
            others = views.project(stronger_points, copies)  # (C, M, 2)
            with np.errstate(invalid="ignore"):
                near = np.linalg.norm(others - place[:, None], axis=2) < radius_px
            ok &= ~near.any(axis=1)
        if not ok.any():
            continue
        here = _window(log_images[k], pixel)
        differences = np.stack([here - _window(log_images[j], p)
                                for j, p in zip(copies[ok], place[ok], strict=True)])
        against.append(float(_disc_contrast(differences).mean()))
        own.append(float(_disc_contrast(_window(background.difference, pixel)[None])[0]))
    if not own or np.median(own) <= 0:
        return float("nan")
    return float(np.median(against) / np.median(own))
