"""A flaw's 3-D point registered on its own appearance, learnt from its views.

The joint point (:mod:`epiray.inspection.multiview_fit`) explains every view with one
Gaussian. A flaw's image is no Gaussian: a large pore is a blurred dome whose log contrast
the thickness around it tilts (the detector's offset and glare, the beam's hardening), a
shrinkage cluster is several voids, whose brightest ones a single blob follows. The centre a
symmetric model gives shifts with the scale and the window, differently in each view, and
with a rotation axis almost parallel to the beam a pixel of such shift is about 2 mm of
depth. Rendered noise-free, the 31 simulated flaws the joint point placed more than 1 mm off
have images whose centroids triangulate within 1 mm (median 0.34 mm for the pores, 0.26 mm
for the clusters): the information is in the images, the model loses it.

Here the model is the flaw's own appearance:

1. Each view's window is resampled onto one grid in the casting's X-Y plane through the
   point, through the full model (the grid's points projected into the view), so that the
   part's rotation, the local magnification and the intensifier's distortion are taken out
   and the flaw looks alike in every view.
2. The view's flaw-free reference is subtracted, and what is left of the background,
   fitted on the grid's outer ring (a plane and the reference's gradients: its local
   sub-pixel misalignment, to first order), is removed; the mean over the views is the
   template.
3. Each view is registered to the template left without it (a 2-D shift by Gauss-Newton,
   the template's amplitude and the background solved linearly per view).
4. The point is triangulated from the registered centres and moved, within the grid's
   plane, onto the template's centroid: the flaw's positive mass, which for a cluster is
   the centroid of its voids' missing metal (in the log image a void adds its chord). A
   view whose registration leaves more of its window unexplained than the typical view
   (the standard error of its shift) counts for less in the triangulation.

With the camera's response (:mod:`epiray.inspection.radiometry`) a void adds its chord times
the view's contrast *gain* at each pixel, which glare and the dark level make fall steeply
on the dark side of a thickness gradient. The views are then registered to the missing
metal itself (each grid point's least-squares fit of the other views' patches as their gain
times it; a view's window is modelled as its gain times that), and the point is moved onto
the missing metal's centroid. The template kept (:attr:`AppearanceFit.template`, which
renders the flaw's image into a view) is the mean image still.

Given also the system's blur, each view is read where its metal's image lies: the blur acts
on the direct light ``D`` the void modulates, before the camera, so a void's image is
``B (D m) / B D`` and not ``B m``. Where ``D`` falls steeply across it, as on the rim beside
the open beam (15 % per px), its brighter side's contrast is spread onto its darker one:
to first order the blurred metal moves by ``blur^2 grad ln D`` towards the dark side (0.3 px
at 1.5 px of blur), which :func:`_template` and :func:`_register` take out.

Three rounds, each on the windows around the point as it then is. The template must cover
the flaw's whole image, or the background fitted on its ring takes the flaw's edge for
background: a flaw's boxes (whose radius the detections' features measure within 12 px) are
smaller than the image of a large pore. So the radius asked for is widened, where the flaw
reaches further, to the flaw's own extent: where the median radial profile of its views'
differences to their references falls under a tenth of its peak above the background just
outside the flaw.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from ..geometry.pose import rotation_z
from .multiview_fit import MIN_COVERED, MIN_VIEWS, _residual, _solve
from .radiometry import ContrastGain, LogDirect
from .views import ViewSet

GRID_PX = 0.5  # template spacing, px of the views: finer than the pixels it is sampled from
RING = 0.8  # the background is fitted beyond this fraction of the template's radius
MAX_SHIFT_PX = 4.0  # a view registered further from the point's projection is refused
ITERATIONS = 8  # Gauss-Newton steps of each view's registration
EXTENT_FRACTION = 0.1  # a flaw's image ends where its radial profile falls under this of its peak
EXTENT_REACH = 3.0  # its end is looked for out to this many times the radius asked for
MIN_RING_COVERED = 0.35  # share of the template's ring a view must know, for its background


@dataclass
class AppearanceFit:
    """The result of :func:`appearance_point`.

    Attributes
    ----------
    position : ndarray, (3,)
        The point, casting coordinates, mm.
    views : ndarray of int, (V,)
        The views registered to the template.
    pixels : ndarray, (V, 2)
        The flaw's centre in each of those views (registered, with the template's centroid
        added), px.
    moved_px : float
        Median distance between the point's projections and the starting point's, px.
    template : ndarray, (G, G)
        The flaw's appearance, the last round's mean of its background-free windows
        resampled onto a square grid in the casting's X-Y plane (rows along Y), log units.
    template_centre : ndarray, (3,)
        The grid's centre, casting coordinates, mm.
    spacing_mm : float
        The grid's spacing, mm.
    """

    position: np.ndarray
    views: np.ndarray
    pixels: np.ndarray
    moved_px: float
    template: np.ndarray
    template_centre: np.ndarray
    spacing_mm: float

    @property
    def radius_mm(self) -> float:
        """Half the template's side, mm."""
        return (self.template.shape[0] - 1) / 2 * self.spacing_mm

    @property
    def disc_radius_px(self) -> float:
        """Radius of the flaw's image in the template, inside the ring its background is
        fitted on, px of the views (``RING`` of its half side)."""
        return RING * (self.template.shape[0] - 1) / 2 * GRID_PX

    def render(self, views: ViewSet, view: int, pixels: np.ndarray, turn_rad: float = 0.0
               ) -> np.ndarray:
        """The flaw's image at pixels of a view, as its template shows it.

        Each pixel's ray meets the template's plane at ``q``; its value is the template's at
        ``q`` (bilinear; 0 off the template). With ``turn_rad``, at ``q`` turned by that angle
        about the casting's z axis: what a copy view, which shows the part turned so
        (:mod:`epiray.inspection.background`), maps onto these pixels.

        Parameters
        ----------
        views : ViewSet
        view : int
            The view's index in ``views``.
        pixels : ndarray, (N, 2)
            Pixels of the view, px.
        turn_rad : float, optional
            The turn about the casting's z axis, rad (0: the flaw where it is).

        Returns
        -------
        ndarray, (N,)
            Log units.
        """
        q = views.back_project_to_plane(np.array([view]), np.asarray(pixels)[None],
                                        float(self.template_centre[2]))[0]
        q = q @ rotation_z(turn_rad)[:2, :2].T
        n = (self.template.shape[0] - 1) / 2
        rows, cols = ((q - self.template_centre[:2]) / self.spacing_mm + n)[:, ::-1].T
        return _sample([self.template[None]], rows[None], cols[None], [0.0])[0][0]


