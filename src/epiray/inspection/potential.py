"""Potential flaws of one image: casting mask, blob response, evidence, local maxima.

A flaw of an aluminium casting (a pore, a shrinkage cavity) is a little less material on the
beam, so a small, faint, bright blob. The response is built to see blobs and not edges:

1. ``log`` of the grey value (attenuation is multiplicative, so a void of a given size gives
   the same log contrast over thin and thick walls), scaled to about 50 units per e-fold;
2. the Hessian blob measure at scale ``sigma``: ``max(0, -lambda_max) sigma^2`` with
   ``lambda_max`` the larger Hessian eigenvalue. It is positive only where the image curves
   down in *every* direction; a straight edge or a ramp (one eigenvalue near zero) gives
   nothing;
3. divided by its mean over a ``local_window`` neighbourhood: a flaw must stand out from its
   surroundings, which damps busy regions (curved edges, texture) where blobs are common
   (against flaw-free references, a winsorised mean: see ``background_local_clip``);
4. turned into *evidence*: ``-log10`` of the fraction of the frame's casting pixels whose
   (tolerance-dilated) response is at least as high. Evidence is comparable between frames
   and series and is what the tracker accumulates (a random pixel has evidence 0.43 on
   average; 2 means a one-in-a-hundred response).

Against flaw-free references (the difference to the part's symmetric copies) the part's
structures are gone, and the top thousandth of the frame's responses is made of the flaws
themselves: a frame holding ten flaws, a large one covering a few hundred pixels, would rank
each flaw against the others, and a clear 4.7 mm pore reached evidence 2.6 at most. There the
tail beyond one in a hundred is extrapolated from the body of the distribution (exponential
in the response, fitted between one in ten and one in a hundred) wherever that gives more
evidence than the ranks (``_TAIL_FIT``). On raw images the upper tail is the part's own
edges and texture, which the ranks measure as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .background import SymmetricBackground
from .parameters import InspectionParameters

MAX_EVIDENCE = 4.0
HALF_RESOLUTION_SIGMA = 6.0  # px: scales from this one up are computed on a half image
LOG_UNITS = 50.0  # log_grey units per e-fold of grey value
_LOG_LUT = (LOG_UNITS * np.log1p(np.arange(256, dtype=np.float32))).astype(np.float32)
_TAILS = np.linspace(0.0, MAX_EVIDENCE, 81)
_TAIL_FIT = (1.0, 2.0)  # evidence between which the tail is fitted, against references


def casting_mask(image: np.ndarray, params: InspectionParameters | None = None) -> np.ndarray:
    """The pixels of an X-ray image that show casting material.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8 or uint16
    params : InspectionParameters, optional
        Uses ``dark_fraction``, ``bright_fraction`` and ``mask_erosion_px``.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Examples
    --------
    >>> img = np.full((50, 50), 100, np.uint8); img[:, :10] = 5; img[:, 40:] = 250
    >>> m = casting_mask(img)
    >>> bool(m[25, 25]), bool(m[25, 5]), bool(m[25, 45])
    (True, False, False)
    """
    params = params or InspectionParameters()
    image = np.asarray(image)
    low, high = np.percentile(image[::4, ::4], [1.0, 99.5])
    span = max(float(high - low), 1.0)
    inside = (image > low + params.dark_fraction * span) & \
             (image < low + params.bright_fraction * span)
    inside = inside.astype(np.uint8)
    # Opening drops isolated pixels of noise; erosion keeps away from material edges.
    inside = cv2.morphologyEx(inside, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    if params.mask_erosion_px > 0:
        size = 2 * params.mask_erosion_px + 1
        inside = cv2.erode(inside, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
        e = params.mask_erosion_px  # the image border is an edge too
        inside[:e], inside[-e:], inside[:, :e], inside[:, -e:] = 0, 0, 0, 0
    return inside.astype(bool)


def log_grey(image: np.ndarray) -> np.ndarray:
    """``50 log(1 + grey)`` of an 8-bit image (16-bit: scaled to 8-bit first), float32.

    Parameters
    ----------
    image : ndarray, (H, W), uint8 or uint16

    Returns
    -------
    ndarray, float32, (H, W)
    """
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return cv2.LUT(image, _LOG_LUT)
    scale = 255.0 / max(float(image.max()), 1.0)  # 16-bit: same units as 8-bit
    return (LOG_UNITS * np.log1p(image.astype(np.float32) * scale)).astype(np.float32)


def _hypot_in_place(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``sqrt(x^2 + y^2)`` element by element, float32 (H, W), each step rounded as IEEE
    arithmetic rounds it (the same bits as numpy's ``np.sqrt(x * x + y * y)``), written
    into ``x``; ``y`` is overwritten too. In place: new arrays of a frame's size cost far
    more than the arithmetic.

    Not ``cv2.magnitude``: in OpenCV 5.1 its result depends on where its output lies in
    memory (at some pixels the last bit changes with the output's offset from a 64-byte
    boundary), so the same frame analysed in another process, with the heap laid out
    otherwise, gave another response.
    """
    cv2.multiply(x, x, dst=x)
    cv2.multiply(y, y, dst=y)
    cv2.add(x, y, dst=x)
    return cv2.sqrt(x, dst=x)


