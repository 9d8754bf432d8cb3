"""Flaws: ellipsoidal voids (gas pores) and irregular clusters of them (shrinkage) in a part.

A void subtracts its chord from the metal's path length along every beam, so it images
brighter than its surroundings. Voids must lie entirely inside the metal and must not overlap
(then the subtraction is exact); :class:`FlawedPhantom` refuses anything else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..geometry import Pose, ProjectionModel
from ..geometry.pose import manipulator_rotation
from . import rays
from .phantom import Phantom, check_rays


def _sphere_points(n: int) -> np.ndarray:
    """n nearly uniform points on the unit sphere (Fibonacci lattice), (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0 ** 0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


@dataclass(frozen=True)
class Void:
    """An ellipsoidal void.

    Parameters
    ----------
    centre : array_like, shape (3,)
        Centre in part coordinates, mm.
    size_mm : array_like, shape (3,)
        Full diameters along the void's own axes, mm (> 0).
    rotation : ndarray, shape (3, 3), optional
        Columns are the void's axes in part coordinates (identity by default).
    flaw_id : int
        The flaw this void belongs to (the voids of one shrinkage cluster share it).

    Examples
    --------
    >>> v = Void([0.0, 0.0, 0.0], [4.0, 4.0, 4.0])
    >>> v.chords(np.array([0.0, 0.0, -10.0]), np.array([[0.0, 0.0, 1.0]])).tolist()
    [4.0]
    """

    centre: np.ndarray
    size_mm: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    flaw_id: int = 0

    def __post_init__(self):
        c = np.asarray(self.centre, dtype=np.float64).reshape(-1)
        s = np.asarray(self.size_mm, dtype=np.float64).reshape(-1)
        if s.size == 1:
            s = np.repeat(s, 3)
        r = np.asarray(self.rotation, dtype=np.float64)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ValueError(f"void centre must be a finite 3-D point, got {self.centre}")
        if s.shape != (3,) or not (np.isfinite(s).all() and (s > 0).all()):
            raise ValueError(f"void size must be three diameters > 0 mm, got {self.size_mm}")
        if r.shape != (3, 3) or not np.allclose(r.T @ r, np.eye(3), atol=1e-9):
            raise ValueError("void rotation must be a (3, 3) orthonormal matrix")
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "size_mm", s)
        object.__setattr__(self, "rotation", r)

    @property
    def semi_axes(self) -> np.ndarray:
        """Semi-axes, mm, (3,)."""
        return self.size_mm / 2

    @property
    def volume_mm3(self) -> float:
        """Volume of the void, ``pi / 6`` times the product of its diameters, mm^3."""
        return float(np.pi / 6 * np.prod(self.size_mm))

    @property
    def bounding_radius(self) -> float:
        """Radius of the smallest centred sphere holding the void, mm."""
        return float(self.semi_axes.max())

    def surface(self, n: int = 400) -> np.ndarray:
        """n points on the void's surface, part coordinates, (n, 3) mm.

        Parameters
        ----------
        n : int
            Number of points (a Fibonacci lattice of the unit sphere, mapped onto the void).

        Returns
        -------
        ndarray, shape (n, 3)
            mm.
        """
        return self.centre + (_sphere_points(n) * self.semi_axes) @ self.rotation.T

    def chords(self, origin, directions) -> np.ndarray:
        """Length of each ray inside the void, (N,) mm.

        Parameters
        ----------
        origin : array_like, shape (3,)
            Common origin of the rays (the X-ray source), part coordinates, mm.
        directions : array_like, shape (N, 3)
            Unit directions.

        Returns
        -------
        ndarray, shape (N,)
            Chord in front of the origin, mm.

        Raises
        ------
        ValueError
            When the origin is not a finite (3,) point, or the directions are not finite unit
            vectors of shape (N, 3).
        """
        return self._chords(*check_rays(origin, directions))

    def _chords(self, o, d) -> np.ndarray:
        out = np.zeros(len(d))
        # cull: only rays within the void's bounding cone can cut it
        to_c = self.centre - o
        dist = np.linalg.norm(to_c)
        if dist <= self.bounding_radius:
            near = np.ones(len(d), dtype=bool)
        else:
            cos_cone = np.sqrt(1.0 - (self.bounding_radius / dist) ** 2)
            near = rays.dot(d, to_c / dist) >= cos_cone - 1e-12
        if near.any():
            t_in, t_out = rays.ellipsoid(o, d[near], self.centre, self.semi_axes, self.rotation)
            out[near] = rays.interval_length(t_in, t_out)
        return out

    def silhouette(self, model: ProjectionModel, pose: Pose, n: int = 720) -> np.ndarray:
        """The outline of the void's image: the projected contour generator, (n, 2) px.

        The rim seen from the source is, on the unit sphere the void maps to, the circle of
        points q with ``q · o' = 1`` (o' the source in that frame); it is sampled and projected
        through the full (distorting) model. Rows are NaN where the model has no image.

        Parameters
        ----------
        model : ProjectionModel
        pose : Pose
            Pose of the part in this view.
        n : int
            Number of outline points.

        Returns
        -------
        ndarray, shape (n, 2)
            px.

        Raises
        ------
        ValueError
            When the X-ray source is inside the void.
        """
        source = model.view_pose(pose).source_in_casting
        local_o = (self.rotation.T @ (source - self.centre)) / self.semi_axes
        norm2 = float(local_o @ local_o)
        if norm2 <= 1.0:
            raise ValueError("the X-ray source is inside a void")
        axis = local_o / np.sqrt(norm2)
        centre = local_o / norm2
        radius = np.sqrt(1.0 - 1.0 / norm2)
        helper = np.eye(3)[np.argmin(np.abs(axis))]
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        q = centre + radius * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
        points = self.centre + (q * self.semi_axes) @ self.rotation.T
        return model.project(points, pose, on_invalid="nan")