@dataclass
class _Stack:
    """Per-view square windows, stacked (V, L, L): the log image minus the reference ``y``,
    the reference's gradients ``ref_x``, ``ref_y``, where it is known ``known``; each
    window's corner pixel ``corner`` (V, 2) and where its views stand among those asked
    for, ``picked`` (V,); with the camera's response, the contrast ``gain`` (V, L, L) of
    :func:`~epiray.inspection.radiometry.contrast_gain`; with the system's blur, each
    pixel's ``drift`` (V, L, L, 2) px: where the metal its image shows lies."""

    y: np.ndarray
    ref_x: np.ndarray
    ref_y: np.ndarray
    known: np.ndarray
    corner: np.ndarray
    picked: np.ndarray
    gain: np.ndarray | None = None
    drift: np.ndarray | None = None


def _window(image: np.ndarray, gx: int, gy: int, half: int, fill: float) -> np.ndarray:
    """The ``2 half + 1`` square of ``image`` centred on pixel ``(gx, gy)``, ``fill`` where it
    leaves the image."""
    h, w = image.shape
    out = np.full((2 * half + 1, 2 * half + 1), fill, dtype=np.float64)
    y0, y1 = max(gy - half, 0), min(gy + half + 1, h)
    x0, x1 = max(gx - half, 0), min(gx + half + 1, w)
    if y0 < y1 and x0 < x1:
        out[y0 - gy + half:y1 - gy + half, x0 - gx + half:x1 - gx + half] = image[y0:y1, x0:x1]
    return out


