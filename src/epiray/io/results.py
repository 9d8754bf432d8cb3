"""results.json: the flaws and detections of an inspection.

Format::

    {"series": "...", "mode": "tracked" | "single-view", "frames": [1, 2, ...],
     "flaws": [{"id": 1, "position_mm": [X, Y, Z], "frames": [7, 8, ...],
                "predicted_frames": [9], "reprojection_rms_px": 1.1,
                "position_sigma_mm": [0.1, 0.1, 0.9], "size_mm": 3.2,
                "size_spread_mm": 0.2, "score": 31.0}, ...],
     "detections": [{"frame": 7, "box": [x1, y1, x2, y2], "flaw": 1,
                     "predicted": false}, ...],
     "refused": [{"position_mm": [X, Y, Z], "frames": [3, 4, ...], "score": 9.1,
                  "reason": "..."}, ...],
     "skipped_frames": [{"frame": 5, "reason": "..."}],
     "references": [{"frame": 7, "copies": [21, 35], "misalignment_px": 0.26,
                     "tolerance_px": 1.0}, ...],
     "parameters": {...}}

Boxes are in epiray's 0-based pixel coordinates (x = column). ``flaw`` is the id of the flaw
a tracked detection belongs to, ``null`` for single-view potential flaws. A flaw's
``frames`` are those it is detected in; ``predicted_frames`` lie in gaps of its track, where
its box (``"predicted": true``) is the projection of its 3-D point (see
``InspectionParameters.fill_gaps``). ``refused`` lists the tracks the multiple-view
verification refused, strongest first, each with the reason (what a missed flaw came
closest to; ``epiray evaluate`` names it). ``flaws`` and ``refused`` are empty in
single-view mode. ``size_mm`` is a flaw's equivalent diameter (the sphere that would show
the same images; ``null`` where none could be measured) and ``size_spread_mm`` its spread
over the views (see :mod:`epiray.inspection.sizing`). ``references`` lists the views
judged against flaw-free references from the part's symmetric copies (none without a
declared symmetry): the frames of their copies, how far those are off the view (px,
measured; ``null`` where it cannot be) and how much of that the reference tolerates (see
:mod:`epiray.inspection.background`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .atomic import write_text_atomic
from .json_file import read_json

MODES = ("tracked", "single-view")


def _finite(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def results_to_dict(result, *, mode: str = "tracked", series: str = "",
                    skipped: list | None = None, parameters: dict | None = None) -> dict:
    """The JSON document of an :class:`~epiray.inspection.pipeline.InspectionResult`.

    Parameters
    ----------
    result : InspectionResult
    mode : {"tracked", "single-view"}
        Tracked flaws and their detections, or the potential flaws before tracking.
    series : str
        Name or path of the series, recorded as is.
    skipped : list of (frame, reason), optional
    parameters : dict, optional

    Returns
    -------
    dict
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    flaws, detections, refused = [], [], []
    if mode == "tracked":
        for flaw in result.flaws:
            flaws.append({"id": int(flaw.id),
                          "position_mm": [round(float(v), 4) for v in flaw.position_mm],
                          "frames": [int(f) for f in flaw.frames],
                          "predicted_frames": [int(f) for f in flaw.predicted_frames],
                          "reprojection_rms_px": _finite(round(flaw.reprojection_rms_px, 4)),
                          "position_sigma_mm": [_finite(round(float(v), 4))
                                                for v in flaw.position_sigma_mm],
                          "size_mm": _finite(round(float(flaw.size_mm), 3)),
                          "size_spread_mm": _finite(round(float(flaw.size_spread_mm), 3)),
                          "score": round(float(flaw.score), 4)})
        for frame in result.frames:
            for box, owner, guess in zip(result.detections[frame],
                                         result.detection_flaw[frame],
                                         result.is_predicted(frame), strict=True):
                detections.append({"frame": int(frame),
                                   "box": [round(float(v), 2) for v in box],
                                   "flaw": int(owner), "predicted": bool(guess)})
        for track in result.refused():
            refused.append({"position_mm": [round(float(v), 4) for v in track.position],
                            "frames": [int(result.frames[k]) for k in track.views],
                            "score": round(float(track.score), 4),
                            "reason": str(track.reason)})
    else:
        for frame in result.frames:
            for box in result.single_view[frame]:
                detections.append({"frame": int(frame),
                                   "box": [round(float(v), 2) for v in box], "flaw": None})
    return {"series": str(series), "mode": mode, "frames": [int(f) for f in result.frames],
            "flaws": flaws, "detections": detections, "refused": refused,
            "skipped_frames": [{"frame": int(f), "reason": str(r)} for f, r in (skipped or [])],
            "references": [{"frame": int(f), "copies": [int(c) for c in note["copies"]],
                            "misalignment_px": _finite(round(note["misalignment_px"], 4)),
                            "tolerance_px": round(float(note["tolerance_px"]), 4)}
                           for f, note in result.references.items()],
            "parameters": parameters or {}}


