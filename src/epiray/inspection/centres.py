"""Sub-pixel centres of blobs: a Gaussian on a sloping plane (or on the view's flaw-free
reference), fitted by Gauss-Newton in the log image; batched over many windows, and the
blob's own scale found in scale space first.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

# Half-side of the window fitted by fit_blob_centre unless the blob's scale asks for more, px:
# a 2 px Gaussian and the plane under it.
FIT_RADIUS_PX = 7


def fit_radius(sigma: float, largest: int) -> int:
    """Half-side of the window fitted to a blob of scale ``sigma`` px: 2.5 ``sigma``, at least
    ``FIT_RADIUS_PX`` and at most ``largest``, px.

    Parameters
    ----------
    sigma : float
        Blob scale, px.
    largest : int
        Upper bound of the half-side, px.

    Returns
    -------
    int
        Half-side, px.
    """
    return int(np.clip(np.ceil(2.5 * sigma), FIT_RADIUS_PX, largest))


def window_slices(shape: tuple[int, int], gx: int, gy: int, radius: int
                  ) -> tuple[slice, slice] | None:
    """Row and column slices of the ``2 radius + 1`` square window centred on pixel
    ``(gx, gy)`` of an image of ``shape`` (H, W); None unless it lies wholly inside.

    Parameters
    ----------
    shape : tuple of int, (2,)
        The image's ``(H, W)``, px.
    gx, gy : int
        Column (x) and row (y) of the window's centre, px.
    radius : int
        Half-side of the window, px.

    Returns
    -------
    rows, columns : slice
        Or None when the window reaches beyond the image.
    """
    h, w = shape
    if not (radius <= gx < w - radius and radius <= gy < h - radius):
        return None
    return slice(gy - radius, gy + radius + 1), slice(gx - radius, gx + radius + 1)


def window_offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets ``u`` (x), ``v`` (y) from the centre of a ``2 radius + 1`` square
    window, row by row, each (N,).

    Parameters
    ----------
    radius : int
        Half-side of the window, px.

    Returns
    -------
    u, v : ndarray, (N,)
        Offsets in x and y, px; ``N = (2 radius + 1)^2``.
    """
    o = np.arange(-radius, radius + 1, dtype=np.float64)
    v, u = np.meshgrid(o, o, indexing="ij")
    return u.ravel(), v.ravel()


def background_columns(u: np.ndarray, v: np.ndarray, reference: np.ndarray | None = None
                       ) -> np.ndarray:
    """The background under a blob in a window: a plane and, with the view's flaw-free
    ``reference`` over the window (2-D, finite), the reference and its gradients (its local
    sub-pixel shift, to first order). Columns (N, 3) or (N, 6), for ``u``, ``v`` of
    :func:`window_offsets`.

    Parameters
    ----------
    u, v : ndarray, (N,)
        Pixel offsets from the window's centre in x and y (:func:`window_offsets`), px.
    reference : ndarray, (2 radius + 1, 2 radius + 1), optional
        The flaw-free reference over the window, log units, finite.

    Returns
    -------
    ndarray, (N, 3) or (N, 6)
        Columns ``1, u, v`` and, with ``reference``, ``R, R_x, R_y`` (the reference and its
        gradients along x and y, per px).
    """
    columns = [np.ones_like(u), u, v]
    if reference is not None:
        ref_y, ref_x = np.gradient(reference)
        columns += [reference.ravel(), ref_x.ravel(), ref_y.ravel()]
    return np.stack(columns, axis=1)


