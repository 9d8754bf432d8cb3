"""The imaging system's unsharpness, measured on the holes of a calibration plate.

A hole in a thin plate is a disc of less metal: in the log image a step, which the system
blurs. For a Gaussian blur of ``sigma`` the blurred disc of radius ``R`` at distance ``r``
from its centre is the probability that a point spread by ``sigma`` around ``r`` falls in
the disc: the cumulative non-central chi-square distribution with two degrees of freedom,
``ncx2.cdf((R / sigma)^2, 2, (r / sigma)^2)`` (exact, no small-blur approximation). Fitting
that to each hole's radial profile (binned at 0.25 px around its sub-pixel centre) gives
``R`` and ``sigma``; the pixels' own integration (a 1 px box, variance 1/12 px^2 per axis)
is taken out, and the median over the most central holes (where the rays cross the plate
square, so the hole's wall adds no penumbra) is the system's unsharpness: what
:mod:`epiray.inspection.sizing` takes out of a flaw's image (``epiray inspect --blur``).
The focal spot's share belongs to the plate's distance, smaller than a casting's nearer
the source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import ncx2

# Holes used (the most central ones), the radial bin, and how far beyond the rim, px.
CENTRAL_HOLES, BIN_PX, MARGIN_PX = 40, 0.25, 10.0
_PIXEL_VARIANCE = 1.0 / 12.0  # a 1 px box, per axis, px^2


@dataclass(frozen=True)
class Unsharpness:
    """The system's blur measured on a plate.

    Attributes
    ----------
    sigma_px : float
        Gaussian sigma of the blur (the pixels' own integration taken out), px; NaN when
        fewer than five holes could be fitted.
    spread_px : float
        Half the interquartile range over the holes, px.
    holes : int
        Holes fitted.
    """

    sigma_px: float
    spread_px: float
    holes: int

    @property
    def measured(self) -> bool:
        """Whether enough holes were fitted to give a blur."""
        return bool(np.isfinite(self.sigma_px))

    def to_dict(self) -> dict:
        """JSON-serialisable description; ``sigma_px`` and ``spread_px`` None when not measured."""
        return {"sigma_px": float(self.sigma_px) if self.measured else None,
                "spread_px": float(self.spread_px) if self.measured else None,
                "holes": int(self.holes)}


def blurred_disc(r: np.ndarray, radius: float, sigma: float) -> np.ndarray:
    """A disc of ``radius`` (1 inside, 0 outside) blurred by a Gaussian of ``sigma``, at the
    distances ``r`` from its centre.

    Parameters
    ----------
    r : array_like
        Distances from the centre, px.
    radius, sigma : float
        px.

    Returns
    -------
    ndarray
        Same shape as ``r``, in [0, 1].

    Examples
    --------
    >>> v = blurred_disc([0.0, 10.0, 20.0], 10.0, 1.0)
    >>> np.round(v, 3).tolist()  # the centre; on the rim a little under half (it curves)
    [1.0, 0.48, 0.0]
    """
    r = np.asarray(r, dtype=np.float64)
    return ncx2.cdf((radius / sigma) ** 2, 2, (r / sigma) ** 2)


def _radial_profile(log_image: np.ndarray, centre: np.ndarray, extent: float):
    """Mean log grey value in rings of ``BIN_PX`` around ``centre`` out to ``extent``:
    (mean distance, mean value, pixel count) of the rings that hold pixels; None where the
    window leaves the image."""
    h, w = log_image.shape
    half = int(np.ceil(extent)) + 1
    gx, gy = np.rint(centre).astype(int)
    if not (half <= gx < w - half and half <= gy < h - half):
        return None
    yy, xx = np.mgrid[gy - half:gy + half + 1, gx - half:gx + half + 1]
    r = np.hypot(xx - centre[0], yy - centre[1]).ravel()
    values = log_image[gy - half:gy + half + 1, gx - half:gx + half + 1].ravel()
    inside = r <= extent
    ring = (r[inside] / BIN_PX).astype(int)
    count = np.bincount(ring)
    used = count > 0
    return (np.bincount(ring, r[inside])[used] / count[used],
            np.bincount(ring, values[inside])[used] / count[used], count[used])


def _fit_hole(distance: np.ndarray, value: np.ndarray, count: np.ndarray,
              radius: float) -> float:
    """The blur sigma of one hole's radial profile (pixel integration included), px; NaN
    when the fit does not converge."""
    weight = np.sqrt(count)

    def residuals(p):
        disc = blurred_disc(distance, p[0], p[1])
        design = np.stack([np.ones_like(disc), disc], axis=1) * weight[:, None]
        coef = np.linalg.lstsq(design, value * weight, rcond=None)[0]
        return design @ coef - value * weight

    fit = least_squares(residuals, [radius, 1.5],
                        bounds=([0.5, 0.2], [radius + MARGIN_PX, MARGIN_PX / 2]))
    return float(fit.x[1]) if fit.success else float("nan")


def hole_unsharpness(image: np.ndarray, centroids: np.ndarray, areas: np.ndarray,
                     most: int = CENTRAL_HOLES) -> Unsharpness:
    """The system's blur from the holes of a plate image.

    Parameters
    ----------
    image : ndarray, (H, W)
        The plate image as read (8 or 16 bits).
    centroids : ndarray, (N, 2)
        The holes' sub-pixel centres, px (:func:`~epiray.calibration.detection.detect_holes`).
    areas : ndarray, (N,)
        Their thresholded areas, px^2 (a first guess of each radius).
    most : int
        How many of the holes nearest the image centre are fitted.

    Returns
    -------
    Unsharpness

    Examples
    --------
    >>> fine = (np.mgrid[:256, :256] + 0.5) / 4 - 0.5  # 4 x 4 samples a pixel
    >>> r = np.hypot(fine[1] - 31.6, fine[0] - 32.2)
    >>> img = (100 + 50 * blurred_disc(r, 8.0, 1.2)).reshape(64, 4, 64, 4).mean(axis=(1, 3))
    >>> u = hole_unsharpness(img, np.array([[31.6, 32.2]] * 5), np.full(5, np.pi * 64))
    >>> round(u.sigma_px, 2), u.holes
    (1.2, 5)
    """
    centroids = np.asarray(centroids, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape
    log_image = np.log(np.asarray(image, dtype=np.float64) + 1.0)
    radii = np.sqrt(np.asarray(areas, dtype=np.float64) / np.pi)
    order = np.argsort(np.hypot(centroids[:, 0] - (w - 1) / 2, centroids[:, 1] - (h - 1) / 2))
    sigmas = []
    for k in order[:most]:
        profile = _radial_profile(log_image, centroids[k], radii[k] + MARGIN_PX)
        if profile is not None:
            sigmas.append(_fit_hole(*profile, radii[k]))
    sigmas = np.array(sigmas)
    sigmas = sigmas[np.isfinite(sigmas)]
    if sigmas.size < 5:
        return Unsharpness(float("nan"), float("nan"), int(sigmas.size))
    q1, q2, q3 = np.percentile(sigmas, [25, 50, 75])
    return Unsharpness(float(np.sqrt(max(q2 ** 2 - _PIXEL_VARIANCE, 0.0))),
                       float((q3 - q1) / 2), int(sigmas.size))
