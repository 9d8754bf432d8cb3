"""The calibration plate phantom: a metal plate with through holes on a regular grid.

Holes may be missing and may differ in diameter (an orientation marker of larger holes); the
path lengths stay exact: each ray only visits the few lattice cells its segment inside the
plate can reach, and looks up that cell's hole.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.arrays import as_points
from . import rays
from .phantom import Phantom
from .physics import ALUMINIUM, Material


def _grid_array(value, shape, dtype, name) -> np.ndarray:
    arr = np.asarray(value, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"HolePlate: {name} must have shape (rows, cols) = {shape}, "
                         f"got {arr.shape}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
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
        Nominal hole diameter, mm (< pitch).
    thickness_mm : float
        Plate thickness, mm.
    rows, cols : int
        Number of hole positions along y and x.
    material : Material
        Plate material (aluminium by default).
    margin_mm : float, optional
        Plate border beyond the outer hole centres, mm (>= the largest hole radius); default
        ``pitch_mm``.
    present : array_like of bool, shape (rows, cols), optional
        Which holes are drilled (default: all). A missing hole is solid metal.
    hole_diameters_mm : array_like, shape (rows, cols), optional
        Per-hole diameters, mm, each in (0, pitch) (default: ``hole_diameter_mm`` everywhere),
        e.g. a marker of larger holes.

    Examples
    --------
    >>> plate = HolePlate(10.0, 4.0, 5.0, 3, 3)
    >>> o = np.array([0.0, 0.0, -100.0])
    >>> plate.path_lengths(o, [[0.0, 0.0, 1.0]]).tolist()  # through the centre hole
    [0.0]
    >>> d = np.array([[5.0, 0.0, 100.0]]) / np.hypot(5.0, 100.0)  # between two holes
    >>> plate.path_lengths(o, d).round(4).tolist()
    [5.0062]
    >>> gone = np.ones((3, 3), bool); gone[1, 1] = False
    >>> HolePlate(10.0, 4.0, 5.0, 3, 3, present=gone).path_lengths(o, [[0.0, 0.0, 1.0]]).tolist()
    [5.0]
    """

    pitch_mm: float
    hole_diameter_mm: float
    thickness_mm: float
    rows: int
    cols: int
    material: Material = field(default=ALUMINIUM)
    margin_mm: float | None = None
    present: np.ndarray | None = None
    hole_diameters_mm: np.ndarray | None = None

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
        shape = (int(self.rows), int(self.cols))
        present = np.ones(shape, bool) if self.present is None else self.present
        present = _grid_array(present, shape, bool, "present")
        diameters = (np.full(shape, float(self.hole_diameter_mm)) if self.hole_diameters_mm
                     is None else self.hole_diameters_mm)
        diameters = _grid_array(diameters, shape, np.float64, "hole_diameters_mm")
        bad = present & ~(np.isfinite(diameters) & (diameters > 0)
                          & (diameters < self.pitch_mm))
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(f"HolePlate: hole ({i}, {j}) has diameter {diameters[i, j]} mm; "
                             f"hole diameters must be > 0 and smaller than the pitch "
                             f"{self.pitch_mm} mm")
        object.__setattr__(self, "present", present)
        object.__setattr__(self, "hole_diameters_mm", diameters)
        radii = np.where(present, diameters / 2, 0.0)
        radii.setflags(write=False)
        object.__setattr__(self, "_radii", radii)  # 0 for missing holes
        margin = self.pitch_mm if self.margin_mm is None else self.margin_mm
        if margin < self.max_radius:
            raise ValueError(f"HolePlate: margin {margin} mm is smaller than the hole radius")
        object.__setattr__(self, "margin_mm", float(margin))

    def _key(self) -> tuple:
        return (self.pitch_mm, self.hole_diameter_mm, self.thickness_mm, self.rows, self.cols,
                self.material, self.margin_mm, self.present.tobytes(),
                self.hole_diameters_mm.tobytes())

    def __eq__(self, other) -> bool:
        return isinstance(other, HolePlate) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def radius(self) -> float:
        """Nominal hole radius, mm."""
        return self.hole_diameter_mm / 2

    @property
    def max_radius(self) -> float:
        """Radius of the largest drilled hole, mm (0 if there is none)."""
        return float(self._radii.max(initial=0.0))

    @property
    def half_size(self) -> np.ndarray:
        """Half extents of the plate ``(x, y, z)``, mm."""
        return np.array([(self.cols - 1) / 2 * self.pitch_mm + self.margin_mm,
                         (self.rows - 1) / 2 * self.pitch_mm + self.margin_mm,
                         self.thickness_mm / 2])

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(-half_size, half_size)``, mm."""
        h = self.half_size
        return -h, h.copy()

    def hole_centres(self, only_present: bool = False) -> np.ndarray:
        """Centres of the holes on the mid-plane z = 0, row-major (i, j), shape (K, 3).

        Parameters
        ----------
        only_present : bool
            Leave out the missing holes (default: every grid position, K = rows * cols).

        Examples
        --------
        >>> HolePlate(10.0, 4.0, 5.0, 2, 3).hole_centres()[:, :2].tolist()
        [[-10.0, -5.0], [0.0, -5.0], [10.0, -5.0], [-10.0, 5.0], [0.0, 5.0], [10.0, 5.0]]
        """
        j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x = (j.ravel() - (self.cols - 1) / 2) * self.pitch_mm
        y = (i.ravel() - (self.rows - 1) / 2) * self.pitch_mm
        centres = np.column_stack([x, y, np.zeros_like(x)])
        return centres[self.present.ravel()] if only_present else centres

    def _lattice_index(self, value: np.ndarray, count: int) -> np.ndarray:
        return value / self.pitch_mm + (count - 1) / 2

    def _lengths(self, o, d) -> np.ndarray:
        low, high = self.bounds
        t_in, t_out = rays.box(o, d, low, high)
        t_in = np.maximum(t_in, 0.0)
        total = np.maximum(t_out - t_in, 0.0)
        hit = np.flatnonzero(total > 0)
        if hit.size == 0 or self.max_radius == 0:
            return total
        if hit.size < len(d):
            d, t_in, t_out = d[hit], t_in[hit], t_out[hit]
        # Fast path: every hole centre but the nearest lattice point's is at least pitch/2 from
        # the midpoint of the ray's segment inside the plate, so a segment shorter than
        # 2 (pitch/2 - largest radius) can only cut that one cell's hole: nearly every ray
        # through a thin plate.
        dx, dy = d[:, 0], d[:, 1]
        t_mid = (t_in + t_out) * 0.5
        a = dx * dx + dy * dy
        single = (t_out - t_in) * 0.5 * np.sqrt(a) + self.max_radius < self.pitch_mm / 2
        col = np.rint(self._lattice_index(o[0] + t_mid * dx, self.cols))
        row = np.rint(self._lattice_index(o[1] + t_mid * dy, self.rows))
        np.clip(col, 0, self.cols - 1, out=col)
        np.clip(row, 0, self.rows - 1, out=row)
        radius = np.take(self._radii, (row * self.cols + col).astype(np.intp))
        # the ray against that hole's cylinder (rays.cylinder_z, inlined: the hot path)
        px = o[0] - (col - (self.cols - 1) / 2) * self.pitch_mm
        py = o[1] - (row - (self.rows - 1) / 2) * self.pitch_mm
        b = px * dx + py * dy
        c = px * px + py * py - radius * radius
        disc = b * b - a * c
        root = np.sqrt(np.maximum(disc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            c_in = (-b - root) / a
            c_out = (-b + root) / a
        holes = np.maximum(np.minimum(c_out, t_out) - np.maximum(c_in, t_in), 0.0)
        holes[(disc <= 0) | (radius == 0)] = 0.0
        axial = a == 0  # along the holes' axis: all in the hole, or none
        if axial.any():
            holes[axial] = np.where((c[axial] < 0) & (radius[axial] > 0),
                                    t_out[axial] - t_in[axial], 0.0)
        if not single.all():  # the general case: every cell in reach of the segment
            rest = np.flatnonzero(~single)
            p0 = o[:2] + t_in[rest, None] * d[rest, :2]
            p1 = o[:2] + t_out[rest, None] * d[rest, :2]
            holes[rest] = self._cut_by_cells(o, d[rest], t_in[rest], t_out[rest], p0, p1)
        total[hit] = np.maximum(total[hit] - holes, 0.0)
        return total

    def _cut_by_cells(self, o, d, t0, t1, p0, p1) -> np.ndarray:
        """Hole chords of segments ``[t0, t1]`` (xy ends p0, p1) over all cells in reach."""
        holes = np.zeros(len(d))
        reach = self.max_radius / self.pitch_mm
        jx0 = np.ceil(self._lattice_index(np.minimum(p0[:, 0], p1[:, 0]), self.cols) - reach)
        jx1 = np.floor(self._lattice_index(np.maximum(p0[:, 0], p1[:, 0]), self.cols) + reach)
        iy0 = np.ceil(self._lattice_index(np.minimum(p0[:, 1], p1[:, 1]), self.rows) - reach)
        iy1 = np.floor(self._lattice_index(np.maximum(p0[:, 1], p1[:, 1]), self.rows) + reach)
        nx = int(np.max(jx1 - jx0, initial=-1)) + 1
        ny = int(np.max(iy1 - iy0, initial=-1)) + 1
        for dj in range(max(nx, 0)):  # a handful of cell offsets, each vectorised over rays
            j = jx0 + dj
            for di in range(max(ny, 0)):
                i = iy0 + di
                valid = (j <= jx1) & (i <= iy1) & (j >= 0) & (j < self.cols) & (i >= 0) & (
                    i < self.rows)
                if not valid.any():
                    continue
                jv, iv = j[valid].astype(np.intp), i[valid].astype(np.intp)
                radius = self._radii[iv, jv]  # this cell's hole, 0 where it is missing
                cx = (jv - (self.cols - 1) / 2) * self.pitch_mm
                cy = (iv - (self.rows - 1) / 2) * self.pitch_mm
                c_in, c_out = rays.cylinder_z(o, d[valid], cx, cy, radius)
                holes[valid] += np.where(radius > 0, rays.interval_length(
                    np.maximum(c_in, t0[valid]), np.minimum(c_out, t1[valid])), 0.0)
        return holes

    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm in the plate's metal (outside every hole).

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Plate coordinates, mm.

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
        inside = ((p >= low) & (p <= high)).all(axis=1)
        # holes are narrower than the pitch, so only the nearest cell's hole can hold a point
        jx = np.clip(np.rint(self._lattice_index(p[:, 0], self.cols)), 0, self.cols - 1)
        iy = np.clip(np.rint(self._lattice_index(p[:, 1], self.rows)), 0, self.rows - 1)
        cx = (jx - (self.cols - 1) / 2) * self.pitch_mm
        cy = (iy - (self.rows - 1) / 2) * self.pitch_mm
        radius = self._radii[iy.astype(np.intp), jx.astype(np.intp)]
        in_hole = (p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2 < radius ** 2
        return inside & ~in_hole