def fit_blob_centre(image: np.ndarray, pixel, sigma: float = 2.0,
                    radius: int = FIT_RADIUS_PX,
                    iterations: int = 12, fit_sigma: bool = False,
                    reference: np.ndarray | None = None) -> np.ndarray:
    """Sub-pixel centre of a blob: least-squares fit of a Gaussian on a sloping plane.

    Model over the ``radius`` window of the log image: ``a + b u + c v + A exp(-((u - u0)^2 +
    (v - v0)^2) / (2 s^2))``, by Gauss-Newton on all six parameters (seven with
    ``fit_sigma``: the width ``s`` too, starting from ``sigma``). The plane absorbs the
    background gradient that pulls simpler estimates (centroids, response peaks) off the
    centre; fitting the width keeps a large flaw from being fitted by a small Gaussian on
    one of its flanks. With a ``reference`` (the same view without the flaw, e.g. the mean
    of its aligned symmetric copies) the background is ``a + b u + c v + d R + e R_u + f R_v``
    instead: the part's edges as the reference shows them, shifted to first order by a
    fraction of a pixel where the copies are not exactly aligned. Falls back to ``pixel``
    when the fit does not converge to a bright blob within ``max(3, radius / 2)`` px, or
    when the reference does not cover the whole window. One blob of
    :func:`fit_blob_centres`.

    Parameters
    ----------
    image : ndarray, (H, W)
        The grey image (as read; the fit is done on its log).
    pixel : array_like, (2,)
        Starting centre ``(x, y)``, px.
    sigma : float
        Blob scale (or its starting value), px.
    radius : int
        Half-side of the fitted window, px.
    iterations : int
        Largest number of Gauss-Newton steps.
    fit_sigma : bool
        Fit the width too.
    reference : ndarray, (H, W), optional
        The view's flaw-free reference in any log units (NaN where unknown), aligned with
        ``image``.

    Returns
    -------
    ndarray, (2,)

    Examples
    --------
    >>> yy, xx = np.mgrid[:40, :40]
    >>> blob = np.exp(-((xx - 20.3) ** 2 + (yy - 19.6) ** 2) / 8.0)
    >>> img = 100 * np.exp(0.02 * xx + 0.15 * blob)  # attenuation: multiplicative
    >>> np.round(fit_blob_centre(img, (20, 20)), 2).tolist()
    [20.3, 19.6]
    >>> wide = 100 * np.exp(0.02 * xx + 0.15 * np.exp(-((xx - 21.4) ** 2 + (yy - 19.6) ** 2)
    ...                                                 / 50.0))  # sigma 5 px
    >>> np.round(fit_blob_centre(wide, (19, 20), 3.0, 15, fit_sigma=True), 1).tolist()
    [21.4, 19.6]
    """
    return fit_blob_centres([image], np.reshape(pixel, (1, 2)), sigma, radius, iterations,
                            fit_sigma, None if reference is None else [reference])[0]


