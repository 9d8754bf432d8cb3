"""Sub-pixel detection of the holes of a calibration plate in an X-ray image."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage


class PlateDetectionError(ValueError):
    """The image does not show a usable calibration plate (with the reason)."""


@dataclass(frozen=True)
class HoleDetections:
    """Holes found in one image.

    Attributes
    ----------
    centroids : ndarray, shape (N, 2)
        Sub-pixel hole centres ``(x, y)``, px.
    areas : ndarray, shape (N,)
        Thresholded hole areas, px².
    contrast : ndarray, shape (N,)
        Peak relative contrast of each hole against its local background.
    centroid_std : ndarray, shape (N,)
        Standard deviation of each centroid coordinate predicted from the image noise, px.
    polarity : str
        ``"bright"`` (holes brighter than the plate) or ``"dark"``.
    noise : float
        Estimated image noise, in relative-contrast units.
    fov_mask : ndarray of bool, shape (rows, cols)
        The exposed field of view.
    """

    centroids: np.ndarray
    areas: np.ndarray
    contrast: np.ndarray
    centroid_std: np.ndarray
    polarity: str
    noise: float
    fov_mask: np.ndarray

    def __len__(self) -> int:
        return len(self.centroids)


def _normalise(image: np.ndarray) -> np.ndarray:
    """Grey values to float32 in [0, 1] by the detector's range; refuses blank or saturated
    images (more than 5 % of the pixels at the top of the range)."""
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise PlateDetectionError(f"expected a 2-D uint8 or uint16 image, got {image.dtype} "
                                  f"{image.shape}")
    top = float(np.iinfo(image.dtype).max)
    if image.dtype == np.uint16:  # 10-, 12- and 14-bit detectors store into 16 bits
        bits = next(b for b in (10, 12, 14, 16) if int(image.max()) < 2 ** b)
        top = float(2 ** bits - 1)
    saturated = np.mean(image >= top)
    if saturated > 0.05:
        raise PlateDetectionError(f"the image is saturated: {100 * saturated:.0f} % of the "
                                  f"pixels are at the maximum grey value {int(top)}; "
                                  "reduce the tube current or exposure")
    out = image.astype(np.float32) / top
    if np.percentile(out, 99) - np.percentile(out, 1) < 8.0 / 255.0:
        raise PlateDetectionError("the image has almost no contrast (blank or empty frame)")
    return out


def field_of_view(image: np.ndarray) -> np.ndarray:
    """The exposed region of an image intensifier: the large bright disc, shape (rows, cols).

    Parameters
    ----------
    image : ndarray, shape (rows, cols), float
        Normalised image.

    Returns
    -------
    ndarray of bool
    """
    smooth = cv2.GaussianBlur(image, (0, 0), 4.0)
    mask = (smooth > 0.2 * np.percentile(smooth, 90)).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=4)
    if count < 2:
        raise PlateDetectionError("no exposed field of view in the image")
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    fov = labels == largest
    return ndimage.binary_fill_holes(fov)


def _square(radius: float) -> np.ndarray:
    # A square element: OpenCV decomposes it, so the opening costs O(1) per pixel.
    size = 2 * int(np.ceil(radius)) + 1
    return cv2.getStructuringElement(cv2.MORPH_RECT, (size, size))


def _relative_tophat(image: np.ndarray, radius: float, bright: bool) -> np.ndarray:
    """Contrast of small features against the local background, relative to it.

    The background is a grey opening (closing for dark holes) with a square larger than the
    holes, smoothed; dividing by it makes the contrast independent of the intensifier's
    brightness fall-off (transmission contrast is multiplicative).
    """
    op = cv2.MORPH_OPEN if bright else cv2.MORPH_CLOSE
    background = cv2.morphologyEx(image, op, _square(radius))
    background = cv2.blur(background, (int(radius) | 1, int(radius) | 1))
    diff = image - background if bright else background - image
    return diff / np.maximum(background, 1e-3)


def _blobs(contrast: np.ndarray, fov: np.ndarray, threshold: float):
    """Connected components above ``threshold`` inside the FOV, with basic shape measures."""
    binary = ((contrast > threshold) & fov).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    area = stats[1:, cv2.CC_STAT_AREA].astype(float)
    w, h = stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]
    fill = area / np.maximum(w * h, 1)
    aspect = np.maximum(w, h) / np.maximum(np.minimum(w, h), 1)
    compact = (fill > 0.5) & (aspect < 2.0) & (area >= 5)
    return labels, area, compact


def _threshold(contrast: np.ndarray, fov: np.ndarray) -> tuple[float, float]:
    """Otsu's threshold of the positive contrast in the FOV, floored at 5 noise sigmas."""
    values = contrast[fov]
    noise = 1.4826 * float(np.median(np.abs(values - np.median(values))))
    positive = values[values > 3 * noise]
    if positive.size < 50:
        return np.inf, noise
    scaled = np.clip(positive / positive.max() * 255, 0, 255).astype(np.uint8)
    otsu, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return max(otsu / 255 * positive.max() * 0.5, 5 * noise), noise


