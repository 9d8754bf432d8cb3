"""Box-level and flaw-level evaluation of detections against ground truth.

Box level: a ground-truth box is *found* when some detection of the same frame has
IoU >= 0.3 with it, or the centre of either box lies inside the other (hand-drawn boxes differ
in size much more than in position). A detection is *correct* when it matches some
ground-truth box by the same rule. Recall = found / ground-truth boxes, precision = correct /
detections.

Flaw level (when the truth has 3-D flaws): a true flaw is found when an accepted flaw lies
within ``max_distance_mm`` of it; precision counts accepted flaws near some true flaw.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

IOU_MIN = 0.3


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
        return self.found / self.truth if self.truth else float("nan")

    @property
    def precision(self) -> float:
        return self.correct / self.detections if self.detections else float("nan")

    def to_dict(self) -> dict:
        return {"truth": self.truth, "found": self.found, "detections": self.detections,
                "correct": self.correct, "recall": self.recall, "precision": self.precision}


def evaluate_boxes(detections: Mapping[int, np.ndarray], truth: Mapping[int, np.ndarray],
                   frames: Iterable[int] | None = None) -> BoxScores:
    """Box-level precision and recall over frames.

    Parameters
    ----------
    detections, truth : mapping frame -> array (K, 4)
        Boxes ``[x1, y1, x2, y2]`` per frame, px (frames absent = no boxes).
    frames : iterable of int, optional
        The frames evaluated (default: every frame of either mapping).

    Returns
    -------
    BoxScores

    Examples
    --------
    >>> s = evaluate_boxes({1: np.array([[0, 0, 9, 9], [40, 40, 49, 49]])},
    ...                    {1: np.array([[2, 2, 12, 12]]), 2: np.array([[5, 5, 9, 9]])})
    >>> s.recall, s.precision
    (0.5, 0.5)
    """
    frames = sorted(set(detections) | set(truth)) if frames is None else list(frames)
    counts = np.zeros(4, dtype=np.int64)
    for frame in frames:
        d = np.asarray(detections.get(frame, np.zeros((0, 4)))).reshape(-1, 4)
        g = np.asarray(truth.get(frame, np.zeros((0, 4)))).reshape(-1, 4)
        match = box_matches(d, g)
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
        return self.found / self.truth if self.truth else float("nan")

    @property
    def precision(self) -> float:
        return self.correct / self.flaws if self.flaws else float("nan")

    def to_dict(self) -> dict:
        return {"truth": self.truth, "found": self.found, "flaws": self.flaws,
                "correct": self.correct, "recall": self.recall, "precision": self.precision,
                "errors_mm": list(self.errors_mm)}


def evaluate_flaws(positions: np.ndarray, truth: np.ndarray, max_distance_mm: float = 3.0
                   ) -> FlawScores:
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


def _frames_of(document: dict, series) -> list[int]:
    frames = document.get("frames") or series.frames
    skipped = {int(s["frame"]) for s in document.get("skipped_frames", [])}
    return [int(f) for f in frames if int(f) not in skipped]


def _by_frame(detections: list[dict]) -> dict[int, np.ndarray]:
    boxes: dict[int, list] = {}
    for det in detections:
        boxes.setdefault(int(det["frame"]), []).append(det["box"])
    return {f: np.asarray(b, dtype=np.float64).reshape(-1, 4) for f, b in boxes.items()}


def evaluate_series(document: dict, series, *, max_distance_mm: float = 3.0) -> list[dict]:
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

    Returns
    -------
    list of dict
        Rows with ``result``, ``level``, ``truth``, ``found``, ``recall``, ``output``,
        ``correct``, ``precision`` and an optional ``note``.
    """
    frames = _frames_of(document, series)
    truth = {f: series.ground_truth(f) for f in frames}
    rows = []
    tracked = document.get("mode", "tracked") == "tracked"
    sets = [("tracked" if tracked else "single-view", document["detections"])]
    if tracked and "single_view_detections" in document:
        sets.insert(0, ("single-view", document["single_view_detections"]))
    for name, detections in sets:
        scores = evaluate_boxes(_by_frame(detections), truth, frames)
        rows.append({"result": name, "level": "boxes", "truth": scores.truth,
                     "found": scores.found, "recall": scores.recall,
                     "output": scores.detections, "correct": scores.correct,
                     "precision": scores.precision})
    if tracked:
        rows.append(_flaw_row(document, series, frames, truth, max_distance_mm))
    return rows


def _flaw_row(document, series, frames, truth, max_distance_mm) -> dict:
    from pathlib import Path

    from ..io.flaws import FLAWS_FILE, read_flaws

    flaws = document.get("flaws", [])
    positions = np.array([f["position_mm"] for f in flaws], dtype=np.float64).reshape(-1, 3)
    flaws_file = Path(series.path) / FLAWS_FILE
    if flaws_file.is_file():
        records = [r for r in read_flaws(flaws_file)
                   if not r["frames"] or set(r["frames"]) & set(frames)]
        t = np.array([r["position_mm"] for r in records]).reshape(-1, 3)
        s = evaluate_flaws(positions, t, max_distance_mm)
        # A reported flaw is also correct when its boxes match the ground truth: superimposed
        # series keep the real flaws of the original in ground_truth.txt, not in flaws.json.
        near = (np.linalg.norm(positions[:, None] - t[None], axis=2) <= max_distance_mm
                ).any(axis=1) if len(t) else np.zeros(len(positions), bool)
        correct = sum(bool(n) or _boxes_agree(document, flaw["id"], truth)
                      for n, flaw in zip(near, flaws, strict=True))
        note = (f"3-D error of found flaws: max {max(s.errors_mm):.2f} mm, mean "
                f"{np.mean(s.errors_mm):.2f} mm" if s.errors_mm else "")
        return {"result": "tracked", "level": "flaws (3-D)", "truth": s.truth,
                "found": s.found, "recall": s.recall, "output": s.flaws, "correct": correct,
                "precision": correct / len(flaws) if flaws else float("nan"), "note": note}
    from .ground_truth import link_ground_truth

    physical = [p for p in link_ground_truth(series) if set(p.frames) & set(frames)]
    found = 0
    for p in physical:
        hits = []
        for frame, centre in zip(p.frames, p.centres, strict=True):
            if frame not in frames:
                continue
            boxes = np.array([d["box"] for d in document["detections"]
                              if d["frame"] == frame]).reshape(-1, 4)
            gt = truth[frame]
            near = gt[np.argmin(np.abs((gt[:, :2] + gt[:, 2:]) / 2 - centre).sum(axis=1))]
            hits.append(bool(box_matches(boxes, near[None]).any()))
        found += bool(hits) and np.mean(hits) >= 0.5
    correct = sum(_boxes_agree(document, flaw["id"], truth) for flaw in flaws)
    return {"result": "tracked", "level": "physical flaws", "truth": len(physical),
            "found": found, "recall": found / len(physical) if physical else float("nan"),
            "output": len(flaws), "correct": correct,
            "precision": correct / len(flaws) if flaws else float("nan"),
            "note": "physical flaws = ground-truth boxes linked by the geometry"}


def _boxes_agree(document: dict, flaw_id: int, truth) -> bool:
    """Whether at least half of a reported flaw's detections match a ground-truth box."""
    ok = [bool(box_matches(np.array([d["box"]]), truth.get(d["frame"], np.zeros((0, 4))))
               .any()) for d in document["detections"] if d.get("flaw") == flaw_id]
    return bool(ok) and float(np.mean(ok)) >= 0.5
