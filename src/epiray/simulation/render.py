"""Ray casting: beams through the imaging model, Beer-Lambert, the detector chain.

One beam per pixel, or s x s spread over it (``supersample``).

The beams come from the same :class:`~epiray.geometry.ProjectionModel` that projects points, so
a simulated image carries exactly the model's distortion: a casting point projected with
``model.project`` lands where the simulator draws it.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Pose, ProjectionModel
from .detector import Detector, detect
from .phantom import Phantom
from .physics import Spectrum, mixed_transmission

DEFAULT_IMAGE_SIZE = (768, 572)


def default_spectrum() -> Spectrum:
    """The default tube: 100 kVp, Kramers' law, 1 mm Be window + 2 mm Al added filtration."""
    from .physics import ALUMINIUM, BERYLLIUM

    return Spectrum.kramers(100.0, filtration=[(BERYLLIUM, 1.0), (ALUMINIUM, 2.0)])


def _spectrum(spectrum: Spectrum | None, energy_kev: float | None) -> Spectrum:
    if spectrum is not None and energy_kev is not None:
        raise ValueError("give either spectrum or energy_kev, not both")
    if energy_kev is not None:
        return Spectrum.monochromatic(energy_kev)
    return spectrum if spectrum is not None else default_spectrum()


def check_pose(model: ProjectionModel, phantom: Phantom, pose: Pose) -> np.ndarray:
    """Refuse poses that put any part of the phantom behind the source or past the detector.

    Parameters
    ----------
    model : ProjectionModel
        Imaging model (its view pose and source-to-detector distance ``f``).
    phantom : Phantom
        Its bounding box is tested.
    pose : Pose
        Pose of the phantom in this view.

    Returns
    -------
    ndarray, shape (8,)
        Distances (mm, along the central beam) of the phantom's bounding-box corners.

    Raises
    ------
    ValueError
        Naming the offending distance.
    """
    z = model.view_pose(pose).apply(phantom.corners())[:, 2]
    if z.min() <= 0:
        raise ValueError(f"the pose puts the part behind the source: a corner of its bounding "
                         f"box is at Z = {z.min():.1f} mm (needs Z > 0; translation "
                         f"{np.round(pose.translation, 1).tolist()} mm)")
    if z.max() >= model.f:
        raise ValueError(f"the pose puts the part behind the detector: a corner is at "
                         f"Z = {z.max():.1f} mm >= f = {model.f:.1f} mm")
    return z


def pixel_grid(image_size) -> np.ndarray:
    """Pixel centres ``(x, y)`` of an image, row-major, shape (rows*cols, 2).

    Parameters
    ----------
    image_size : tuple of int
        ``(width, height)``, pixels.

    Returns
    -------
    ndarray, shape (height * width, 2)
        0-based pixel coordinates, px.

    Raises
    ------
    ValueError
        When the width or height is below 1.
    """
    w, h = (int(v) for v in image_size)
    if w < 1 or h < 1:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    return np.column_stack([gx.ravel(), gy.ravel()])


def subpixel_offsets(supersample: int) -> np.ndarray:
    """Offsets ``(dx, dy)`` (px) of the s x s beams sampling a pixel, shape (s*s, 2).

    The centres of an s x s grid of equal sub-pixels: ``(k + 1/2) / s - 1/2``, k = 0..s-1;
    ``supersample=1`` gives the pixel centre alone.

    Parameters
    ----------
    supersample : int
        s (>= 1).

    Returns
    -------
    ndarray, shape (s*s, 2)
        px.

    Raises
    ------
    ValueError
        When ``supersample`` is not an integer >= 1.

    Examples
    --------
    >>> subpixel_offsets(2).tolist()
    [[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]]
    """
    if int(supersample) != supersample or supersample < 1:
        raise ValueError(f"supersample must be an integer >= 1, got {supersample}")
    s = int(supersample)
    k = (np.arange(s) + 0.5) / s - 0.5
    gx, gy = np.meshgrid(k, k)
    return np.column_stack([gx.ravel(), gy.ravel()])


def _sub_beams(model: ProjectionModel, pose: Pose, image_size, supersample: int):
    """Yield ``(origin, directions (h*w, 3))`` for each of the s*s sub-pixel offsets."""
    pixels = pixel_grid(image_size)
    for offset in subpixel_offsets(supersample):
        yield model.backproject(pixels + offset if offset.any() else pixels, pose)


