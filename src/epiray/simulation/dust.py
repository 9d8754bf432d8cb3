"""Dust: small dense particles (spheres or flat discs) lying on a part, and assemblies of parts.

A :class:`Dust` phantom holds many small particles with exact chords. Rays are matched to the
particles they can hit through a hash grid on the particles' layer, so the cost is one pass over
the rays plus the few ray-particle pairs, whatever the number of particles. :class:`Assembly`
images disjoint parts of different materials together (a steel-dusted aluminium plate), and
:func:`random_dust` scatters particles over a :class:`~epiray.simulation.HolePlate`'s metal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.arrays import as_points
from . import rays
from .flaws import _sphere_points
from .phantom import Phantom
from .physics import STEEL, Material
from .plate import HolePlate


@dataclass(frozen=True, eq=False)
class Dust(Phantom):
    """Disjoint small particles of one material: spheres, or flat discs with their axis along z.

    Parameters
    ----------
    centres : array_like, shape (D, 3)
        Particle centres, mm (a disc's centre is the middle of its thickness).
    diameters_mm : array_like, shape (D,) or scalar
        Sphere or disc diameters, mm (> 0).
    material : Material
        Default :data:`~epiray.simulation.STEEL`.
    shape : {"sphere", "disc"}
    thickness_mm : float
        Thickness of the discs, mm (ignored for spheres).

    Raises
    ------
    ValueError
        Bad sizes, or two particles that may overlap.

    Examples
    --------
    >>> dust = Dust([[0.0, 0.0, -1.5]], 1.0)
    >>> dust.path_lengths([0.3, 0.0, -100.0], [[0.0, 0.0, 1.0]]).round(6).tolist()  # chord
    [0.8]
    """

    centres: np.ndarray
    diameters_mm: np.ndarray
    material: Material = field(default=STEEL)
    shape: str = "sphere"
    thickness_mm: float = 0.1

    def __post_init__(self):
        c = np.asarray(self.centres, dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(c).all():
            raise ValueError("Dust: particle centres must be finite")
        dia = np.broadcast_to(np.asarray(self.diameters_mm, dtype=np.float64), len(c)).copy()
        if not (np.isfinite(dia).all() and (dia > 0).all()):
            raise ValueError(f"Dust: particle diameters must be > 0 mm, got {dia}")
        if self.shape not in ("sphere", "disc"):
            raise ValueError(f"Dust: shape must be 'sphere' or 'disc', got {self.shape!r}")
        if self.shape == "disc" and not (np.isfinite(self.thickness_mm)
                                         and self.thickness_mm > 0):
            raise ValueError(f"Dust: disc thickness must be > 0 mm, got {self.thickness_mm}")
        c.setflags(write=False)
        dia.setflags(write=False)
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "diameters_mm", dia)
        bound = self.bounding_radii
        if len(c) > 1:  # disjoint particles: then chords add up exactly
            pairs = cKDTree(c).query_pairs(2 * float(bound.max()), output_type="ndarray")
            gap = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
            close = gap < bound[pairs[:, 0]] + bound[pairs[:, 1]]
            if close.any():
                a, b = pairs[np.argmax(close)]
                raise ValueError(f"Dust: particles {a} and {b} may overlap "
                                 f"(centres {gap[np.argmax(close)]:.3f} mm apart)")

    def __len__(self) -> int:
        return len(self.centres)

    @property
    def radii(self) -> np.ndarray:
        """Particle radii, (D,) mm."""
        return self.diameters_mm / 2

    @property
    def half_heights(self) -> np.ndarray:
        """Half extents along z, (D,) mm."""
        if self.shape == "sphere":
            return self.radii
        return np.full(len(self), self.thickness_mm / 2)

    @property
    def bounding_radii(self) -> np.ndarray:
        """Radii of the smallest centred spheres holding the particles, (D,) mm."""
        return np.hypot(self.radii, self.half_heights) if self.shape == "disc" else self.radii

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(low (3,), high (3,))`` of the particles, mm.

        Both zeros when there are no particles.
        """
        if len(self) == 0:
            return np.zeros(3), np.zeros(3)
        ext = np.column_stack([self.radii, self.radii, self.half_heights])
        return (self.centres - ext).min(axis=0), (self.centres + ext).max(axis=0)

    def interior_points(self, n: int = 64) -> np.ndarray:
        """Centres plus points just inside each particle's boundary, (D * (n + 1), 3) mm.

        Parameters
        ----------
        n : int
            Boundary points per particle (a Fibonacci lattice of the sphere; for discs pushed
            out onto the rim and faces).

        Returns
        -------
        ndarray, shape (D * (n + 1), 3)
            Particle by particle: its centre, then its n boundary points, mm.
        """
        unit = np.vstack([np.zeros(3), _sphere_points(n)])
        if self.shape == "disc":  # pushed out onto the unit cylinder: rim and faces
            reach = np.maximum(np.hypot(unit[:, 0], unit[:, 1]), np.abs(unit[:, 2]))
            unit = unit / np.where(reach > 0, reach, 1.0)[:, None]
        ext = np.column_stack([self.radii, self.radii, self.half_heights]) * (1 - 1e-6)
        return (self.centres[:, None, :] + unit[None] * ext[:, None, :]).reshape(-1, 3)

    def _pair_lengths(self, o, d, k) -> np.ndarray:
        """Chord of ray ``d[p]`` through particle ``k[p]``, for pairs p, (P,) mm."""
        c = self.centres[k]
        r = self.radii[k]
        if self.shape == "sphere":
            # from the point of closest approach (stabler than b² - c for far sources)
            oc = o - c
            t_c = -np.einsum("ij,ij->i", d, oc)
            q = oc + t_c[:, None] * d
            disc = r * r - np.einsum("ij,ij->i", q, q)
            root = np.sqrt(np.maximum(disc, 0.0))
            t_in = np.where(disc > 0, t_c - root, np.inf)
            t_out = np.where(disc > 0, t_c + root, -np.inf)
            return rays.interval_length(t_in, t_out)
        t_in, t_out = rays.cylinder_z(o, d, c[:, 0], c[:, 1], r)
        dz = d[:, 2]
        low, high = c[:, 2] - self.thickness_mm / 2, c[:, 2] + self.thickness_mm / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (low - o[2]) / dz, (high - o[2]) / dz
        flat = dz == 0  # a ray parallel to the disc's faces: inside the slab or not at all
        inside = (low <= o[2]) & (o[2] <= high)
        s_in = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
        s_out = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
        return rays.interval_length(np.maximum(t_in, s_in), np.minimum(t_out, s_out))

    def _lengths(self, o, d) -> np.ndarray:
        out = np.zeros(len(d))
        if len(self) == 0:
            return out
        low, high = self.bounds
        z_mid, half_t = (low[2] + high[2]) / 2, (high[2] - low[2]) / 2
        if low[2] <= o[2] <= high[2]:  # the source inside the dust's layer: test every pair
            return self._all_pairs(o, d, np.arange(len(d)), out)
        # A ray crosses the layer over an xy segment centred where it meets z = z_mid, of
        # half-length half_t tan(theta); it can hit particle k only if that centre is within
        # r_k + half of c_k. Rays with half <= reach look up a grid of cells of side
        # 2 (r_max + reach) in which each particle is entered in the (<= 2 x 2) cells it
        # reaches; steeper-than-grazing is |dz| large: dz² (half_t² + reach²) > half_t².
        r_max = float(self.radii.max())
        reach = 2 * r_max + 2 * half_t
        dz = d[:, 2]
        steep = dz * dz * (half_t * half_t + reach * reach) > half_t * half_t
        with np.errstate(divide="ignore", invalid="ignore"):
            t_mid = (z_mid - o[2]) / dz
        grid = _CellGrid(self.centres[:, :2], r_max + reach)
        t_mid[~(steep & (t_mid > 0))] = np.nan  # NaN: outside every cell
        ray_idx, parts = grid.pairs(o[0] + t_mid * d[:, 0], o[1] + t_mid * d[:, 1])
        if ray_idx.size:
            lengths = self._pair_lengths(o, d[ray_idx], parts)
            out += np.bincount(ray_idx, lengths, minlength=len(d))
        grazing = np.flatnonzero(~steep)
        if grazing.size:  # rays almost parallel to the layer: rare in practice
            self._all_pairs(o, d, grazing, out)
        return out

    def _all_pairs(self, o, d, idx, out) -> np.ndarray:
        """Add the chords of rays ``idx`` through every particle to ``out``; returns it."""
        for k in range(len(self)):
            out[idx] += self._pair_lengths(o, d[idx], np.full(len(idx), k))
        return out

    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm strictly inside a particle.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Phantom coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)

        Raises
        ------
        ValueError
            When ``points`` is not of shape (N, 3) or (3,), or holds NaN or infinite values.
        """
        p = as_points(points, 3)
        inside = np.zeros(len(p), bool)
        for c, r, h in zip(self.centres, self.radii, self.half_heights, strict=True):
            q = p - c
            if self.shape == "sphere":
                inside |= np.einsum("ij,ij->i", q, q) < r * r
            else:
                inside |= (q[:, 0] ** 2 + q[:, 1] ** 2 < r * r) & (np.abs(q[:, 2]) < h)
        return inside


class _CellGrid:
    """Points (K, 2) entered in the square cells (side 2 reach) their reach overlaps.

    ``pairs(x, y)`` returns every (query, point) pair with the point within ``reach`` of the
    query along both axes, and possibly a few more: a dense table of cells, so a query costs a
    few array operations, whatever the number of points.
    """

    def __init__(self, points: np.ndarray, reach: float):
        size = 2 * reach
        span = points.max(axis=0) - points.min(axis=0) + 2 * reach
        size = max(size, float(np.sqrt(span[0] * span[1] / 4e6)))  # at most ~4M cells
        self.size = size
        self.origin = points.min(axis=0) - reach
        g_lo = np.floor((points - reach - self.origin) / size).astype(np.int64)
        g_hi = np.floor((points + reach - self.origin) / size).astype(np.int64)
        self.shape = tuple(int(v) for v in g_hi.max(axis=0) + 1)
        cells, owners = [], []
        for dx in (0, 1):
            for dy in (0, 1):
                g = g_lo + [dx, dy]
                ok = (g <= g_hi).all(axis=1)
                cells.append(g[ok, 0] * self.shape[1] + g[ok, 1])
                owners.append(np.flatnonzero(ok))
        cells, owners = np.concatenate(cells), np.concatenate(owners)
        order = np.argsort(cells, kind="stable")
        self.owners = owners[order]
        n_cells = self.shape[0] * self.shape[1]
        self.count = np.bincount(cells, minlength=n_cells)
        self.start = np.cumsum(self.count) - self.count

    def pairs(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Candidate pairs ``(query index (P,), point index (P,))`` for queries (x, y)."""
        gx = np.floor((x - self.origin[0]) / self.size)
        gy = np.floor((y - self.origin[1]) / self.size)
        inside = np.flatnonzero((gx >= 0) & (gx < self.shape[0]) & (gy >= 0)
                                & (gy < self.shape[1]))
        cell = gx[inside].astype(np.intp) * self.shape[1] + gy[inside].astype(np.intp)
        count = self.count[cell]
        busy = count > 0
        inside, cell, count = inside[busy], cell[busy], count[busy]
        query = np.repeat(inside, count)
        offsets = np.arange(query.size) - np.repeat(np.cumsum(count) - count, count)
        return query, self.owners[np.repeat(self.start[cell], count) + offsets]


