"""Simulated calibration images of a :class:`PlateSpec`: missing holes, marker, dust.

Built on :func:`epiray.simulation.render`, whose :class:`~epiray.simulation.HolePlate` has
identical holes on a full grid. Missing holes and the larger marker holes are composited
from renders of the same plate with tiny and with large holes, cell by cell (the cells meet
on plain metal, so the seams are invisible); dust is a few absorbing Gaussian specks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.model import ProjectionModel
from ..geometry.pose import Pose
from .plate import PlateSpec


@dataclass(frozen=True)
class SyntheticPlate:
    """A simulated plate image and its truth.

    Attributes
    ----------
    image : ndarray, shape (height, width)
    present : ndarray of int, shape (K, 2)
        Plate indices ``(i, j)`` of the holes that exist.
    missing : ndarray of int, shape (M, 2)
        Indices of the holes left out.
    dust : ndarray, shape (D, 2)
        Pixel positions of the dust specks.
    """

    image: np.ndarray
    present: np.ndarray
    missing: np.ndarray
    dust: np.ndarray


def _cell_index(model, pose, spec: PlateSpec, size) -> np.ndarray:
    """Plate index (i, j) of the grid cell each pixel's beam crosses, shape (h, w, 2)."""
    w, h = size
    gx, gy = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    origin, d = model.backproject(np.column_stack([gx.ravel(), gy.ravel()]), pose)
    with np.errstate(divide="ignore", invalid="ignore"):
        hit = origin + (-origin[2] / d[:, 2])[:, None] * d  # the beam meets z = 0
    ij = np.rint(hit[:, :2] / spec.pitch)
    ij[~np.isfinite(ij)] = 10 ** 6
    return ij.astype(np.int64).reshape(h, w, 2)


def synthetic_plate_image(model: ProjectionModel, pose: Pose, spec: PlateSpec, *,
                          hole_diameter: float = 4.0, marker_diameter: float = 6.5,
                          thickness: float = 2.0, missing: float = 0.1, dust: int = 4,
                          image_size=(768, 572), detector=None, seed: int = 0
                          ) -> SyntheticPlate:
    """Render a plate with random missing holes, an orientation marker and dust.

    Parameters
    ----------
    model : ProjectionModel
    pose : Pose
        Plate -> X-ray transform (plate coordinates of ``spec``).
    spec : PlateSpec
        Odd ``rows`` and ``cols`` (the plate's centre is then the origin hole).
    hole_diameter, marker_diameter, thickness : float
        mm.
    missing : float
        Fraction of (non-marker) holes left out at random.
    dust : int
        Number of dust specks.
    image_size : tuple of int
    detector : epiray.simulation.Detector, optional
    seed : int

    Returns
    -------
    SyntheticPlate

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> spec = PlateSpec(12.0, 21, 29)
    >>> sim = synthetic_plate_image(HyperbolicModel.c0001(), Pose(np.eye(3), [0, 0, 800.0]),
    ...                             spec, seed=1)
    >>> sim.image.shape, len(sim.present) + len(sim.missing)
    ((572, 768), 609)
    """
    from ..simulation import Detector, HolePlate, render

    if spec.rows is None or spec.cols is None or spec.rows % 2 == 0 or spec.cols % 2 == 0:
        raise ValueError("synthetic plates need odd rows and cols in the PlateSpec")
    rng = np.random.default_rng(seed)
    detector = detector or Detector()
    (i0, i1), (j0, j1) = spec.index_range()
    gi, gj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1))
    every = np.column_stack([gi.ravel(), gj.ravel()])
    marker = set() if spec.marker is None else {tuple(m) for m in spec.marker}
    is_marker = np.array([tuple(p) in marker for p in every.tolist()], bool)
    gone = (rng.random(len(every)) < missing) & ~is_marker

    def plate(diameter):
        return HolePlate(spec.pitch, diameter, thickness, spec.rows, spec.cols)

    image = render(model, plate(hole_diameter), pose, image_size, detector=detector,
                   seed=int(rng.integers(2 ** 31)))
    cells = _cell_index(model, pose, spec, image_size)
    flat = (cells[..., 0] - i0) * 10007 + (cells[..., 1] - j0)
    keys = (every[:, 0] - i0) * 10007 + (every[:, 1] - j0)
    for chosen, diameter in ((gone, 0.02), (is_marker, marker_diameter)):
        if chosen.any():
            other = render(model, plate(diameter), pose, image_size, detector=detector,
                           seed=int(rng.integers(2 ** 31)))
            where = np.isin(flat, keys[chosen])
            image[where] = other[where]
    w, h = image_size
    specks = np.column_stack([rng.uniform(0.2 * w, 0.8 * w, dust),
                              rng.uniform(0.2 * h, 0.8 * h, dust)])
    if dust:
        yy, xx = np.mgrid[0:h, 0:w]
        absorb = np.zeros((h, w))
        for (x, y), s in zip(specks, rng.uniform(1.5, 4.0, dust), strict=True):
            absorb += 0.35 * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * s * s))
        dark = detector.dark * (image.dtype.itemsize > 1 and 257 or 1)
        value = dark + (image.astype(float) - dark) * np.clip(1 - absorb, 0, 1)
        image = np.clip(np.rint(value), 0, np.iinfo(image.dtype).max).astype(image.dtype)
    return SyntheticPlate(image=image, present=every[~gone], missing=every[gone], dust=specks)
