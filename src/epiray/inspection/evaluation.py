"""Box-level and flaw-level evaluation of detections against ground truth.

Box level: a ground-truth box is *found* when some detection of the same frame has
IoU >= 0.3 with it, or the centre of either box lies inside the other (hand-drawn boxes differ
in size much more than in position). A detection is *correct* when it matches some
ground-truth box by the same rule. Recall = found / ground-truth boxes, precision = correct /
detections.

Flaw level (when the truth has 3-D flaws): a true flaw is found when an accepted flaw lies
within ``max_distance_mm`` of it; precision counts accepted flaws near some true flaw.

By size (``min_size_mm``, where flaws.json gives each flaw's equivalent diameter and boxes):
the flaws under that size are left out of the truth and what finds them is not counted
either way, neither correct nor false: the usual "don't care" of a size class.

Every missed flaw is explained by what came closest to it (:mod:`epiray.inspection.misses`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..io.flaws import KIND_PLURALS
from .misses import explain_3d, explain_boxes, tracked_candidates
from .potential import FrameEvidence, evidence_in_casting
from .views import ViewSet

IOU_MIN = 0.3
FLAW_DISTANCE_MM = 3.0  # a true flaw is found by an accepted one this close


def box_matches(detections: np.ndarray, truth: np.ndarray, iou_min: float = IOU_MIN
                ) -> np.ndarray:
    """Which detection matches which ground-truth box, ``(D, G)`` bool.

    Parameters
    ----------
    detections : array_like, shape (D, 4)
        ``[x1, y1, x2, y2]``, px.
    truth : array_like, shape (G, 4)
    iou_min : float

    Returns
    -------
    ndarray of bool, shape (D, G)

    Examples
    --------
    >>> box_matches([[0, 0, 10, 10], [50, 50, 52, 52]], [[4, 4, 30, 30]]).ravel().tolist()
    [True, False]
    """
    d = np.asarray(detections, dtype=np.float64).reshape(-1, 4)[:, None, :]
    g = np.asarray(truth, dtype=np.float64).reshape(-1, 4)[None, :, :]
    iw = np.clip(np.minimum(d[..., 2], g[..., 2]) - np.maximum(d[..., 0], g[..., 0]), 0, None)
    ih = np.clip(np.minimum(d[..., 3], g[..., 3]) - np.maximum(d[..., 1], g[..., 1]), 0, None)
    inter = iw * ih
    area_d = (d[..., 2] - d[..., 0]) * (d[..., 3] - d[..., 1])
    area_g = (g[..., 2] - g[..., 0]) * (g[..., 3] - g[..., 1])
    iou = inter / np.maximum(area_d + area_g - inter, 1e-12)

    def centre_in(a, b):
        cx, cy = (a[..., 0] + a[..., 2]) / 2, (a[..., 1] + a[..., 3]) / 2
        return (cx >= b[..., 0]) & (cx <= b[..., 2]) & (cy >= b[..., 1]) & (cy <= b[..., 3])

    return (iou >= iou_min) | centre_in(d, g) | centre_in(g, d)


@dataclass(frozen=True)
class BoxScores:
    """Box-level counts and figures (see the module docstring)."""

    truth: int
    found: int
    detections: int
    correct: int

    @property
    def recall(self) -> float:
        """``found / truth``; NaN without ground-truth boxes."""
        return self.found / self.truth if self.truth else float("nan")

    @property
    def precision(self) -> float:
        """``correct / detections``; NaN without detections."""
        return self.correct / self.detections if self.detections else float("nan")

    def to_dict(self) -> dict:
        """The counts and figures as a plain dict.

        Returns
        -------
        dict
            ``truth``, ``found``, ``detections``, ``correct``, ``recall``, ``precision``.
        """
        return {"truth": self.truth, "found": self.found, "detections": self.detections,
                "correct": self.correct, "recall": self.recall, "precision": self.precision}


def evaluate_boxes(detections: Mapping[int, np.ndarray], truth: Mapping[int, np.ndarray],
                   frames: Iterable[int] | None = None,
                   ignore: Mapping[int, np.ndarray] | None = None) -> BoxScores:
    """Box-level precision and recall over frames.

    Parameters
    ----------
    detections, truth : mapping frame -> array (K, 4)
        Boxes ``[x1, y1, x2, y2]`` per frame, px (frames absent = no boxes).
    frames : iterable of int, optional
        The frames evaluated (default: every frame of either mapping).
    ignore : mapping frame -> array (K, 4), optional
        Boxes of flaws that do not count (not in ``truth``): a detection matching one of
        them and no box of ``truth`` is left out, neither correct nor false.

    Returns
    -------
    BoxScores

    Examples
    --------
    >>> s = evaluate_boxes({1: np.array([[0, 0, 9, 9], [40, 40, 49, 49]])},
    ...                    {1: np.array([[2, 2, 12, 12]]), 2: np.array([[5, 5, 9, 9]])})
    >>> s.recall, s.precision
    (0.5, 0.5)
    >>> evaluate_boxes({1: np.array([[0, 0, 9, 9], [40, 40, 49, 49]])},
    ...                {1: np.array([[2, 2, 12, 12]])},
    ...                ignore={1: np.array([[41, 41, 48, 48]])}).precision
    1.0
    """
    frames = sorted(set(detections) | set(truth)) if frames is None else list(frames)
    counts = np.zeros(4, dtype=np.int64)
    for frame in frames:
        d = np.asarray(detections.get(frame, np.zeros((0, 4)))).reshape(-1, 4)
        g = np.asarray(truth.get(frame, np.zeros((0, 4)))).reshape(-1, 4)
        match = box_matches(d, g)
        if ignore is not None and frame in ignore and len(d):
            keep = match.any(axis=1) | ~box_matches(d, ignore[frame]).any(axis=1)
            d, match = d[keep], match[keep]
        counts += [len(g), match.any(axis=0).sum(), len(d), match.any(axis=1).sum()]
    return BoxScores(*(int(c) for c in counts))


@dataclass(frozen=True)
class FlawScores:
    """Flaw-level figures: counts, and the 3-D error of each found true flaw (mm)."""

    truth: int
    found: int
    flaws: int
    correct: int
    errors_mm: tuple

    @property
    def recall(self) -> float:
        """``found / truth``; NaN without true flaws."""
        return self.found / self.truth if self.truth else float("nan")

    @property
    def precision(self) -> float:
        """``correct / flaws``; NaN without accepted flaws."""
        return self.correct / self.flaws if self.flaws else float("nan")

    def to_dict(self) -> dict:
        """The counts and figures as a plain dict.

        Returns
        -------
        dict
            ``truth``, ``found``, ``flaws``, ``correct``, ``recall``, ``precision`` and
            ``errors_mm`` (a list, mm).
        """
        return {"truth": self.truth, "found": self.found, "flaws": self.flaws,
                "correct": self.correct, "recall": self.recall, "precision": self.precision,
                "errors_mm": list(self.errors_mm)}


def evaluate_flaws(positions: np.ndarray, truth: np.ndarray,
                   max_distance_mm: float = FLAW_DISTANCE_MM) -> FlawScores:
    """Flaw-level figures of accepted 3-D flaws against true 3-D flaw centres.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Accepted flaws, mm.
    truth : array_like, shape (T, 3)
        True flaw centres, mm.
    max_distance_mm : float

    Returns
    -------
    FlawScores
        ``errors_mm`` holds, for each found true flaw, the distance to its nearest accepted
        flaw.

    Examples
    --------
    >>> s = evaluate_flaws([[0, 0, 0.5], [50, 0, 0]], [[0, 0, 0], [10, 0, 0]])
    >>> s.recall, s.precision, s.errors_mm
    (0.5, 0.5, (0.5,))
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    dist = np.linalg.norm(p[:, None, :] - t[None, :, :], axis=2)
    near = dist <= max_distance_mm
    errors = tuple(float(v) for v in dist.min(axis=0)[near.any(axis=0)]) if len(p) else ()
    return FlawScores(len(t), int(near.any(axis=0).sum()), len(p), int(near.any(axis=1).sum()),
                      errors)