def fit_blob_centres(images: Sequence[np.ndarray], pixels, sigma: float = 2.0,
                     radius: int = FIT_RADIUS_PX, iterations: int = 12,
                     fit_sigma: bool = False,
                     references: Sequence[np.ndarray | None] | None = None,
                     with_sigma: bool = False, min_cover: float = 1.0,
                     logged: bool = False
                     ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """:func:`fit_blob_centre` of K blobs at once (one Gauss-Newton over all of them).

    Parameters
    ----------
    images : sequence of ndarray (H, W), length K
        The image each blob is fitted in (the same one may repeat).
    pixels : array_like, (K, 2)
        Starting centres ``(x, y)``, px.
    sigma, radius, iterations, fit_sigma
        As :func:`fit_blob_centre`, the same for every blob.
    references : sequence of ndarray (H, W) or None, length K, optional
        Each blob's flaw-free reference; a blob whose entry is None keeps its start (with
        ``references`` given, only blobs with a reference are fitted).
    with_sigma : bool
        Return the fitted widths too (with ``fit_sigma``; else ``sigma`` wherever fitted).
    min_cover : float
        With ``references``: the fraction of a blob's window its reference must cover
        (finite there) for the blob to be fitted; under 1, the pixels it does not cover, and
        those beside them, are left out of the fit.
    logged : bool
        The images are log values already (fitted as they are), not grey values (fitted in
        their ``log1p``); with ``references``, their pixels that are not finite are left out
        as those the references do not cover are (without, they must be finite).

    Returns
    -------
    centres : ndarray, (K, 2)
        Each blob's centre, or its start where its fit falls back (see
        :func:`fit_blob_centre`).
    sigmas : ndarray, (K,)
        Only ``with_sigma``: each blob's fitted Gaussian width, px; NaN where its fit falls
        back.

    Examples
    --------
    >>> yy, xx = np.mgrid[:40, :40]
    >>> imgs = [100 * np.exp(0.15 * np.exp(-((xx - cx) ** 2 + (yy - 19.6) ** 2) / 8.0))
    ...         for cx in (18.7, 21.2)]
    >>> np.round(fit_blob_centres(imgs, [(19, 20), (21, 20)]), 2).tolist()
    [[18.7, 19.6], [21.2, 19.6]]
    """
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    out = pixels.copy()
    corner = np.rint(pixels).astype(np.intp)
    u, v = window_offsets(radius)
    windows, refs, items, masks = [], [], [], []
    for i, (image, (gx, gy)) in enumerate(zip(images, corner, strict=True)):
        window = window_slices(image.shape, gx, gy, radius)
        if window is None:
            continue
        values = np.asarray(image[window], dtype=np.float64)
        if references is not None:
            if references[i] is None:
                continue
            ref = np.asarray(references[i][window], dtype=np.float64)
            covered = np.isfinite(ref)
            if logged:
                covered &= np.isfinite(values)
            if not covered.all():
                # The reference's gradient is not known beside what it does not cover.
                covered = cv2.erode(covered.astype(np.uint8), np.ones((3, 3), np.uint8),
                                    borderType=cv2.BORDER_REPLICATE).astype(bool)
                if covered.mean() < min_cover:
                    continue
            refs.append(np.where(covered, ref, 0.0))
            masks.append(covered.ravel())
        if logged:
            values = np.where(np.isfinite(values), values, 0.0)  # left out with the reference
        windows.append((values if logged else np.log1p(values)).ravel())
        items.append(i)
    sigmas = np.full(len(pixels), np.nan)
    if not items:
        return (out, sigmas) if with_sigma else out
    items = np.array(items)
    win = np.stack(windows)  # (B, N)
    background = np.stack([background_columns(u, v, r) for r in refs]) if refs else \
        np.broadcast_to(background_columns(u, v), (len(items),) + u.shape + (3,))
    weight = None  # pixels left out (0) where a reference does not cover its window
    if masks and not all(m.all() for m in masks):
        weight = np.stack(masks).astype(np.float64)
        win, background = win * weight, background * weight[..., None]
    n = background.shape[2]  # the Gaussian's amplitude, then its centre
    u0 = pixels[items, 0] - corner[items, 0]
    v0 = pixels[items, 1] - corner[items, 1]
    s2 = np.full(len(items), float(sigma) ** 2)
    active = np.ones(len(items), bool)  # still iterating
    failed = np.zeros(len(items), bool)
    fitted = np.zeros(len(items), bool)  # took at least one step
    for _ in range(iterations):
        a = np.nonzero(active)[0]
        if a.size == 0:
            break
        du_, dv_ = u[None] - u0[a, None], v[None] - v0[a, None]  # (A, N)
        r2 = du_ ** 2 + dv_ ** 2
        g = np.exp(-r2 / (2 * s2[a, None]))
        if weight is not None:
            g = g * weight[a]
        design = np.concatenate([background[a], g[..., None]], axis=2)
        lin = _least_squares(design, win[a])
        amp = lin[:, n]
        bad = amp <= 0
        failed[a[bad]] = True
        active[a[bad]] = False
        # Linearise in the centre too: d model / d u0 = A g (u - u0) / s2 (and in log s2).
        ag = amp[:, None] * g
        extra = [ag * du_ / s2[a, None], ag * dv_ / s2[a, None]]
        if fit_sigma:
            extra.append(ag * r2 / (2 * s2[a, None]))
        jac = np.concatenate([design, np.stack(extra, axis=2)], axis=2)
        resid = win[a] - (design @ lin[..., None])[..., 0]
        step = _least_squares(jac, resid)
        step[bad] = 0.0
        du, dv = step[:, n + 1], step[:, n + 2]
        # Damped: at most half a blob width per iteration (large windows on curved
        # backgrounds otherwise throw the first Gauss-Newton step out of the blob).
        move = np.hypot(du, dv)
        limit = 0.5 * np.sqrt(s2[a])
        shrink = np.where(move > limit, limit / np.maximum(move, 1e-300), 1.0)
        du, dv = du * shrink, dv * shrink
        ok = ~bad
        u0[a[ok]] += du[ok]
        v0[a[ok]] += dv[ok]
        if fit_sigma:
            s2[a[ok]] = np.clip(s2[a[ok]] * np.exp(np.clip(step[ok, n + 3], -0.5, 0.5)), 0.5,
                                radius ** 2)
        fitted[a[ok]] = True
        converged = ok & (np.abs(du) < 1e-3) & (np.abs(dv) < 1e-3)
        active[a[converged]] = False
    with np.errstate(invalid="ignore"):
        good = fitted & ~failed & np.isfinite(u0) & np.isfinite(v0) & \
            (np.hypot(u0, v0) <= max(3.0, radius / 2))
    out[items[good], 0] = corner[items[good], 0] + u0[good]
    out[items[good], 1] = corner[items[good], 1] + v0[good]
    if with_sigma:
        sigmas[items[good]] = np.sqrt(s2[good])
        return out, sigmas
    return out


def _least_squares(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares solutions of a stack of systems ``a x = b``, ``a`` (K, N, M), ``b``
    (K, N) -> (K, M), as ``numpy.linalg.lstsq`` would give each.

    By the normal equations of the column-scaled systems, M x M and cheap for these tall
    windows (an SVD of each window costs ten times more). Systems that are ill-conditioned
    even when scaled (``cond(a) > 1e5``; for instance a reference without gradient over the
    window) take the minimum-norm solution of the pseudo-inverse, lstsq's default cut-off.
    """
    transposed = a.transpose(0, 2, 1)
    normal = transposed @ a
    norms = np.sqrt(np.diagonal(normal, axis1=1, axis2=2))  # of a's columns
    scale = 1.0 / np.where(norms > 0, norms, 1.0)
    normal = normal * scale[:, :, None] * scale[:, None, :]
    rhs = (transposed @ b[..., None])[..., 0] * scale
    out = np.empty(rhs.shape)
    eig = np.linalg.eigvalsh(normal)  # ascending
    good = eig[:, 0] > 1e-10 * eig[:, -1]  # cond(a) < 1e5
    if good.any():
        out[good] = np.linalg.solve(normal[good], rhs[good, :, None])[..., 0] * scale[good]
    if not good.all():
        cutoff = np.finfo(np.float64).eps * max(a.shape[1], a.shape[2])
        out[~good] = np.einsum("kmn,kn->km", np.linalg.pinv(a[~good], rcond=cutoff),
                               b[~good])
    return out


def scale_space_centre(image: np.ndarray, pixel, sigmas, search_px: float = 6.0
                       ) -> tuple[np.ndarray, float]:
    """The strongest blob near ``pixel`` over scales, and its scale: the flaw's own size.

    The Hessian blob response (:func:`epiray.inspection.potential.blob_response`) is
    computed on a patch at every scale; the largest scale-normalised response within
    ``search_px`` of ``pixel`` wins, refined to sub-pixel by a parabola through its
    neighbours. Second derivatives ignore the background's slope, and at the flaw's own
    scale its flanks do not make peaks of their own, so a large flaw on a gradient is
    centred better than by the fine-scale response peak.

    Parameters
    ----------
    image : ndarray, (H, W)
    pixel : array_like, (2,)
        Start ``(x, y)``, px.
    sigmas : sequence of float
        Scales, px.
    search_px : float

    Returns
    -------
    centre : ndarray, (2,)
    sigma : float
        The winning scale (``pixel`` and the first scale when no blob is found).

    Examples
    --------
    >>> yy, xx = np.mgrid[:80, :80]
    >>> img = 100 * np.exp(0.01 * xx + 0.1 * np.exp(-((xx - 41.3) ** 2 + (yy - 38.0) ** 2)
    ...                                             / 32.0))
    >>> c, s = scale_space_centre(img, (43, 36), (1.5, 2.5, 4.0, 6.0))
    >>> np.round(c, 1).tolist(), s
    ([41.3, 38.0], 4.0)
    """
    from .potential import blob_response

    pixel = np.asarray(pixel, dtype=np.float64)
    h, w = image.shape
    half = int(3 * max(sigmas) + search_px + 2)
    gx, gy = int(round(pixel[0])), int(round(pixel[1]))
    x0, x1, y0, y1 = max(gx - half, 0), min(gx + half + 1, w), max(gy - half, 0), \
        min(gy + half + 1, h)
    patch = np.asarray(image[y0:y1, x0:x1])
    if patch.size == 0:
        return pixel, float(sigmas[0])
    yy, xx = np.mgrid[y0:y1, x0:x1]
    near = (xx - pixel[0]) ** 2 + (yy - pixel[1]) ** 2 <= search_px ** 2
    best, best_sigma, best_map = -1.0, float(sigmas[0]), None
    for sigma in sigmas:
        r = np.where(near, blob_response(patch, sigma), -1.0)
        if r.max() > best:
            best, best_sigma, best_map = float(r.max()), float(sigma), r
    if best <= 0:
        return pixel, float(sigmas[0])
    py, px = np.unravel_index(int(np.argmax(best_map)), best_map.shape)
    if not (0 < py < best_map.shape[0] - 1 and 0 < px < best_map.shape[1] - 1):
        return np.array([x0 + px, y0 + py], dtype=np.float64), best_sigma
    r = best_map
    offsets = []
    for lo, mid, hi in ((r[py, px - 1], r[py, px], r[py, px + 1]),
                        (r[py - 1, px], r[py, px], r[py + 1, px])):
        curve = lo - 2 * mid + hi
        offsets.append(float(np.clip(0.5 * (lo - hi) / curve, -1, 1)) if curve < 0 else 0.0)
    return np.array([x0 + px + offsets[0], y0 + py + offsets[1]]), best_sigma