class FlawedPhantom(Phantom):
    """A phantom with voids: path length = the part's minus the voids' chords.

    Parameters
    ----------
    part : Phantom
        The flawless part.
    voids : sequence of Void
        Disjoint voids, each entirely inside the part's metal.

    Raises
    ------
    ValueError
        When a void reaches outside the metal or two voids overlap (the message names them).

    Examples
    --------
    >>> from epiray.simulation import HolePlate
    >>> plate = HolePlate(10.0, 4.0, 6.0, 3, 3)
    >>> flawed = FlawedPhantom(plate, [Void([5.0, 5.0, 0.0], [3.0, 3.0, 3.0])])
    >>> flawed.path_lengths([5.0, 5.0, -100.0], [[0.0, 0.0, 1.0]]).round(9).tolist()
    [3.0]
    """

    def __init__(self, part: Phantom, voids: Sequence[Void]):
        self.part = part
        self.voids = tuple(voids)
        self.material = part.material
        for k, void in enumerate(self.voids):
            inside = part.contains(np.vstack([void.centre, void.surface()]))
            if not inside.all():
                where = np.round(void.centre, 2).tolist()
                raise ValueError(f"flaw {void.flaw_id} (void {k} at {where} mm, size "
                                 f"{np.round(void.size_mm, 2).tolist()} mm) is not inside the "
                                 f"metal of the part")
        for i in range(len(self.voids)):
            for j in range(i + 1, len(self.voids)):
                a, b = self.voids[i], self.voids[j]
                if np.linalg.norm(a.centre - b.centre) < a.bounding_radius + b.bounding_radius:
                    raise ValueError(f"voids {i} and {j} (flaws {a.flaw_id}, {b.flaw_id}) "
                                     f"may overlap")

    @property
    def bounds(self):
        """The part's bounding box ``(low (3,), high (3,))``, mm."""
        return self.part.bounds

    def void_lengths(self, origin, directions) -> np.ndarray:
        """Total chord through the voids of each ray, (N,) mm.

        Parameters
        ----------
        origin : array_like, shape (3,)
            Common origin of the rays (the X-ray source), part coordinates, mm.
        directions : array_like, shape (N, 3)
            Unit directions.

        Returns
        -------
        ndarray, shape (N,)
            mm.

        Raises
        ------
        ValueError
            When the origin is not a finite (3,) point, or the directions are not finite unit
            vectors of shape (N, 3).
        """
        return self._void_lengths(*check_rays(origin, directions))

    def _void_lengths(self, o, d) -> np.ndarray:
        total = np.zeros(len(d))
        for void in self.voids:
            total += void._chords(o, d)
        return total

    def _lengths(self, o, d) -> np.ndarray:
        return np.maximum(self.part._lengths(o, d) - self._void_lengths(o, d), 0.0)

    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm in the part's metal and outside every void.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Part coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside = self.part.contains(p)
        for void in self.voids:
            local = ((p - void.centre) @ void.rotation) / void.semi_axes
            inside &= (local * local).sum(axis=1) > 1.0
        return inside


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A random rotation matrix (uniform Euler angles; enough for void orientations).

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the manipulator angles ``wx, wy, wz``, each uniform in [-pi, pi), rad.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    return manipulator_rotation(*rng.uniform(-np.pi, np.pi, 3))