def path_length_image(model: ProjectionModel, phantom: Phantom, pose: Pose,
                      image_size=DEFAULT_IMAGE_SIZE, *, supersample: int = 1) -> np.ndarray:
    """Path length through the phantom of each pixel's beam.

    Parameters
    ----------
    model : ProjectionModel
        Imaging model (gives the beams).
    phantom : Phantom
        All its materials count (an :class:`~epiray.simulation.Assembly`: their sum).
    pose : Pose
        Pose of the phantom in this view.
    image_size : tuple of int
        ``(width, height)``, pixels.
    supersample : int
        s: the mean over s x s beams spread evenly over each pixel (1: the pixel centre).

    Returns
    -------
    ndarray, shape (height, width), float64
        mm of material along each pixel's beam (mean over its beams).

    Examples
    --------
    >>> from epiray import LinearModel, Pose
    >>> from epiray.simulation import HolePlate
    >>> model = LinearModel(1000.0, np.array([[5.0, 0, 32], [0, 5.0, 24], [0, 0, 1]]))
    >>> plate = HolePlate(10.0, 4.0, 3.0, 3, 3)
    >>> lengths = path_length_image(model, plate, Pose.from_manipulator(0, 0, 500, 0, 0, 0),
    ...                             (64, 48))
    >>> float(lengths[24, 32]), round(float(lengths[24, 60]), 3)  # a hole, then metal
    (0.0, 3.0)
    """
    check_pose(model, phantom, pose)
    w, h = (int(v) for v in image_size)
    total = np.zeros(w * h)
    for origin, directions in _sub_beams(model, pose, image_size, supersample):
        total += phantom._lengths(origin, directions)  # unit beams: no need to check them
    return (total / subpixel_offsets(supersample).shape[0]).reshape(h, w)


def transmission_image(model: ProjectionModel, phantom: Phantom, pose: Pose,
                       image_size=DEFAULT_IMAGE_SIZE, *, spectrum: Spectrum | None = None,
                       energy_kev: float | None = None, supersample: int = 1) -> np.ndarray:
    """Noise-free Beer-Lambert transmission of each pixel's beam, (height, width), in (0, 1].

    ``exp(-mu L)`` at ``energy_kev``, or the detector-weighted sum over a spectrum's bins
    (default: :func:`default_spectrum`), through each of the phantom's materials. With
    ``supersample`` s > 1 the *transmission* (not the path length) is averaged over s x s beams
    per pixel, as a pixel integrates the radiation falling on it: edges are then
    area-weighted instead of sampled at one point.

    Parameters
    ----------
    model : ProjectionModel
        Imaging model (gives the beams).
    phantom : Phantom
        Each of its materials attenuates with its own ``mu``.
    pose : Pose
        Pose of the phantom in this view.
    image_size : tuple of int
        ``(width, height)``, pixels.
    spectrum : Spectrum, optional
        Tube spectrum; default :func:`default_spectrum`.
    energy_kev : float, optional
        Monochromatic energy instead of a spectrum, keV.
    supersample : int
        s: the mean transmission of s x s beams spread evenly over each pixel (1: the pixel
        centre).

    Returns
    -------
    ndarray, shape (height, width), float64
        Transmitted fraction of the open-beam signal.

    Raises
    ------
    ValueError
        When the pose puts the phantom behind the source or past the detector, when both
        ``spectrum`` and ``energy_kev`` are given, or on a bad ``image_size`` or
        ``supersample``.

    Examples
    --------
    >>> from epiray import LinearModel, Pose
    >>> from epiray.simulation import Block
    >>> model = LinearModel(1000.0, np.array([[5.0, 0, 2], [0, 5.0, 2], [0, 0, 1]]))
    >>> pose = Pose.from_manipulator(0, 0, 500, 0, 0, 0)  # 10 px per mm at the block
    >>> block = Block((0.05, 100.0, 20.0))  # a 0.5 px wide strip along the middle column
    >>> t1 = transmission_image(model, block, pose, (5, 5), energy_kev=60.0)
    >>> t4 = transmission_image(model, block, pose, (5, 5), energy_kev=60.0, supersample=4)
    >>> t1[2].round(3).tolist(), t4[2].round(3).tolist()  # centre only / half the pixel
    ([1.0, 1.0, 0.223, 1.0, 1.0], [1.0, 1.0, 0.612, 1.0, 1.0])
    """
    check_pose(model, phantom, pose)
    spectrum = _spectrum(spectrum, energy_kev)
    w, h = (int(v) for v in image_size)
    total = np.zeros(w * h)
    for origin, directions in _sub_beams(model, pose, image_size, supersample):
        # the model's beams are unit vectors already: skip the public method's checks
        total += mixed_transmission(phantom._material_lengths(origin, directions), spectrum)
    return (total / subpixel_offsets(supersample).shape[0]).reshape(h, w)