def write_results(path, document: dict) -> None:
    """Write a results document atomically (temporary file + rename).

    Parameters
    ----------
    path : str or Path
        The file to write, usually results.json.
    document : dict
        JSON-serialisable, e.g. from :func:`results_to_dict`.

    Raises
    ------
    OSError
        When the folder of ``path`` does not exist.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "results.json"
    >>> write_results(p, {"flaws": [], "detections": [{"frame": 1, "box": [0, 0, 9, 9],
    ...                                                 "flaw": None}]})
    >>> read_results(p)["detections"][0]["box"]
    [0.0, 0.0, 9.0, 9.0]
    """
    write_text_atomic(path, json.dumps(document, indent=1) + "\n")


def read_results(path) -> dict:
    """Read and check a results.json.

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    dict
        With ``flaws``, ``detections`` and ``refused`` checked (boxes as 4 floats, frames
        as int; ``refused`` empty when the document has none).

    Raises
    ------
    OSError
        When the file does not exist.
    ValueError
        Naming the file and the entry that is malformed.
    """
    path = Path(path)
    document = read_json(path, "results file")
    if not isinstance(document, dict) or "detections" not in document:
        raise ValueError(f"{path}: expected an object with 'detections' (and 'flaws')")
    document.setdefault("flaws", [])
    for k, det in enumerate(document["detections"]):
        try:
            det["frame"] = int(det["frame"])
            det["box"] = [float(v) for v in det["box"]]
            if len(det["box"]) != 4:
                raise ValueError("box needs 4 values")
            det.setdefault("flaw", None)
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{path}: detection {k} is malformed ({error})") from None
    for k, flaw in enumerate(document["flaws"]):
        try:
            flaw["id"] = int(flaw["id"])
            flaw["position_mm"] = [float(v) for v in flaw["position_mm"]]
            if len(flaw["position_mm"]) != 3:
                raise ValueError("position_mm needs 3 values")
            flaw["frames"] = [int(v) for v in flaw.get("frames", [])]
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{path}: flaw {k} is malformed ({error})") from None
    document.setdefault("refused", [])
    for k, track in enumerate(document["refused"]):
        try:
            track["position_mm"] = [float(v) for v in track["position_mm"]]
            if len(track["position_mm"]) != 3:
                raise ValueError("position_mm needs 3 values")
            track["frames"] = [int(v) for v in track["frames"]]
            track["score"] = float(track.get("score", float("nan")))
            track["reason"] = str(track.get("reason", ""))
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{path}: refused track {k} is malformed ({error})") from None
    return document


def detections_by_frame(document: dict) -> dict[int, np.ndarray]:
    """Boxes ``{frame: (K, 4)}`` of a results document.

    Parameters
    ----------
    document : dict
        A results document (:func:`read_results`, :func:`results_to_dict`).

    Returns
    -------
    dict
        frame -> float64 ndarray (K, 4) of ``[x1, y1, x2, y2]``, 0-based pixels; frames
        without detections are absent.

    Examples
    --------
    >>> d = {"detections": [{"frame": 2, "box": [0, 0, 5, 5], "flaw": 1}]}
    >>> detections_by_frame(d)[2].shape
    (1, 4)
    """
    boxes: dict[int, list] = {}
    for det in document["detections"]:
        boxes.setdefault(int(det["frame"]), []).append(det["box"])
    return {f: np.asarray(b, dtype=np.float64).reshape(-1, 4) for f, b in boxes.items()}