def gas_pore(centre, size_mm: float, rng: np.random.Generator, flaw_id: int = 0,
             elongation: float = 0.3) -> Void:
    """A gas pore: a nearly round void of diameter ``size_mm`` with random elongation.

    Parameters
    ----------
    centre : array_like, shape (3,)
        Part coordinates, mm.
    size_mm : float
        The void's largest diameter, mm.
    rng : numpy.random.Generator
        Draws the elongation and the orientation.
    flaw_id : int
    elongation : float
        Each diameter is scaled by ``1 + uniform(-elongation, elongation)`` before the
        largest is set to ``size_mm``.

    Returns
    -------
    Void

    Raises
    ------
    ValueError
        When ``centre`` is not a finite 3-D point or ``size_mm`` is not > 0.
    """
    stretch = 1.0 + rng.uniform(-elongation, elongation, 3)
    return Void(centre, size_mm * stretch / stretch.max(), random_rotation(rng), flaw_id)


def shrinkage_cluster(centre, extent_mm: float, rng: np.random.Generator, flaw_id: int = 0,
                      n: int = 6, size_mm=(0.8, 2.0)) -> list[Void]:
    """An irregular cluster of small disjoint voids within a sphere of diameter ``extent_mm``.

    Parameters
    ----------
    centre : array_like, shape (3,)
        Part coordinates, mm.
    extent_mm : float
        Diameter of the sphere around ``centre`` holding the voids' centres, mm.
    rng : numpy.random.Generator
    flaw_id : int
    n : int
        Number of voids; fewer when ``50 n`` draws do not find room for them.
    size_mm : tuple of float
        Range of the void sizes, mm: each void's diameters are its size times
        ``uniform(0.4, 1)``.

    Returns
    -------
    list of Void
        All with the same ``flaw_id``; the first is at ``centre``.
    """
    centre = np.asarray(centre, dtype=np.float64)
    voids: list[Void] = []
    for _ in range(50 * n):
        if len(voids) == n:
            break
        offset = np.zeros(3) if not voids else rng.normal(0.0, extent_mm / 4, 3)
        if np.linalg.norm(offset) > extent_mm / 2:
            continue
        size = rng.uniform(*size_mm)
        axes = size * rng.uniform(0.4, 1.0, 3)
        candidate = Void(centre + offset, axes, random_rotation(rng), flaw_id)
        if all(np.linalg.norm(candidate.centre - v.centre) >= candidate.bounding_radius
               + v.bounding_radius for v in voids):
            voids.append(candidate)
    return voids
