"""Grouping a series' ground-truth boxes into physical flaws, with the geometry itself.

GDXray's ground truth lists boxes per frame, not which boxes show the same flaw. Here every
pair of boxes in nearby frames that satisfies the epipolar constraint is triangulated into a
3-D hypothesis; each hypothesis is projected into every frame and counts the boxes it hits; the
best-supported hypotheses are taken greedily, each claiming its boxes. Box centres are hand
drawn (good to a pixel or two), hence the generous default tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import (
    epipolar_distances,
    fundamental_matrix,
    point_line_distances,
    triangulate,
)


@dataclass(frozen=True)
class TruthFlaw:
    """One physical flaw of the ground truth.

    Attributes
    ----------
    position_mm : ndarray, shape (3,)
        Triangulated position in casting coordinates, mm.
    frames : ndarray of int, shape (K,)
        Frames where a box shows it, sorted.
    centres : ndarray, shape (K, 2)
        The boxes' centres, pixels.
    residuals : ndarray, shape (K,)
        Reprojection error of the position at each box centre, pixels.
    """

    position_mm: np.ndarray
    frames: np.ndarray
    centres: np.ndarray
    residuals: np.ndarray


def box_centres(boxes: np.ndarray) -> np.ndarray:
    """Centres of ``[x1, y1, x2, y2]`` boxes, (K, 4) -> (K, 2) pixels.

    Parameters
    ----------
    boxes : array_like, shape (K, 4)
        ``[x1, y1, x2, y2]``, pixels.

    Returns
    -------
    ndarray, shape (K, 2)
        ``(x, y)``, pixels.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return (boxes[:, :2] + boxes[:, 2:]) / 2.0


def frame_pairs(series, gap: int) -> list[tuple[int, int]]:
    """Pairs of frames ``gap`` steps apart, closing the turn when the sequence does.

    The sequence is taken as closed when its last and first frames are about one rotation
    step apart (C0001's 72 frames: frame 72 and frame 1 are neighbours).

    Parameters
    ----------
    series : GDXraySeries
    gap : int
        Steps between the two frames of a pair (frame numbers ``gap`` apart).

    Returns
    -------
    list of (int, int)
        ``(a, b)``, ``b`` the frame ``gap`` steps after ``a``; the closing pairs (``a`` among
        the last frames, ``b`` among the first) at the end.
    """
    frames = series.frames
    pairs = [(a, b) for a, b in zip(frames, frames[gap:], strict=False) if b - a == gap]
    if len(frames) > 2 and _closes(series):
        n = len(frames)
        pairs += [(frames[n - gap + k], frames[k]) for k in range(gap)]
    return pairs


def _rotation_angle(pose_a, pose_b) -> float:
    relative = pose_b.rotation @ pose_a.rotation.T
    return float(np.degrees(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1.0, 1.0))))


def _closes(series) -> bool:
    frames = series.frames
    steps = [_rotation_angle(series.pose(a), series.pose(b)) for a, b in
             zip(frames[:-1], frames[1:], strict=True)]
    closing = _rotation_angle(series.pose(frames[-1]), series.pose(frames[0]))
    return closing < 1.5 * float(np.median(steps)) and sum(steps) > 300.0


def link_ground_truth(series, *, epipolar_tol: float = 6.0, reprojection_tol: float = 8.0,
                      max_gap: int = 2, min_views: int = 3) -> list[TruthFlaw]:
    """Group the ground-truth boxes of a series into physical flaws.

    Parameters
    ----------
    series : GDXraySeries
        A series with ground truth.
    epipolar_tol : float
        Largest epipolar distance of two box centres that may show one flaw, pixels.
    reprojection_tol : float
        Largest distance of a box centre to a hypothesis' projection, pixels.
    max_gap : int
        Pairs of frames up to this many steps apart seed hypotheses.
    min_views : int
        Flaws seen in fewer frames are not returned.

    Returns
    -------
    list of TruthFlaw
        Sorted by first frame.
    """
    model, frames = series.model, series.frames
    centres = {f: box_centres(series.ground_truth(f)) for f in frames}
    seeds = []
    for gap in range(1, max_gap + 1):
        for fa, fb in frame_pairs(series, gap):
            ca, cb = centres[fa], centres[fb]
            if not (len(ca) and len(cb)):
                continue
            d = epipolar_distances(model, series.pose(fa), series.pose(fb), ca, cb)
            ia, ib = np.nonzero(d < epipolar_tol)
            if ia.size:
                points, _ = triangulate(model, [series.pose(fa), series.pose(fb)],
                                        np.stack([ca[ia], cb[ib]]))
                seeds.append(points)
    if not seeds:
        return []
    hypotheses = np.concatenate(seeds)
    hypotheses = hypotheses[np.isfinite(hypotheses).all(axis=1)]

    taken = {f: np.zeros(len(centres[f]), bool) for f in frames}
    flaws = []
    while len(hypotheses):
        hits = _hits(model, series, frames, centres, taken, hypotheses, reprojection_tol)
        support = (hits >= 0).sum(axis=1)
        best = int(np.argmax(support))
        if support[best] < min_views:
            break
        flaw = _refine_flaw(model, series, frames, centres, taken, hits[best], reprojection_tol)
        if flaw is None:
            hypotheses = np.delete(hypotheses, best, axis=0)
            continue
        flaws.append(flaw)
        for f in flaw.frames:
            taken[f][np.argmin(np.linalg.norm(centres[f] - flaw.centres[
                list(flaw.frames).index(f)], axis=1))] = True
    return sorted(flaws, key=lambda fl: int(fl.frames[0]))


