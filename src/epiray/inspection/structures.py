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

import numpy as np

from .potential import FrameEvidence
from .views import ViewSet


def symmetric_copies(point: np.ndarray, order: int, centre=(0.0, 0.0)) -> np.ndarray:
    """The ``order - 1`` copies of a point rotated about the axis through ``centre`` along z.

    Examples
    --------
    >>> np.round(symmetric_copies(np.array([10.0, 0.0, 5.0]), 4), 6).tolist()
    [[0.0, 10.0, 5.0], [-10.0, 0.0, 5.0], [-0.0, -10.0, 5.0]]
    """
    angles = 2.0 * np.pi * np.arange(1, int(order)) / int(order)
    c, s = np.cos(angles), np.sin(angles)
    dx, dy = point[0] - centre[0], point[1] - centre[1]
    return np.stack([centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy,
                     np.full_like(c, point[2])], axis=1)


def copy_evidence_ratio(views: ViewSet, frames: Sequence[FrameEvidence], track, order: int,
                        floor: float, centre=(0.0, 0.0), min_views: int = 5) -> float:
    """Largest ratio of a symmetric copy's mean excess evidence to the track's own.

    The copies are projected into every view of the sequence; only views where a copy falls
    inside the casting mask count (at least ``min_views`` of them, else the copy is ignored).

    Returns
    -------
    float
        0 when no copy is visible often enough.
    """
    own = np.maximum(track.evidence - floor, 0.0).mean()
    if own <= 0:
        return 0.0
    copies = symmetric_copies(track.position, order, centre)
    x = views.project(copies)  # (F, C, 2)
    total, seen = np.zeros(len(copies)), np.zeros(len(copies), int)
    for k in range(len(views)):  # every copy at once in each view
        inside = frames[k].in_mask(x[k])
        total += np.where(inside, np.maximum(frames[k].sample(x[k]) - floor, 0.0), 0.0)
        seen += inside
    visible = seen >= min_views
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