class Assembly(Phantom):
    """Disjoint parts imaged together, each of its own material (a plate with dust on it).

    Path lengths add up; :meth:`material_lengths` keeps them apart by material, which is what
    the renderer uses for Beer-Lambert. The first part should be the largest: its material is
    the assembly's :attr:`material` and the transmission table is built for it.

    Parameters
    ----------
    parts : sequence of Phantom
        Parts that do not overlap (checked for :class:`Dust` parts against the others).

    Examples
    --------
    >>> plate = HolePlate(10.0, 4.0, 2.0, 3, 3)
    >>> both = Assembly([plate, Dust([[5.0, 5.0, -1.5]], 1.0)])
    >>> [(m.name, L.round(6).tolist()) for m, L in both.material_lengths(
    ...     [5.0, 5.0, -100.0], [[0.0, 0.0, 1.0]])]
    [('aluminium', [2.0]), ('steel', [1.0])]
    """

    def __init__(self, parts: Sequence[Phantom]):
        self.parts = tuple(parts)
        if not self.parts:
            raise ValueError("an Assembly needs at least one part")
        self.material = self.parts[0].material
        for k, part in enumerate(self.parts):
            if not isinstance(part, Dust) or len(part) == 0:
                continue
            samples = part.interior_points()
            for m, other in enumerate(self.parts):
                if m != k and other.contains(samples).any():
                    where = np.flatnonzero(other.contains(samples))[0] // (len(samples)
                                                                          // len(part))
                    raise ValueError(f"Assembly: dust particle {where} of part {k} at "
                                     f"{np.round(part.centres[where], 3).tolist()} mm overlaps "
                                     f"part {m}")

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(low (3,), high (3,))`` of all the parts, mm."""
        lows, highs = zip(*(p.bounds for p in self.parts), strict=True)
        return np.min(lows, axis=0), np.max(highs, axis=0)

    def _lengths(self, o, d) -> np.ndarray:
        return sum(part._lengths(o, d) for part in self.parts)

    def _material_lengths(self, o, d) -> list[tuple[Material, np.ndarray]]:
        merged: dict[Material, np.ndarray] = {}
        for part in self.parts:
            for material, lengths in part._material_lengths(o, d):
                merged[material] = merged[material] + lengths if material in merged else lengths
        return list(merged.items())

    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm inside any part.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Phantom coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)

        Raises
        ------
        ValueError
            When ``points`` is not of shape (N, 3) or (3,), or holds NaN or infinite values.
        """
        p = as_points(points, 3)
        return np.logical_or.reduce([part.contains(p) for part in self.parts])


