"""What came closest to each missed flaw: an accepted flaw beyond the distance that counts,
a track the verification refused (results.json's ``refused``, with its reason), or nothing
tracked near it at all; and the one line ``epiray evaluate`` and the report print on it.
"""

from __future__ import annotations

import numpy as np

EXPLAIN_MM = 10.0  # a missed flaw is explained by a track this close to it (3-D truth)
EXPLAIN_PX = 12.0  # or whose projections lie this close to its boxes (median; boxes only)


def tracked_candidates(document: dict) -> tuple[list[dict], np.ndarray]:
    """What a missed flaw may have come closest to: a results document's accepted flaws and
    refused tracks.

    Parameters
    ----------
    document : dict
        A results.json document (see :mod:`epiray.io.results`).

    Returns
    -------
    candidates : list of dict
        Each with ``what`` ("accepted flaw N" or "refused track"), ``position_mm``,
        ``frames``, ``score`` and ``reason`` ("" for an accepted flaw).
    positions : ndarray, (N, 3)
        Their 3-D points, casting coordinates, mm.
    """
    candidates = ([{"what": f"accepted flaw {f['id']}", "position_mm": f["position_mm"],
                    "frames": f["frames"], "score": f.get("score"), "reason": ""}
                   for f in document.get("flaws", [])]
                  + [{"what": "refused track", **t} for t in document.get("refused", [])])
    positions = np.array([c["position_mm"] for c in candidates], dtype=np.float64)
    return candidates, positions.reshape(-1, 3)


def _miss(flaw: str, frames, nearest: dict | None, distance: float, unit: str) -> dict:
    """The entry of a missed flaw: its name, first and last frame, and what came closest."""
    shown = sorted(frames)
    return {"flaw": flaw, "frames": [int(shown[0]), int(shown[-1])] if shown else [],
            "nearest": None if nearest is None else
            {"what": nearest["what"], "distance": round(float(distance), 2), "unit": unit,
             "views": len(nearest["frames"]), "score": nearest["score"],
             "reason": nearest["reason"]}}


def explain_3d(tracked: list[dict], where: np.ndarray, record: dict, frames,
               max_distance_mm: float) -> dict:
    """What came closest in 3-D to a missed flaw of flaws.json.

    Parameters
    ----------
    tracked, where : list of dict, ndarray (N, 3)
        :func:`tracked_candidates` of the results, positions in mm.
    record : dict
        The flaw's record of flaws.json (``id``, ``position_mm``, ``frames``).
    frames : collection of int
        The frames inspected.
    max_distance_mm : float
        The distance within which a flaw counts as found, mm: a candidate up to
        ``EXPLAIN_MM`` (or this, if larger) explains the miss.

    Returns
    -------
    dict
        ``flaw``, ``frames`` (first and last inspected frame it is in) and ``nearest``
        (None when nothing lies that close: ``what``, ``distance``, ``unit`` "mm",
        ``views``, ``score``, ``reason``).
    """
    shown = set(record["frames"]) & set(frames) if record["frames"] else set(frames)
    if not tracked:
        return _miss(f"flaw {record['id']}", shown, None, np.nan, "mm")
    distance = np.linalg.norm(where - np.asarray(record["position_mm"]), axis=1)
    k = int(np.argmin(distance))
    near = distance[k] <= max(EXPLAIN_MM, max_distance_mm)
    return _miss(f"flaw {record['id']}", shown, tracked[k] if near else None, distance[k],
                 "mm")


def explain_boxes(tracked: list[dict], where: np.ndarray, series, number: int, physical,
                  frames) -> dict:
    """What came closest to a missed physical flaw of the ground-truth boxes: the median
    distance of a candidate's projections to the flaw's box centres over its frames.

    Parameters
    ----------
    tracked, where : list of dict, ndarray (N, 3)
        :func:`tracked_candidates` of the results, positions in mm.
    series : GDXraySeries
        For the model and the poses.
    number : int
        The physical flaw's number, for its name.
    physical : TruthFlaw
        From :func:`epiray.inspection.ground_truth.link_ground_truth`: ``frames`` (F,) and
        box ``centres`` (F, 2), px.
    frames : collection of int
        The frames inspected.

    Returns
    -------
    dict
        As :func:`explain_3d`, with distances in px (a candidate up to ``EXPLAIN_PX``
        explains the miss).
    """
    keep = np.isin(physical.frames, list(frames))
    shown, centres = physical.frames[keep], physical.centres[keep]
    if not tracked or not len(shown):
        return _miss(f"physical flaw {number}", shown, None, np.nan, "px")
    pixels = np.stack([series.model.project(where, series.pose(int(f)), on_invalid="nan")
                       for f in shown])  # (frames, candidates, 2)
    with np.errstate(invalid="ignore"):
        distance = np.linalg.norm(pixels - centres[:, None], axis=2)
    seen = np.isfinite(distance).any(axis=0)
    median = np.full(len(tracked), np.inf)
    median[seen] = np.nanmedian(distance[:, seen], axis=0)
    k = int(np.argmin(median))
    near = median[k] <= EXPLAIN_PX
    return _miss(f"physical flaw {number}", shown, tracked[k] if near else None, median[k],
                 "px")


def describe_miss(miss: dict) -> str:
    """One line on a missed flaw (an entry of an evaluation row's ``missed``).

    Parameters
    ----------
    miss : dict
        :func:`explain_3d` or :func:`explain_boxes`: ``flaw``, ``frames`` and ``nearest``.

    Returns
    -------
    str
        Without a final newline.

    Examples
    --------
    >>> describe_miss({"flaw": "flaw 3", "frames": [8, 21], "nearest": {
    ...     "what": "refused track", "distance": 1.2, "unit": "mm", "views": 14,
    ...     "score": 10.7, "reason": "score 10.7 (< 14.0)"}})
    'flaw 3 (frames 8-21): a refused track, 1.2 mm away, 14 views, score 10.7: score 10.7 (< 14.0)'
    >>> describe_miss({"flaw": "flaw 2", "frames": [1, 5], "nearest": None})
    'flaw 2 (frames 1-5): nothing tracked near it'
    """
    frames = miss["frames"]
    head = miss["flaw"] + (f" (frames {frames[0]}-{frames[-1]})" if frames else "")
    near = miss["nearest"]
    if near is None:
        return f"{head}: nothing tracked near it"
    score = f", score {near['score']:.1f}" if near.get("score") is not None else ""
    text = (f"{head}: {'an' if near['what'].startswith('accepted') else 'a'} {near['what']}, "
            f"{near['distance']:g} {near['unit']} away, {near['views']} views{score}")
    return text + (f": {near['reason']}" if near["reason"] else "")