def _hits(model, series, frames, centres, taken, hypotheses, tol) -> np.ndarray:
    """Index of the free box each hypothesis hits in each frame, -1 for none; (H, F)."""
    hits = np.full((len(hypotheses), len(frames)), -1)
    for k, f in enumerate(frames):
        free = np.nonzero(~taken[f])[0]
        if not free.size:
            continue
        projected = model.project(hypotheses, series.pose(f), on_invalid="nan")
        dist = np.linalg.norm(projected[:, None, :] - centres[f][free][None], axis=2)
        nearest = np.nanargmin(np.where(np.isnan(dist), np.inf, dist), axis=1)
        ok = dist[np.arange(len(hypotheses)), nearest] < tol
        hits[ok, k] = free[nearest[ok]]
    return hits


def _refine_flaw(model, series, frames, centres, taken, hit_row, tol):
    """Triangulate a hypothesis from all its boxes and keep the boxes it still explains."""
    views = np.nonzero(hit_row >= 0)[0]
    for _ in range(3):
        chosen = [frames[k] for k in views]
        pixels = np.stack([centres[frames[k]][hit_row[k]] for k in views])
        point, _ = triangulate(model, series.poses(chosen), pixels)
        if not np.isfinite(point).all():
            return None
        new_hits = _hits(model, series, frames, centres, taken, point[None], tol)[0]
        new_views = np.nonzero(new_hits >= 0)[0]
        if np.array_equal(new_views, views) and np.array_equal(new_hits, hit_row):
            break
        if len(new_views) < 2:
            return None
        views, hit_row = new_views, new_hits
    chosen = [frames[k] for k in views]
    pixels = np.stack([centres[frames[k]][hit_row[k]] for k in views])
    point, residuals = triangulate(model, series.poses(chosen), pixels)
    return TruthFlaw(point, np.array(chosen), pixels, residuals)


@dataclass(frozen=True)
class EpipolarErrors:
    """Distances of matched ground-truth points to their epipolar curves and lines.

    Attributes
    ----------
    pairs : list of (int, int)
        The frame pairs ``(a, b)`` of every correspondence.
    curve : ndarray, shape (P,)
        Distance of the point in b to the epipolar curve of the point in a (hyperbolic), px.
    line : ndarray, shape (P,)
        The same with the epipolar line of the best linear model, px.
    """

    pairs: list
    curve: np.ndarray
    line: np.ndarray

    def summary(self) -> dict:
        """``{"pairs": P, "curve": {"mean", "median", "max"}, "line": {...}}`` in pixels.

        Returns
        -------
        dict
            NaN statistics without correspondences.
        """
        def stats(values):
            if not len(values):
                return {"mean": float("nan"), "median": float("nan"), "max": float("nan")}
            return {"mean": float(np.mean(values)), "median": float(np.median(values)),
                    "max": float(np.max(values))}
        return {"pairs": len(self.pairs), "curve": stats(self.curve), "line": stats(self.line)}


def epipolar_errors(series, flaws: list[TruthFlaw], gap: int, linear_model=None
                    ) -> EpipolarErrors:
    """Epipolar errors of all ground-truth correspondences ``gap`` frames apart.

    Parameters
    ----------
    series : GDXraySeries
    flaws : list of TruthFlaw
        From :func:`link_ground_truth`.
    gap : int
        Frame step between the two views of a correspondence.
    linear_model : LinearModel, optional
        The linear model to compare with; default the best linear model of the series'
        model over the whole image (:meth:`ProjectionModel.linearized`).

    Returns
    -------
    EpipolarErrors
        One entry per correspondence, flaw by flaw, pairs sorted.
    """
    model = series.model
    linear = linear_model or model.linearized(image_size=series.image_size)
    wanted = set(frame_pairs(series, gap))
    pairs, curve, line = [], [], []
    for flaw in flaws:
        where = {int(f): c for f, c in zip(flaw.frames, flaw.centres, strict=True)}
        for fa, fb in sorted(wanted):
            if fa in where and fb in where:
                pa, pb = series.pose(fa), series.pose(fb)
                xa, xb = where[fa][None], where[fb][None]
                curve.append(epipolar_distances(model, pa, pb, xa, xb)[0, 0])
                f_lin = fundamental_matrix(linear.projection_matrix(pa),
                                           linear.projection_matrix(pb))
                lines = (f_lin @ np.append(xa[0], 1.0))[None]
                line.append(point_line_distances(lines, xb)[0, 0])
                pairs.append((fa, fb))
    return EpipolarErrors(pairs, np.array(curve), np.array(line))