def random_dust(plate: HolePlate, n: int, seed=None, diameter_mm=(0.2, 1.0), *,
                material: Material = STEEL, shape: str = "sphere", thickness_mm: float = 0.1,
                face: int = -1, clearance_mm: float = 0.0,
                accept: Callable[[np.ndarray], np.ndarray] | None = None) -> Dust:
    """Scatter ``n`` particles at random over a hole plate's metal, lying on one face.

    Positions are uniform over the face; a particle needs metal under it (its footprint, grown
    by ``clearance_mm``, clear of every drilled hole and inside the plate) and must not touch
    another particle. Spheres touch the face at one point, discs lie flat on it.

    Parameters
    ----------
    plate : HolePlate
    n : int
        Number of particles.
    seed : int or numpy.random.Generator, optional
    diameter_mm : float or (float, float)
        A diameter, or the range diameters are drawn from uniformly, mm.
    material : Material
    shape : {"sphere", "disc"}
    thickness_mm : float
        Disc thickness, mm.
    face : {-1, +1}
        The face ``z = face * thickness / 2`` the dust lies on (-1: towards the source when the
        plate's z axis points along the beam).
    clearance_mm : float
        Extra distance kept from the holes' rims, mm.
    accept : callable, optional
        ``accept(centres (K, 3)) -> (K,) bool``: further condition on a position (e.g. that it
        projects into the middle of the image).

    Returns
    -------
    Dust

    Raises
    ------
    ValueError
        When fewer than ``n`` positions are found (plate too small or too crowded).

    Examples
    --------
    >>> dust = random_dust(HolePlate(12.0, 4.0, 2.0, 5, 5), 6, seed=0)
    >>> len(dust), bool((dust.centres[:, 2] < -1.0).all())
    (6, True)
    """
    if face not in (-1, 1):
        raise ValueError(f"random_dust: face must be -1 or +1, got {face}")
    if int(n) != n or n < 0:
        raise ValueError(f"random_dust: n must be an integer >= 0, got {n}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    lo, hi = (diameter_mm, diameter_mm) if np.isscalar(diameter_mm) else diameter_mm
    if not 0 < lo <= hi:
        raise ValueError(f"random_dust: need 0 < smallest <= largest diameter, got {diameter_mm}")
    half = plate.half_size
    centres, sizes = np.zeros((0, 3)), np.zeros(0)
    for _ in range(200):  # batches of candidates, each filtered at once
        if len(centres) >= n:
            break
        m = max(64, 4 * (n - len(centres)))
        d = rng.uniform(lo, hi, m)
        r = d / 2
        xy = rng.uniform(-half[:2], half[:2], (m, 2))
        height = r if shape == "sphere" else np.full(m, thickness_mm / 2)
        z = face * (half[2] + height * (1 + 1e-9))
        cand = np.column_stack([xy, z])
        ok = (np.abs(xy) <= half[:2] - r[:, None]).all(axis=1)
        ok &= _clear_of_holes(plate, xy, r + clearance_mm)
        if accept is not None:
            ok &= np.asarray(accept(cand), dtype=bool)
        for c, s in zip(cand[ok], d[ok], strict=True):  # greedy, a few dozen at most
            if len(centres) >= n:
                break
            bound = s / 2 if shape == "sphere" else np.hypot(s / 2, thickness_mm / 2)
            gaps = np.linalg.norm(centres - c, axis=1)
            others = sizes / 2 if shape == "sphere" else np.hypot(sizes / 2, thickness_mm / 2)
            if (gaps >= bound + others).all():
                centres, sizes = np.vstack([centres, c]), np.append(sizes, s)
    if len(centres) < n:
        raise ValueError(f"random_dust: found room for only {len(centres)} of {n} particles")
    return Dust(centres, sizes, material=material, shape=shape, thickness_mm=thickness_mm)


def _clear_of_holes(plate: HolePlate, xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Whether discs (centres (K, 2), radii (K,)) clear every drilled hole of the plate."""
    radii = plate._radii
    col = np.rint(xy[:, 0] / plate.pitch_mm + (plate.cols - 1) / 2).astype(np.intp)
    row = np.rint(xy[:, 1] / plate.pitch_mm + (plate.rows - 1) / 2).astype(np.intp)
    clear = np.ones(len(xy), bool)
    steps = int(np.ceil((radius.max(initial=0.0) + plate.max_radius) / plate.pitch_mm))
    for di in range(-steps, steps + 1):  # the neighbouring cells a disc can reach
        for dj in range(-steps, steps + 1):
            i, j = row + di, col + dj
            valid = (i >= 0) & (i < plate.rows) & (j >= 0) & (j < plate.cols)
            r_hole = np.where(valid, radii[np.clip(i, 0, plate.rows - 1),
                                           np.clip(j, 0, plate.cols - 1)], 0.0)
            cx = (j - (plate.cols - 1) / 2) * plate.pitch_mm
            cy = (i - (plate.rows - 1) / 2) * plate.pitch_mm
            far = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) >= r_hole + radius
            clear &= far | (r_hole == 0)
    return clear
