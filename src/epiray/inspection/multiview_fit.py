"""One blob fitted to the images of every view at once: a flaw's 3-D point from its pixels.

The per-view route to a flaw's point fits a centre in each view and triangulates them. Where
a flaw is faint, each of those centres is off by a pixel or more, and with a rotation axis
almost parallel to the beam a pixel is about 2 mm of depth. Here the unknown is the point
itself, and every view's window is explained at once: in view ``k`` the log grey value is a
background (a plane, plus the view's flaw-free reference, and its gradients for a sub-pixel
shift, where there is one) plus a Gaussian of amplitude ``A_k`` centred on the point's
projection ``x_k(P)`` (the per-view model of
:func:`~epiray.inspection.centres.fit_blob_centre`). The background and ``A_k`` enter
linearly and are solved per view (variable projection); Gauss-Newton moves ``P`` through the
model's Jacobian, each view weighted by its residual variance, so a noisy or cluttered view
counts less and a view where the blob comes out dark counts not at all. The blob's scale is
chosen first, from the likelihood ratio of a blob at the point over all views on one common
window.

Measured on 51 simulated and superimposed wheel series (issue 5): against triangulated
per-view centres, 3 more flaws within 3 mm of the truth and 6 more within 1 mm (per-view
fits at the scale chosen here: 1 and 2); on 8 series generated afterwards, none more and 2
fewer, where the likelihood ratio took too broad a scale on the real C0001 background. On
idealised views (Gaussian blobs in white noise, the scale given) the two are as good as each
other: the gain is where a view's own fit locks onto the structured noise of a real or
simulated detector, or picks its scale.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .centres import background_columns, window_offsets, window_slices
from .views import ViewSet

MIN_VIEWS = 3  # a 3-D point from fewer windows is not worth a fit
MIN_COVERED = 0.7  # a view's window must have a reference on this fraction of its pixels


@dataclass
class BlobPointFit:
    """The result of :func:`fit_blob_point`.

    Attributes
    ----------
    position : ndarray, (3,)
        The fitted point, mm.
    sigma_px : float
        The blob's Gaussian scale, px.
    views : ndarray of int, (V,)
        The views whose windows were fitted.
    amplitudes : ndarray, (V,)
        The blob's amplitude per view (log grey units of ``numpy.log1p``; <= 0: not seen).
    statistic : float
        Sum over the views where the blob is bright of ``(RSS_0 - RSS_1) / variance``, the
        likelihood-ratio statistic of a blob at the point against the background alone.
    moved_px : float
        Median distance between the point's projections and those of the starting point, px.
    """

    position: np.ndarray
    sigma_px: float
    views: np.ndarray
    amplitudes: np.ndarray
    statistic: float
    moved_px: float


@dataclass
class _Windows:
    """Per-view windows, stacked: the log grey values ``y`` (V, N), the background columns
    ``basis`` (V, N, b), which pixels have a reference ``mask`` (V, N; both are zero where
    not), the windows' centre pixels ``origin`` (V, 2), the view indices ``views`` (V,) and
    the pixel offsets ``u``, ``v`` (N,) from the centre."""

    y: np.ndarray
    basis: np.ndarray
    mask: np.ndarray
    origin: np.ndarray
    views: np.ndarray
    u: np.ndarray
    v: np.ndarray


def _windows(views: ViewSet, images: Sequence[np.ndarray],
             references: Sequence[np.ndarray | None] | None, view_ids: np.ndarray,
             point: np.ndarray, radius: int) -> _Windows | None:
    """The windows of side ``2 radius + 1`` around the point's projection in each view."""
    u, v = window_offsets(radius)
    projected = views.project(point[None], view_ids)[:, 0]
    ys, bases, masks, origins, kept = [], [], [], [], []
    for k, x in zip(view_ids, projected, strict=True):
        if not np.isfinite(x).all():
            continue
        gx, gy = int(round(x[0])), int(round(x[1]))
        window = window_slices(images[k].shape, gx, gy, radius)
        if window is None:
            continue
        ref, covered = None, np.ones(u.size, bool)
        if references is not None:
            if references[k] is None:
                continue
            ref = np.asarray(references[k][window], dtype=np.float64)
            covered = np.isfinite(ref).ravel()
            if covered.mean() < MIN_COVERED:
                continue
            ref = np.where(np.isfinite(ref), ref, np.nanmean(ref))
        ys.append(np.log1p(images[k][window].astype(np.float64)).ravel())
        bases.append(background_columns(u, v, ref))  # the model fit_blob_centre fits per view
        masks.append(covered)
        origins.append((gx, gy))
        kept.append(k)
    if len(kept) < MIN_VIEWS:
        return None
    mask = np.stack(masks).astype(np.float64)
    return _Windows(np.stack(ys) * mask, np.stack(bases) * mask[..., None], mask,
                    np.array(origins, dtype=np.float64), np.array(kept, dtype=int), u, v)


