"""Grid indices of detected holes, found without knowing the distortion.

The lattice is grown from the most central hole in waves: every newly indexed hole predicts
its neighbours from its own, locally measured lattice steps (one step, diagonal, and two
steps to jump over a missing hole); the nearest detection within a third of a step is taken.
Because each step is measured where it is taken, the slowly varying distortion of the image
intensifier never has to be known. A check of the lattice's local straightness (second
differences) then removes the few wrong assignments.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

UNINDEXED = np.iinfo(np.int64).min

# Offsets tried from every indexed hole: 4 axial, 4 diagonal, 4 double axial steps.
_OFFSETS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1],
                     [2, 0], [-2, 0], [0, 2], [0, -2]])


def _initial_steps(centroids: np.ndarray, tree: cKDTree, start: int,
                   strict: bool = False) -> np.ndarray:
    """The two lattice steps at the start hole, columns of a (2, 2) matrix, px.

    ``strict`` also asks for at least 3 neighbours at about the same distance (a hole
    inside the grid, not a dust speck beside it).
    """
    dist, idx = tree.query(centroids[start], k=min(9, len(centroids)))
    vectors = centroids[idx[1:]] - centroids[start]
    lengths = dist[1:]
    spacing = lengths[0]
    near = vectors[lengths < 1.3 * spacing]
    if len(near) < (3 if strict else 2):
        raise ValueError("the holes do not form a grid (the central hole has < 2 neighbours)")
    u = near[0]
    cosines = np.abs(near @ u) / (np.linalg.norm(near, axis=1) * np.linalg.norm(u))
    v = near[int(np.argmin(cosines))]
    if cosines.min() > 0.5:
        raise ValueError("the holes do not form a square grid (no perpendicular neighbour)")
    if u[0] * v[1] - u[1] * v[0] < 0:  # keep the growth frame right-handed in the image
        v = -v
    if strict:  # a speck in the middle of a cell has 4 "neighbours" too, but no diagonals
        diagonals = centroids[start] + np.array([u + v, u - v, v - u, -u - v])
        dist, _ = tree.query(diagonals)
        if (dist < 0.3 * np.linalg.norm(u)).sum() < 2:
            raise ValueError("the holes do not form a square grid (no diagonal neighbours)")
    return np.column_stack([u, v])


def grow_grid(centroids, *, tolerance: float = 0.3,
              start: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integer grid indices of detected holes, relative to a start hole.

    Parameters
    ----------
    centroids : array_like, shape (N, 2)
        Hole centres, px.
    tolerance : float
        Largest accepted distance between a predicted and a detected hole, as a fraction of
        the local lattice step.
    start : int, optional
        Index of the start hole; by default the one nearest the centroid of all holes.

    Returns
    -------
    ij : ndarray of int64, shape (N, 2)
        ``(i, j)`` per hole in the growth frame (origin at the start hole, +i along the
        shorter initial step); :data:`UNINDEXED` for holes off the lattice (dust, noise).
    steps : ndarray, shape (2, 2)
        The image steps of +i and +j at the start hole (columns), px.

    Examples
    --------
    >>> gi, gj = np.meshgrid(np.arange(5), np.arange(4))
    >>> pts = np.column_stack([20.0 * gi.ravel() + 3, 21.0 * gj.ravel() + 5])
    >>> ij, steps = grow_grid(np.vstack([pts, [[13.0, 15.0]]]))
    >>> int((ij[:, 0] == UNINDEXED).sum())
    1
    """
    centroids = np.asarray(centroids, dtype=np.float64)
    n = len(centroids)
    if n < 4:
        raise ValueError(f"too few holes to index a grid: {n}")
    tree = cKDTree(centroids)
    if start is None:  # the most central hole whose neighbourhood looks like a square grid
        order = np.argsort(np.linalg.norm(centroids - np.median(centroids, axis=0), axis=1))
        error = None
        for candidate in order[:25]:
            try:
                first = _initial_steps(centroids, tree, int(candidate), strict=True)
                start = int(candidate)
                break
            except ValueError as err:
                error = err
        else:
            raise error
    else:
        first = _initial_steps(centroids, tree, start)
    ij = np.full((n, 2), UNINDEXED, dtype=np.int64)
    steps = np.zeros((n, 2, 2))
    ij[start] = 0
    steps[start] = first
    size = 2 * n + 5  # occupancy table over index space, origin in the middle
    table = np.full((size, size), -1, dtype=np.int64)
    table[n + 2, n + 2] = start
    frontier = np.array([start])
    while frontier.size:
        src = np.repeat(frontier, len(_OFFSETS))
        off = np.tile(_OFFSETS, (len(frontier), 1))
        target = ij[src] + off
        inside = (np.abs(target) <= n).all(axis=1)
        src, off, target = src[inside], off[inside], target[inside]
        free = table[target[:, 0] + n + 2, target[:, 1] + n + 2] < 0
        src, off, target = src[free], off[free], target[free]
        step = np.einsum("kab,kb->ka", steps[src], off)
        predicted = centroids[src] + step
        dist, hit = tree.query(predicted)
        # Tolerance relative to one lattice step, whatever the offset's length.
        error = dist / np.linalg.norm(steps[src], axis=1).min(axis=1)
        ok = (error < tolerance) & (ij[hit, 0] == UNINDEXED)
        src, off, target, hit, error = src[ok], off[ok], target[ok], hit[ok], error[ok]
        # Resolve conflicts: the best prediction wins, per detection and per target index.
        order = np.argsort(error, kind="stable")
        src, off, target, hit = src[order], off[order], target[order], hit[order]
        _, first_hit = np.unique(hit, return_index=True)
        keep = np.zeros(len(hit), bool)
        keep[first_hit] = True
        key = target[:, 0] * (4 * n + 11) + target[:, 1]
        _, first_key = np.unique(key, return_index=True)
        keep2 = np.zeros(len(hit), bool)
        keep2[first_key] = True
        keep &= keep2
        src, off, target, hit = src[keep], off[keep], target[keep], hit[keep]
        ij[hit] = target
        table[target[:, 0] + n + 2, target[:, 1] + n + 2] = hit
        # The new hole's steps: the one just measured replaces its axis, the other is inherited.
        new_steps = steps[src].copy()
        measured = (centroids[hit] - centroids[src])
        axial = (off != 0).sum(axis=1) == 1
        axis = np.argmax(off != 0, axis=1)
        length = off[np.arange(len(off)), axis]
        rows = np.nonzero(axial)[0]
        new_steps[rows, :, axis[rows]] = measured[rows] / length[rows, None]
        steps[hit] = new_steps
        frontier = hit
    return _reject_outliers(centroids, ij), steps[start]