def detect_holes(image: np.ndarray, *, polarity: str = "auto",
                 hole_radius: float | None = None) -> HoleDetections:
    """Find the holes of a calibration plate with sub-pixel centroids.

    The local background (a grey opening with a square larger than the holes) is removed and the
    contrast divided by it, so the brightness fall-off of the intensifier does not matter;
    blobs above an automatic threshold that are compact, of a plausible size and entirely
    inside the field of view (holes cut by the rim are left out) are kept; each centre is
    the contrast-weighted centroid over the blob grown by two pixels.

    Parameters
    ----------
    image : ndarray, shape (rows, cols), uint8 or uint16
        The X-ray image of the plate.
    polarity : {"auto", "bright", "dark"}
        Whether holes image brighter (the usual transmission image) or darker than the plate.
    hole_radius : float, optional
        Approximate hole radius in pixels; estimated from the image by default.

    Returns
    -------
    HoleDetections

    Raises
    ------
    PlateDetectionError
        Saturated or blank images, no field of view, no hole-like blobs.

    Examples
    --------
    >>> import cv2
    >>> img = np.full((120, 160), 60, np.uint8)
    >>> for x in range(20, 150, 20):
    ...     for y in range(20, 110, 20):
    ...         _ = cv2.circle(img, (x, y), 4, 160, -1)
    >>> holes = detect_holes(cv2.GaussianBlur(img, (0, 0), 1.0))
    >>> len(holes), holes.polarity
    (35, 'bright')
    """
    if polarity not in ("auto", "bright", "dark"):
        raise ValueError(f"polarity must be auto, bright or dark, got {polarity!r}")
    norm = _normalise(image)
    fov = field_of_view(norm)
    if fov.sum() < 0.05 * fov.size:
        raise PlateDetectionError("the exposed field of view covers less than 5 % of the image")
    big = max(7.0, min(norm.shape) / 12.0)
    candidates = ("bright", "dark") if polarity == "auto" else (polarity,)
    best = None
    for pol in candidates:  # keep the polarity that shows the most compact blobs
        radius = big if hole_radius is None else 2.5 * hole_radius
        contrast = _relative_tophat(norm, radius, pol == "bright")
        threshold, noise = _threshold(contrast, fov)
        labels, area, compact = _blobs(contrast, fov, threshold)
        n = int(compact.sum())
        if best is None or n > best[0]:
            best = (n, pol, contrast, threshold, noise, labels, area, compact)
    n, pol, contrast, threshold, noise, labels, area, compact = best
    if n < 4:
        raise PlateDetectionError("no hole-like blobs in the image: is there a plate in it?")
    if hole_radius is None:
        # Second pass with a background disc fitted to the holes' size.
        hole_radius = float(np.sqrt(np.median(area[compact]) / np.pi))
        contrast = _relative_tophat(norm, max(3.0, 2.5 * hole_radius + 2), pol == "bright")
        threshold, noise = _threshold(contrast, fov)
        labels, area, compact = _blobs(contrast, fov, threshold)
    median_area = float(np.median(area[compact])) if compact.any() else 0.0
    keep = compact & (area > 0.3 * median_area) & (area < 4.0 * median_area)
    return _centroids(contrast, fov, labels, area, keep, pol, noise, threshold)


def _centroids(contrast, fov, labels, area, keep, polarity, noise, threshold) -> HoleDetections:
    """Contrast-weighted centroids of the kept blobs (vectorised).

    The weights are the contrast minus the threshold, clipped at 0: a symmetric function of
    a symmetric profile, so unbiased, and zero before the edge of the window (the blob grown
    by 2 px), so the pixel grid does not truncate the profile asymmetrically.
    """
    lut = np.zeros(len(area) + 1, np.int32)
    lut[1:][keep] = np.arange(1, int(keep.sum()) + 1)
    kept = lut[labels]
    grown = ndimage.grey_dilation(kept, size=(5, 5))
    rows, cols = np.nonzero(grown)
    lab = grown[rows, cols]
    w = np.clip(contrast[rows, cols] - threshold, 0.0, None).astype(np.float64)
    n = int(keep.sum()) + 1
    sw = np.bincount(lab, w, n)
    cx = np.bincount(lab, w * cols, n) / np.maximum(sw, 1e-12)
    cy = np.bincount(lab, w * rows, n) / np.maximum(sw, 1e-12)
    # Variance of a weighted centroid under white noise: noise² Σ (x - c)² / (Σ w)².
    spread = np.bincount(lab, (w > 0) * ((cols - cx[lab]) ** 2 + (rows - cy[lab]) ** 2), n) / 2
    std = noise * np.sqrt(spread) / np.maximum(sw, 1e-12)
    peak = ndimage.maximum(contrast, labels=grown, index=np.arange(1, n))
    # Holes cut by the rim: their grown region touches the border of the field of view.
    inside = ndimage.binary_erosion(fov, iterations=2, border_value=0)
    touching = np.bincount(lab, ~inside[rows, cols], n) > 0
    ok = ~touching[1:]
    centroids = np.column_stack([cx[1:], cy[1:]])[ok]
    return HoleDetections(centroids=centroids, areas=area[keep][ok],
                          contrast=np.asarray(peak)[ok], centroid_std=std[1:][ok],
                          polarity=polarity, noise=noise, fov_mask=fov)