def focal_sigma(model: ProjectionModel, phantom: Phantom, pose: Pose,
                detector: Detector) -> float:
    """Sigma (pixels) of the focal-spot blur at the phantom's centre for this view.

    Parameters
    ----------
    model : ProjectionModel
        Imaging model (gives ``f`` and the pixels per mm on the ideal image plane).
    phantom : Phantom
        The centre of its :attr:`~Phantom.bounds` sets the object distance.
    pose : Pose
        Pose of the phantom in this view.
    detector : Detector
        Its focal spot (:meth:`Detector.focal_sigma_px`).

    Returns
    -------
    float
        Sigma, px.
    """
    low, high = phantom.bounds
    centre = model.view_pose(pose).apply((low + high) / 2)[0]
    ideal = model.f * centre[None, :2] / centre[2]
    jac = model.ideal_jacobian(ideal)[0]
    px_per_mm = float(np.sqrt(abs(np.linalg.det(jac))))
    return detector.focal_sigma_px(model.f, float(centre[2]), px_per_mm)


def render(model: ProjectionModel, phantom: Phantom, pose: Pose,
           image_size=DEFAULT_IMAGE_SIZE, *, detector: Detector | None = None,
           spectrum: Spectrum | None = None, energy_kev: float | None = None,
           seed: int | None = None, noise: bool = True, supersample: int = 1) -> np.ndarray:
    """Simulate an X-ray image of a phantom.

    Parameters
    ----------
    model : ProjectionModel
        Imaging model (hyperbolic, linear or cubic); its beams are cast through the phantom.
    phantom : Phantom
        A :class:`HolePlate`, :class:`Wheel`, or a phantom with flaws.
    pose : Pose
        The phantom's pose in this view (phantom coordinates -> X-ray coordinates).
    image_size : tuple of int
        ``(width, height)``, pixels; default 768 x 572 as in GDXray.
    detector : Detector, optional
        Detector chain; default :class:`Detector` (looks like C0001).
        ``Detector.ideal()`` gives ``65535 * transmission`` exactly.
    spectrum : Spectrum, optional
        Tube spectrum; default :func:`default_spectrum`.
    energy_kev : float, optional
        Monochromatic energy instead of a spectrum.
    seed : int, optional
        Seed of the noise.
    noise : bool
        False gives the expected (noise-free) image.
    supersample : int
        s x s beams per pixel, their transmissions averaged (1: one beam through the pixel
        centre). 3 removes most of the sampling error of sharp edges (hole centroids:
        see :func:`transmission_image`) at 9 times the ray-casting cost.

    Returns
    -------
    ndarray, shape (height, width), uint8 or uint16 (``detector.bits``)
        Brighter where more radiation arrives (holes and voids are brighter than metal).

    Raises
    ------
    ValueError
        When the pose puts the phantom behind the source or past the detector.

    Examples
    --------
    >>> from epiray import HyperbolicModel, Pose
    >>> from epiray.simulation import HolePlate, render
    >>> plate = HolePlate(10.0, 4.0, 5.0, 15, 19)
    >>> image = render(HyperbolicModel.c0001(), plate, Pose.from_manipulator(0, 0, 500, 0, 0, 0),
    ...                seed=1)
    >>> image.shape, image.dtype
    ((572, 768), dtype('uint8'))
    """
    detector = Detector() if detector is None else detector
    t = transmission_image(model, phantom, pose, image_size, spectrum=spectrum,
                           energy_kev=energy_kev, supersample=supersample)
    sigma = focal_sigma(model, phantom, pose, detector)
    return detect(t, detector, focal_sigma_px=sigma, noise=noise,
                  rng=np.random.default_rng(seed))
