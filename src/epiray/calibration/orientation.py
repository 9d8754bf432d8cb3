"""Absolute plate indices from grown grid indices: the marker, and the plate's orientation."""

from __future__ import annotations

import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from .detection import PlateDetectionError
from .indexing import UNINDEXED
from .plate import PlateSpec

# The 8 symmetries of the square lattice (rotations by 0, 90, 180, 270 degrees, and mirrored).
_ROTATIONS = [np.array([[1, 0], [0, 1]]), np.array([[0, -1], [1, 0]]),
              np.array([[-1, 0], [0, -1]]), np.array([[0, 1], [-1, 0]])]
SYMMETRIES = _ROTATIONS + [r @ np.array([[1, 0], [0, -1]]) for r in _ROTATIONS]


def nominal_plate_pose(distance: float) -> Pose:
    """The plate facing the source at ``distance`` mm, its axes along the X-ray X and Y.

    Parameters
    ----------
    distance : float
        Source-to-plate distance, mm.

    Returns
    -------
    Pose
        Identity rotation, translation ``(0, 0, distance)``.
    """
    return Pose(np.eye(3), np.array([0.0, 0.0, float(distance)]))


def _nominal_axes(model: ProjectionModel, pose: Pose) -> np.ndarray:
    """Image directions of the plate's +x and +y at its centre, columns of (2, 2), px/mm."""
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    px = model.project(pts, pose, on_invalid="raise")
    return np.column_stack([px[1] - px[0], px[2] - px[0]])


def _angle(matrix: np.ndarray) -> float:
    """Rotation angle (degrees) of the rotation part of a 2x2 matrix."""
    return float(np.degrees(np.arctan2(matrix[1, 0] - matrix[0, 1], matrix[0, 0] + matrix[1, 1])))


def orient_grid(ij: np.ndarray, areas: np.ndarray, steps: np.ndarray, spec: PlateSpec,
                reference: ProjectionModel, expected: Pose | float) -> np.ndarray:
    """Turn growth-frame indices into the plate's own indices, or refuse a mis-mounted plate.

    With a marker, the marker's large holes fix the origin and the one lattice symmetry that
    maps the detected marker onto the specified one; the plate's axes then appear in the
    image in some direction, which is compared with the direction the reference model
    predicts for the plate in its expected pose (by default facing the source, axes along
    X-ray X and Y): a mirrored marker means the plate is upside down, a rotation of more
    than 45 degrees means it is rotated. Without a marker the symmetry closest to the
    nominal orientation is taken and the origin is the start hole of the growth.

    Parameters
    ----------
    ij : ndarray, shape (N, 2), int
        Growth-frame indices (:data:`UNINDEXED` for holes off the grid).
    areas : ndarray, shape (N,)
        Hole areas, px² (the marker holes are the large ones).
    steps : ndarray, shape (2, 2)
        Image lattice steps of the growth frame's +i, +j at the start hole (columns), px.
    spec : PlateSpec
    reference : ProjectionModel
        An approximate model of the system (the initial guess).
    expected : Pose or float
        The plate's expected pose (e.g. from the manipulator), or only its distance from the
        source, mm, for the nominal pose (facing the source, axes along X-ray X and Y).

    Returns
    -------
    ndarray of int64, shape (N, 2)
        Plate indices, :data:`UNINDEXED` kept.

    Raises
    ------
    PlateDetectionError
        Marker not found, plate mirrored (upside down) or rotated, indices off the plate.
    """
    ok = ij[:, 0] != UNINDEXED
    if not isinstance(expected, Pose):
        expected = nominal_plate_pose(expected)
    nominal = _nominal_axes(reference, expected)
    if spec.marker is None:
        scores = [abs(_angle(steps @ np.linalg.inv(t) @ np.linalg.inv(nominal)))
                  if np.linalg.det(steps @ np.linalg.inv(t)) * np.linalg.det(nominal) > 0
                  else np.inf for t in SYMMETRIES]
        t = SYMMETRIES[int(np.argmin(scores))]
        shift = np.zeros(2, dtype=np.int64)
    else:
        t, shift = _match_marker(ij[ok], areas[ok], spec)
        observed = steps @ np.linalg.inv(t)
        relative = observed @ np.linalg.inv(nominal)
        if np.linalg.det(relative) < 0:
            raise PlateDetectionError("the plate is upside down: its orientation marker appears "
                                      "mirrored; turn the plate over")
        angle = _angle(relative)
        if abs(angle) > 45.0:
            turn = int(90 * np.rint(angle / 90.0))
            raise PlateDetectionError(f"the plate is rotated by about {turn} degrees from its "
                                      "nominal orientation (marker at the wrong place); "
                                      "remount it")
    out = ij.copy()
    out[ok] = ij[ok] @ t.T + shift
    index_range = spec.index_range()
    if index_range is not None and spec.marker is not None:
        (i0, i1), (j0, j1) = index_range
        off = ok & ((out[:, 0] < i0) | (out[:, 0] > i1) | (out[:, 1] < j0) | (out[:, 1] > j1))
        if off.sum() > 0.02 * ok.sum():
            raise PlateDetectionError(f"{int(off.sum())} holes fall outside the "
                                      f"{spec.cols}x{spec.rows} plate: wrong plate description?")
        out[off] = UNINDEXED
    return out


def _match_marker(ij: np.ndarray, areas: np.ndarray, spec: PlateSpec):
    """The lattice symmetry and shift mapping the detected large holes onto the marker."""
    marker = np.array(spec.marker)
    median = np.median(areas)
    large = ij[areas > 1.5 * median]
    if len(large) < len(marker):
        raise PlateDetectionError(f"the plate's orientation marker was not found: "
                                  f"{len(large)} large holes, the marker has {len(marker)} "
                                  "(a plate without one: PlateSpec(marker=None), "
                                  "`epiray calibrate --no-marker`)")
    marker_set = {tuple(m) for m in marker}
    matches = []
    for t in SYMMETRIES:  # 8 symmetries x a handful of large holes: not a hot path
        moved = large @ t.T
        for anchor in moved:
            shift = marker[0] - anchor
            placed = {tuple(p) for p in moved + shift}
            if marker_set <= placed:
                matches.append((t, shift))
    if not matches:
        raise PlateDetectionError("the large holes do not form the plate's orientation marker")
    return matches[0]
