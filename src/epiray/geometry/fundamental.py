"""Epipolar geometry of linear cameras: fundamental matrix, epipolar lines, distances."""

from __future__ import annotations

import numpy as np

from .arrays import as_points, skew, to_homogeneous


def _as_projection(matrix, name: str) -> np.ndarray:
    p = np.asarray(matrix, dtype=np.float64)
    if p.shape != (3, 4) or not np.isfinite(p).all():
        raise ValueError(f"{name} must be a finite (3, 4) projection matrix, got {p.shape}")
    return p


def camera_centre(projection) -> np.ndarray:
    """The centre of a finite camera: the null vector of ``P``, homogeneous, shape (4,).

    Parameters
    ----------
    projection : array_like, shape (3, 4)
        Projection matrix ``P``.

    Returns
    -------
    ndarray, shape (4,)
        Scaled to a last coordinate of 1; left at unit norm when that coordinate is (close
        to) 0, a camera at infinity.

    Raises
    ------
    ValueError
        When ``projection`` is not a finite (3, 4) array.
    """
    p = _as_projection(projection, "projection")
    centre = np.linalg.svd(p)[2][-1]
    return centre / centre[-1] if abs(centre[-1]) > 1e-12 * np.abs(centre).max() else centre


def fundamental_matrix(projection_a, projection_b) -> np.ndarray:
    """The fundamental matrix ``F = [e_b]x P_b P_a^+`` of two linear views.

    ``x_b^T F x_a = 0`` for corresponding homogeneous pixels. ``F`` is scaled to unit
    Frobenius norm.

    Parameters
    ----------
    projection_a, projection_b : array_like, shape (3, 4)
        Projection matrices of views a and b.

    Returns
    -------
    ndarray, shape (3, 3)

    Examples
    --------
    >>> pa = np.hstack([np.eye(3), np.zeros((3, 1))])
    >>> pb = np.hstack([np.eye(3), [[-1.0], [0.0], [0.0]]])
    >>> f = fundamental_matrix(pa, pb)
    >>> float(abs(np.array([0.5, 0.2, 1.0]) @ f @ np.array([1.5, 0.2, 1.0]))) < 1e-12
    True
    """
    pa = _as_projection(projection_a, "projection_a")
    pb = _as_projection(projection_b, "projection_b")
    epipole_b = pb @ camera_centre(pa)
    f = skew(epipole_b) @ pb @ np.linalg.pinv(pa)
    return f / np.linalg.norm(f)


def epipolar_lines(fundamental, points, which: int = 1) -> np.ndarray:
    """Epipolar lines of points, normalised so that ``a² + b² = 1``.

    Same convention as ``cv2.computeCorrespondEpilines``: with ``which=1`` the points are in
    view a and the lines ``F x`` in view b; with ``which=2`` the reverse (``F^T x``).

    Parameters
    ----------
    fundamental : array_like, shape (3, 3)
    points : array_like, shape (N, 2)
        Pixels.
    which : {1, 2}

    Returns
    -------
    ndarray, shape (N, 3)
        Lines ``(a, b, c)`` with ``a x + b y + c = 0``.

    Examples
    --------
    >>> epipolar_lines(np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0.0]]), [[3.0, 2.0]]).tolist()
    [[0.0, -1.0, 2.0]]
    """
    f = np.asarray(fundamental, dtype=np.float64)
    if f.shape != (3, 3):
        raise ValueError(f"fundamental must be (3, 3), got {f.shape}")
    if which not in (1, 2):
        raise ValueError(f"which must be 1 or 2, got {which}")
    x = to_homogeneous(as_points(points, 2))
    lines = x @ (f.T if which == 1 else f)
    return lines / np.hypot(lines[:, 0], lines[:, 1])[:, None]


def point_line_distances(lines, points) -> np.ndarray:
    """Unsigned distances of every point to every line, shape (N, M), pixels.

    Parameters
    ----------
    lines : array_like, shape (N, 3)
        Lines ``(a, b, c)``, any scale.
    points : array_like, shape (M, 2)

    Returns
    -------
    ndarray, shape (N, M)
        In the unit of the points' coordinates (pixels).

    Examples
    --------
    >>> point_line_distances([[0.0, 1.0, -2.0]], [[5.0, 5.0], [0.0, 2.0]]).tolist()
    [[3.0, 0.0]]
    """
    lines = np.asarray(lines, dtype=np.float64).reshape(-1, 3)
    lines = lines / np.hypot(lines[:, 0], lines[:, 1])[:, None]
    return np.abs(lines @ to_homogeneous(as_points(points, 2)).T)