def blob_response(image: np.ndarray, sigma: float = 2.0, *, log_image: np.ndarray | None = None
                  ) -> np.ndarray:
    """Hessian blob measure of bright blobs, ``max(0, -lambda_max) sigma^2`` of the log image.

    Parameters
    ----------
    image : ndarray, shape (H, W)
    sigma : float
        Gaussian scale, px.
    log_image : ndarray, optional
        The image's log already computed (float32), to share it between scales.

    Returns
    -------
    ndarray, float32, shape (H, W)

    Examples
    --------
    >>> yy, xx = np.mgrid[:41, :41]
    >>> img = (100 + 20 * np.exp(-((xx - 20) ** 2 + (yy - 20) ** 2) / 8.0)).astype(np.uint8)
    >>> r = blob_response(img)
    >>> tuple(int(v) for v in np.unravel_index(np.argmax(r), r.shape))
    (20, 20)
    """
    g = cv2.GaussianBlur(log_grey(image) if log_image is None else log_image, (0, 0), sigma)
    s2 = float(sigma * sigma)
    # Scale-normalised second derivatives; OpenCV arithmetic keeps this at a few ms per frame.
    dxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3, scale=s2)
    dyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3, scale=s2)
    dxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3, scale=s2)
    root = _hypot_in_place(cv2.addWeighted(dxx, 0.5, dyy, -0.5, 0.0), dxy)
    # -lambda_max where positive, written over dxx (in place, as the root)
    minus_lam_max = cv2.addWeighted(dxx, -0.5, dyy, -0.5, 0.0, dst=dxx)
    cv2.subtract(minus_lam_max, root, dst=minus_lam_max)
    return cv2.threshold(minus_lam_max, 0.0, 0.0, cv2.THRESH_TOZERO, dst=minus_lam_max)[1]