def _drift(log_direct: np.ndarray, blur_px: float) -> np.ndarray:
    """The blur's lean towards the dark side (see :func:`_template`), ``blur_px^2 grad ln
    D`` (L, L, 2) px (x, y), from a window of ``ln D`` (L, L; NaN where there is no direct
    light). ``ln D`` is smoothed at the blur's own scale first (NaN left out), the scale the
    first order averages it over: where the direct light is almost all glare, its log is
    mostly the reference's noise. The lean is at most half the blur, beyond which the first
    order does not hold."""
    known = np.isfinite(log_direct)
    weight = gaussian_filter(known.astype(np.float64), blur_px, mode="constant")
    smooth = gaussian_filter(np.where(known, log_direct, 0.0), blur_px, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        smooth = np.where(weight > 0.5, smooth / weight, np.nan)
    dy, dx = np.gradient(smooth)
    lean = np.nan_to_num(np.stack([dx, dy], axis=2)) * blur_px ** 2
    length = np.hypot(lean[..., 0], lean[..., 1])
    return lean * np.minimum(1.0, 0.5 * blur_px / np.maximum(length, 1e-12))[..., None]


def _stack(log_images: Sequence[np.ndarray], references: Sequence[np.ndarray | None],
           masks: Sequence[np.ndarray] | None, view_ids: np.ndarray, projected: np.ndarray,
           half: int, gains: Sequence[np.ndarray | None] | None = None,
           blur_px: float = 0.0) -> _Stack | None:
    """The windows of side ``2 half + 1`` around the point's projections ``projected``
    (V, 2) in the views ``view_ids``, in those that have a reference (and, with ``masks``, the
    casting) anywhere in theirs (what a view must know is :func:`_template`'s to judge);
    with ``gains`` (per view, (H, W)), their windows too, and with ``blur_px`` > 0 and gains
    that know their direct light (:class:`~epiray.inspection.radiometry.ContrastGain`), each
    pixel's drift ``blur_px^2 grad ln D`` (V, L, L, 2), px (x, y)."""
    ys, refs, known, corners, kept, gain, drift = [], [], [], [], [], [], []
    for position, (k, x) in enumerate(zip(view_ids, projected, strict=True)):
        if references[k] is None:
            continue
        gx, gy = int(round(x[0])), int(round(x[1]))
        ref = _window(references[k], gx, gy, half, np.nan)
        covered = np.isfinite(ref)
        if masks is not None:
            covered &= _window(masks[k], gx, gy, half, 0.0) > 0
        if not covered.any():
            continue
        ref = np.where(covered, ref, np.nanmean(ref[covered]))
        # what the reference leaves: the flaw, and the background it misses
        ys.append(np.where(covered, _window(log_images[k], gx, gy, half, 0.0) - ref, 0.0))
        refs.append(ref)
        known.append(covered)
        corners.append((gx - half, gy - half))
        kept.append(position)
        if gains is not None:
            gain.append(np.ones_like(ref) if gains[k] is None
                        else _window(gains[k], gx, gy, half, 0.0))
            if blur_px > 0 and isinstance(gains[k], ContrastGain):
                drift.append(_drift(_window(LogDirect(gains[k]), gx, gy, half, np.nan),
                                    blur_px))
            else:
                drift.append(np.zeros(ref.shape + (2,)))
    if len(kept) < MIN_VIEWS:
        return None
    ref_y, ref_x = np.gradient(np.stack(refs), axis=(1, 2))
    return _Stack(np.stack(ys), ref_x, ref_y, np.stack(known),
                  np.array(corners, dtype=np.float64), np.array(kept, dtype=int),
                  np.stack(gain) if gains is not None else None,
                  np.stack(drift) if any(d.any() for d in drift) else None)


def _window_pixels(st: _Stack) -> np.ndarray:
    """The pixels of each window of ``st``, row by row: (V, L L, 2) px."""
    o = np.arange(st.y.shape[1], dtype=np.float64)
    rows, cols = (a.ravel() for a in np.meshgrid(o, o, indexing="ij"))
    return np.stack([cols + st.corner[:, 0, None], rows + st.corner[:, 1, None]], axis=2)


def _sample(stacks: Sequence[np.ndarray], rows: np.ndarray, cols: np.ndarray,
            fills: Sequence[float]) -> list[np.ndarray]:
    """Bilinear values of each layer of every stack of ``stacks`` (V, A, B each, A and B at
    least 2) at the layer's own ``rows``, ``cols`` (V, N); a stack's ``fill`` outside
    ``[0, A - 1] x [0, B - 1]``.

    The same numbers as ``scipy.ndimage.map_coordinates(..., order=1, mode="constant")``
    to the bit (the corners summed in its order), a third of its time: the weights are
    found once for all the stacks, and no third, layer, coordinate is interpolated.
    """
    count, height, width = stacks[0].shape
    inside = (rows >= 0) & (rows <= height - 1) & (cols >= 0) & (cols <= width - 1)
    r, c = np.where(inside, rows, 0.0), np.where(inside, cols, 0.0)
    r0 = np.minimum(np.floor(r).astype(np.intp), height - 2)
    c0 = np.minimum(np.floor(c).astype(np.intp), width - 2)
    fr, fc = r - r0, c - c0
    gr, gc = 1.0 - fr, 1.0 - fc
    corner = (np.arange(count)[:, None] * height + r0) * width + c0
    values = []
    for stack, fill in zip(stacks, fills, strict=True):
        flat = np.asarray(stack, dtype=np.float64).reshape(-1)
        value = flat[corner] * gr * gc
        value += flat[corner + 1] * gr * fc
        value += flat[corner + width] * fr * gc
        value += flat[corner + width + 1] * fr * fc
        values.append(np.where(inside, value, fill))
    return values


def _template(st: _Stack, pixels: np.ndarray, grid: tuple[np.ndarray, np.ndarray],
              radius_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Each view's background-free patch on the grid of offsets ``grid`` (X, Y; (S,) each,
    mm) around the point, whose projections are ``pixels`` (V, S, 2): (V, S), NaN where
    unknown; which views are usable (V,): they know ``MIN_COVERED`` of the flaw's disc
    (within ``RING`` of ``radius_mm``) and ``MIN_RING_COVERED`` of the ring beyond it; and
    with ``st.gain``, the contrast gain on the grid (V, S), else None."""
    gx, gy = grid
    u, v = np.nan_to_num(pixels, nan=-1e6).transpose(2, 0, 1)  # no image: outside
    rows, cols = v - st.corner[:, 1, None], u - st.corner[:, 0, None]
    if st.drift is not None:
        # The system's blur acts on the direct light D before the camera: a void's image
        # is the blur of D times its chord, over the blur of D, which to first order is the
        # blurred chord moved by blur^2 grad ln D towards the dark side. Each grid point is
        # read where its metal's image lies.
        du, dv = _sample([st.drift[..., 0], st.drift[..., 1]], rows, cols, [0.0, 0.0])
        rows, cols = rows - dv, cols - du
    stacks, fills = [st.y, st.known, st.ref_x, st.ref_y], [np.nan, 0.0, 0.0, 0.0]
    if st.gain is not None:  # sampled with the others: the weights are found once
        stacks, fills = stacks + [st.gain], fills + [0.0]
    y, known, ref_x, ref_y, *gain = _sample(stacks, rows, cols, fills)
    known = (known > 0.999) & np.isfinite(y)
    y = np.nan_to_num(y)
    columns = [np.ones_like(u), np.broadcast_to(gx, u.shape), np.broadcast_to(gy, u.shape),
               ref_x, ref_y]
    basis = np.stack(columns, axis=2)
    outer = np.hypot(gx, gy) > RING * radius_mm
    ring = outer[None] & known
    weight = ring.astype(np.float64)
    beta, _ = _solve(basis * weight[..., None], y * weight)
    patches = np.where(known, y - (basis @ beta[..., None])[..., 0], np.nan)
    # The flaw's disc must be known, and enough of the ring for its background. Not the
    # window as a whole: beside the casting's edge a window is half outside it, where no
    # flaw's image can lie.
    usable = (((known & ~outer).sum(axis=1) >= MIN_COVERED * (~outer).sum())
              & (ring.sum(axis=1) >= MIN_RING_COVERED * outer.sum()))
    return patches, usable, gain[0] if gain else None


def _register(st: _Stack, x: np.ndarray, j2: np.ndarray, offsets: np.ndarray,
              templates: np.ndarray, spacing: float, radius_px: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each view's shift (V, 2) px that registers its window onto its template (V, G, G),
    whether the view is usable: the template's amplitude there positive, the shift under
    ``MAX_SHIFT_PX`` (V,), and the shift's standard error (V,) px: the residual's RMS over
    the window times the root mean of the inverse normal matrix's diagonal. A window its
    template explains badly (an edge beside the flaw that its reference misses) has a
    larger residual, and the centre it gives is less sure. ``offsets`` (V, L L, 2) mm:
    where each window pixel's ray meets the template's plane, from the point; a view's
    shift moves them by its inverse through ``j2`` (V, 2, 2) px/mm. With the contrast gain
    ``st.gain``, the templates are of missing metal, and a view's image of it is the
    template times its gain at each pixel."""
    n = (templates.shape[1] - 1) // 2
    grad_y, grad_x = np.gradient(templates, spacing, axis=(1, 2))
    half = (st.y.shape[1] - 1) // 2
    count = len(st.picked)
    px_u, px_v = _window_pixels(st).transpose(2, 0, 1)
    inside = ((np.abs(px_u - x[:, 0, None]) <= radius_px)
              & (np.abs(px_v - x[:, 1, None]) <= radius_px)
              & st.known.reshape(count, -1))
    weight = inside.astype(np.float64)
    u, v = px_u - st.corner[:, 0, None] - half, px_v - st.corner[:, 1, None] - half
    fixed = np.stack([np.ones_like(u), u, v, st.ref_x.reshape(u.shape),
                      st.ref_y.reshape(u.shape)], axis=2)
    data = st.y.reshape(u.shape) * weight
    gain = None if st.gain is None else st.gain.reshape(u.shape)
    inverse_j = np.linalg.inv(j2)
    if st.drift is not None:  # each pixel shows the metal its blur's lean brings to it
        offsets = offsets + np.einsum("vij,vnj->vni", inverse_j,
                                      st.drift.reshape(count, -1, 2))
    shift = np.zeros((count, 2))
    amplitude = np.zeros(count)
    for _ in range(ITERATIONS):
        moved = inverse_j @ shift[:, :, None]  # (V, 2, 1) mm
        gx = offsets[:, :, 0] - moved[:, 0]
        gy = offsets[:, :, 1] - moved[:, 1]
        ri, ci = gy / spacing + n, gx / spacing + n
        t, tx, ty = _sample([templates, grad_x, grad_y], ri, ci, [0.0, 0.0, 0.0])
        if gain is not None:
            t, tx, ty = t * gain, tx * gain, ty * gain
        design = np.concatenate([t[..., None], fixed], axis=2) * weight[..., None]
        beta, inverse = _solve(design, data)
        residual = _residual(design, data, beta)
        amplitude = beta[:, 0]
        # d model / d shift: the template moves with the shift, d g / d shift = -J^-1
        deriv = -amplitude[:, None, None] * (tx[..., None] * inverse_j[:, None, 0, :]
                                             + ty[..., None] * inverse_j[:, None, 1, :])
        deriv = deriv * weight[..., None]
        deriv -= design @ (inverse @ (design.transpose(0, 2, 1) @ deriv))
        normal = deriv.transpose(0, 2, 1) @ deriv + 1e-9 * np.eye(2)
        step = np.linalg.solve(normal, (deriv.transpose(0, 2, 1) @ residual[..., None]))[..., 0]
        length = np.hypot(*step.T)
        step *= np.minimum(1.0, 1.0 / np.maximum(length, 1e-12))[:, None]  # at most 1 px
        step[amplitude <= 0] = 0.0
        shift += step
        if length.max() < 1e-3:
            break
    good = (amplitude > 0) & (np.hypot(*shift.T) < MAX_SHIFT_PX) & np.isfinite(shift).all(axis=1)
    rms = np.sqrt((residual ** 2).sum(axis=1) / np.maximum(weight.sum(axis=1), 1.0))
    error = rms * np.sqrt(np.trace(np.linalg.inv(normal), axis1=1, axis2=2) / 2)
    return shift, good, error


def _extent_px(log_images: Sequence[np.ndarray], references: Sequence[np.ndarray | None],
               masks: Sequence[np.ndarray] | None, view_ids: np.ndarray, projected: np.ndarray,
               reach_px: float) -> float:
    """How far a flaw's image reaches from the point's projections ``projected`` (V, 2),
    px: the radius where the median over the views of the radial profile of the log image
    minus the reference first falls under ``EXTENT_FRACTION`` of its central excess over the
    background, or three quarters of ``reach_px`` where it does not. The background is the
    profile's median from two to three times the radius it falls to half its excess at
    (over the profile's median beyond those three quarters), or that outer median where
    this ring is not known. 0 where there is no central excess or fewer than ``MIN_VIEWS``
    views have a reference there."""
    half = int(np.ceil(reach_px))
    st = _stack(log_images, references, masks, view_ids, projected, half)
    if st is None:
        return 0.0
    count, side = st.y.shape[:2]
    du, dv = (_window_pixels(st) - projected[st.picked][:, None]).transpose(2, 0, 1)
    bins = half + 1
    radius = np.hypot(du, dv).astype(int).reshape(count, side, side)  # 1-px annuli
    use = st.known & (radius < bins)
    index = (np.arange(count)[:, None, None] * bins + radius)[use]
    sums = np.bincount(index, st.y[use], minlength=count * bins).reshape(count, bins)
    counts = np.bincount(index, minlength=count * bins).reshape(count, bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        profiles = np.where(counts > 0, sums / counts, np.nan)
    with warnings.catch_warnings():  # annuli no view knows are NaN and left out
        warnings.simplefilter("ignore", RuntimeWarning)
        profile = np.nanmedian(profiles, axis=0)
        outer = int(0.75 * half)
        centre = np.nanmax(profile[:4])
        background = np.nanmedian(profile[outer:])
        if not centre > background:
            return 0.0
        # What the references leave drifts over a window three times the flaw's, so the
        # background is read just outside the flaw, where its image has surely ended: at two
        # to three times the radius its profile falls to half its peak (a pore's image, with
        # its blur, ends at about 1.2 times that radius).
        half_peak = np.flatnonzero(profile[:outer] - background < 0.5 * (centre - background))
        if half_peak.size:
            near = profile[min(2 * half_peak[0], outer):3 * half_peak[0] + 1]
            if near.size >= 2 and np.isfinite(near).any():
                background = np.nanmedian(near)
    peak = centre - background
    if not peak > 0:
        return 0.0
    below = np.flatnonzero(profile[:outer] - background < EXTENT_FRACTION * peak)
    return float(below[0]) if below.size else float(outer)


def _metal_fit(power: np.ndarray, fitted: np.ndarray) -> np.ndarray:
    """``fitted / power`` where ``power`` > 0, else 0 (the least-squares missing metal from
    its normal equations' two sides)."""
    return np.where(power > 0, fitted / np.where(power > 0, power, 1.0), 0.0)


def _missing_metal(patches: np.ndarray, gain: np.ndarray, seen: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The void's ``50 mu l`` at each grid point: the least-squares fit of the views'
    patches (V, S) as their contrast ``gain`` (V, S) times it, over the views ``seen`` there
    (V, S); 0 where none has a gain. Returns the fit over all the views (S,), and over the
    views other than each (V, S), with the view's own where no other has a gain."""
    weight = np.where(seen, gain, 0.0)
    power = weight * weight
    fitted = weight * np.where(seen, patches, 0.0)
    power_all, fitted_all = power.sum(axis=0), fitted.sum(axis=0)
    power_others = power_all[None] - power
    others = np.where(power_others > 1e-12 * power_all[None],
                      _metal_fit(power_others, fitted_all[None] - fitted),
                      _metal_fit(power, fitted))
    return _metal_fit(power_all, fitted_all), others


def _rounds(views: ViewSet, log_images: Sequence[np.ndarray],
            references: Sequence[np.ndarray | None], masks: Sequence[np.ndarray] | None,
            view_ids: np.ndarray, start: np.ndarray, radius_px: float, rounds: int,
            robust_px: float, gains: Sequence[np.ndarray | None] | None = None,
            blur_px: float = 0.0
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float] | None:
    """:func:`appearance_point`'s rounds with the template's radius ``radius_px``: the point
    (3,) mm, the views registered (V,), their centres (V, 2) px, and the last round's
    template (G, G), its centre (3,) mm and spacing, mm; or None."""
    point = start.copy()
    fit = None
    for _ in range(rounds):
        x, jac = views.project_with_jacobian(point, view_ids)
        j2 = jac.reshape(len(view_ids), 2, 3)[:, :, :2]  # px per mm along casting X, Y
        if not (np.isfinite(x).all() and np.isfinite(j2).all()):
            return None
        scale = float(np.median(np.sqrt(np.abs(np.linalg.det(j2)))))
        stretch = float(np.max(np.linalg.svd(j2, compute_uv=False))) / scale
        half = int(np.ceil(radius_px * stretch)) + 2
        st = _stack(log_images, references, masks, view_ids, x, half, gains, blur_px)
        if st is None:
            return None
        x, j2 = x[st.picked], j2[st.picked]  # the views with a window
        spacing, radius_mm = GRID_PX / scale, radius_px / scale
        n = int(np.ceil(radius_mm / spacing))
        g = np.arange(-n, n + 1) * spacing
        gy, gx = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        # The grid is projected through the full model, not the Jacobian: the intensifier's
        # distortion bends a large flaw's image, and its centroid under the Jacobian's
        # straight map lies off its centre's projection (for a 7 mm ball, 0.2 mm of depth).
        plane = point + np.stack([gx, gy, np.zeros_like(gx)], axis=1)
        grid_centre = point.copy()
        picked = view_ids[st.picked]
        patches, usable, gain = _template(st, views.project(plane, picked), (gx, gy),
                                          radius_mm)
        if usable.sum() < MIN_VIEWS:
            return None
        seen = np.isfinite(patches) & usable[:, None]
        total = np.where(seen, patches, 0.0).sum(axis=0)
        count = seen.sum(axis=0)
        template = total / np.maximum(count, 1)
        disc = np.hypot(gx, gy) <= RING * radius_mm
        if template[disc].sum() <= 0:  # no brighter than its background: no void
            return None
        # each view against the mean of the others: its own noise does not pull it
        others = count[None] - seen
        loo = np.where(others > 0, (total[None] - np.where(seen, patches, 0.0))
                       / np.maximum(others, 1), template[None])
        if gain is not None:  # of the others' missing metal, which the view's gain images
            metal, loo = _missing_metal(patches, gain, seen)
        side = 2 * n + 1
        offsets = views.back_project_to_plane(picked, _window_pixels(st), float(point[2]))
        offsets -= point[:2]
        shift, good, error = _register(st, x, j2, offsets, loo.reshape(-1, side, side),
                                       spacing, radius_px)
        good &= usable & np.isfinite(error) & (error > 0)
        if good.sum() < MIN_VIEWS:
            return None
        registered = picked[good]
        centres = x[good] + shift[good]
        # A view whose centre is known less well than the typical one weighs less: with few
        # views along a short arc a pixel of one view's error is millimetres of depth. None
        # weighs more: the errors that matter are biases, which a small residual does not
        # rule out (weighing the best views up too took a cluster 2 mm off, sup5 #3).
        scales = np.maximum(error[good] / np.median(error[good]), 1.0)
        point, _ = views.robust_refine(registered, centres, point, robust_px,
                                       view_scales=scales)
        mass = np.clip(template, 0.0, None) * disc
        if gain is not None:
            # the centroid of the void's missing metal, not of its image through the camera
            metal = np.clip(metal, 0.0, None) * disc
            mass = metal if metal.sum() > 0 else mass
        offset = np.array([(mass * gx).sum(), (mass * gy).sum()]) / mass.sum()
        point[:2] += offset
        fit = (registered, centres + j2[good] @ offset,
               template.reshape(side, side), grid_centre, spacing)
    return (point, *fit)


def appearance_point(views: ViewSet, log_images: Sequence[np.ndarray],
                     references: Sequence[np.ndarray | None], view_ids, start,
                     radius_px: float, *, masks: Sequence[np.ndarray] | None = None,
                     rounds: int = 3, robust_px: float = 1.0,
                     gains: Sequence[np.ndarray | None] | None = None,
                     blur_px: float = 0.0) -> AppearanceFit | None:
    """A flaw's 3-D point from its views registered on its own appearance.

    Parameters
    ----------
    views : ViewSet
    log_images : sequence of ndarray (H, W)
        The log images (:func:`~epiray.inspection.potential.log_grey`), one per view of
        ``views``.
    references : sequence of ndarray (H, W) or None
        Per view its flaw-free reference in the same units (NaN where unknown; e.g. the
        mean of its aligned symmetric copies' log images), or None; views without one are
        left out.
    view_ids : array_like of int, (V,)
        The views the flaw is seen in.
    start : array_like, (3,)
        The point to start from, casting coordinates, mm.
    radius_px : float
        Radius of the flaw's image with a margin for its background, px (the template
        covers it; its outer ``1 - RING`` holds the background). Where the flaw's measured
        extent (:data:`EXTENT_FRACTION`, looked for out to ``EXTENT_REACH`` times this)
        reaches beyond ``RING * radius_px``, the radius is ``extent / RING`` instead, unless
        too few views cover that larger window.
    masks : sequence of ndarray of bool (H, W), optional
        Per view the casting's image (:func:`~epiray.inspection.potential.casting_mask`):
        pixels outside it are left out.
    rounds : int
        Template-and-registration rounds (at least 1).
    robust_px : float
        Scale of the Cauchy weights of the triangulation of the registered centres, px.
    gains : sequence of ContrastGain or ndarray (H, W), optional
        Per view the contrast gain of the camera's response
        (:class:`~epiray.inspection.radiometry.ContrastGain`, or the whole view's
        :func:`~epiray.inspection.radiometry.contrast_gain`): each view is then registered
        to the void's missing metal (the others' patches fitted as their gain times it),
        its window modelled as its own gain times that, and the point is moved onto the
        missing metal's centroid instead of the mean image's. Where glare and the dark
        level compress the contrast on the dark side of a steep thickness gradient, the
        image's centroid leans towards the bright side.
    blur_px : float
        The imaging system's blur as a Gaussian sigma, px. With ``gains`` given as
        :class:`~epiray.inspection.radiometry.ContrastGain`, whose direct light's slope it
        reads, each view is read where its metal's image lies, ``blur_px^2 grad ln D``
        away (see the module notes); 0, or gains as arrays: not.

    Returns
    -------
    AppearanceFit or None
        None when fewer than three views have a usable window or register, or when the
        template is not brighter than its background (no void).

    Examples
    --------
    >>> # see tests/test_inspection_appearance.py: an asymmetric flaw rendered in C0001's
    >>> # views is placed on its centroid, where one Gaussian is not
    """
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")
    start = np.asarray(start, dtype=np.float64)
    view_ids = np.asarray(view_ids, dtype=int)
    first = views.project(start[None], view_ids)[:, 0]
    if not np.isfinite(first).all():
        return None
    extent = _extent_px(log_images, references, masks, view_ids, first,
                        EXTENT_REACH * radius_px)
    fit = None
    if extent > RING * radius_px:  # the flaw reaches into the ring its background is fitted on
        fit = _rounds(views, log_images, references, masks, view_ids, start, extent / RING,
                      rounds, robust_px, gains, blur_px)
    if fit is None:  # or its larger window is not covered in enough views
        fit = _rounds(views, log_images, references, masks, view_ids, start, radius_px,
                      rounds, robust_px, gains, blur_px)
    if fit is None:
        return None
    point, registered, pixels, template, centre, spacing = fit
    moved = views.project(point[None], view_ids)[:, 0] - first
    return AppearanceFit(point, registered, pixels, float(np.median(np.hypot(*moved.T))),
                         template, centre, spacing)
