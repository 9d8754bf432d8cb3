"""Features of potential flaws: radial grey-level profile, contrast, size, shape.

All computed at once for K regions from ``(K, 2W+1, 2W+1)`` windows cut out around their
centres (fancy indexing, no loop over regions).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

RADIUS_PX = 12  # half-side of the window the features look at
_RING = (7, 11)  # radii of the neighbourhood ring, px


@lru_cache(maxsize=1)
def _geometry() -> dict:
    """Offsets, radii, ring indices and the ring-averaging matrix of the window (computed
    once; a cache rather than a module dict filled on first use, which another thread could
    read half-filled)."""
    offsets = np.arange(-RADIUS_PX, RADIUS_PX + 1)
    dy, dx = np.meshgrid(offsets, offsets, indexing="ij")
    radius = np.hypot(dx, dy)
    ring_index = np.minimum(np.rint(radius).astype(np.intp), RADIUS_PX).ravel()
    counts = np.bincount(ring_index, minlength=RADIUS_PX + 1)[:RADIUS_PX]
    onehot = np.zeros((ring_index.size, RADIUS_PX + 1), np.float32)
    onehot[np.arange(ring_index.size), ring_index] = 1.0
    return {"dx": dx, "dy": dy, "radius": radius, "counts": counts, "onehot": onehot}


def _windows(image: np.ndarray, centres: np.ndarray, half: int) -> np.ndarray:
    """``(K, 2 half + 1, 2 half + 1)`` float32 windows; beyond the border the edge pixel
    repeats (indices clipped: the same as edge padding, without copying the image)."""
    h, w = image.shape
    c = np.rint(centres).astype(np.intp)
    offsets = np.arange(-half, half + 1)
    rows = np.clip(c[:, 1, None, None] + offsets[None, :, None], 0, h - 1)
    cols = np.clip(c[:, 0, None, None] + offsets[None, None, :], 0, w - 1)
    return image[rows, cols].astype(np.float32)


def region_features(image: np.ndarray, centres: np.ndarray) -> dict[str, np.ndarray]:
    """Features of the regions centred at ``centres``.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        The grey image (as read).
    centres : ndarray, shape (K, 2)
        Region centres ``(x, y)``, px.

    Returns
    -------
    dict of ndarray, each (K,) unless noted
        ``profile`` (K, 12): mean grey value on rings of radius 0..11 px (the grey-level
        profile across the region); ``contrast``: centre (radius <= 2 px) minus the
        neighbourhood ring (7-11 px), grey levels; ``relative_contrast``: contrast divided by
        the ring's mean; ``radius_px``: radius where the profile falls to half the contrast;
        ``area_px``: pixels above half contrast within that radius; ``elongation``: ratio
        of the eigenvalues of the second moments of the excess grey value (1 = round);
        ``ring_std``: grey-level standard deviation on the ring (busy neighbourhood).

    Examples
    --------
    >>> yy, xx = np.mgrid[:60, :60]
    >>> img = 100 + 20 * np.exp(-((xx - 30) ** 2 + (yy - 30) ** 2) / 18.0)
    >>> f = region_features(img, np.array([[30.0, 30.0]]))
    >>> bool(15 < f["contrast"][0] < 21), bool(2 < f["radius_px"][0] < 5)
    (True, True)
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    k = len(centres)
    if k == 0:
        empty = np.zeros(0)
        return {"profile": np.zeros((0, RADIUS_PX)), "contrast": empty,
                "relative_contrast": empty, "radius_px": empty, "area_px": empty,
                "elongation": empty, "ring_std": empty}
    win = _windows(image, centres, RADIUS_PX)
    g = _geometry()
    dx, dy, radius = g["dx"], g["dy"], g["radius"]
    flat = win.reshape(k, -1)
    # Ring means as one matrix product: (K, pixels) @ (pixels, rings).
    profile = (flat @ g["onehot"])[:, :RADIUS_PX] / g["counts"]
    ring = (radius >= _RING[0]) & (radius <= _RING[1])
    ring_mean = flat[:, ring.ravel()].mean(axis=1)
    ring_std = flat[:, ring.ravel()].std(axis=1)
    centre_mean = flat[:, (radius <= 2).ravel()].mean(axis=1)
    contrast = centre_mean - ring_mean
    excess = profile - ring_mean[:, None]
    half = 0.5 * np.maximum(contrast, 1e-6)
    below = excess < half[:, None]
    below[:, -1] = True
    radius_px = np.argmax(below, axis=1).astype(np.float64)
    above = (win - ring_mean[:, None, None]) > half[:, None, None]
    area = (above & (radius[None] <= np.maximum(radius_px, 1)[:, None, None])).sum(axis=(1, 2))
    weight = np.clip(win - ring_mean[:, None, None], 0, None) * (radius[None] <= _RING[0])
    total = weight.sum(axis=(1, 2)) + 1e-9
    mx = (weight * dx).sum(axis=(1, 2)) / total
    my = (weight * dy).sum(axis=(1, 2)) / total
    cxx = (weight * dx * dx).sum(axis=(1, 2)) / total - mx * mx
    cyy = (weight * dy * dy).sum(axis=(1, 2)) / total - my * my
    cxy = (weight * dx * dy).sum(axis=(1, 2)) / total - mx * my
    root = np.sqrt(((cxx - cyy) / 2) ** 2 + cxy ** 2)
    mean = (cxx + cyy) / 2
    elongation = np.sqrt(np.maximum(mean + root, 1e-9) / np.maximum(mean - root, 1e-9))
    return {"profile": profile, "contrast": contrast,
            "relative_contrast": contrast / np.maximum(ring_mean, 1.0),
            "radius_px": radius_px, "area_px": area.astype(np.float64),
            "elongation": elongation, "ring_std": ring_std}