@dataclass
class FrameEvidence:
    """The single-view analysis of one frame, kept for tracking and the report.

    Attributes
    ----------
    mask : ndarray of bool, (H, W)
        Casting pixels.
    response : ndarray, float32, (H, W)
        Normalised blob response, 0 outside the mask.
    dilated : ndarray, float32, (H, W)
        ``response`` maximised over the ``tolerance_px`` square (what projections sample).
    levels : ndarray, (Q,)
        Response levels whose tail probability in this frame is ``10 ** -tails``.
    peaks : ndarray, (K, 2)
        Local maxima ``(x, y)`` in the mask, strongest first, px.
    peak_evidence : ndarray, (K,)
    normalisers : tuple of (float, float)
        Per scale of the response, the floor (the casting's mean raw response) and the
        quantile it was divided by (1 where none): with ``levels``, what
        :func:`analyse_frame` takes from the frame as a whole (its ``like``).
    """

    mask: np.ndarray
    response: np.ndarray
    dilated: np.ndarray
    levels: np.ndarray
    peaks: np.ndarray
    peak_evidence: np.ndarray
    normalisers: tuple = ()

    @property
    def shape(self) -> tuple[int, int]:
        """The frame's ``(H, W)``, px."""
        return self.mask.shape

    def evidence(self, values: np.ndarray) -> np.ndarray:
        """Evidence ``-log10 P(response >= value)`` of response values (any shape).

        Parameters
        ----------
        values : array_like, any shape
            Normalised blob responses (as :attr:`response`).

        Returns
        -------
        ndarray, the shape of ``values``
            Interpolated in :attr:`levels`, within 0 and ``MAX_EVIDENCE``.
        """
        return np.interp(values, self.levels, _TAILS[: len(self.levels)])

    def _on_image(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which pixels ``(N, 2)`` round onto the image, and their ``(x, y)`` indices."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        h, w = self.mask.shape
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(points).all(axis=1)
            ok &= (points[:, 0] > -0.5) & (points[:, 0] < w - 0.5)
            ok &= (points[:, 1] > -0.5) & (points[:, 1] < h - 0.5)
        return ok, np.rint(points[ok]).astype(np.intp)

    def sample(self, points: np.ndarray) -> np.ndarray:
        """Evidence at pixels ``(N, 2)`` (max over the tolerance square); 0 off the image.

        Parameters
        ----------
        points : array_like, (N, 2)
            ``(x, y)``, px, rounded to the nearest pixel; NaN counts as off the image.

        Returns
        -------
        ndarray, (N,)
        """
        ok, index = self._on_image(points)
        out = np.zeros(len(ok))
        out[ok] = self.evidence(self.dilated[index[:, 1], index[:, 0]])
        return out

    def in_mask(self, points: np.ndarray) -> np.ndarray:
        """Whether pixels ``(N, 2)`` fall on casting pixels, bool (N,); False off the image.

        Parameters
        ----------
        points : array_like, (N, 2)
            ``(x, y)``, px, rounded to the nearest pixel; NaN counts as off the image.

        Returns
        -------
        ndarray of bool, (N,)
        """
        ok, index = self._on_image(points)
        out = np.zeros(len(ok), bool)
        out[ok] = self.mask[index[:, 1], index[:, 0]]
        return out

    def sample_in_mask(self, points: np.ndarray) -> np.ndarray:
        """Evidence at pixels ``(N, 2)`` as :meth:`sample`, NaN where they fall off the
        casting (:meth:`in_mask` False), (N,).

        Parameters
        ----------
        points : array_like, (N, 2)
            ``(x, y)``, px, rounded to the nearest pixel; NaN counts as off the image.

        Returns
        -------
        ndarray, (N,)
        """
        ok, index = self._on_image(points)
        out = np.full(len(ok), np.nan)
        rows, cols = index[:, 1], index[:, 0]
        inside = self.mask[rows, cols]
        out[np.nonzero(ok)[0][inside]] = self.evidence(self.dilated[rows[inside], cols[inside]])
        return out


def evidence_in_casting(frames: Sequence[FrameEvidence], pixels: np.ndarray) -> np.ndarray:
    """Each frame's evidence at its pixels, NaN where they fall off its casting.

    Parameters
    ----------
    frames : sequence of FrameEvidence, length F
    pixels : ndarray, (F, N, 2)
        ``(x, y)`` in each frame, px (e.g. a :class:`~epiray.inspection.views.ViewSet`'s
        projection of N points).

    Returns
    -------
    ndarray, (F, N)
        :meth:`FrameEvidence.sample_in_mask` of each frame.
    """
    return np.stack([frame.sample_in_mask(x) for frame, x in zip(frames, pixels, strict=True)])


def evidence_levels(samples: np.ndarray, *, extrapolate: bool = False) -> np.ndarray:
    """Response levels whose tail probability among ``samples`` is ``10 ** -t``, for the
    evidence steps ``t`` (0 to ``MAX_EVIDENCE`` by 0.05), shape (81,) (or ``[inf]`` for
    fewer than 100 samples).

    Parameters
    ----------
    samples : ndarray, (N,)
        The frame's (dilated) responses over the casting.
    extrapolate : bool
        Beyond ``_TAIL_FIT[1]``, take the exponential tail fitted between the two levels of
        ``_TAIL_FIT`` where it lies below the empirical level (more evidence), as against
        references, where the strongest responses are the flaws themselves.

    Returns
    -------
    ndarray, (81,) or (1,)
        Non-decreasing response levels, one per evidence step.

    Examples
    --------
    >>> x = np.random.default_rng(0).exponential(1.0, 100000)
    >>> levels = evidence_levels(x)
    >>> bool(abs(levels[40] - np.log(100.0)) < 0.1)  # P(x >= ln 100) = 1 %
    True
    >>> bool((evidence_levels(x, extrapolate=True) <= levels).all())
    True
    """
    samples = np.asarray(samples).ravel()
    if samples.size < 100:
        return np.array([np.inf])
    # The frame's own distribution, from a sorted subsample of about 40000 pixels.
    samples = np.sort(samples[:: max(samples.size // 40000, 1)])
    index = np.rint((1.0 - 10.0 ** -_TAILS[:-1]) * (samples.size - 1)).astype(np.intp)
    levels = np.maximum.accumulate(np.append(samples[index], samples[-1] + 1e-6))
    if extrapolate:
        levels = levels.astype(np.float64)
        low, high = np.searchsorted(_TAILS, _TAIL_FIT)
        slope = (levels[high] - levels[low]) / (_TAILS[high] - _TAILS[low])
        fitted = levels[high] + (_TAILS[high:] - _TAILS[high]) * slope
        # Both non-decreasing and equal at ``high``: so is their minimum.
        levels[high:] = np.minimum(levels[high:], fitted)
    return levels


def analyse_frame(image: np.ndarray, params: InspectionParameters | None = None,
                  background: SymmetricBackground | None = None, *,
                  log_image: np.ndarray | None = None, mask: np.ndarray | None = None,
                  like: FrameEvidence | None = None) -> FrameEvidence:
    """Mask, response, evidence table and local maxima of one image.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8 or uint16
    params : InspectionParameters, optional
    background : SymmetricBackground, optional
        The view's flaw-free reference from the part's symmetric copies: the response is
        then that of the image's difference to it, on the pixels it covers.
    log_image, mask : ndarray, optional
        :func:`log_grey` and :func:`casting_mask` of the image, when already computed.
    like : FrameEvidence, optional
        The frame analysed before (with the same parameters and scales) against a
        reference that differed in places: its normalisers and evidence table are kept,
        so that the response and the evidence change only near where the difference did
        (each is otherwise taken over the whole casting, and moves a little everywhere).

    Returns
    -------
    FrameEvidence
        Peaks hold every local maximum with evidence >= ``seed_evidence``, strongest first.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> img = rng.normal(100, 2, (120, 120))
    >>> img[:, :8], img[:, -8:] = 5, 240  # outside the field; open background
    >>> yy, xx = np.mgrid[:120, :120]
    >>> img += 12 * np.exp(-((xx - 60) ** 2 + (yy - 50) ** 2) / 18.0)
    >>> ev = analyse_frame(np.clip(img, 0, 255).astype(np.uint8))
    >>> bool(np.abs(ev.peaks[0] - [60, 50]).max() <= 1)
    True
    """
    params = params or InspectionParameters()
    mask = casting_mask(image, params) if mask is None else mask
    window = int(params.local_window_px) | 1
    response = None
    log_image = log_grey(image) if log_image is None else log_image
    if background is not None:
        # Against the part's own flaw-free copies: what is left is flaws, noise and slightly
        # misaligned edges (see epiray.inspection.background).
        log_image = background.difference
        mask = mask & cv2.erode(background.valid.astype(np.uint8),
                                np.ones((5, 5), np.uint8)).astype(bool)
    sigmas = params.sigmas_px if background is None else params.background_sigmas_px
    clip = 0.0 if background is None else params.background_local_clip
    if like is not None and len(like.normalisers) != len(sigmas):
        raise ValueError(f"the frame to analyse like was analysed at {len(like.normalisers)} "
                         f"scales, these parameters ask for {len(sigmas)}")
    half = None
    normalisers = []
    for index, sigma in enumerate(sigmas):  # the best of a few scales: flaws differ in size
        if sigma >= HALF_RESOLUTION_SIGMA:
            # Large scales at half resolution, four times cheaper: the scale-normalised
            # measure is the same, and a blob that large is smooth over two pixels.
            half = cv2.pyrDown(log_image) if half is None else half
            raw = cv2.resize(blob_response(image, sigma / 2.0, log_image=half),
                             (log_image.shape[1], log_image.shape[0]),
                             interpolation=cv2.INTER_LINEAR)
        else:
            raw = blob_response(image, sigma, log_image=log_image)
        if like is not None:
            floor, q = like.normalisers[index]
        else:
            floor, q = (float(raw[mask].mean()) if mask.any() else 1.0), 1.0
        # The neighbourhood grows with the scale: a large flaw must not fill its own window.
        side = max(window, int(params.local_window_sigmas * sigma) | 1)
        offset = np.float32(params.response_floor * floor + 1e-6)
        # In place where an array is ours and done with: a new array of a frame's size
        # costs more than the arithmetic done in it.
        local = cv2.blur(raw, (side, side))
        local += offset
        if clip > 0:
            # Winsorised: a strong blob (the flaw itself, or a larger one beside it) counts
            # at most ``clip`` times the plain local mean, so that it does not fill the
            # neighbourhood it is compared with; seams and texture, spread over much of
            # the window, still raise the mean as before.
            local *= np.float32(clip)
            local = cv2.blur(cv2.min(raw, local, dst=local), (side, side))
            local += offset
        normalised = np.divide(raw, local, out=raw)
        if params.scale_quantile > 0 and mask.any():
            # Each scale in units of its own upper quantile over the casting: a large, faint
            # flaw competes with the large-scale noise, not with the fine-scale noise.
            if like is None:
                sub = normalised[mask][::7]
                q = float(np.quantile(sub, params.scale_quantile)) if sub.size else 1.0
            normalised /= np.float32(max(q, 1e-6))
        normalisers.append((floor, q))
        response = (normalised if response is None
                    else np.maximum(response, normalised, out=response))
    response[~mask] = 0.0
    size = 2 * int(params.tolerance_px) + 1
    dilated = cv2.dilate(response, np.ones((size, size), np.uint8))
    levels = (evidence_levels(dilated[mask], extrapolate=background is not None)
              if like is None else like.levels)
    peak_map = (response == cv2.dilate(response, np.ones((7, 7), np.uint8))) & mask
    peak_map &= response > 0
    ys, xs = np.nonzero(peak_map)
    frame = FrameEvidence(mask, response, dilated, levels, np.zeros((0, 2)), np.zeros(0),
                          tuple(normalisers))
    evidence = frame.evidence(response[ys, xs])
    keep = evidence >= params.seed_evidence
    order = np.argsort(-evidence[keep], kind="stable")
    frame.peaks = np.stack([xs[keep], ys[keep]], axis=1)[order].astype(np.float64)
    frame.peak_evidence = evidence[keep][order]
    return frame
