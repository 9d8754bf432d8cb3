"""Array checks and homogeneous-coordinate helpers shared by the geometry modules."""

from __future__ import annotations

import numpy as np


def as_points(points, dim: int, name: str = "points", allow_nan: bool = False) -> np.ndarray:
    """Return ``points`` as a float64 array of shape ``(N, dim)``.

    A single point of shape ``(dim,)`` is accepted and returned as ``(1, dim)``.

    Parameters
    ----------
    points : array_like, shape (N, dim) or (dim,)
        Input coordinates.
    dim : int
        Expected number of coordinates per point (2 for pixels, 3 for mm).
    name : str
        Name used in error messages.
    allow_nan : bool
        If False (default) non-finite values raise ``ValueError``.

    Returns
    -------
    ndarray, shape (N, dim)

    Examples
    --------
    >>> as_points([1.0, 2.0], 2).shape
    (1, 2)
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}) or ({dim},), got {np.shape(points)}")
    if not allow_nan and not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=1).sum())
        raise ValueError(f"{name} contains {bad} point(s) with NaN or infinite coordinates")
    return arr


def rotate(vectors: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``vectors @ matrix`` for (N, 3) @ (3, k), column by column, shape (N, k).

    A product this thin is memory-bound; through a multi-threaded BLAS on a busy 2-core
    machine it was measured 8x slower (0.22 s against 0.03 s for 439k vectors) than done
    directly, because the threads contend for the cores.

    Parameters
    ----------
    vectors : ndarray, shape (N, 3)
        Row vectors, any unit.
    matrix : ndarray, shape (3, k)
        Right-hand factor; ``R.T`` rotates the rows by a rotation ``R``.

    Returns
    -------
    ndarray, shape (N, k)
        In the unit of ``vectors``.

    Examples
    --------
    >>> rotate(np.array([[1.0, 2.0, 3.0]]), np.eye(3)).tolist()
    [[1.0, 2.0, 3.0]]
    """
    return np.stack([vectors[:, 0] * matrix[0, k] + vectors[:, 1] * matrix[1, k] +
                     vectors[:, 2] * matrix[2, k] for k in range(matrix.shape[1])], axis=1)


def to_homogeneous(points: np.ndarray) -> np.ndarray:
    """Append a column of ones: ``(N, d)`` -> ``(N, d + 1)``.

    Parameters
    ----------
    points : array_like, shape (N, d)
        Cartesian coordinates, any unit (any leading shape: ones go along the last axis).

    Returns
    -------
    ndarray, shape (N, d + 1)
        Float64, last coordinate 1.

    Examples
    --------
    >>> to_homogeneous(np.zeros((2, 2))).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    points = np.asarray(points, dtype=np.float64)
    return np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1)


def from_homogeneous(points: np.ndarray) -> np.ndarray:
    """Divide by the last coordinate: ``(N, d + 1)`` -> ``(N, d)``.

    Points at infinity (last coordinate 0) give ``inf``/NaN.

    Parameters
    ----------
    points : array_like, shape (N, d + 1)
        Homogeneous coordinates (any leading shape: the last axis is divided).

    Returns
    -------
    ndarray, shape (N, d)
        Float64 Cartesian coordinates.

    Examples
    --------
    >>> from_homogeneous(np.array([[2.0, 4.0, 2.0]])).tolist()
    [[1.0, 2.0]]
    """
    points = np.asarray(points, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return points[..., :-1] / points[..., -1:]


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]x`` of a 3-vector, so that ``skew(a) @ b == cross(a, b)``.

    Parameters
    ----------
    v : array_like, 3 values
        The vector, any shape with 3 elements.

    Returns
    -------
    ndarray, shape (3, 3)
        Antisymmetric.

    Raises
    ------
    ValueError
        When ``v`` does not have 3 elements.

    Examples
    --------
    >>> skew(np.array([1.0, 2.0, 3.0])) @ np.array([0.0, 0.0, 1.0])
    array([ 2., -1.,  0.])
    """
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
