"""Simulated calibration images of a :class:`PlateSpec`: missing holes, marker, dust.

A thin wrapper over the simulator: the plate is a :class:`~epiray.simulation.HolePlate` with
the spec's missing holes and larger marker holes, the dust real steel particles lying on its
metal (:func:`~epiray.simulation.random_dust`), the image a supersampled
:func:`~epiray.simulation.render` through the imaging model.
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
        Pixel positions of the dust particles (their projected centres).
    """

    image: np.ndarray
    present: np.ndarray
    missing: np.ndarray
    dust: np.ndarray


def plate_phantom(spec: PlateSpec, *, hole_diameter: float = 4.0,
                  marker_diameter: float = 6.5, thickness: float = 2.0, missing: float = 0.0,
                  rng=None):
    """The :class:`~epiray.simulation.HolePlate` of a spec, with random holes left out.

    Parameters
    ----------
    spec : PlateSpec
        Odd ``rows`` and ``cols``: the spec's origin hole is then the plate's centre, so plate
        coordinates of the spec and of the HolePlate agree.
    hole_diameter, marker_diameter, thickness : float
        mm; the spec's marker holes get ``marker_diameter``.
    missing : float
        Fraction of the non-marker holes left out at random.
    rng : numpy.random.Generator or int, optional

    Returns
    -------
    plate : HolePlate
    every : ndarray of int, shape (rows*cols, 2)
        Spec indices ``(i, j)`` of all grid positions, in the plate's row-major order.
    gone : ndarray of bool, shape (rows*cols,)
        Which of them are left out.

    Examples
    --------
    >>> plate, every, gone = plate_phantom(PlateSpec(12.0, 3, 5), missing=0.0)
    >>> plate.hole_diameters_mm[1].tolist(), every[7].tolist()  # the L marker's first row
    ([4.0, 4.0, 6.5, 6.5, 6.5], [0, 0])
    """
    from ..simulation import HolePlate

    if spec.rows is None or spec.cols is None or spec.rows % 2 == 0 or spec.cols % 2 == 0:
        raise ValueError("synthetic plates need odd rows and cols in the PlateSpec")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    (i0, i1), (j0, j1) = spec.index_range()
    # every hole (i, j) of the spec, row-major over the HolePlate's (row, col) = (j, i) grid
    gi, gj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1))
    is_marker = np.zeros(gi.shape, bool)
    if spec.marker is not None:
        m = np.array(spec.marker)
        if not ((m[:, 0] >= i0) & (m[:, 0] <= i1) & (m[:, 1] >= j0) & (m[:, 1] <= j1)).all():
            raise ValueError(f"the plate marker {spec.marker} does not fit a "
                             f"{spec.rows} x {spec.cols} plate")
        is_marker[m[:, 1] - j0, m[:, 0] - i0] = True
    gone = (rng.random(gi.shape) < missing) & ~is_marker
    plate = HolePlate(spec.pitch, hole_diameter, thickness, spec.rows, spec.cols,
                      present=~gone,
                      hole_diameters_mm=np.where(is_marker, marker_diameter, hole_diameter))
    return plate, np.column_stack([gi.ravel(), gj.ravel()]), gone.ravel()


def synthetic_plate_image(model: ProjectionModel, pose: Pose, spec: PlateSpec, *,
                          hole_diameter: float = 4.0, marker_diameter: float = 6.5,
                          thickness: float = 2.0, missing: float = 0.1, dust: int = 4,
                          image_size=(768, 572), detector=None, seed: int = 0,
                          supersample: int = 3, dust_diameter=(1.0, 2.0)) -> SyntheticPlate:
    """Render a plate with random missing holes, an orientation marker and dust.

    Parameters
    ----------
    model : ProjectionModel
    pose : Pose
        Plate -> X-ray transform (plate coordinates of ``spec``).
    spec : PlateSpec
        Odd ``rows`` and ``cols`` (the plate's centre is then the origin hole).
    hole_diameter, marker_diameter, thickness : float
        mm (an aluminium plate).
    missing : float
        Fraction of (non-marker) holes left out at random.
    dust : int
        Number of steel dust spheres lying on metal on the face z = -thickness/2 (the source
        side unless the pose flips the plate), at positions that project into the middle
        60 % of the image (where they are seen).
    image_size : tuple of int
    detector : epiray.simulation.Detector, optional
    seed : int
        Seed of the missing holes, the dust and the noise.
    supersample : int
        Beams per pixel along each axis (see :func:`epiray.simulation.render`); with 1 the
        point sampling alone puts 0.05-0.07 px of error into noise-free centroids.
    dust_diameter : float or (float, float)
        Dust (grit) sphere diameter or range, mm; the default makes specks of about the
        contrast the detection must ignore (30-50 grey levels), smaller ones barely show
        through the detector blur.

    Returns
    -------
    SyntheticPlate

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> spec = PlateSpec(12.0, 21, 29)
    >>> sim = synthetic_plate_image(HyperbolicModel.c0001(), Pose(np.eye(3), [0, 0, 800.0]),
    ...                             spec, seed=1)
    >>> sim.image.shape, len(sim.present) + len(sim.missing), sim.dust.shape
    ((572, 768), 609, (4, 2))
    """
    from ..simulation import Assembly, Detector, random_dust, render

    rng = np.random.default_rng(seed)
    plate, every, gone = plate_phantom(spec, hole_diameter=hole_diameter,
                                       marker_diameter=marker_diameter, thickness=thickness,
                                       missing=missing, rng=rng)
    noise_seed = int(rng.integers(2 ** 31))
    w, h = image_size

    def in_view(centres):
        px = model.project(centres, pose, on_invalid="nan")
        return ((px[:, 0] > 0.2 * w) & (px[:, 0] < 0.8 * w) & (px[:, 1] > 0.2 * h)
                & (px[:, 1] < 0.8 * h))

    particles = random_dust(plate, dust, rng, dust_diameter, accept=in_view)
    phantom = Assembly([plate, particles]) if dust else plate
    image = render(model, phantom, pose, image_size, detector=detector or Detector(),
                   seed=noise_seed, supersample=supersample)
    specks = (model.project(particles.centres, pose, on_invalid="nan") if dust
              else np.zeros((0, 2)))
    return SyntheticPlate(image=image, present=every[~gone], missing=every[gone], dust=specks)
