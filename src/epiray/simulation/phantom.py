"""Phantoms: solids that report the path length of any set of rays through their material.

The base class and a plain block; the hole plate is in :mod:`.plate`, dust and assemblies of
several materials in :mod:`.dust`.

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
    """Validate a common origin (3,) and unit directions (N, 3), as float64 arrays (views of
    the inputs where they are float64 already, copies otherwise).

    Parameters
    ----------
    origin : array_like, shape (3,)
        Common origin of the rays, mm.
    directions : array_like, shape (N, 3) or (3,)
        Unit directions.

    Returns
    -------
    origin : ndarray, shape (3,)
    directions : ndarray, shape (N, 3)

    Raises
    ------
    ValueError
        When the origin is not a finite (3,) point, or the directions are not finite unit
        vectors of shape (N, 3).
    """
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

    def material_lengths(self, origin, directions) -> list[tuple[Material, np.ndarray]]:
        """Path length of each ray through each material of the phantom.

        Parameters
        ----------
        origin : array_like, shape (3,)
            Common origin of the rays, phantom coordinates, mm.
        directions : array_like, shape (N, 3)
            Unit directions.

        Returns
        -------
        list of (Material, ndarray of shape (N,))
            One entry per distinct material, mm; a phantom of one material returns
            ``[(self.material, self.path_lengths(origin, directions))]``.

        Examples
        --------
        >>> [(m.name, L.tolist()) for m, L in Block((2.0, 2.0, 3.0)).material_lengths(
        ...     [0.0, 0.0, -9.0], [[0.0, 0.0, 1.0]])]
        [('aluminium', [3.0])]
        """
        return self._material_lengths(*check_rays(origin, directions))

    def _material_lengths(self, o: np.ndarray, d: np.ndarray) -> list[tuple[Material,
                                                                          np.ndarray]]:
        return [(self.material, self._lengths(o, d))]

    @abstractmethod
    def _lengths(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """:meth:`path_lengths` on validated rays (origin (3,), unit directions (N, 3))."""

    @abstractmethod
    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm inside the material.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Phantom coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)
        """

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
        """Axis-aligned bounding box ``(low (3,), high (3,))``, mm: ``-/+ size_mm / 2``."""
        h = np.asarray(self.size_mm) / 2
        return -h, h

    def _lengths(self, o, d) -> np.ndarray:
        return rays.interval_length(*rays.box(o, d, *self.bounds))

    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm strictly inside the block (faces excluded).

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Block coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)

        Raises
        ------
        ValueError
            When ``points`` is not of shape (N, 3) or (3,), or holds NaN or infinite values.
        """
        p = as_points(points, 3)
        low, high = self.bounds
        return ((p > low) & (p < high)).all(axis=1)
