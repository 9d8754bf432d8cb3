"""Analytic ray / convex-solid intersections, vectorised over rays.

Every function takes a common ray origin ``o`` (3,) and unit directions ``d`` (N, 3) and returns
the parameter interval ``(t_in, t_out)`` (each (N,), mm along the ray) where the ray is inside
the solid; ``t_in >= t_out`` means no intersection. Intervals of convex solids intersect by
``max`` of entries and ``min`` of exits, which is how phantoms build exact path lengths out of
slabs, cylinders, boxes and ellipsoids.
"""

from __future__ import annotations

import numpy as np

from ..geometry.arrays import rotate

Interval = tuple[np.ndarray, np.ndarray]


def dot(d: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``d @ v`` for (N, 3) @ (3,), without BLAS (see :func:`epiray.geometry.arrays.rotate`).

    Parameters
    ----------
    d : ndarray, shape (N, 3)
    v : ndarray, shape (3,)

    Returns
    -------
    ndarray, shape (N,)
    """
    return d[:, 0] * v[0] + d[:, 1] * v[1] + d[:, 2] * v[2]


def interval_length(t_in: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Length ``max(0, t_out - max(t_in, 0))`` of an interval, clipped to the ray's front half.

    Parameters
    ----------
    t_in, t_out : ndarray, shape (N,)
        Entry and exit along each ray, mm.

    Returns
    -------
    ndarray, shape (N,)
        Length inside the solid in front of the origin, mm (>= 0).

    Examples
    --------
    >>> interval_length(np.array([-1.0, 2.0]), np.array([3.0, 1.0])).tolist()
    [3.0, 0.0]
    """
    return np.maximum(t_out - np.maximum(t_in, 0.0), 0.0)


def intersect(*intervals: Interval) -> Interval:
    """Intersection of intervals (of convex solids): ``(max t_in, min t_out)``."""
    t_in = intervals[0][0]
    t_out = intervals[0][1]
    for a, b in intervals[1:]:
        t_in = np.maximum(t_in, a)
        t_out = np.minimum(t_out, b)
    return t_in, t_out


def slab(o: np.ndarray, d: np.ndarray, axis: int, low: float, high: float) -> Interval:
    """Interval inside the slab ``low <= p[axis] <= high``.

    Rays parallel to the slab get (-inf, inf) inside it and an empty interval outside it.

    Parameters
    ----------
    o, d : ndarray
        Ray origin (3,) and unit directions (N, 3), mm.
    axis : {0, 1, 2}
        The coordinate bounded by the slab.
    low, high : float
        The slab's faces along ``axis``, mm.

    Returns
    -------
    t_in, t_out : ndarray, shape (N,)
        Entry and exit along each ray, mm.

    Examples
    --------
    >>> t_in, t_out = slab(np.zeros(3), np.array([[0.0, 0.0, 1.0]]), 2, 1.0, 3.0)
    >>> (t_in.tolist(), t_out.tolist())
    ([1.0], [3.0])
    """
    dz = d[:, axis]
    oz = o[axis]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / dz
        a = (low - oz) * inv
        b = (high - oz) * inv
    t_in = np.minimum(a, b)
    t_out = np.maximum(a, b)
    parallel = dz == 0
    if parallel.any():
        inside = low <= oz <= high
        t_in[parallel] = -np.inf if inside else np.inf
        t_out[parallel] = np.inf if inside else -np.inf
    return t_in, t_out


def box(o: np.ndarray, d: np.ndarray, low, high) -> Interval:
    """Interval inside the axis-aligned box ``low <= p <= high`` (each (3,), mm).

    Parameters
    ----------
    o, d : ndarray
        Ray origin (3,) and unit directions (N, 3), mm.
    low, high : array_like, shape (3,)
        Opposite corners of the box, mm.

    Returns
    -------
    t_in, t_out : ndarray, shape (N,)
        Entry and exit along each ray, mm.
    """
    return intersect(*(slab(o, d, k, low[k], high[k]) for k in range(3)))


def cylinder_z(o: np.ndarray, d: np.ndarray, cx, cy, radius: float) -> Interval:
    """Interval inside the infinite cylinder ``(x - cx)² + (y - cy)² <= r²`` (axis along z).

    ``cx`` and ``cy`` may be scalars or arrays of shape (N,) (a different axis per ray).

    Parameters
    ----------
    o, d : ndarray
        Ray origin (3,) and unit directions (N, 3), mm.
    cx, cy : float or ndarray, shape (N,)
        The axis' x and y, mm.
    radius : float or ndarray, shape (N,)
        mm.

    Returns
    -------
    t_in, t_out : ndarray, shape (N,)
        Entry and exit along each ray, mm; (-inf, inf) or empty for rays parallel to the axis.

    Examples
    --------
    >>> o = np.array([-10.0, 0.0, 0.0])
    >>> t_in, t_out = cylinder_z(o, np.array([[1.0, 0.0, 0.0]]), 0.0, 0.0, 2.0)
    >>> (t_in.tolist(), t_out.tolist())
    ([8.0], [12.0])
    """
    px = o[0] - cx
    py = o[1] - cy
    dx, dy = d[:, 0], d[:, 1]
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c = px * px + py * py - radius * radius
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t_in = (-b - root) / a
        t_out = (-b + root) / a
    miss = disc <= 0
    t_in = np.where(miss, np.inf, t_in)
    t_out = np.where(miss, -np.inf, t_out)
    along = a == 0  # ray parallel to the axis: inside everywhere or nowhere
    if np.any(along):
        inside = np.broadcast_to(c <= 0, along.shape)[along]
        t_in[along] = np.where(inside, -np.inf, np.inf)
        t_out[along] = np.where(inside, np.inf, -np.inf)
    return t_in, t_out


def elliptic_cylinder(o: np.ndarray, d: np.ndarray, axis: int, centre, radii) -> Interval:
    """Interval inside an infinite elliptic cylinder along coordinate ``axis``.

    The cross-section is the ellipse centred at ``centre`` (the two other coordinates, in
    increasing order) with semi-axes ``radii``.

    Parameters
    ----------
    o, d : ndarray
        Ray origin (3,) and unit directions (N, 3), mm.
    axis : {0, 1, 2}
        The coordinate the cylinder runs along.
    centre : tuple of float
        Centre of the cross-section in the two other coordinates, mm.
    radii : tuple of float
        Semi-axes along those coordinates, mm.

    Returns
    -------
    t_in, t_out : ndarray, shape (N,)
        Entry and exit along each ray, mm.

    Examples
    --------
    >>> t_in, t_out = elliptic_cylinder(np.array([0.0, -10.0, 0.0]),
    ...                                 np.array([[0.0, 1.0, 0.0]]), 0, (0.0, 0.0), (3.0, 1.0))
    >>> (t_in.round(9).tolist(), t_out.round(9).tolist())
    ([7.0], [13.0])
    """
    i, j = [k for k in range(3) if k != axis]
    scale = 1.0 / np.asarray(radii, dtype=np.float64)
    local_o = np.zeros(3)
    local_o[0] = (o[i] - centre[0]) * scale[0]
    local_o[1] = (o[j] - centre[1]) * scale[1]
    local_d = np.zeros_like(d)
    local_d[:, 0] = d[:, i] * scale[0]
    local_d[:, 1] = d[:, j] * scale[1]
    return cylinder_z(local_o, local_d, 0.0, 0.0, 1.0)


def ellipsoid(o: np.ndarray, d: np.ndarray, centre, semi_axes, rotation=None) -> Interval:
    """Interval inside an ellipsoid.

    Parameters
    ----------
    o, d : ndarray
        Ray origin (3,) and directions (N, 3).
    centre : array_like, shape (3,)
        Centre, mm.
    semi_axes : array_like, shape (3,)
        Semi-axes along the ellipsoid's own x, y, z, mm.
    rotation : ndarray, shape (3, 3), optional
        Columns are the ellipsoid's axes in the ray's frame (identity by default).

    Examples
    --------
    >>> t_in, t_out = ellipsoid(np.zeros(3), np.array([[0.0, 0.0, 1.0]]), [0, 0, 10], [1, 1, 2])
    >>> (t_in.tolist(), t_out.tolist())
    ([8.0], [12.0])
    """
    r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    scale = 1.0 / np.asarray(semi_axes, dtype=np.float64)
    # map to the unit sphere: q = diag(1/s) R^T (p - c)
    local_o = scale * (r.T @ (np.asarray(o, dtype=np.float64) - np.asarray(centre, float)))
    local_d = rotate(d, r) * scale
    a = np.einsum("ij,ij->i", local_d, local_d)
    b = dot(local_d, local_o)
    c = local_o @ local_o - 1.0
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    t_in = (-b - root) / a
    t_out = (-b + root) / a
    miss = disc <= 0
    return np.where(miss, np.inf, t_in), np.where(miss, -np.inf, t_out)


def to_local(o: np.ndarray, d: np.ndarray, rotation: np.ndarray, centre) -> tuple:
    """Express rays in a solid's local frame ``p_local = R^T (p - c)`` (columns of R = axes).

    Parameters
    ----------
    o, d : ndarray
        Ray origin (3,) and directions (N, 3), mm.
    rotation : ndarray, shape (3, 3)
        R: columns are the solid's axes in the rays' frame.
    centre : array_like, shape (3,)
        c: the solid's origin in the rays' frame, mm.

    Returns
    -------
    o_local : ndarray, shape (3,)
    d_local : ndarray, shape (N, 3)
    """
    o_local = rotation.T @ (np.asarray(o, dtype=np.float64) - np.asarray(centre, float))
    return o_local, rotate(d, rotation)
