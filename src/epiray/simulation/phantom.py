"""Phantoms: solids that report the path length of any set of rays through their material.

A phantom lives in its own (casting) coordinates, mm; a view's :class:`~epiray.geometry.Pose`
places it in front of the source. ``path_lengths(origin, directions)`` is exact (analytic
intersections of convex pieces) and vectorised over the rays.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from ..geometry.arrays import as_points
from . import rays
from .physics import ALUMINIUM, Material


def check_rays(origin, directions) -> tuple[np.ndarray, np.ndarray]:
    """Validate a common origin (3,) and unit directions (N, 3); returns float64 copies."""
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise ValueError(f"ray origin must be a finite (3,) point, got shape {np.shape(origin)}")
    d = as_points(directions, 3, "directions")
    norms2 = np.einsum("ij,ij->i", d, d)
    if not np.allclose(norms2, 1.0, atol=2e-6):
        raise ValueError("ray directions must be unit vectors")
    return o, d


class Phantom(ABC):
    """Base class: a solid of one :class:`~epiray.simulation.physics.Material`."""

    material: Material

    def path_lengths(self, origin, directions) -> np.ndarray:
        """Path length of each ray through the material.

        Parameters
        ----------
        origin : array_like, shape (3,)
            Common origin of the rays (the X-ray source), phantom coordinates, mm.
        directions : array_like, shape (N, 3)
            Unit directions.

        Returns
        -------
        ndarray, shape (N,)
            Length inside the material, mm, counting only the part in front of the origin.
        """
        return self._lengths(*check_rays(origin, directions))

    @abstractmethod
    def _lengths(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """:meth:`path_lengths` on validated rays (origin (3,), unit directions (N, 3))."""

    @abstractmethod
    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm inside the material."""

    @property
    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(low (3,), high (3,))``, mm."""

    def corners(self) -> np.ndarray:
        """The 8 corners of :attr:`bounds`, shape (8, 3)."""
        low, high = self.bounds
        grid = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
        return low + grid * (high - low)


@dataclass(frozen=True)
class HolePlate(Phantom):
    """A calibration plate: a rectangular metal plate with through holes on a regular grid.

    Plate coordinates: the plate is centred at the origin, its faces are the planes
    ``z = -thickness/2`` and ``z = +thickness/2``, the holes are cylinders parallel to z.
    Hole ``(i, j)`` (row i along y, column j along x, both from 0) is centred at
    ``x = (j - (cols - 1) / 2) * pitch``, ``y = (i - (rows - 1) / 2) * pitch``; the plate
    extends ``margin_mm`` beyond the outer hole centres (default: one pitch).

    Parameters
    ----------
    pitch_mm : float
        Centre distance of neighbouring holes, mm.
    hole_diameter_mm : float
        Hole diameter, mm (< pitch).
    thickness_mm : float
        Plate thickness, mm.
    rows, cols : int
        Number of holes along y and x.
    material : Material
        Plate material (aluminium by default).
    margin_mm : float, optional
        Plate border beyond the outer hole centres, mm (>= hole radius); default ``pitch_mm``.

    Examples
    --------
    >>> plate = HolePlate(10.0, 4.0, 5.0, 3, 3)
    >>> o = np.array([0.0, 0.0, -100.0])
    >>> plate.path_lengths(o, [[0.0, 0.0, 1.0]]).tolist()  # through the centre hole
    [0.0]
    >>> d = np.array([[5.0, 0.0, 100.0]]) / np.hypot(5.0, 100.0)  # between two holes
    >>> plate.path_lengths(o, d).round(4).tolist()
    [5.0062]
    """

    pitch_mm: float
    hole_diameter_mm: float
    thickness_mm: float
    rows: int
    cols: int
    material: Material = field(default=ALUMINIUM)
    margin_mm: float | None = None

    def __post_init__(self):
        for name in ("pitch_mm", "hole_diameter_mm", "thickness_mm"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"HolePlate: {name} must be > 0, got {value}")
        if self.hole_diameter_mm >= self.pitch_mm:
            raise ValueError(f"HolePlate: hole diameter {self.hole_diameter_mm} mm must be "
                             f"smaller than the pitch {self.pitch_mm} mm")
        if int(self.rows) != self.rows or int(self.cols) != self.cols or min(
                self.rows, self.cols) < 1:
            raise ValueError(f"HolePlate: rows and cols must be integers >= 1, "
                             f"got {self.rows} x {self.cols}")
        margin = self.pitch_mm if self.margin_mm is None else self.margin_mm
        if margin < self.hole_diameter_mm / 2:
            raise ValueError(f"HolePlate: margin {margin} mm is smaller than the hole radius")
        object.__setattr__(self, "margin_mm", float(margin))

    @property
    def radius(self) -> float:
        """Hole radius, mm."""
        return self.hole_diameter_mm / 2

    @property
    def half_size(self) -> np.ndarray:
        """Half extents of the plate ``(x, y, z)``, mm."""
        return np.array([(self.cols - 1) / 2 * self.pitch_mm + self.margin_mm,
                         (self.rows - 1) / 2 * self.pitch_mm + self.margin_mm,
                         self.thickness_mm / 2])

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        h = self.half_size
        return -h, h.copy()

    def hole_centres(self) -> np.ndarray:
        """Centres of the holes on the mid-plane z = 0, row-major (i, j), shape (rows*cols, 3).

        Examples
        --------
        >>> HolePlate(10.0, 4.0, 5.0, 2, 3).hole_centres()[:, :2].tolist()
        [[-10.0, -5.0], [0.0, -5.0], [10.0, -5.0], [-10.0, 5.0], [0.0, 5.0], [10.0, 5.0]]
        """
        j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x = (j.ravel() - (self.cols - 1) / 2) * self.pitch_mm
        y = (i.ravel() - (self.rows - 1) / 2) * self.pitch_mm
        return np.column_stack([x, y, np.zeros_like(x)])

    def _lattice_index(self, value: np.ndarray, count: int) -> np.ndarray:
        return value / self.pitch_mm + (count - 1) / 2

    def _lengths(self, o, d) -> np.ndarray:
        low, high = self.bounds
        t_in, t_out = rays.box(o, d, low, high)
        total = rays.interval_length(t_in, t_out)
        hit = total > 0
        if not hit.any():
            return total
        o_hit, d_hit = o, d[hit]
        t0 = np.maximum(t_in[hit], 0.0)
        t1 = t_out[hit]
        # the ray's segment inside the plate, in lattice units; only holes whose centre is
        # within a radius of its bounding box can be cut, a few lattice cells per ray
        p0 = o_hit[:2] + t0[:, None] * d_hit[:, :2]
        p1 = o_hit[:2] + t1[:, None] * d_hit[:, :2]
        reach = self.radius / self.pitch_mm
        jx0 = np.ceil(self._lattice_index(np.minimum(p0[:, 0], p1[:, 0]), self.cols) - reach)
        jx1 = np.floor(self._lattice_index(np.maximum(p0[:, 0], p1[:, 0]), self.cols) + reach)
        iy0 = np.ceil(self._lattice_index(np.minimum(p0[:, 1], p1[:, 1]), self.rows) - reach)
        iy1 = np.floor(self._lattice_index(np.maximum(p0[:, 1], p1[:, 1]), self.rows) + reach)
        nx = int(np.max(jx1 - jx0, initial=-1)) + 1
        ny = int(np.max(iy1 - iy0, initial=-1)) + 1
        holes = np.zeros(len(t0))
        for dj in range(max(nx, 0)):  # a handful of cell offsets, each vectorised over rays
            j = jx0 + dj
            for di in range(max(ny, 0)):
                i = iy0 + di
                valid = (j <= jx1) & (i <= iy1) & (j >= 0) & (j < self.cols) & (i >= 0) & (
                    i < self.rows)
                if not valid.any():
                    continue
                cx = (j[valid] - (self.cols - 1) / 2) * self.pitch_mm
                cy = (i[valid] - (self.rows - 1) / 2) * self.pitch_mm
                c_in, c_out = rays.cylinder_z(o_hit, d_hit[valid], cx, cy, self.radius)
                holes[valid] += rays.interval_length(np.maximum(c_in, t0[valid]),
                                                     np.minimum(c_out, t1[valid]))
        total[hit] = np.maximum(total[hit] - holes, 0.0)
        return total

    def contains(self, points) -> np.ndarray:
        p = as_points(points, 3)
        low, high = self.bounds
        inside = ((p >= low) & (p <= high)).all(axis=1)
        jx = np.rint(self._lattice_index(p[:, 0], self.cols))
        iy = np.rint(self._lattice_index(p[:, 1], self.rows))
        jx = np.clip(jx, 0, self.cols - 1)
        iy = np.clip(iy, 0, self.rows - 1)
        cx = (jx - (self.cols - 1) / 2) * self.pitch_mm
        cy = (iy - (self.rows - 1) / 2) * self.pitch_mm
        in_hole = (p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2 < self.radius ** 2
        return inside & ~in_hole


@dataclass(frozen=True)
class Block(Phantom):
    """A rectangular block centred at the origin, edges along the axes.

    Parameters
    ----------
    size_mm : tuple of float
        Edge lengths ``(x, y, z)``, mm.
    material : Material

    Examples
    --------
    >>> Block((10.0, 10.0, 4.0)).path_lengths([0.0, 0.0, -50.0], [[0.0, 0.0, 1.0]]).tolist()
    [4.0]
    """

    size_mm: tuple[float, float, float]
    material: Material = field(default=ALUMINIUM)

    def __post_init__(self):
        size = np.asarray(self.size_mm, dtype=np.float64).reshape(-1)
        if size.shape != (3,) or not (np.isfinite(size).all() and (size > 0).all()):
            raise ValueError(f"Block: size_mm must be three lengths > 0, got {self.size_mm}")
        object.__setattr__(self, "size_mm", tuple(size.tolist()))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        h = np.asarray(self.size_mm) / 2
        return -h, h

    def _lengths(self, o, d) -> np.ndarray:
        return rays.interval_length(*rays.box(o, d, *self.bounds))

    def contains(self, points) -> np.ndarray:
        p = as_points(points, 3)
        low, high = self.bounds
        return ((p > low) & (p < high)).all(axis=1)
