"""Matching potential flaws of nearby views into 3-D hypotheses.

Two seeds (strong local maxima) of views a and b whose rotation differs by at most
``pair_angle_deg`` (or a little more than the sequence's step, :func:`pairing_angle`) are a
pair when each lies within ``epipolar_tolerance_px`` of the other's epipolar curve, the
curve cut to the depths where the beam crosses the casting volume.
Each pair is triangulated (linearly, in the ideal plane: exact for exact points); pairs whose
point falls outside the casting are dropped. The number of pairs is (seeds per frame)^2 per
neighbouring view pair, so the cost grows linearly with the number of frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry.epipolar import epipolar_distances
from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from .views import ViewSet

PAIR_STEP_MARGIN = 1.1  # a coarse sequence pairs views up to this many times its step


def pairing_angle(angles: np.ndarray, pair_angle_deg: float) -> float:
    """The rotation up to which seeds of two views are paired, degrees.

    ``pair_angle_deg``; where the median rotation between consecutive views exceeds it,
    ``PAIR_STEP_MARGIN`` times that step instead: in a sequence of 15 degree steps no two
    views lie within the 11 degrees set for 5 and 10 degree steps, and nothing would be
    matched.

    Parameters
    ----------
    angles : ndarray, (F, F)
        Rotation between every two views, degrees (:func:`rotation_angles`), in frame order.
    pair_angle_deg : float
        The configured pairing angle, degrees.

    Returns
    -------
    float

    Examples
    --------
    >>> steps = np.abs(np.subtract.outer([0.0, 15.0, 30.0], [0.0, 15.0, 30.0]))
    >>> round(pairing_angle(steps, 11.0), 1), pairing_angle(steps / 3, 11.0)
    (16.5, 11.0)
    """
    if len(angles) < 2:
        return float(pair_angle_deg)
    step = float(np.median(consecutive_steps(angles)))
    return float(pair_angle_deg) if step <= pair_angle_deg else PAIR_STEP_MARGIN * step


def consecutive_steps(angles: np.ndarray) -> np.ndarray:
    """The rotation from each view to the next, degrees, shape (F - 1,).

    Parameters
    ----------
    angles : ndarray, (F, F)
        Rotation between every two views, degrees (:func:`rotation_angles`), in frame order.

    Returns
    -------
    ndarray, (F - 1,)
    """
    f = len(angles)
    return angles[np.arange(f - 1), np.arange(1, f)]


def rotation_angles(poses: Sequence[Pose]) -> np.ndarray:
    """Rotation angle between every two poses, degrees, shape (F, F).

    Parameters
    ----------
    poses : sequence of Pose, length F

    Returns
    -------
    ndarray, (F, F)
        Angle of the relative rotation ``Ra Rb^T`` of each pair, degrees, in [0, 180];
        symmetric.

    Examples
    --------
    >>> p = [Pose.from_manipulator(0, 0, 500, 0, 0, w) for w in (0.0, 0.1)]
    >>> round(float(rotation_angles(p)[0, 1]), 3)
    5.73
    """
    r = np.stack([p.rotation for p in poses])
    trace = np.einsum("aij,bij->ab", r, r)  # trace(Ra Rb^T)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


@dataclass
class Hypotheses:
    """3-D flaw hypotheses from matched seed pairs.

    Attributes
    ----------
    points : ndarray, (P, 3)
        Triangulated points, casting coordinates, mm.
    views : ndarray of int, (P, 2)
        Indices (into the sequence) of the two seed views.
    pixels : ndarray, (P, 2, 2)
        The seed pixels in those views.
    """

    points: np.ndarray
    views: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def match_pairs(model: ProjectionModel, poses: Sequence[Pose], seeds: Sequence[np.ndarray],
                volume, *, pair_angle_deg: float, tolerance_px: float,
                margin_mm: float = 0.0) -> Hypotheses:
    """Pair seeds of nearby views by epipolar distance and triangulate them.

    Parameters
    ----------
    model : ProjectionModel
    poses : sequence of Pose, length F
    seeds : sequence of ndarray (K_f, 2)
        Seed pixels per view.
    volume : Box or Cylinder
        The casting volume in casting coordinates (limits the epipolar curves).
    pair_angle_deg : float
    tolerance_px : float
        Epipolar distance tolerance, and the largest reprojection residual of the pair.
    margin_mm : float
        Grows the volume for the inside test.

    Returns
    -------
    Hypotheses

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> from epiray.geometry.volume import Box
    >>> model = HyperbolicModel.c0001()
    >>> poses = [Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, w) for w in (0, .09)]
    >>> point = np.array([[-40.0, 10.0, -15.0]])
    >>> seeds = [model.project(point, p) for p in poses]
    >>> h = match_pairs(model, poses, seeds, Box([-60, -10, -30], [-20, 30, 0]),
    ...                 pair_angle_deg=6.0, tolerance_px=1.0)
    >>> len(h), bool(np.abs(h.points - point).max() < 1e-6)
    (1, True)
    """
    angles = rotation_angles(poses)
    views = ViewSet(model, poses)
    points, pairs, pixels = [], [], []
    for a in range(len(poses)):
        if len(seeds[a]) == 0:
            continue
        origin, dirs = model.backproject(seeds[a], poses[a])
        # one origin per ray, whether the model gives one source or one per ray
        depth = volume.ray_interval(np.broadcast_to(origin, dirs.shape), dirs)
        usable = np.isfinite(depth).all(axis=1)
        depth = np.clip(depth, 1e-3, None)
        usable &= depth[:, 1] > depth[:, 0]
        if not usable.any():
            continue
        seeds_a = seeds[a][usable]
        for b in np.nonzero((angles[a] > 1e-6) & (angles[a] <= pair_angle_deg))[0]:
            if b <= a or len(seeds[b]) == 0:
                continue
            dist = epipolar_distances(model, poses[a], poses[b], seeds_a, seeds[b],
                                      depth[usable], refine_below=4 * tolerance_px)
            ia, ib = np.nonzero(dist < tolerance_px)
            if ia.size == 0:
                continue
            x = np.stack([seeds_a[ia], seeds[b][ib]])  # (2, P, 2)
            p3, res = views.triangulate(np.array([a, b]), x)
            with np.errstate(invalid="ignore"):
                keep = np.isfinite(p3).all(axis=1) & (res.max(axis=1) < tolerance_px)
            keep &= volume.contains(p3, margin=margin_mm)
            points.append(p3[keep])
            pairs.append(np.tile([a, b], (int(keep.sum()), 1)))
            pixels.append(x[:, keep].transpose(1, 0, 2))
    if not points:
        return Hypotheses(np.zeros((0, 3)), np.zeros((0, 2), int), np.zeros((0, 2, 2)))
    return Hypotheses(np.concatenate(points), np.concatenate(pairs).astype(int),
                      np.concatenate(pixels))
