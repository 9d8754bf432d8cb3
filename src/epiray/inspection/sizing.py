"""The size of a flaw: its equivalent diameter, from the width of its image in every view.

A void of diameter ``d`` seen at a lateral magnification ``M`` (px per mm at its point)
attenuates less along its chords: in the log image it adds ``mu`` times the chord length,
a dome ``sqrt(1 - r^2 / rho^2)`` of radius ``rho = M d / 2`` px, blurred by the imaging
system's unsharpness. A Gaussian fitted to that image (free width, on the view's flaw-free
reference, as the centres are fitted) has a width that grows with ``rho`` one-to-one;
:func:`dome_width` gives it, computed by fitting the same Gaussian to rendered domes, so
that the fit's own biases (its window, the plane absorbing the tails) cancel. Inverting it
in each view and taking the median over the views gives the diameter of the sphere that
would show the same images: for a gas pore its mean diameter; for a shrinkage cluster only
the size of the brightest part of it, which is what one blob follows. Without a flaw-free
reference there is no size: on a plane, the part's own grey-level structure under the flaw
biases the width by 10-30 % (measured on rendered wheels).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from .centres import fit_blob_centres
from .radiometry import ContrastGain, LogDirect
from .views import ViewSet

# Half-sides of the windows a width is fitted in (a few sizes, so that the views of a flaw
# are fitted together), px; beyond _BINNED_FROM on 2 x 2 averages.
_WINDOWS_PX, _BINNED_FROM = (7, 10, 14, 20, 30, 40), 12
# A flaw's size is the median over at most this many of its views, at least this many.
MAX_SIZE_VIEWS, MIN_SIZE_VIEWS = 9, 3
# The fraction of a window a view's reference must cover for a width to be fitted there.
MIN_REFERENCE_COVER = 0.6
# The domes :func:`dome_width` is tabulated on: projected radii, px.
_RADII_PX = np.geomspace(0.4, 40.0, 48)


def _window(sigma: np.ndarray) -> np.ndarray:
    """Half-side of the window a width ``sigma`` is fitted in: the smallest of
    ``_WINDOWS_PX`` that holds three widths, px (NaN: the smallest)."""
    sigma = np.nan_to_num(np.asarray(sigma, dtype=np.float64), nan=0.0)
    index = np.searchsorted(_WINDOWS_PX, np.ceil(3.0 * sigma))
    return np.asarray(_WINDOWS_PX)[np.minimum(index, len(_WINDOWS_PX) - 1)]


def fit_widths(images: Sequence[np.ndarray], pixels: np.ndarray, start_sigma: np.ndarray,
               references: Sequence[np.ndarray | None] | None = None,
               logged: bool = False) -> np.ndarray:
    """Width of the blob at each pixel: a Gaussian of free width fitted in a window of three
    widths.

    The window follows the guess ``start_sigma``; where the fitted width asks for another
    window the blob is fitted again in that one, and a blob whose fit fails (its guess too
    small for a window that holds it) is tried again from twice the guess.

    Parameters
    ----------
    images : sequence of ndarray (H, W), length K
        The grey images (as read; fitted in their log).
    pixels : ndarray, (K, 2)
        The blobs' centres ``(x, y)``, px.
    start_sigma : ndarray, (K,)
        A first guess of each width, px.
    references : sequence of ndarray (H, W) or None, length K, optional
        Each view's flaw-free reference (:func:`~epiray.inspection.centres.fit_blob_centres`);
        a blob without one, or whose window it covers less than ``MIN_REFERENCE_COVER`` of,
        gets no width. None: every blob is fitted on a plane (a flat background, as the
        rendered domes').
    logged : bool
        The images are log values already (fitted as they are; ``images`` and
        ``references`` may be any objects sliced like an image, with a ``shape``).

    Returns
    -------
    ndarray, (K,)
        Fitted widths, px; NaN where a fit fails or has no reference.
    """
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    start = np.asarray(start_sigma, dtype=np.float64).reshape(-1)
    width, used = np.full(len(pixels), np.nan), np.full(len(pixels), np.nan)
    for factor in (1.0, 2.0):
        todo = np.nonzero(~np.isfinite(width))[0]
        if todo.size == 0:
            break
        used[todo] = factor * start[todo]
        width[todo] = _fit_once(images, pixels, used, references, todo, logged)
    again = np.nonzero(np.isfinite(width) & (_window(width) != _window(used)))[0]
    if again.size:
        width[again] = _fit_once(images, pixels, width, references, again, logged)
    return width


def _binned(image: np.ndarray, pixel: np.ndarray, radius: int):
    """The patch of ``image`` around ``pixel`` that holds its ``radius`` window, averaged
    over 2 x 2 pixels, with the pixel's and the window's coordinates there; None where the
    window leaves the image."""
    half = 2 * (radius // 2 + 2)
    gx, gy = np.rint(pixel).astype(int)
    h, w = image.shape
    if not (half <= gx < w - half and half <= gy < h - half):
        return None
    patch = np.asarray(image[gy - half:gy + half, gx - half:gx + half], dtype=np.float32)
    binned = cv2.resize(patch, (half, half), interpolation=cv2.INTER_AREA)
    return binned, (np.asarray(pixel) - [gx - half, gy - half] + 0.5) / 2.0 - 0.5


def _fit_once(images, pixels, sigma, references, rows, logged: bool = False) -> np.ndarray:
    """Fitted widths of the blobs ``rows`` from ``sigma``, in windows of three ``sigma``,
    one batched fit per window size; (len(rows),). Windows wider than ``2 * _BINNED_FROM``
    px are fitted on 2 x 2 averages, four times cheaper."""
    out = np.full(len(rows), np.nan)
    windows = _window(sigma[rows])
    for radius in np.unique(windows):
        sel = np.nonzero(windows == radius)[0]
        blob_images = [images[i] for i in rows[sel]]
        blob_pixels = pixels[rows[sel]]
        blob_refs = [None if references is None else references[i] for i in rows[sel]]
        fit_radius, scale, keep = int(radius), 1.0, np.ones(len(sel), bool)
        if radius > _BINNED_FROM:
            fit_radius, scale = int(np.ceil(radius / 2)), 2.0
            patches = [_binned(img, x, int(radius)) for img, x in zip(blob_images, blob_pixels,
                                                                     strict=True)]
            keep = np.array([p is not None for p in patches], dtype=bool)
            blob_refs = [None if r is None or p is None else _binned(r, x, int(radius))[0]
                         for r, p, x in zip(blob_refs, patches, blob_pixels, strict=True)]
            blob_images = [p[0] if p is not None else img
                           for p, img in zip(patches, blob_images, strict=True)]
            blob_pixels = np.array([p[1] if p is not None else x
                                    for p, x in zip(patches, blob_pixels, strict=True)])
        if references is not None:
            # Where a reference covers most of the window: at the edge of what the copies
            # cover, the rest is left out of the fit.
            keep &= np.array([r is not None for r in blob_refs], dtype=bool)
        group = np.nonzero(keep)[0]
        if group.size == 0:
            continue
        _, width = fit_blob_centres(
            [blob_images[j] for j in group], blob_pixels[group],
            float(np.median(sigma[rows[sel[group]]])) / scale, fit_radius, fit_sigma=True,
            references=None if references is None else [blob_refs[j] for j in group],
            with_sigma=True, min_cover=MIN_REFERENCE_COVER, logged=logged)
        out[sel[group]] = scale * width
    return out


@lru_cache(maxsize=16)
def _dome_table(blur_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(radii, fitted widths) of rendered domes blurred by ``blur_px``, px."""
    size = 2 * _WINDOWS_PX[-1] + 41
    centre = size // 2 + 0.3  # off the pixel grid, as a flaw is
    supersample = 4
    fine = (np.arange(size * supersample) + 0.5) / supersample - 0.5
    yy, xx = np.meshgrid(fine - centre, fine - centre + 0.1, indexing="ij")
    r2 = xx ** 2 + yy ** 2
    images, widths = [], []
    for rho in _RADII_PX:
        dome = np.sqrt(np.clip(1.0 - r2 / rho ** 2, 0.0, None))
        # Integrated over each pixel, then blurred; an amplitude of 0.2 in the log image.
        dome = dome.reshape(size, supersample, size, supersample).mean(axis=(1, 3))
        if blur_px > 0:
            dome = cv2.GaussianBlur(dome, (0, 0), blur_px)
        images.append(100.0 * np.exp(0.2 * dome / max(dome.max(), 1e-12)))
        widths.append(max(0.45 * rho, 0.8))
    fitted = fit_widths(images, np.full((len(images), 2), [centre + 0.1, centre]),
                        np.array(widths))
    # Only widths whose three-width window is one of ours are measured.
    keep = np.isfinite(fitted) & (fitted <= _WINDOWS_PX[-1] / 3.0)
    # Monotone by construction of the physics; enforce it against the fit's last digits.
    return _RADII_PX[keep], np.maximum.accumulate(fitted[keep])


def dome_width(radius_px, blur_px: float = 0.0) -> np.ndarray:
    """Width of the Gaussian fitted (:func:`fit_widths`) to the log image of a sphere of
    projected radius ``radius_px`` blurred by a Gaussian of ``blur_px``.

    Parameters
    ----------
    radius_px : array_like
        Projected radii, px.
    blur_px : float
        The imaging system's unsharpness, as a Gaussian sigma, px.

    Returns
    -------
    ndarray
        Fitted widths, px.

    Examples
    --------
    >>> w = dome_width([2.0, 4.0, 8.0])
    >>> bool(np.all(np.diff(w) > 0)), np.round(w / [2.0, 4.0, 8.0], 2).tolist()
    (True, [0.56, 0.56, 0.56])
    """
    radii, widths = _dome_table(round(float(blur_px), 3))
    return np.interp(np.log(np.asarray(radius_px, dtype=np.float64)), np.log(radii), widths)


def dome_radius(width_px, blur_px: float = 0.0) -> np.ndarray:
    """Inverse of :func:`dome_width`: the projected radius of the sphere whose image is
    fitted by a Gaussian of ``width_px``.

    Parameters
    ----------
    width_px : array_like
        Fitted widths, px.
    blur_px : float
        The imaging system's unsharpness, as a Gaussian sigma, px.

    Returns
    -------
    ndarray
        Projected radii, px; NaN under the width of the smallest dome (a blob no wider than
        the blur alone has no measurable size) and over the widest one measured.
    """
    radii, widths = _dome_table(round(float(blur_px), 3))
    w = np.asarray(width_px, dtype=np.float64)
    rising = np.concatenate([[True], np.diff(widths) > 0])
    radius = np.exp(np.interp(w, widths[rising], np.log(radii[rising])))
    return np.where((w >= widths[0]) & (w <= widths[-1]), radius, np.nan)


def magnification(views: ViewSet, point: np.ndarray, view_indices: np.ndarray) -> np.ndarray:
    """Lateral magnification at a point in each view: the geometric mean of the two
    singular values of the projection's Jacobian (distortion included).

    Parameters
    ----------
    views : ViewSet
    point : ndarray, (3,)
        Casting coordinates, mm.
    view_indices : ndarray of int, (V,)

    Returns
    -------
    ndarray, (V,)
        px per mm.
    """
    _, jac = views.project_with_jacobian(np.asarray(point, dtype=np.float64), view_indices)
    s = np.linalg.svd(jac.reshape(-1, 2, 3), compute_uv=False)  # (V, 2)
    return np.sqrt(s[:, 0] * s[:, 1])


def flaw_diameter(views: ViewSet, images: Sequence[np.ndarray],
                  references: Sequence[np.ndarray | None] | None, view_indices: np.ndarray,
                  pixels: np.ndarray, point: np.ndarray, start_sigma: float,
                  blur_px: float, gains: Sequence | None = None) -> tuple[float, float]:
    """A flaw's equivalent diameter, from the width of its image in each of its views.

    Parameters
    ----------
    views : ViewSet
    images : sequence of ndarray (H, W)
        The images as read, aligned with ``views``.
    references : sequence of ndarray (H, W) or None, or None
        Per view the flaw-free reference (the mean log image of its copies), or None. Only
        the views with one are measured: on a plane the part's own structure biases the
        width by 10-30 % (measured on rendered wheels), so without references there is no
        size.
    view_indices : ndarray of int, (V,)
        The views the flaw is detected in.
    pixels : ndarray, (V, 2)
        Its centre in each, px.
    point : ndarray, (3,)
        Its 3-D point, mm.
    start_sigma : float
        A first guess of its image's width, px.
    blur_px : float
        The imaging system's unsharpness (Gaussian sigma), px.
    gains : sequence of ContrastGain or None, optional
        Per view the camera's response
        (:class:`~epiray.inspection.radiometry.ContrastGain`): the widths are then fitted
        on the log of the direct light the void modulates, in the image and in the
        reference (:class:`~epiray.inspection.radiometry.LogDirect`), in which the void
        adds exactly ``mu`` times its chord: not on the log grey values, in which glare
        flattens a large void's dome.

    Returns
    -------
    diameter : float
        Median of ``2 dome_radius(width) / magnification`` over up to ``MAX_SIZE_VIEWS``
        of the views, spread over the track, mm; NaN when fewer than ``MIN_SIZE_VIEWS``
        give a width.
    spread : float
        Half the interquartile range of the views' diameters, mm.
    """
    nothing = float("nan"), float("nan")
    if references is None:
        return nothing
    view_indices = np.asarray(view_indices, dtype=int)
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    with_reference = np.array([references[k] is not None for k in view_indices], dtype=bool)
    view_indices, pixels = view_indices[with_reference], pixels[with_reference]
    if len(view_indices) < MIN_SIZE_VIEWS:
        return nothing
    # A median needs no more than a few views, spread over the track.
    pick = np.unique(np.rint(np.linspace(0, len(view_indices) - 1,
                                         min(len(view_indices), MAX_SIZE_VIEWS))).astype(int))
    view_indices, pixels = view_indices[pick], pixels[pick]
    fitted_images = [images[k] for k in view_indices]
    fitted_references = [references[k] for k in view_indices]
    logged = gains is not None and all(isinstance(gains[k], ContrastGain) for k in view_indices)
    if logged:
        fitted_images = [LogDirect(gains[k].against(None)) for k in view_indices]
        fitted_references = [LogDirect(gains[k].against(references[k]), reference_only=True)
                             for k in view_indices]
    widths = fit_widths(fitted_images, pixels, np.full(len(view_indices), float(start_sigma)),
                        fitted_references, logged=logged)
    diameters = 2.0 * dome_radius(widths, blur_px) / magnification(views, point, view_indices)
    diameters = diameters[np.isfinite(diameters)]
    if diameters.size < MIN_SIZE_VIEWS:
        return nothing
    q1, q2, q3 = np.percentile(diameters, [25, 50, 75])
    return float(q2), float((q3 - q1) / 2)
