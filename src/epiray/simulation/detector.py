"""The detector chain of an image-intensifier system, from transmission to grey values.

Order (each step where it happens physically):

1. focal-spot blur of the X-ray fluence (geometric unsharpness ``U = s (f - z) / z`` of a focal
   spot of size ``s`` for an object at distance ``z`` from the source, ``f`` to the screen);
2. quantum noise: the input phosphor absorbs a Poisson number of photons;
3. intensifier unsharpness (light spread in the tube and phosphor), which also blurs the noise,
   and veiling glare (a small fraction of the light scattered over a large area);
4. the circular field of view with a soft rim and the brightness fall-off towards it;
5. the camera: grey scale ``dark + (white - dark) * signal ** gamma``, read noise, clipping and
   rounding to 8 or 16 bits.

The defaults make frames that look like GDXray's C0001 (open beam about 200 grey levels,
about 12 outside the field of view, a field of view of radius 365 px).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np


@dataclass(frozen=True)
class Detector:
    """Parameters of the detector chain (see the module notes for the order).

    Parameters
    ----------
    focal_spot_mm : float
        Focal-spot size (FWHM), mm.
    intensifier_sigma_px : float
        Gaussian sigma of the intensifier's unsharpness, pixels.
    photons_per_pixel : float
        Mean absorbed photons per pixel in the open beam (sets the quantum noise).
    read_noise : float
        Camera read noise, grey levels (8-bit scale), standard deviation.
    fov_radius_px : float or None
        Radius of the circular field of view, pixels; None: no field-of-view mask.
    fov_centre_px : tuple of float or None
        Centre ``(x, y)`` of the field of view; None: the image centre.
    fov_edge_px : float
        Width of the soft rim of the field of view, pixels.
    falloff : float
        Relative brightness loss at the rim (``1 - falloff * (r / R)²``).
    glare : float
        Fraction of the light spread as veiling glare.
    glare_sigma_px : float
        Spread of the glare, pixels.
    dark, white : float
        Grey values (8-bit scale) of no signal and of the open beam at the centre.
    gamma : float
        Camera gamma: grey ``= dark + (white - dark) * signal ** gamma`` (1: linear; video
        cameras behind intensifiers typically use about 0.5).
    bits : {8, 16}
        Output depth.

    Examples
    --------
    >>> Detector.ideal().photons_per_pixel
    inf
    """

    focal_spot_mm: float = 0.4
    intensifier_sigma_px: float = 1.5
    photons_per_pixel: float = 4000.0
    read_noise: float = 0.6
    fov_radius_px: float | None = 365.0
    fov_centre_px: tuple[float, float] | None = (384.0, 275.0)
    fov_edge_px: float = 6.0
    falloff: float = 0.12
    glare: float = 0.04
    glare_sigma_px: float = 60.0
    dark: float = 12.0
    white: float = 200.0
    gamma: float = 0.5
    bits: int = 8

    def __post_init__(self):
        for name in ("focal_spot_mm", "intensifier_sigma_px", "read_noise", "fov_edge_px",
                     "glare_sigma_px"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Detector: {name} must be >= 0, got {getattr(self, name)}")
        if not self.photons_per_pixel > 0:
            raise ValueError(f"Detector: photons_per_pixel must be > 0, "
                             f"got {self.photons_per_pixel}")
        if self.fov_radius_px is not None and not self.fov_radius_px > 0:
            raise ValueError(f"Detector: fov_radius_px must be > 0, got {self.fov_radius_px}")
        if not (0 <= self.falloff < 1 and 0 <= self.glare < 1):
            raise ValueError("Detector: falloff and glare must be in [0, 1)")
        if self.bits not in (8, 16):
            raise ValueError(f"Detector: bits must be 8 or 16, got {self.bits}")
        if not self.gamma > 0:
            raise ValueError(f"Detector: gamma must be > 0, got {self.gamma}")
        if not self.white > self.dark:
            raise ValueError("Detector: white must be above dark")

    @classmethod
    def ideal(cls, bits: int = 16) -> Detector:
        """No blur, no noise, no field of view: grey = 65535 * transmission (16-bit).

        Parameters
        ----------
        bits : {8, 16}
            Output depth (8: grey = 255 * transmission).

        Returns
        -------
        Detector

        Raises
        ------
        ValueError
            When ``bits`` is not 8 or 16.
        """
        return cls(focal_spot_mm=0.0, intensifier_sigma_px=0.0, photons_per_pixel=np.inf,
                   read_noise=0.0, fov_radius_px=None, falloff=0.0, glare=0.0, dark=0.0,
                   white=255.0, gamma=1.0, bits=bits)

    def with_(self, **changes) -> Detector:
        """A copy with some parameters changed."""
        return replace(self, **changes)

    @property
    def full_scale(self) -> float:
        """Largest grey value of the output type."""
        return 255.0 if self.bits == 8 else 65535.0

    def camera_response(self) -> dict:
        """What the inspection needs to know of this chain's grey scale
        (:class:`~epiray.inspection.radiometry.CameraResponse`).

        Returns
        -------
        dict
            ``dark_grey`` (in the output's grey units), ``gamma``, ``glare`` and
            ``glare_sigma_px``.

        Examples
        --------
        >>> Detector(bits=16).camera_response()["dark_grey"]
        3084.0
        """
        return {"dark_grey": self.dark * self.full_scale / 255.0, "gamma": self.gamma,
                "glare": self.glare, "glare_sigma_px": self.glare_sigma_px}

    def focal_sigma_px(self, f_mm: float, object_distance_mm: float, px_per_mm: float) -> float:
        """Gaussian sigma (pixels) of the focal-spot unsharpness for an object distance.

        The geometric unsharpness ``U = focal_spot_mm (f - z) / z`` on the detector is taken
        as the blur's FWHM.

        Parameters
        ----------
        f_mm : float
            f: source-to-detector distance, mm.
        object_distance_mm : float
            z: source-to-object distance, mm.
        px_per_mm : float
            Pixels per mm on the detector.

        Returns
        -------
        float
            Sigma, px; 0 for ``z <= 0`` or ``z >= f``.
        """
        if object_distance_mm <= 0:
            return 0.0
        unsharpness = self.focal_spot_mm * (f_mm - object_distance_mm) / object_distance_mm
        return max(unsharpness, 0.0) * px_per_mm / 2.3548

    def field_of_view(self, image_size) -> np.ndarray:
        """The field-of-view gain image: soft circular mask times fall-off, (rows, cols).

        Parameters
        ----------
        image_size : tuple of int
            ``(width, height)``, pixels.

        Returns
        -------
        ndarray, shape (height, width), float64
            Gain in [0, 1]; all ones when :attr:`fov_radius_px` is None.
        """
        w, h = image_size
        if self.fov_radius_px is None:
            return np.ones((h, w))
        cx, cy = self.fov_centre_px if self.fov_centre_px is not None else ((w - 1) / 2,
                                                                             (h - 1) / 2)
        x = np.arange(w) - cx
        y = np.arange(h)[:, None] - cy
        r = np.sqrt(x * x + y * y)
        rr = self.fov_radius_px
        gain = 1.0 - self.falloff * np.minimum(r / rr, 1.0) ** 2
        if self.fov_edge_px > 0:
            edge = 0.5 * (1.0 - np.tanh((r - rr) / (0.5 * self.fov_edge_px)))
        else:
            edge = (r <= rr).astype(float)
        return gain * edge


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0.05:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma,
                            borderType=cv2.BORDER_REFLECT)


def detect(transmission: np.ndarray, detector: Detector, *, focal_sigma_px: float = 0.0,
           noise: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
    """Turn a transmission image into grey values through the detector chain.

    Parameters
    ----------
    transmission : ndarray, shape (rows, cols)
        Fraction of the open-beam signal reaching each pixel, in [0, 1].
    detector : Detector
    focal_sigma_px : float
        Sigma of the focal-spot blur for this view (:meth:`Detector.focal_sigma_px`).
    noise : bool
        Add quantum and read noise (False gives the expected image).
    rng : numpy.random.Generator, optional
        Random source for the noise.

    Returns
    -------
    ndarray, shape (rows, cols), uint8 or uint16

    Examples
    --------
    >>> detect(np.full((2, 2), 0.5), Detector.ideal(bits=8), noise=False).tolist()
    [[128, 128], [128, 128]]
    """
    signal = np.asarray(transmission, dtype=np.float32)
    signal = _blur(signal, focal_sigma_px)
    if noise and np.isfinite(detector.photons_per_pixel):
        rng = np.random.default_rng() if rng is None else rng
        n0 = detector.photons_per_pixel
        signal = rng.poisson(np.maximum(signal, 0.0) * n0).astype(np.float32) / np.float32(n0)
    signal = _blur(signal, detector.intensifier_sigma_px)
    if detector.glare > 0:
        # the wide glare kernel is computed on a 4x smaller image: it is smooth anyway
        small = cv2.resize(signal, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
        small = _blur(small, detector.glare_sigma_px / 4)
        wide = cv2.resize(small, (signal.shape[1], signal.shape[0]),
                          interpolation=cv2.INTER_LINEAR)
        signal = (1.0 - detector.glare) * signal + detector.glare * wide
    signal = signal * detector.field_of_view((signal.shape[1], signal.shape[0])).astype(
        np.float32)
    scale = detector.full_scale / 255.0
    if detector.gamma != 1.0:
        signal = np.maximum(signal, 0.0) ** np.float32(detector.gamma)
    grey = (detector.dark + (detector.white - detector.dark) * signal) * scale
    if noise and detector.read_noise > 0:
        rng = np.random.default_rng() if rng is None else rng
        grey = grey + rng.normal(0.0, detector.read_noise * scale, grey.shape).astype(
            np.float32)
    out = np.clip(np.rint(grey), 0, detector.full_scale)
    return out.astype(np.uint8 if detector.bits == 8 else np.uint16)
