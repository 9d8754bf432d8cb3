"""Where flaws go and where they show: random placement inside metal, per-frame truth boxes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry import Pose, ProjectionModel
from .detector import Detector
from .flaws import Void, gas_pore, shrinkage_cluster
from .phantom import Phantom


@dataclass(frozen=True)
class Flaw:
    """One flaw: a gas pore (one void) or a shrinkage cluster (several), with an id.

    Attributes
    ----------
    flaw_id : int
        1-based id, as in flaws.json.
    voids : tuple of Void
    kind : str
        ``"pore"`` or ``"shrinkage"``.
    """

    flaw_id: int
    voids: tuple[Void, ...]
    kind: str = "pore"

    @property
    def position_mm(self) -> np.ndarray:
        """The flaw's centre: the volume-weighted centroid of its voids, (3,) mm.

        The missing material is what the images show, so this is the point whose projection
        is the centroid of the flaw's image (for a pore: its centre; for a shrinkage cluster
        not its first void, which may sit millimetres off the cluster's middle).
        """
        volume = np.array([np.prod(v.semi_axes) for v in self.voids])
        centres = np.array([v.centre for v in self.voids])
        return (volume[:, None] * centres).sum(axis=0) / volume.sum()

    @property
    def size_mm(self) -> np.ndarray:
        """Extent of the flaw: the pore's diameters, or the cluster's bounding box, (3,) mm."""
        if len(self.voids) == 1:
            return self.voids[0].size_mm
        pts = np.vstack([v.surface(60) for v in self.voids])
        return pts.max(axis=0) - pts.min(axis=0)

    @property
    def volume_mm3(self) -> float:
        """The metal the flaw lacks: the volume of its voids, mm^3."""
        return float(sum(v.volume_mm3 for v in self.voids))

    @property
    def equivalent_diameter_mm(self) -> float:
        """Diameter of the sphere of the flaw's volume, mm (the inspection's sizes,
        :mod:`epiray.inspection.sizing`, are diameters of an equivalent sphere too). A
        pore's is about its diameter (less when it is elongated); a shrinkage cluster's is
        far less than its extent, its voids being small and apart."""
        return float(np.cbrt(6.0 * self.volume_mm3 / np.pi))

    def box(self, model: ProjectionModel, pose: Pose, image_size) -> np.ndarray | None:
        """Pixel box ``[x1, y1, x2, y2]`` (0-based, integers) bounding the flaw's image.

        None when the flaw does not project fully into the image.

        Parameters
        ----------
        model : ProjectionModel
        pose : Pose
            Pose of the part in this view.
        image_size : tuple of int
            ``(width, height)``, pixels.

        Returns
        -------
        ndarray, shape (4,), or None
            Whole pixel numbers (float64), px.

        Raises
        ------
        ValueError
            When the X-ray source is inside one of the flaw's voids.
        """
        outline = np.vstack([v.silhouette(model, pose) for v in self.voids])
        if not np.isfinite(outline).all():
            return None
        low = np.floor(outline.min(axis=0))
        high = np.ceil(outline.max(axis=0))
        w, h = image_size
        if low[0] < 0 or low[1] < 0 or high[0] > w - 1 or high[1] > h - 1:
            return None
        return np.concatenate([low, high])

    def to_record(self, frames: Sequence[int], boxes: Sequence | None = None) -> dict:
        """The flaws.json record (:mod:`epiray.io.flaws`); ``boxes``: the flaw's
        ground-truth box in each of ``frames``.

        Parameters
        ----------
        frames : sequence of int
            The frames in which the flaw has a ground-truth box.
        boxes : sequence of array_like, shape (4,), optional
            Its box ``[x1, y1, x2, y2]`` in each of ``frames``, 0-based px (stored as int).

        Returns
        -------
        dict
            ``id``, ``kind``, ``position_mm``, ``size_mm``, ``equivalent_diameter_mm``,
            ``frames`` and, when given, ``boxes``.
        """
        record = {"id": self.flaw_id, "kind": self.kind,
                  "position_mm": self.position_mm.tolist(), "size_mm": self.size_mm.tolist(),
                  "equivalent_diameter_mm": self.equivalent_diameter_mm,
                  "frames": [int(f) for f in frames]}
        if boxes is not None:
            record["boxes"] = [[int(v) for v in box] for box in boxes]
        return record


def visible(model: ProjectionModel, pose: Pose, points: np.ndarray, image_size,
            detector: Detector | None, margin_px: float = 12.0) -> np.ndarray:
    """Mask of points whose image lies inside the image and the field of view with a margin.

    Parameters
    ----------
    model : ProjectionModel
    pose : Pose
        Pose of the part in this view.
    points : ndarray, shape (N, 3)
        Part coordinates, mm.
    image_size : tuple of int
        ``(width, height)``, pixels.
    detector : Detector or None
        Its circular field of view (centred on the image when ``fov_centre_px`` is None);
        None, or a detector without one: the image alone.
    margin_px : float
        Distance kept from the image's border and the field of view's rim, px.

    Returns
    -------
    ndarray of bool, shape (N,)
        False also where the model has no image of the point.
    """
    px = model.project(points, pose, on_invalid="nan")
    w, h = image_size
    ok = np.isfinite(px).all(axis=1)
    x, y = px[:, 0], px[:, 1]
    with np.errstate(invalid="ignore"):
        ok &= (x >= margin_px) & (x <= w - 1 - margin_px) & (y >= margin_px) & (
            y <= h - 1 - margin_px)
        if detector is not None and detector.fov_radius_px is not None:
            cx, cy = detector.fov_centre_px or ((w - 1) / 2, (h - 1) / 2)
            ok &= np.hypot(x - cx, y - cy) <= detector.fov_radius_px - margin_px
    return ok


def flaw_contrast(flaw: Flaw, part: Phantom, model: ProjectionModel, poses: Sequence[Pose],
                  detector: Detector, spectrum) -> tuple[np.ndarray, np.ndarray]:
    """Expected grey-level contrast of a flaw's centre in each view, and the pixel noise there.

    Along the beam through the flaw's centre: the grey value of the metal without the flaw
    minus with it, through the detector's grey scale (``dark + (white - dark) T ** gamma``,
    8-bit units; blur, glare and the field of view's fall-off are left out). The noise is
    the quantum noise of that pixel after the intensifier's blur (a Gaussian of sigma ``s``
    averages about ``4 pi s^2`` pixels) and the read noise.

    Parameters
    ----------
    flaw : Flaw
    part : Phantom
        The flawless part (its material and path lengths).
    model : ProjectionModel
    poses : sequence of Pose
        The V views.
    detector : Detector
        Grey scale, ``photons_per_pixel``, ``intensifier_sigma_px`` and ``read_noise``.
    spectrum : Spectrum

    Returns
    -------
    contrast : ndarray, (V,)
        Grey levels (8-bit scale), > 0 for a void.
    noise : ndarray, (V,)
        Standard deviation of one pixel there, grey levels.
    """
    from .physics import transmission

    centre = flaw.position_mm
    contrast, noise = np.zeros(len(poses)), np.zeros(len(poses))
    for k, pose in enumerate(poses):
        source = model.view_pose(pose).source_in_casting
        d = (centre - source) / np.linalg.norm(centre - source)
        length = float(part.path_lengths(source, d[None])[0])
        chord = sum(float(v.chords(source, d[None])[0]) for v in flaw.voids)
        t_metal, t_flaw = transmission(np.array([length, max(length - chord, 0.0)]),
                                       part.material, spectrum)
        span, g = detector.white - detector.dark, detector.gamma
        contrast[k] = span * (t_flaw ** g - t_metal ** g)
        photons = detector.photons_per_pixel * t_metal * 4 * np.pi * max(
            detector.intensifier_sigma_px, 0.5) ** 2
        relative = 1.0 / np.sqrt(photons) if np.isfinite(photons) and photons > 0 else 0.0
        noise[k] = np.hypot(span * g * t_metal ** g * relative, detector.read_noise)
    return contrast, noise


def truth_boxes(flaws: Sequence[Flaw], model: ProjectionModel, poses: dict[int, Pose],
                image_size, detector: Detector | None = None) -> tuple[dict, dict, dict]:
    """Ground-truth boxes per frame and the frames of each flaw.

    A flaw has a box in a frame when its centre is inside the field of view (with a margin)
    and its whole image is inside the image.

    Parameters
    ----------
    flaws : sequence of Flaw
    model : ProjectionModel
    poses : dict
        frame -> Pose.
    image_size : tuple of int
        ``(width, height)``, pixels.
    detector : Detector, optional
        Its field of view (see :func:`visible`); None: the image alone.

    Returns
    -------
    boxes : dict
        frame -> (K, 4) ``[x1, y1, x2, y2]`` 0-based.
    frames : dict
        flaw id -> sorted list of frames.
    flaw_boxes : dict
        flaw id -> its box in each of those frames, list of (4,) arrays.
    """
    boxes: dict[int, list] = {}
    frames: dict[int, list] = {f.flaw_id: [] for f in flaws}
    flaw_boxes: dict[int, list] = {f.flaw_id: [] for f in flaws}
    for frame, pose in sorted(poses.items()):
        for flaw in flaws:
            if not visible(model, pose, flaw.position_mm[None], image_size, detector)[0]:
                continue
            box = flaw.box(model, pose, image_size)
            if box is not None:
                boxes.setdefault(frame, []).append(box)
                frames[flaw.flaw_id].append(frame)
                flaw_boxes[flaw.flaw_id].append(box)
    return {k: np.array(v) for k, v in boxes.items()}, frames, flaw_boxes


def random_flaws(part: Phantom, n: int, rng: np.random.Generator, *,
                 model: ProjectionModel | None = None, poses: Sequence[Pose] = (),
                 image_size=(768, 572), detector: Detector | None = None,
                 size_mm=(1.0, 8.0), shrinkage_fraction: float = 0.25,
                 min_views: int = 3, accept=None, start_id: int = 1) -> list[Flaw]:
    """Place ``n`` disjoint flaws at random inside the metal of a part.

    Parameters
    ----------
    part : Phantom
        Where the metal is (``part.contains``).
    n : int
        Number of flaws.
    rng : numpy.random.Generator
    model, poses, image_size, detector : optional
        When poses are given, each flaw must be visible in at least ``min_views`` of them.
    size_mm : (float, float)
        Range of pore diameters (shrinkage clusters: their overall extent), mm.
    shrinkage_fraction : float
        Fraction of the flaws that are shrinkage clusters.
    min_views : int
        Poses in which a flaw's centre must be visible (at most all of them).
    accept : callable, optional
        Extra test ``accept(voids) -> bool`` (e.g. contrast on real images).
    start_id : int
        Id of the first flaw; the others follow.

    Returns
    -------
    list of Flaw

    Raises
    ------
    ValueError
        When the part has too little visible metal to place the flaws.
    """
    lo_size, hi_size = size_mm
    if not 0 < lo_size <= hi_size:
        raise ValueError(f"flaw sizes must be 0 < min <= max mm, got {size_mm}")
    if n < 0:
        raise ValueError(f"the number of flaws must be >= 0, got {n}")
    low, high = part.bounds
    flaws: list[Flaw] = []
    taken: list[Void] = []
    for _ in range(40):
        if len(flaws) == n:
            break
        points = rng.uniform(low, high, (4000, 3))
        points = points[part.contains(points)]
        if poses and model is not None and len(points):
            views = sum(visible(model, p, points, image_size, detector).astype(int)
                        for p in poses)
            points = points[views >= min(min_views, len(poses))]
        for centre in points:
            if len(flaws) == n:
                break
            flaw_id = start_id + len(flaws)
            size = rng.uniform(lo_size, hi_size)
            if rng.uniform() < shrinkage_fraction:
                voids = shrinkage_cluster(centre, size, rng, flaw_id,
                                          size_mm=(max(lo_size, 0.4 * size) * 0.4,
                                                   max(lo_size, 0.4 * size)))
                kind = "shrinkage"
                if Flaw(0, tuple(voids)).size_mm.max() < lo_size:
                    continue  # a cluster that came out smaller than the sizes asked for
            else:
                voids = [gas_pore(centre, size, rng, flaw_id)]
                kind = "pore"
            if not all(part.contains(np.vstack([v.centre, v.surface()])).all() for v in voids):
                continue
            if any(np.linalg.norm(v.centre - t.centre) < v.bounding_radius + t.bounding_radius
                   + 1.0 for v in voids for t in taken):
                continue
            if accept is not None and not accept(voids):
                continue
            flaws.append(Flaw(flaw_id, tuple(voids), kind))
            taken.extend(voids)
    if len(flaws) < n:
        raise ValueError(f"could place only {len(flaws)} of {n} flaws inside the visible metal "
                         f"(sizes {size_mm} mm); use fewer or smaller flaws")
    return flaws
