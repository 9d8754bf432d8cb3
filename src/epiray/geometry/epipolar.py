"""Epipolar curves and point-to-curve distances for any imaging model.

In every model of :mod:`epiray.geometry` the beam of a pixel of view a projects into view b's
*ideal plane* (the central projection onto Z = f, before any distortion) as a straight line:
the geometry is linear there, and the epipolar curve in pixels is the image of that line under
the model's 2-D map. Distances therefore need no sampling of the curve:

1. all pairs: undistort the candidates in closed form and take the first-order pixel distance
   ``|n . xi + c| / |J^-T n|`` to the ideal-plane line (``J`` the map's Jacobian at the
   candidate), by matrix algebra over the ``N x M`` pairs;
2. pairs that matter (first-order distance under ``refine_below``): exact 1-D minimisation
   along the line by Gauss-Newton, the line parameter clamped to the depth range and to the
   model's domain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import as_points, rotate
from .model import ProjectionModel
from .pose import Pose


@dataclass(frozen=True)
class IdealLines:
    """The ideal-plane epipolar lines in view b of N pixels of view a.

    Line ``i`` is ``p0[i] + t * u[i]``, with ``t`` in mm increasing with depth along the beam;
    the part that is the epipolar curve is ``t`` in ``[t_lo[i], t_hi[i]]``.
    """

    p0: np.ndarray  # (N, 2) mm, the foot of the origin on the line
    u: np.ndarray  # (N, 2) unit direction
    t_lo: np.ndarray  # (N,)
    t_hi: np.ndarray  # (N,)
    origin: np.ndarray  # (3,) source of view a in casting coordinates, mm
    directions: np.ndarray  # (N, 3) beams in casting coordinates

    @property
    def normal(self) -> np.ndarray:
        """Unit normals, shape (N, 2)."""
        return np.stack([-self.u[:, 1], self.u[:, 0]], axis=1)


def _depth_bounds(depth_range, n: int) -> tuple[np.ndarray, np.ndarray]:
    if depth_range is None:
        return np.zeros(n), np.full(n, np.inf)
    bounds = np.asarray(depth_range, dtype=np.float64)
    if bounds.shape == (2,):
        bounds = np.broadcast_to(bounds, (n, 2))
    if bounds.shape != (n, 2):
        raise ValueError(f"depth_range must be (near, far) or of shape ({n}, 2), "
                         f"got {np.shape(depth_range)}")
    if np.isnan(bounds).any() or (bounds[:, 1] <= bounds[:, 0]).any() or (bounds < 0).any():
        raise ValueError("depth_range needs 0 <= near < far (mm along the beam from the source)")
    return bounds[:, 0], bounds[:, 1]


def ideal_epipolar_lines(model: ProjectionModel, pose_a: Pose, pose_b: Pose, points_a,
                         depth_range=None) -> IdealLines:
    """Ideal-plane epipolar lines in view b of pixels of view a (see :class:`IdealLines`).

    Parameters
    ----------
    model : ProjectionModel
    pose_a, pose_b : Pose
        Poses of the two views.
    points_a : array_like, shape (N, 2)
        Pixels of view a.
    depth_range : (near, far) or array_like (N, 2), optional
        Distances from the source along the beam, mm, where the casting lies. Default: the
        whole beam in front of the source.

    Returns
    -------
    IdealLines
        One line per point; ``t_lo`` and ``t_hi`` NaN where the beam has no image in view b.

    Raises
    ------
    ValueError
        When the two views share the source position (no epipolar geometry), or
        ``points_a`` or ``depth_range`` is malformed.
    """
    points_a = as_points(points_a, 2, "points_a")
    origin, directions = model.backproject(points_a, pose_a)
    view_b = model.view_pose(pose_b)
    x0 = view_b.apply(origin)[0]  # source of view a in view b's X-ray coordinates
    if np.linalg.norm(x0) < 1e-9 * (1.0 + np.linalg.norm(view_b.translation)):
        raise ValueError("the two views share the source position (zero baseline): "
                         "they have no epipolar geometry")
    d = rotate(directions, view_b.rotation.T)
    f = model.f
    # Ideal point at depth s: f (x0_xy + s d_xy) / (x0_z + s d_z); its direction of motion
    # with s is constant: d_xy x0_z - x0_xy d_z.
    w = d[:, :2] * x0[2] - x0[:2] * d[:, 2:3]
    u = w / np.linalg.norm(w, axis=1, keepdims=True)
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    # Any point of the line: take the vanishing point direction or the source; the line
    # through the image of depth 1 mm works whatever the sign of x0_z.
    ref = f * (x0[:2] + d[:, :2] * 1e3) / (x0[2] + d[:, 2:3] * 1e3)
    p0 = normal * np.sum(normal * ref, axis=1, keepdims=True)

    near, far = _depth_bounds(depth_range, len(points_a))
    # Restrict the depths to the branch in front of view b's source (Z_b > 0).
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_zero = -x0[2] / dz
    lo_is_zero = (dz > 0) & (s_zero >= near)
    hi_is_zero = (dz < 0) & (s_zero <= far)
    near = np.where(lo_is_zero, s_zero, near)
    far = np.where(hi_is_zero, s_zero, far)
    visible = (far > near) & ((dz != 0) | (x0[2] > 0))

    def t_at(s):
        with np.errstate(divide="ignore", invalid="ignore"):
            finite = np.isfinite(s)
            s_f = np.where(finite, s, 0.0)[:, None]
            point = np.where(finite[:, None],
                             f * (x0[:2] + s_f * d[:, :2]) / (x0[2] + s_f * d[:, 2:3]),
                             f * d[:, :2] / dz[:, None])
        return np.sum(u * (point - p0), axis=1)

    t_lo = np.where(lo_is_zero, -np.inf, t_at(near))
    t_hi = np.where(hi_is_zero | (~np.isfinite(far) & (dz <= 0)), np.inf, t_at(far))
    dom_lo, dom_hi = model.ideal_line_interval(p0, u)
    t_lo, t_hi = np.maximum(t_lo, dom_lo), np.minimum(t_hi, dom_hi)
    t_lo[~visible], t_hi[~visible] = np.nan, np.nan
    return IdealLines(p0, u, t_lo, t_hi, origin, directions)


def epipolar_curve(model: ProjectionModel, pose_a: Pose, pose_b: Pose, point_a,
                   depth_range=None, n: int = 100) -> np.ndarray:
    """The epipolar curve in view b of pixel(s) of view a, as polylines.

    Parameters
    ----------
    model : ProjectionModel
    pose_a, pose_b : Pose
    point_a : array_like, shape (2,) or (N, 2)
        Pixel(s) of view a.
    depth_range : (near, far), optional
        Distances along the beam from the source, mm; the curve is sampled uniformly in depth.
        Default: the whole visible part of the curve, sampled uniformly along it.
    n : int
        Number of samples.

    Returns
    -------
    ndarray, shape (n, 2) for one point, (N, n, 2) for several
        Pixels of view b; NaN where a sample has no image.

    Examples
    --------
    >>> from epiray import HyperbolicModel, Pose
    >>> model = HyperbolicModel.c0001()
    >>> a = Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, 0.0)
    >>> b = Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, 0.087)
    >>> epipolar_curve(model, a, b, [380.0, 280.0], (400.0, 700.0), n=5).shape
    (5, 2)
    """
    single = np.ndim(point_a) == 1
    points_a = as_points(point_a, 2, "point_a")
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    if depth_range is not None:
        near, far = _depth_bounds(depth_range, len(points_a))
        origin, directions = model.backproject(points_a, pose_a)
        depth = near[:, None] + (far - near)[:, None] * np.linspace(0.0, 1.0, n)
        samples = origin + depth[:, :, None] * directions[:, None, :]
        curves = model.project(samples.reshape(-1, 3), pose_b, on_invalid="nan")
    else:
        lines = ideal_epipolar_lines(model, pose_a, pose_b, points_a)
        if not (np.isfinite(lines.t_lo).all() and np.isfinite(lines.t_hi).all()):
            raise ValueError("the epipolar curve is unbounded under this model: "
                             "give a depth_range")
        t = lines.t_lo[:, None] + (lines.t_hi - lines.t_lo)[:, None] * np.linspace(
            1e-9, 1 - 1e-9, n)
        ideal = lines.p0[:, None, :] + t[:, :, None] * lines.u[:, None, :]
        curves = model.ideal_to_pixels(ideal.reshape(-1, 2))
    curves = curves.reshape(len(points_a), n, 2)
    return curves[0] if single else curves


def epipolar_distances(model: ProjectionModel, pose_a: Pose, pose_b: Pose, points_a,
                       points_b, depth_range=None, *, refine_below: float = 11.0,
                       tol: float = 1e-4, max_iter: int = 8) -> np.ndarray:
    """Pixel distance of every candidate in view b to the epipolar curve of every point of a.

    Parameters
    ----------
    model : ProjectionModel
    pose_a, pose_b : Pose
    points_a : array_like, shape (N, 2)
        Pixels of view a.
    points_b : array_like, shape (M, 2)
        Candidate pixels of view b.
    depth_range : (near, far) or array_like (N, 2), optional
        Distances along the beam from the source where the casting lies, mm; the curve ends
        there (distances are to the nearest point of that arc). Default: the whole beam.
    refine_below : float
        Pairs whose first-order distance is below this (px) are refined to the exact distance
        (see ``tol``); the others keep the first-order value. Must exceed any matching
        tolerance the result is compared with. Measured on C0001's system, the first-order
        value exceeds the exact one by at most 0.9 % below 10 px (it can only be smaller
        where the depth range clips the curve), so the default makes every distance under
        10 px exact.
    tol : float
        Stop when the foot point moves less than this, px; the distance is then exact to
        about ``1e-3 * tol`` px (the iteration converges linearly at a rate of ~1e-3).
    max_iter : int
        Gauss-Newton iterations at most.

    Returns
    -------
    ndarray, shape (N, M)
        Distances in pixels; ``inf`` where point a has no epipolar curve in view b.

    Examples
    --------
    >>> from epiray import HyperbolicModel, Pose
    >>> model = HyperbolicModel.c0001()
    >>> a = Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, 0.0)
    >>> b = Pose.from_manipulator(1.27, 88.0, 510.0, 0.032, 0.0, 0.087)
    >>> x_b = model.project([[-40.0, 10.0, -15.0]], b)
    >>> x_a = model.project([[-40.0, 10.0, -15.0]], a)
    >>> float(epipolar_distances(model, a, b, x_a, x_b)[0, 0]) < 1e-6
    True
    """
    points_b = as_points(points_b, 2, "points_b")
    lines = ideal_epipolar_lines(model, pose_a, pose_b, points_a, depth_range)
    normal = lines.normal
    ideal_b = model.pixels_to_ideal(points_b)
    jac_b = model.ideal_jacobian(ideal_b)
    jinv_t = np.linalg.inv(jac_b).transpose(0, 2, 1)  # (M, 2, 2)

    # First order for all pairs: |n . xi_b - c| / |J^-T n|, squared so that both the
    # numerator and |J^-T n|^2 = n^T (J^-1 J^-T) n are three broadcast products each. In
    # float32: it only has to pick the pairs to refine (exact values come from the
    # refinement), and halving the memory traffic is what makes it fast. Broadcasting beats
    # BLAS here: with an inner dimension of 3 the products are memory-bound.
    line = np.concatenate([normal, -np.sum(normal * lines.p0, axis=1, keepdims=True)], axis=1)
    metric = np.stack([jinv_t[:, 0, 0] ** 2 + jinv_t[:, 1, 0] ** 2,
                       2 * (jinv_t[:, 0, 0] * jinv_t[:, 0, 1] + jinv_t[:, 1, 0] * jinv_t[:, 1, 1]),
                       jinv_t[:, 0, 1] ** 2 + jinv_t[:, 1, 1] ** 2])  # (3, M)
    weights = np.stack([normal[:, 0] ** 2, normal[:, 0] * normal[:, 1], normal[:, 1] ** 2], 1)
    line, weights = line.astype(np.float32), weights.astype(np.float32)
    ideal32, metric = ideal_b.T.astype(np.float32), metric.astype(np.float32)
    squared = line[:, 0:1] * ideal32[0]
    squared += line[:, 1:2] * ideal32[1]
    squared += line[:, 2:3]
    squared *= squared
    norm = weights[:, 0:1] * metric[0]
    norm += weights[:, 1:2] * metric[1]
    norm += weights[:, 2:3] * metric[2]
    squared /= norm
    squared[np.isnan(lines.t_lo)] = np.inf
    rows, cols = np.nonzero(squared < refine_below ** 2)
    distances = np.sqrt(squared, out=squared).astype(np.float64)
    if rows.size:
        distances[rows, cols] = _refine(model, lines, rows, cols, points_b, ideal_b, jac_b,
                                        tol, max_iter)
    return distances


def _refine(model, lines: IdealLines, rows, cols, points_b, ideal_b, jac_b, tol, max_iter):
    """Exact distances of pairs (rows[k], cols[k]) by Gauss-Newton along the ideal line."""
    p0, u = lines.p0[rows], lines.u[rows]
    lo, hi = lines.t_lo[rows], lines.t_hi[rows]
    # Keep off the domain boundary, where the distortion map diverges.
    span = np.where(np.isfinite(hi - lo), hi - lo, 0.0)
    lo, hi = lo + 1e-9 * span, hi - 1e-9 * span
    target = points_b[cols]
    # Start at the foot point in the pixel metric of the candidate's Jacobian.
    jac = jac_b[cols]
    a = _apply(jac, u)
    b = _apply(jac, p0 - ideal_b[cols])
    t = np.clip(-np.sum(a * b, axis=1) / np.sum(a * a, axis=1), lo, hi)
    active = np.arange(rows.size)
    for _ in range(max_iter):
        ideal = p0[active] + t[active, None] * u[active]
        residual = model.ideal_to_pixels(ideal) - target[active]
        tangent = _apply(model.ideal_jacobian(ideal), u[active])
        step = -np.sum(tangent * residual, axis=1) / np.sum(tangent * tangent, axis=1)
        new_t = np.clip(t[active] + step, lo[active], hi[active])
        moved = np.abs(new_t - t[active]) * np.hypot(tangent[:, 0], tangent[:, 1])
        t[active] = new_t
        active = active[~(moved < tol)]
        if active.size == 0:
            break
    pixels = model.ideal_to_pixels(p0 + t[:, None] * u)
    return np.hypot(pixels[:, 0] - target[:, 0], pixels[:, 1] - target[:, 1])


def _apply(matrices: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Batched 2x2 matrix times vector, (K, 2, 2) x (K, 2) -> (K, 2)."""
    return np.stack([matrices[:, 0, 0] * vectors[:, 0] + matrices[:, 0, 1] * vectors[:, 1],
                     matrices[:, 1, 0] * vectors[:, 0] + matrices[:, 1, 1] * vectors[:, 1]],
                    axis=1)