def _solve(design: np.ndarray, data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-view least squares: coefficients (V, p) and the inverse normal matrices.

    Batched matrix products (BLAS), not ``einsum``: this is the inner loop."""
    transposed = design.transpose(0, 2, 1)
    inverse = np.linalg.inv(transposed @ design + 1e-9 * np.eye(design.shape[2]))
    return (inverse @ (transposed @ data[..., None]))[..., 0], inverse


def _residual(design: np.ndarray, data: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """``data - design beta`` per view, (V, N)."""
    return data - (design @ beta[..., None])[..., 0]


def _blob(views: ViewSet, win: _Windows, point: np.ndarray, sigma: float):
    """The blob at a point: its projections (V, 2), their Jacobian (V, 2, 3) px/mm, the
    window pixels' offsets from them ``du``, ``dv`` (V, N) and the Gaussian (V, N)."""
    x, jac = views.project_with_jacobian(point, win.views)
    du = win.u[None] - (x[:, 0] - win.origin[:, 0])[:, None]
    dv = win.v[None] - (x[:, 1] - win.origin[:, 1])[:, None]
    g = np.exp(-(du ** 2 + dv ** 2) / (2.0 * sigma * sigma)) * win.mask
    return x, jac.reshape(len(win.views), 2, 3), du, dv, g


def _background_rss(win: _Windows) -> np.ndarray:
    """Residual sum of squares of the background alone, per view (V,)."""
    return (_residual(win.basis, win.y, _solve(win.basis, win.y)[0]) ** 2).sum(axis=1)


def _statistic(win: _Windows, g: np.ndarray, rss0: np.ndarray | None = None
               ) -> tuple[float, np.ndarray]:
    """Likelihood-ratio statistic of the blob columns ``g``, and the per-view amplitudes
    (``rss0``: :func:`_background_rss`, when already computed)."""
    design = np.concatenate([win.basis, g[..., None]], axis=2)
    beta, _ = _solve(design, win.y)
    rss1 = (_residual(design, win.y, beta) ** 2).sum(axis=1)
    rss0 = _background_rss(win) if rss0 is None else rss0
    dof = np.maximum(win.mask.sum(axis=1) - design.shape[2], 1.0)
    amplitude = beta[:, -1]
    gain = np.where(amplitude > 0, rss0 - rss1, 0.0) / np.maximum(rss1 / dof, 1e-12)
    return float(gain.sum()), amplitude


def blob_scale(views: ViewSet, images: Sequence[np.ndarray],
               references: Sequence[np.ndarray | None] | None, view_ids, point,
               sigmas: Sequence[float], radius: int) -> float | None:
    """The scale of the blob at a 3-D point: the largest likelihood ratio over all views.

    Every scale is judged on the same windows (``radius``), at the point as it is: a noisy
    per-view choice (the strongest response near each detection) favours fine scales on a
    faint flaw, where the noise's own blobs win; summed over the views, the flaw's scale does.

    Parameters
    ----------
    views : ViewSet
    images : sequence of ndarray (H, W)
        Grey images, one per view of ``views`` (fitted on their ``log1p``).
    references : sequence of ndarray or None, optional
        Per view its flaw-free reference in log units (NaN where unknown), or None; views
        without one are left out. None: no references, a plane background.
    view_ids : array_like of int, (V,)
    point : ndarray, (3,)
        mm.
    sigmas : sequence of float
        Candidate scales, px.
    radius : int
        Half-side of the common windows, px (at least three times the largest scale).

    Returns
    -------
    float or None
        The winning scale, px; None when fewer than three views have a window.
    """
    point = np.asarray(point, dtype=np.float64)
    win = _windows(views, images, references, np.asarray(view_ids, int), point, radius)
    if win is None:
        return None
    rss0 = _background_rss(win)
    stats = [_statistic(win, _blob(views, win, point, s)[4], rss0)[0] for s in sigmas]
    return float(sigmas[int(np.argmax(stats))])


def fit_blob_point(views: ViewSet, images: Sequence[np.ndarray],
                   references: Sequence[np.ndarray | None] | None, view_ids, start,
                   sigma: float, radius: int, iterations: int = 15) -> BlobPointFit | None:
    """Fit one 3-D point (and the blob's amplitude and background per view) to all windows.

    Parameters
    ----------
    views : ViewSet
    images, references
        As for :func:`blob_scale`.
    view_ids : array_like of int, (V,)
    start : ndarray, (3,)
        Starting point, mm (e.g. the triangulated per-view centres); the windows are centred
        on its projections.
    sigma : float
        The blob's Gaussian scale, px (see :func:`blob_scale`).
    radius : int
        Half-side of the windows, px.
    iterations : int
        Largest number of Gauss-Newton steps; each moves the projections by at most half
        the scale.

    Returns
    -------
    BlobPointFit or None
        None when fewer than three views have a window or a bright blob, or the point leaves
        the images.

    Examples
    --------
    >>> from epiray import HyperbolicModel
    >>> from epiray.geometry.pose import Pose
    >>> poses = [Pose.from_manipulator(1.27, 88, 510, 0.032, 0, 0.087 * k) for k in range(6)]
    >>> views = ViewSet(HyperbolicModel.c0001(), poses)
    >>> truth = np.array([-30.0, -70.0, -20.0])
    >>> yy, xx = np.mgrid[:572, :768]
    >>> images = [100.0 * np.exp(0.1 * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / 18.0))
    ...           for x, y in views.project(truth[None])[:, 0]]
    >>> fit = fit_blob_point(views, images, None, range(6), truth + [0.5, -0.5, 3.0], 3.0, 9)
    >>> bool(np.linalg.norm(fit.position - truth) < 0.05)
    True
    """
    point = np.asarray(start, dtype=np.float64).copy()
    win = _windows(views, images, references, np.asarray(view_ids, int), point, radius)
    if win is None:
        return None
    first = views.project(point[None], win.views)[:, 0]
    nb = win.basis.shape[2]
    for _ in range(iterations):
        x, jac, du, dv, g = _blob(views, win, point, sigma)
        if not np.isfinite(x).all() or not np.isfinite(jac).all():
            return None
        design = np.concatenate([win.basis, g[..., None]], axis=2)
        beta, inverse = _solve(design, win.y)
        residual = _residual(design, win.y, beta)
        amplitude = beta[:, -1]
        bright = amplitude > 0
        if bright.sum() < MIN_VIEWS:
            return None
        variance = (residual ** 2).sum(axis=1) / np.maximum(win.mask.sum(axis=1) - nb - 1, 1)
        # d model / d P through d x_k / d P, with the linear unknowns projected out
        # (variable projection, Kaufman's form).
        slope = amplitude[:, None] * g / (sigma * sigma)
        deriv = ((slope * du)[..., None] * jac[:, 0][:, None, :]
                 + (slope * dv)[..., None] * jac[:, 1][:, None, :])
        deriv -= design @ (inverse @ (design.transpose(0, 2, 1) @ deriv))
        root = np.sqrt(bright / np.maximum(variance, 1e-12))[:, None]
        rows = (deriv * root[..., None]).reshape(-1, 3)
        try:
            step = np.linalg.solve(rows.T @ rows + 1e-9 * np.eye(3),
                                   rows.T @ (residual * root).reshape(-1))
        except np.linalg.LinAlgError:
            return None
        move = float(np.abs(jac @ step).max())
        if move > 0.5 * sigma:  # damped: large steps on a faint blob overshoot
            step *= 0.5 * sigma / move
        point += step
        if move < 1e-3:
            break
    x, _, _, _, g = _blob(views, win, point, sigma)
    if not np.isfinite(x).all():
        return None
    statistic, amplitude = _statistic(win, g)
    return BlobPointFit(point, float(sigma), win.views, amplitude, statistic,
                        float(np.median(np.hypot(*(x - first).T))))