def ignored_flaws(positions: np.ndarray, ignore: np.ndarray,
                  max_distance_mm: float = FLAW_DISTANCE_MM) -> np.ndarray:
    """Which accepted flaws lie within ``max_distance_mm`` of a true flaw that does not
    count, (N,) bool (whether they also find one that counts is for the caller).

    Parameters
    ----------
    positions : array_like, (N, 3)
        Accepted flaws, mm.
    ignore : array_like, (I, 3)
        True flaws that do not count, mm.
    max_distance_mm : float
        3-D distance within which an accepted flaw finds a true one, mm.

    Returns
    -------
    ndarray of bool, (N,)
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    i = np.asarray(ignore, dtype=np.float64).reshape(-1, 3)
    return (np.linalg.norm(p[:, None] - i[None], axis=2) <= max_distance_mm).any(axis=1)


def split_by_size(records: Sequence[dict], min_size_mm: float, path=None
                  ) -> tuple[list[dict], list[dict], dict[int, np.ndarray]]:
    """The flaws.json records of at least ``min_size_mm`` equivalent diameter, the smaller
    ones, and the smaller ones' ground-truth boxes per frame (what does not count).

    Parameters
    ----------
    records : sequence of dict
        :func:`~epiray.io.flaws.read_flaws` records with ``equivalent_diameter_mm`` and
        ``boxes``.
    min_size_mm : float
        Equivalent diameter (the sphere of the flaw's volume) from which a flaw counts, mm.
    path : path, optional
        The flaws.json they come from, for the error message.

    Returns
    -------
    counted, smaller : list of dict
    ignore : dict frame -> ndarray (K, 4)

    Raises
    ------
    ValueError
        When a record lacks its equivalent diameter or its boxes (a series written before
        epiray recorded them), naming the file.

    Examples
    --------
    >>> big = {"id": 1, "equivalent_diameter_mm": 2.4, "frames": [1], "boxes": [[0, 0, 9, 9]]}
    >>> small = {"id": 2, "equivalent_diameter_mm": 1.6, "frames": [1, 2],
    ...          "boxes": [[20, 20, 26, 26], [21, 20, 27, 26]]}
    >>> counted, smaller, ignore = split_by_size([big, small], 2.0)
    >>> [r["id"] for r in counted], sorted(ignore), ignore[2].tolist()
    ([1], [1, 2], [[21.0, 20.0, 27.0, 26.0]])
    """
    where = "flaws.json" if path is None else str(path)
    for record in records:
        if record.get("equivalent_diameter_mm") is None or record.get("boxes") is None:
            raise ValueError(f"{where}: flaw {record.get('id')} has no equivalent diameter "
                             "or no boxes (written by an older epiray): simulate the series "
                             "again to evaluate by size")
    counted = [r for r in records if r["equivalent_diameter_mm"] >= min_size_mm]
    smaller = [r for r in records if r["equivalent_diameter_mm"] < min_size_mm]
    ignore: dict[int, list] = {}
    for record in smaller:
        for frame, box in zip(record["frames"], record["boxes"], strict=True):
            ignore.setdefault(int(frame), []).append(box)
    return counted, smaller, {f: np.asarray(b, dtype=np.float64).reshape(-1, 4)
                              for f, b in ignore.items()}


def without_boxes(truth: Mapping[int, np.ndarray], ignore: Mapping[int, np.ndarray]
                  ) -> dict[int, np.ndarray]:
    """Ground-truth boxes per frame without those in ``ignore`` (the same coordinates,
    to half a pixel).

    Parameters
    ----------
    truth : mapping frame -> array (K, 4)
        Boxes ``[x1, y1, x2, y2]`` per frame, px.
    ignore : mapping frame -> ndarray (J, 4)
        The boxes to drop, px (:func:`split_by_size`'s ``ignore``).

    Returns
    -------
    dict frame -> ndarray (K', 4)
        Every frame of ``truth``, with the boxes that remain.

    Examples
    --------
    >>> without_boxes({1: np.array([[0, 0, 9, 9], [20, 20, 26, 26]])},
    ...               {1: np.array([[20, 20, 26, 26]])})[1].tolist()
    [[0, 0, 9, 9]]
    """
    out = {}
    for frame, boxes in truth.items():
        boxes = np.asarray(boxes).reshape(-1, 4)
        drop = ignore.get(frame)
        if drop is not None and len(boxes):
            same = (np.abs(boxes[:, None] - drop[None]) <= 0.5).all(axis=2).any(axis=1)
            boxes = boxes[~same]
        out[frame] = boxes
    return out


def size_errors(positions: np.ndarray, sizes: np.ndarray, truth: np.ndarray,
                truth_sizes: np.ndarray, max_distance_mm: float = FLAW_DISTANCE_MM
                ) -> np.ndarray:
    """Relative error of the measured size of each found true flaw: its nearest accepted
    flaw's equivalent diameter against the mean of its true extents.

    Parameters
    ----------
    positions : array_like, (N, 3)
        Accepted flaws, mm.
    sizes : array_like, (N,)
        Their equivalent diameters, mm (NaN: not measured).
    truth : array_like, (T, 3)
        True flaw centres, mm.
    truth_sizes : array_like, (T, 3)
        True extents along X, Y, Z, mm.
    max_distance_mm : float

    Returns
    -------
    ndarray, (T,)
        ``measured / true - 1``; NaN for a flaw not found or whose size was not measured.

    Examples
    --------
    >>> e = size_errors([[0, 0, 0.5]], [3.3], [[0, 0, 0], [10, 0, 0]], [[3, 3, 3], [2, 2, 2]])
    >>> np.round(e, 3).tolist()
    [0.1, nan]
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    out = np.full(len(t), np.nan)
    if not len(p) or not len(t):
        return out
    dist = np.linalg.norm(p[:, None, :] - t[None, :, :], axis=2)
    nearest = dist.argmin(axis=0)
    found = dist[nearest, np.arange(len(t))] <= max_distance_mm
    true_size = np.asarray(truth_sizes, dtype=np.float64).reshape(-1, 3).mean(axis=1)
    measured = np.asarray(sizes, dtype=np.float64).reshape(-1)[nearest]
    out[found] = (measured / true_size - 1.0)[found]
    return out


def _size_note(flaws: list[dict], records: list[dict], max_distance_mm: float) -> str:
    """The measured sizes of the found flaws against flaws.json, by kind, or ''."""
    if not flaws or not records or any("size_mm" not in r for r in records):
        return ""
    errors = size_errors([f["position_mm"] for f in flaws],
                         [np.nan if f.get("size_mm") is None else f["size_mm"] for f in flaws],
                         [r["position_mm"] for r in records], [r["size_mm"] for r in records],
                         max_distance_mm)
    parts = []
    for kind in dict.fromkeys(r.get("kind", "flaw") for r in records):
        e = errors[[r.get("kind", "flaw") == kind for r in records]]
        e = e[np.isfinite(e)]
        if e.size:
            name = KIND_PLURALS.get(kind, kind + "s")
            parts.append(f"{name} {e.size}: median {np.median(e):+.0%}, "
                         f"median |error| {np.median(np.abs(e)):.0%}")
    return ("size of found flaws (equivalent diameter against the mean extent): "
            + "; ".join(parts)) if parts else ""


MAD_TO_SIGMA = 1.4826  # the standard deviation of a Gaussian is 1.4826 times its MAD


def matched_filter_snr(signal: np.ndarray, clutter: np.ndarray, centres: np.ndarray,
                       radii_px, mask: np.ndarray | None = None) -> np.ndarray:
    """Signal-to-noise ratio a matched filter reaches on known flaw images in one view.

    For each centre, over the square window of half-side ``radius``: ``sqrt(sum(signal**2))``
    divided by the clutter's robust standard deviation there (1.4826 times its median
    absolute deviation, over ``mask``). It is what an ideal detector knowing the flaw's
    exact image would reach if the clutter were white noise of that level, and so an upper
    bound of how detectable the flaw is: correlated clutter (seams, residual edges) leaves
    less. For flaws superimposed on a real series, ``signal`` is the superimposed image minus
    the original (log units) and ``clutter`` what the detector faces without the flaw, e.g.
    the original's difference to its flaw-free reference.

    Parameters
    ----------
    signal : ndarray, (H, W)
        The flaws' own image, zero elsewhere (any units).
    clutter : ndarray, (H, W)
        The flaw-free image the detector works on, same units; NaN where unknown.
    centres : array_like, (K, 2)
        ``(x, y)`` of each flaw's projection, px.
    radii_px : float or array_like, (K,)
        Half-side of each window, px (a few of the flaw's projected radii).
    mask : ndarray of bool, (H, W), optional
        Where the clutter counts (the casting's image).

    Returns
    -------
    ndarray, (K,)
        The SNR of each flaw; NaN where its window holds fewer than 20 clutter pixels.

    Examples
    --------
    A Gaussian blob of amplitude 2 and scale 3 px (``sum g**2 = pi (2 * 3)**2``) in white
    noise of standard deviation 0.5:

    >>> yy, xx = np.mgrid[:128, :128]
    >>> blob = 2.0 * np.exp(-((xx - 64.0) ** 2 + (yy - 64.0) ** 2) / (2 * 3.0 ** 2))
    >>> noise = np.random.default_rng(0).normal(0.0, 0.5, blob.shape)
    >>> snr = matched_filter_snr(blob, noise, [[64, 64]], 40)
    >>> bool(abs(snr[0] - np.sqrt(np.pi) * 6.0 / 0.5) < 1.0)
    True
    """
    signal = np.asarray(signal, dtype=np.float64)
    clutter = np.asarray(clutter, dtype=np.float64)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii_px, dtype=np.float64), (len(centres),))
    valid = np.isfinite(clutter) if mask is None else np.isfinite(clutter) & mask
    height, width = signal.shape
    out = np.full(len(centres), np.nan)
    for k, ((x, y), r) in enumerate(zip(centres, radii, strict=True)):  # a few flaws a view
        x0, x1 = max(int(round(x - r)), 0), min(int(round(x + r)) + 1, width)
        y0, y1 = max(int(round(y - r)), 0), min(int(round(y + r)) + 1, height)
        if x0 >= x1 or y0 >= y1:
            continue
        values = clutter[y0:y1, x0:x1][valid[y0:y1, x0:x1]]
        if values.size < 20:
            continue
        sigma = MAD_TO_SIGMA * np.median(np.abs(values - np.median(values)))
        energy = float((signal[y0:y1, x0:x1] ** 2).sum())
        out[k] = np.sqrt(energy) / sigma if sigma > 0 else np.inf
    return out


def combined_evidence(views: ViewSet, frames: Sequence[FrameEvidence], points: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Evidence of 3-D points over every view whose casting they project into, combined by
    Fisher's method.

    A view's evidence ``e`` at a projection (:meth:`FrameEvidence.sample`) is ``-log10`` of
    the fraction of that frame's casting pixels responding as strongly: a p-value against the
    frame's own distribution. For ``n`` independent views ``2 ln(10) sum(e)`` follows a
    chi-squared law with ``2 n`` degrees of freedom, and the combined evidence is ``-log10``
    of its tail: one view gives back its own evidence, two of evidence 2 give 2.99 (``p =
    10 ** -4 (1 + 4 ln 10)``), ten of evidence 1 give 3.1. Unlike the tracker's score, which
    counts only the excess over ``evidence_floor``, it keeps what a faint flaw seen in many
    views adds a little in each. It measures how detectable a point is, not whether it is a
    flaw: the part's own structures are 3-D points too, so it is to be compared with the
    same measure at the tracks the inspection refused, the clutter a flaw must stand out of.

    Parameters
    ----------
    views : ViewSet
        The sequence's views (F).
    frames : sequence of FrameEvidence, length F
        Their single-view analyses, aligned with ``views``.
    points : array_like, (N, 3)
        Casting coordinates, mm.

    Returns
    -------
    evidence : ndarray, (N,)
        Combined evidence, ``-log10`` of the combined p-value; NaN for a point in no view's
        casting. Each view counts at most ``MAX_EVIDENCE`` (4).
    n_views : ndarray of int, (N,)
        The views counted.
    """
    from scipy.stats import chi2

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    per_view = evidence_in_casting(frames, views.project(points))  # (F, N)
    inside = np.isfinite(per_view)
    total = np.where(inside, per_view, 0.0).sum(axis=0)
    counted = inside.sum(axis=0)
    evidence = np.full(len(points), np.nan)
    seen = counted > 0
    evidence[seen] = -chi2.logsf(2.0 * np.log(10.0) * total[seen], 2 * counted[seen]) \
        / np.log(10.0)
    return evidence, counted


def _frames_of(document: dict, series) -> list[int]:
    frames = document.get("frames") or series.frames
    skipped = {int(s["frame"]) for s in document.get("skipped_frames", [])}
    return [int(f) for f in frames if int(f) not in skipped]


def _by_frame(detections: list[dict]) -> dict[int, np.ndarray]:
    boxes: dict[int, list] = {}
    for det in detections:
        boxes.setdefault(int(det["frame"]), []).append(det["box"])
    return {f: np.asarray(b, dtype=np.float64).reshape(-1, 4) for f, b in boxes.items()}


def evaluate_series(document: dict, series, *,
                    max_distance_mm: float = FLAW_DISTANCE_MM,
                    min_size_mm: float | None = None) -> list[dict]:
    """Every figure ``epiray evaluate`` prints, for a results document and its series.

    Box level for the tracked detections and for the single-view potential flaws (when the
    document holds them). Flaw level: against ``flaws.json`` (3-D truth, simulated or
    superimposed flaws) when the series has one, otherwise against the physical flaws
    obtained by linking the ground-truth boxes through the geometry
    (:func:`epiray.inspection.ground_truth.link_ground_truth`): a physical flaw counts as found
    when at least half of its boxes are found, a reported flaw as correct when at least half
    of its detections match a ground-truth box.

    Parameters
    ----------
    document : dict
        A results.json document (see :mod:`epiray.io.results`).
    series : GDXraySeries
        With ground truth.
    max_distance_mm : float
        3-D distance for a flaw to count as found (flaws.json case).
    min_size_mm : float, optional
        Count only the flaws of flaws.json of at least this equivalent diameter, mm
        (:func:`split_by_size`); the smaller ones, their boxes and what finds them are left
        out. The series' other ground-truth boxes (a superimposed series' real flaws) count.

    Returns
    -------
    list of dict
        Rows with ``result``, ``level``, ``truth``, ``found``, ``recall``, ``output``,
        ``correct``, ``precision``, an optional ``note`` and, with ``min_size_mm``, the
        ``scope`` (what was left out).

    Raises
    ------
    ValueError
        With ``min_size_mm``, when the series has no flaws.json or its records lack the
        equivalent diameters or boxes; the message names the file.
    """
    from pathlib import Path

    from ..io.flaws import FLAWS_FILE, read_flaws

    frames = _frames_of(document, series)
    truth = {f: series.ground_truth(f) for f in frames}
    by_size, ignore = None, None
    if min_size_mm is not None:
        flaws_file = Path(series.path) / FLAWS_FILE
        if not flaws_file.is_file():
            raise ValueError(f"{flaws_file}: not found; evaluating by size needs the 3-D "
                             "truth of a simulated or superimposed series")
        counted, smaller, ignore = split_by_size(read_flaws(flaws_file), min_size_mm,
                                                 flaws_file)
        truth = without_boxes(truth, ignore)
        by_size = (counted, smaller, ignore)
    rows = []
    tracked = document.get("mode", "tracked") == "tracked"
    sets = [("tracked" if tracked else "single-view", document["detections"])]
    if tracked and "single_view_detections" in document:
        sets.insert(0, ("single-view", document["single_view_detections"]))
    for name, detections in sets:
        scores = evaluate_boxes(_by_frame(detections), truth, frames, ignore)
        rows.append({"result": name, "level": "boxes", "truth": scores.truth,
                     "found": scores.found, "recall": scores.recall,
                     "output": scores.detections, "correct": scores.correct,
                     "precision": scores.precision})
    if tracked:
        rows.append(_flaw_row(document, series, frames, truth, max_distance_mm, by_size))
    if by_size is not None:
        smaller = [r for r in by_size[1] if set(r["frames"]) & set(frames)]
        boxes = sum(len(b) for f, b in ignore.items() if f in set(frames))
        note = (f"only the flaws of {min_size_mm:g} mm equivalent diameter and more count: "
                f"{len(smaller)} smaller flaw{'' if len(smaller) == 1 else 's'} of "
                f"flaws.json left out, with {boxes} box{'' if boxes == 1 else 'es'}")
        for row in rows:
            row["scope"] = note
    return rows


def _flaw_row(document, series, frames, truth, max_distance_mm, by_size=None) -> dict:
    from pathlib import Path

    from ..io.flaws import FLAWS_FILE, read_flaws

    flaws = document.get("flaws", [])
    flaws_file = Path(series.path) / FLAWS_FILE
    if flaws_file.is_file():
        counted, smaller, ignore = ((read_flaws(flaws_file), [], {}) if by_size is None
                                    else by_size)
        records = [r for r in counted if not r["frames"] or set(r["frames"]) & set(frames)]
        t = np.array([r["position_mm"] for r in records]).reshape(-1, 3)
        positions = np.array([f["position_mm"] for f in flaws],
                             dtype=np.float64).reshape(-1, 3)
        within = np.linalg.norm(positions[:, None] - t[None], axis=2) <= max_distance_mm
        if smaller:
            # What finds only a flaw that does not count is left out: near it in 3-D, or
            # following its boxes rather than the boxes that count.
            ignored = ignored_flaws(positions, [r["position_mm"] for r in smaller],
                                    max_distance_mm)
            keep = np.array([bool(n) or not (i or (_boxes_agree(document, f["id"], ignore)
                                                   and not _boxes_agree(document, f["id"],
                                                                        truth)))
                             for f, n, i in zip(flaws, within.any(axis=1), ignored,
                                                strict=True)], dtype=bool)
            flaws = [f for f, k in zip(flaws, keep, strict=True) if k]
            positions, within = positions[keep], within[keep]
        s = evaluate_flaws(positions, t, max_distance_mm)
        # A reported flaw is also correct when its boxes match the ground truth: superimposed
        # series keep the real flaws of the original in ground_truth.txt, not in flaws.json.
        correct = sum(bool(n) or _boxes_agree(document, flaw["id"], truth)
                      for n, flaw in zip(within.any(axis=1), flaws, strict=True))
        note = (f"3-D error of found flaws: max {max(s.errors_mm):.2f} mm, mean "
                f"{np.mean(s.errors_mm):.2f} mm" if s.errors_mm else "")
        sizes = _size_note(flaws, records, max_distance_mm)
        note = "; ".join(n for n in (note, sizes) if n)
        tracked = tracked_candidates(document)
        missed = [explain_3d(*tracked, record, frames, max_distance_mm)
                  for record, hit in zip(records, within.any(axis=0), strict=True) if not hit]
        return {"result": "tracked", "level": "flaws (3-D)", "truth": s.truth,
                "found": s.found, "recall": s.recall, "output": s.flaws, "correct": correct,
                "precision": correct / len(flaws) if flaws else float("nan"), "note": note,
                "missed": missed}
    from .ground_truth import link_ground_truth

    physical = [p for p in link_ground_truth(series) if set(p.frames) & set(frames)]
    found, missed, tracked = 0, [], tracked_candidates(document)
    for number, p in enumerate(physical, start=1):
        hits = []
        for frame, centre in zip(p.frames, p.centres, strict=True):
            if frame not in frames:
                continue
            boxes = np.array([d["box"] for d in document["detections"]
                              if d["frame"] == frame]).reshape(-1, 4)
            gt = truth[frame]
            near = gt[np.argmin(np.abs((gt[:, :2] + gt[:, 2:]) / 2 - centre).sum(axis=1))]
            hits.append(bool(box_matches(boxes, near[None]).any()))
        if bool(hits) and np.mean(hits) >= 0.5:
            found += 1
        else:
            missed.append(explain_boxes(*tracked, series, number, p, frames))
    correct = sum(_boxes_agree(document, flaw["id"], truth) for flaw in flaws)
    return {"result": "tracked", "level": "physical flaws", "truth": len(physical),
            "found": found, "recall": found / len(physical) if physical else float("nan"),
            "output": len(flaws), "correct": correct,
            "precision": correct / len(flaws) if flaws else float("nan"),
            "note": "physical flaws = ground-truth boxes linked by the geometry",
            "missed": missed}


def _boxes_agree(document: dict, flaw_id: int, truth) -> bool:
    """Whether at least half of a reported flaw's detections match a ground-truth box."""
    ok = [bool(box_matches(np.array([d["box"]]), truth.get(d["frame"], np.zeros((0, 4))))
               .any()) for d in document["detections"] if d.get("flaw") == flaw_id]
    return bool(ok) and float(np.mean(ok)) >= 0.5
