"""Simple casting volumes (box, cylinder): inside tests and beam depth intervals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import as_points


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in casting coordinates.

    Parameters
    ----------
    lower, upper : array_like, shape (3,)
        Opposite corners, mm.

    Examples
    --------
    >>> Box([0, 0, 0], [1, 1, 1]).contains([[0.5, 0.5, 0.5], [2, 0, 0]]).tolist()
    [True, False]
    """

    lower: tuple
    upper: tuple

    def __post_init__(self):
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or not (hi > lo).all():
            raise ValueError(f"a box needs corners lower < upper of shape (3,), "
                             f"got {self.lower} and {self.upper}")
        object.__setattr__(self, "lower", tuple(lo.tolist()))
        object.__setattr__(self, "upper", tuple(hi.tolist()))

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """Whether points (N, 3) mm lie inside, grown by ``margin`` mm; bool (N,).

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Points in casting coordinates, mm; NaN points are outside.
        margin : float
            Growth of the volume on every side, mm (negative: shrink).

        Returns
        -------
        ndarray of bool, shape (N,)
        """
        p = as_points(points, 3, allow_nan=True)
        with np.errstate(invalid="ignore"):
            return ((p >= np.subtract(self.lower, margin)) &
                    (p <= np.add(self.upper, margin))).all(axis=1)

    def ray_interval(self, origin, directions) -> np.ndarray:
        """Depths (N, 2) in mm along rays ``origin + s d`` where they are inside; NaN if missed.

        Parameters
        ----------
        origin : array_like, shape (3,) or (N, 3)
            Start of the rays (the X-ray source), casting coordinates, mm.
        directions : array_like, shape (N, 3)
            Directions of the rays; unit vectors for depths in mm.

        Returns
        -------
        ndarray, shape (N, 2)
            ``[near, far]`` depths, mm, ``near`` clipped at 0; NaN where the ray misses the
            volume or it lies behind the origin.

        Raises
        ------
        ValueError
            When ``directions`` is not (N, 3) or contains NaN or infinite values.
        """
        o = np.asarray(origin, float).reshape(-1, 3)
        d = as_points(directions, 3, "directions")
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (np.asarray(self.lower) - o) / d
            t2 = (np.asarray(self.upper) - o) / d
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        return _interval(near, far)

    def corners(self) -> np.ndarray:
        """The 8 corners, shape (8, 3) mm."""
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        index = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
        return np.where(index == 1, hi, lo)


@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder (optionally a tube) along the casting's Z axis.

    Parameters
    ----------
    radius : float
        Outer radius, mm.
    z_min, z_max : float
        Extent along Z, mm.
    centre : tuple of float
        ``(X, Y)`` of the axis, mm.
    inner_radius : float
        Radius of a central bore that is not part of the volume, mm (0: solid).

    Examples
    --------
    >>> Cylinder(10.0, -5.0, 5.0).contains([[0, 9, 0], [0, 11, 0]]).tolist()
    [True, False]
    """

    radius: float
    z_min: float
    z_max: float
    centre: tuple = (0.0, 0.0)
    inner_radius: float = 0.0

    def __post_init__(self):
        if not (self.radius > 0 and self.z_max > self.z_min and
                0 <= self.inner_radius < self.radius):
            raise ValueError(f"bad cylinder: radius {self.radius}, inner {self.inner_radius}, "
                             f"z {self.z_min}..{self.z_max}")

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """Whether points (N, 3) mm lie inside, grown by ``margin`` mm; bool (N,).

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Points in casting coordinates, mm; NaN points are outside.
        margin : float
            Growth of the volume on every side, mm (negative: shrink); the bore shrinks by it.

        Returns
        -------
        ndarray of bool, shape (N,)
        """
        p = as_points(points, 3, allow_nan=True)
        r = np.hypot(p[:, 0] - self.centre[0], p[:, 1] - self.centre[1])
        with np.errstate(invalid="ignore"):
            inside = (r <= self.radius + margin) & (p[:, 2] >= self.z_min - margin)
            inside &= p[:, 2] <= self.z_max + margin
            if self.inner_radius > 0:
                inside &= r >= self.inner_radius - margin
        return inside

    def ray_interval(self, origin, directions) -> np.ndarray:
        """Depths (N, 2) in mm where rays meet the outer cylinder (bore ignored); NaN if missed.

        Parameters
        ----------
        origin : array_like, shape (3,) or (N, 3)
            Start of the rays (the X-ray source), casting coordinates, mm.
        directions : array_like, shape (N, 3)
            Directions of the rays; unit vectors for depths in mm.

        Returns
        -------
        ndarray, shape (N, 2)
            ``[near, far]`` depths, mm, ``near`` clipped at 0; NaN where the ray misses the
            volume or it lies behind the origin.

        Raises
        ------
        ValueError
            When ``directions`` is not (N, 3) or contains NaN or infinite values.
        """
        d = as_points(directions, 3, "directions")
        o = np.broadcast_to(np.asarray(origin, float).reshape(-1, 3), d.shape)
        ox, oy = o[:, 0] - self.centre[0], o[:, 1] - self.centre[1]
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (ox * d[:, 0] + oy * d[:, 1])
        c = ox ** 2 + oy ** 2 - self.radius ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.sqrt(b * b - 4 * a * c)
            side = np.sort(np.stack([(-b - root) / (2 * a), (-b + root) / (2 * a)]), axis=0)
            parallel = a < 1e-15
            side[:, parallel] = np.where(c[parallel] <= 0, [[-np.inf], [np.inf]], np.nan)
            t1 = (self.z_min - o[:, 2]) / d[:, 2]
            t2 = (self.z_max - o[:, 2]) / d[:, 2]
        flat = np.abs(d[:, 2]) < 1e-15
        cap_lo = np.where(flat, -np.inf, np.minimum(t1, t2))
        cap_hi = np.where(flat, np.inf, np.maximum(t1, t2))
        inside_caps = ~flat | ((o[:, 2] >= self.z_min) & (o[:, 2] <= self.z_max))
        near, far = np.maximum(side[0], cap_lo), np.minimum(side[1], cap_hi)
        far[~inside_caps] = np.nan
        return _interval(near, far)


def _interval(near: np.ndarray, far: np.ndarray) -> np.ndarray:
    """Stack near/far depths, NaN where the ray misses or the volume lies behind it."""
    out = np.stack([np.maximum(near, 0.0), far], axis=1)
    with np.errstate(invalid="ignore"):
        missed = ~(far > np.maximum(near, 0.0))
    out[missed] = np.nan
    return out
