"""An aluminium car wheel: rim, hub with bore and stepped bolt holes, elliptic hollowed spokes.

Wheel coordinates (mm): the wheel axis is z, the centre of the mounting face is on the axis.
The hub and spokes form a disc between ``z = hub_z[0]`` and ``hub_z[1]``; the rim is a barrel
(an annulus ``rim_inner < r < rim_outer``) between ``rim_z[0]`` and ``rim_z[1]`` with a flange at
each end. The defaults are fitted to what GDXray's C0001 shows (a 5-spoke wheel whose centre
lies just above the image, rim at a radius of about 150 mm): with C0001's poses a simulated
frame frames the same part of the wheel.

Path lengths are exact: every piece is a convex solid (slab, cylinder, box) or a difference of
nested convex solids, and the pieces are disjoint, so lengths add and subtract.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.arrays import as_points
from . import rays
from .phantom import Phantom
from .physics import ALUMINIUM, Material


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Wheel(Phantom):
    """A cast aluminium wheel (see the module notes for its coordinates).

    Parameters
    ----------
    hub_radius : float
        Outer radius of the hub disc, mm (its rim is rounded: the disc is intersected with an
        oblate ellipsoid that leaves the full thickness out to the bolt seats).
    hub_z : tuple of float
        z range of the hub disc (its thickness along the axis), mm.
    bore_radius : float
        Radius of the centre bore, mm.
    n_spokes : int
        Number of spokes (and of bolt holes, which sit at the spokes' roots).
    bolt_circle_radius, bolt_radius : float
        Pitch-circle radius of the bolt holes and their radius, mm.
    seat_radius, seat_depth : float
        Counterbore (bolt seat) radius and depth from the front face ``hub_z[1]``, mm.
    small_bore_radius, pocket_radius, pocket_depth : float
        A small bore between each pair of bolt holes, in a pocket on the front face, mm.
    spoke_width : float
        Spoke width, mm (spokes have an elliptic cross-section, width x thickness).
    spoke_z : tuple of float
        z range of the spokes, mm.
    spoke_pocket_depth : float
        Height of the weight-saving cavity low in each spoke, mm (0: none).
    rim_inner, rim_outer, flange_radius : float
        Rim barrel radii and the flanges' outer radius, mm.
    rim_z : tuple of float
        z range of the barrel, mm.
    flange_thickness : float
        Thickness of each flange along z, mm.
    angle : float
        Angle of the first spoke from the +x axis, rad.
    material : Material

    Examples
    --------
    >>> wheel = Wheel()
    >>> a = wheel.spoke_angles[0]
    >>> o = np.array([84.0 * np.cos(a), 84.0 * np.sin(a), -500.0])  # along z through a spoke
    >>> round(float(wheel.path_lengths(o, [[0.0, 0.0, 1.0]])[0]), 9)  # the spoke's thickness
    22.0
    """

    hub_radius: float = 76.0
    hub_z: tuple[float, float] = (-36.0, -6.0)
    bore_radius: float = 28.0
    n_spokes: int = 5
    bolt_circle_radius: float = 50.0
    bolt_radius: float = 7.0
    seat_radius: float = 11.5
    seat_depth: float = 12.0
    small_bore_radius: float = 2.0
    pocket_radius: float = 8.0
    pocket_depth: float = 10.0
    spoke_width: float = 44.0
    spoke_z: tuple[float, float] = (-34.0, -12.0)
    spoke_pocket_depth: float = 9.0
    rim_inner: float = 150.0
    rim_outer: float = 157.0
    flange_radius: float = 172.0
    rim_z: tuple[float, float] = (-95.0, 60.0)
    flange_thickness: float = 8.0
    angle: float = np.deg2rad(-90.0 - 34.0)
    material: Material = field(default=ALUMINIUM)

    def __post_init__(self):
        def fail(message):
            raise ValueError(f"Wheel: {message}")

        values = [v for v in vars(self).values() if isinstance(v, float)]
        if not np.isfinite(values).all():
            fail("parameters must be finite")
        for name in ("hub_radius", "bore_radius", "bolt_radius", "seat_radius",
                     "small_bore_radius", "pocket_radius", "spoke_width", "rim_inner",
                     "flange_thickness"):
            if getattr(self, name) <= 0:
                fail(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("hub_z", "spoke_z", "rim_z"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                fail(f"{name} must be an increasing (low, high) pair, got {(lo, hi)}")
        if not self.bore_radius < self.bolt_circle_radius - self.seat_radius:
            fail("the bolt seats cut into the centre bore")
        if not self.bolt_circle_radius + self.seat_radius < self.hub_radius:
            fail("the bolt seats reach outside the hub")
        if not self.hub_radius < self.rim_inner < self.rim_outer < self.flange_radius:
            fail("need hub_radius < rim_inner < rim_outer < flange_radius")
        if not (self.bolt_radius < self.seat_radius and self.small_bore_radius
                < self.pocket_radius):
            fail("bolt and small bores must be narrower than their seats and pockets")
        if not (0 < self.seat_depth < self.hub_z[1] - self.hub_z[0]
                and 0 < self.pocket_depth < self.hub_z[1] - self.hub_z[0]):
            fail("seat and pocket depths must be within the hub thickness")
        half, ry = self.spoke_width / 2 - 7.0, self.spoke_width / 2
        room = (self.spoke_z[1] - self.spoke_z[0]) * np.sqrt(1.0 - (half / ry) ** 2) \
            if half > 0 else 0.0
        if not 0 <= self.spoke_pocket_depth < room:
            fail(f"spoke_pocket_depth must be within the spoke's section (< {room:.1f} mm)")
        if int(self.n_spokes) != self.n_spokes or self.n_spokes < 1:
            fail(f"n_spokes must be an integer >= 1, got {self.n_spokes}")
        if not (self.rim_z[0] <= self.spoke_z[0] and self.spoke_z[1] <= self.rim_z[1]):
            fail("the spokes must lie within the rim's z range")
        gap = 2 * self.hub_radius * np.sin(np.pi / self.n_spokes)
        if self.n_spokes > 1 and not self.spoke_width < gap:
            fail("the spokes are too wide for their number")

    # -- layout ----------------------------------------------------------------------------
    @property
    def spoke_angles(self) -> np.ndarray:
        """Angles of the spokes (and bolt holes) from +x, rad, (n_spokes,)."""
        return self.angle + 2 * np.pi * np.arange(self.n_spokes) / self.n_spokes

    def bolt_hole_centres(self) -> np.ndarray:
        """Axes of the bolt holes on the front face, (n_spokes, 3) mm."""
        a = self.spoke_angles
        r = self.bolt_circle_radius
        return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(a.shape, self.hub_z[1])])

    def small_bore_centres(self) -> np.ndarray:
        """Axes of the small bores (between the bolt holes) on the front face, (n, 3) mm."""
        a = self.spoke_angles + np.pi / self.n_spokes
        r = self.bolt_circle_radius
        return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(a.shape, self.hub_z[1])])

    @property
    def _hub_mid(self) -> float:
        return (self.hub_z[0] + self.hub_z[1]) / 2

    @property
    def _hub_dome(self) -> np.ndarray:
        """Semi-axes of the oblate ellipsoid that rounds the hub's rim (the hub is the disc
        intersected with it): it clears the full thickness out to the bolt seats' outer edge,
        and thins the hub towards its rim like a casting's fillet."""
        half = (self.hub_z[1] - self.hub_z[0]) / 2
        inner = self.bolt_circle_radius + self.seat_radius + 0.5
        radius = self.hub_radius + 6.0
        height = half / np.sqrt(1.0 - (inner / radius) ** 2)
        return np.array([radius, radius, height])

    def _hub_cuts(self):
        """Disjoint stepped holes in the hub: (cx, cy, radius, z0, z1) each."""
        z0, z1 = self.hub_z
        cuts = []
        for cx, cy, _ in self.bolt_hole_centres():
            cuts += [(cx, cy, self.seat_radius, z1 - self.seat_depth, z1),
                     (cx, cy, self.bolt_radius, z0, z1 - self.seat_depth)]
        for cx, cy, _ in self.small_bore_centres():
            cuts += [(cx, cy, self.pocket_radius, z1 - self.pocket_depth, z1),
                     (cx, cy, self.small_bore_radius, z0, z1 - self.pocket_depth)]
        return cuts

    @property
    def _spoke_section(self) -> tuple[float, float, float]:
        """The spoke's elliptic cross-section: centre z, semi-axes along y and z, mm."""
        z0, z1 = self.spoke_z
        return (z0 + z1) / 2, self.spoke_width / 2, (z1 - z0) / 2

    def _spoke_pocket(self):
        """The weight-saving pocket of a spoke in its local frame: (low, high) of a box.

        It sits low in the elliptic section, its bottom corners on the section's outline,
        so it lies inside the spoke.
        """
        margin = 14.0
        zc, ry, rz = self._spoke_section
        half = ry - 7.0
        bottom = zc - rz * np.sqrt(1.0 - (half / ry) ** 2)
        return (np.array([self.hub_radius + margin, -half, bottom]),
                np.array([self.rim_inner - margin, half, bottom + self.spoke_pocket_depth]))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(low (3,), high (3,))``, mm."""
        r = self.flange_radius
        zlo = min(self.rim_z[0] - self.flange_thickness, self.hub_z[0])
        zhi = max(self.rim_z[1] + self.flange_thickness, self.hub_z[1])
        return np.array([-r, -r, zlo]), np.array([r, r, zhi])

    # -- path lengths ----------------------------------------------------------------------
    @staticmethod
    def _annulus(o, d, r_in, r_out, z0, z1) -> np.ndarray:
        zs = rays.slab(o, d, 2, z0, z1)
        outer = rays.interval_length(*rays.intersect(zs, rays.cylinder_z(o, d, 0.0, 0.0, r_out)))
        inner = rays.interval_length(*rays.intersect(zs, rays.cylinder_z(o, d, 0.0, 0.0, r_in)))
        return outer - inner

    @staticmethod
    def _xy_at(o, d, z) -> np.ndarray:
        """Where rays cross the plane at height z, (N, 2) (rays here are never parallel)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z - o[2]) / d[:, 2]
        return o[:2] + t[:, None] * d[:, :2]

    def _hub(self, o, d) -> np.ndarray:
        zs = rays.slab(o, d, 2, *self.hub_z)
        disc = rays.intersect(zs, rays.cylinder_z(o, d, 0.0, 0.0, self.hub_radius),
                              rays.ellipsoid(o, d, [0.0, 0.0, self._hub_mid], self._hub_dome))
        total = rays.interval_length(*disc)
        hit = np.flatnonzero(total > 0)
        if hit.size == 0:
            return total
        dh = d[hit]
        sub = rays.interval_length(*rays.intersect(
            rays.slab(o, dh, 2, *self.hub_z), rays.cylinder_z(o, dh, 0.0, 0.0, self.bore_radius)))
        # the ray's footprint over the hub's thickness: a cut can only be hit by rays whose
        # footprint box comes within its radius (a cheap, conservative cull)
        p0, p1 = self._xy_at(o, dh, self.hub_z[0]), self._xy_at(o, dh, self.hub_z[1])
        lo, hi = np.minimum(p0, p1), np.maximum(p0, p1)
        flat = ~np.isfinite(lo).all(axis=1) | ~np.isfinite(hi).all(axis=1)
        lo[flat], hi[flat] = -np.inf, np.inf  # rays parallel to the hub's faces: keep them
        for cx, cy, r, z0, z1 in self._hub_cuts():
            near = np.flatnonzero((lo[:, 0] < cx + r) & (hi[:, 0] > cx - r)
                                  & (lo[:, 1] < cy + r) & (hi[:, 1] > cy - r))
            if near.size == 0:
                continue
            dn = dh[near]
            sub[near] += rays.interval_length(*rays.intersect(
                rays.slab(o, dn, 2, z0, z1), rays.cylinder_z(o, dn, cx, cy, r)))
        total[hit] -= sub
        return total

    def _spokes(self, o, d) -> np.ndarray:
        total = self._annulus(o, d, self.hub_radius, self.rim_inner, *self.spoke_z)
        hit = np.flatnonzero(total > 0)
        out = np.zeros(len(d))
        if hit.size == 0:
            return out
        dh = d[hit]
        half = self.spoke_width / 2
        zc, ry, rz = self._spoke_section
        far = self.rim_inner + half
        p_low, p_high = self._spoke_pocket()
        acc = np.zeros(hit.size)
        p0, p1 = self._xy_at(o, dh, self.spoke_z[0]), self._xy_at(o, dh, self.spoke_z[1])
        for a in self.spoke_angles:
            # cull: rays whose footprint lies wholly on one side of the spoke's strip
            normal = np.array([-np.sin(a), np.cos(a)])
            with np.errstate(invalid="ignore"):  # NaN footprints (parallel rays) stay near
                s0 = p0[:, 0] * normal[0] + p0[:, 1] * normal[1]
                s1 = p1[:, 0] * normal[0] + p1[:, 1] * normal[1]
            near = np.flatnonzero(~(((s0 > half) & (s1 > half)) | ((s0 < -half) & (s1 < -half))))
            if near.size == 0:
                continue
            rot = _rot_z(a)
            lo_, ld = rays.to_local(o, dh[near], rot, np.zeros(3))
            spoke = rays.intersect(rays.slab(lo_, ld, 0, 0.0, far),
                                   rays.elliptic_cylinder(lo_, ld, 0, (0.0, zc), (ry, rz)))
            part = rays.interval_length(*rays.intersect(
                spoke, rays.cylinder_z(lo_, ld, 0.0, 0.0, self.rim_inner)))
            part -= rays.interval_length(*rays.intersect(
                spoke, rays.cylinder_z(lo_, ld, 0.0, 0.0, self.hub_radius)))
            if self.spoke_pocket_depth > 0:
                part -= rays.interval_length(*rays.box(lo_, ld, p_low, p_high))
            acc[near] += part
        out[hit] = acc
        return out

    def _rim(self, o, d) -> np.ndarray:
        z0, z1 = self.rim_z
        t = self.flange_thickness
        return (self._annulus(o, d, self.rim_inner, self.rim_outer, z0, z1)
                + self._annulus(o, d, self.rim_outer, self.flange_radius, z0, z0 + t)
                + self._annulus(o, d, self.rim_outer, self.flange_radius, z1 - t, z1))

    def _lengths(self, o, d) -> np.ndarray:
        total = self._hub(o, d) + self._spokes(o, d) + self._rim(o, d)
        return np.maximum(total, 0.0)

    # -- membership ------------------------------------------------------------------------
    def contains(self, points) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) mm inside the metal of hub, spokes and rim.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Wheel coordinates, mm.

        Returns
        -------
        ndarray of bool, shape (N,)

        Raises
        ------
        ValueError
            When ``points`` is not of shape (N, 3) or (3,), or holds NaN or infinite values.
        """
        p = as_points(points, 3)
        x, y, z = p.T
        r = np.hypot(x, y)

        def within(v, lo, hi):
            return (v > lo) & (v < hi)

        hub = within(r, self.bore_radius, self.hub_radius) & within(z, *self.hub_z)
        dome = self._hub_dome
        hub &= (r / dome[0]) ** 2 + ((z - self._hub_mid) / dome[2]) ** 2 < 1.0
        for cx, cy, rad, z0, z1 in self._hub_cuts():
            hub &= ~(((x - cx) ** 2 + (y - cy) ** 2 < rad * rad) & within(z, z0, z1))
        spokes = np.zeros(len(p), dtype=bool)
        annulus = within(r, self.hub_radius, self.rim_inner) & within(z, *self.spoke_z)
        p_low, p_high = self._spoke_pocket()
        zc, ry, rz = self._spoke_section
        for a in self.spoke_angles:
            local = p @ _rot_z(a)
            in_box = (local[:, 0] > 0) & ((local[:, 1] / ry) ** 2
                                          + ((local[:, 2] - zc) / rz) ** 2 < 1.0)
            in_pocket = ((local > p_low) & (local < p_high)).all(axis=1)
            spokes |= annulus & in_box & ~(in_pocket & (self.spoke_pocket_depth > 0))
        z0, z1 = self.rim_z
        t = self.flange_thickness
        rim = within(r, self.rim_inner, self.rim_outer) & within(z, z0, z1)
        rim |= within(r, self.rim_outer - 1e-9, self.flange_radius) & (
            within(z, z0, z0 + t) | within(z, z1 - t, z1))
        return hub | spokes | rim