def _reject_outliers(centroids: np.ndarray, ij: np.ndarray) -> np.ndarray:
    """Un-index holes that bend the lattice: a large second difference along i or j.

    The distortion is smooth, so ``p(i-1) - 2 p(i) + p(i+1)`` is a small fraction of a step
    for correct indices; a wrong hole makes it large at itself and half as large at its
    neighbours, so the threshold sits between the two.
    """
    ok = ij[:, 0] != UNINDEXED
    if ok.sum() < 9:
        return ij
    lo = ij[ok].min(axis=0)
    shape = tuple(ij[ok].max(axis=0) - lo + 3)
    table = np.full(shape, -1, dtype=np.int64)
    pos = ij[ok] - lo + 1
    table[pos[:, 0], pos[:, 1]] = np.nonzero(ok)[0]
    worst = np.zeros(len(centroids))
    spacing = []
    for axis in (np.array([1, 0]), np.array([0, 1])):
        a, b = pos - axis, pos + axis
        ia, ib = table[a[:, 0], a[:, 1]], table[b[:, 0], b[:, 1]]
        both = (ia >= 0) & (ib >= 0)
        idx = np.nonzero(ok)[0][both]
        second = centroids[ia[both]] + centroids[ib[both]] - 2 * centroids[idx]
        step = np.linalg.norm(centroids[ib[both]] - centroids[ia[both]], axis=1) / 2
        worst[idx] = np.maximum(worst[idx], np.linalg.norm(second, axis=1) / step)
        spacing.append(step)
    bad = ok & (worst > 0.25)
    ij[bad] = UNINDEXED
    return ij