def boxes_around(centres: np.ndarray, radius_px: np.ndarray, shape: tuple[int, int],
                 min_half: float = 6.0, max_half: float = 20.0) -> np.ndarray:
    """Boxes ``(K, 4)`` ``[x1, y1, x2, y2]`` centred on regions, clipped to the image.

    The half-side is the region's half-contrast radius plus 2 px, within
    ``[min_half, max_half]``.

    Parameters
    ----------
    centres : array_like, (K, 2)
        Region centres ``(x, y)``, px.
    radius_px : ndarray, (K,)
        Half-contrast radii (:func:`region_features`' ``radius_px``), px.
    shape : tuple of int, (2,)
        The image's ``(H, W)``, px.
    min_half, max_half : float
        Bounds of the half-side, px.

    Returns
    -------
    ndarray, (K, 4)
        ``[x1, y1, x2, y2]``, px.

    Examples
    --------
    >>> boxes_around(np.array([[10.0, 10.0]]), np.array([3.0]), (100, 100)).tolist()
    [[4.0, 4.0, 16.0, 16.0]]
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    half = np.clip(np.asarray(radius_px, dtype=np.float64) + 2.0, min_half, max_half)
    return clip_boxes(np.concatenate([centres - half[:, None], centres + half[:, None]],
                                     axis=1), shape)


def clip_boxes(boxes: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Boxes ``(K, 4)`` ``[x1, y1, x2, y2]`` clipped in place to an image of ``shape``
    ``(H, W)``, and returned.

    Parameters
    ----------
    boxes : ndarray, (K, 4)
        ``[x1, y1, x2, y2]``, px; modified in place.
    shape : tuple of int, (2,)
        The image's ``(H, W)``, px.

    Returns
    -------
    ndarray, (K, 4)
        ``boxes`` itself, within ``[0, W - 1]`` in x and ``[0, H - 1]`` in y.

    Examples
    --------
    >>> clip_boxes(np.array([[-3.0, 5.0, 12.0, 120.0]]), (100, 10)).tolist()
    [[0.0, 5.0, 9.0, 99.0]]
    """
    h, w = shape
    boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0, w - 1)
    boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, h - 1)
    return boxes
