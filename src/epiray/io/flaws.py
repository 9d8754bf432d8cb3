"""flaws.json: the exact 3-D truth of simulated or superimposed flaws in a series.

Format: a JSON list of objects ``{"id": int, "kind": str, "position_mm": [X, Y, Z],
"size_mm": [a, b, c], "equivalent_diameter_mm": d, "frames": [int, ...],
"boxes": [[x1, y1, x2, y2], ...]}`` (part coordinates; the full diameters of a pore or the
extent of a shrinkage cluster; the diameter of the sphere of the flaw's volume; the 1-based
frames in which the flaw is visible and has a ground-truth box, and that box in each, 0-based
pixels). ``equivalent_diameter_mm`` and ``boxes`` are optional: series written before epiray
recorded them lack them.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from .atomic import write_text_atomic
from .json_file import read_json

FLAWS_FILE = "flaws.json"
# The kinds of flaw records, and how they are named in the plural when counted.
KIND_PLURALS = {"pore": "pores", "shrinkage": "shrinkage clusters"}


def write_flaws(path, flaws: list[dict]) -> None:
    """Write flaw records atomically (see the module notes for the fields).

    Parameters
    ----------
    path : str or Path
        The file to write, usually flaws.json.
    flaws : list of dict
        Records with ``id``, ``position_mm`` (3 values) and ``size_mm``; ``kind`` (default
        ``"pore"``), ``frames``, ``equivalent_diameter_mm`` and ``boxes`` (4 values each)
        optional.

    Raises
    ------
    KeyError
        When a record lacks ``id``, ``position_mm`` or ``size_mm``.
    ValueError
        When ``position_mm`` does not have 3 values or a box 4, a value is not a number,
        ``equivalent_diameter_mm`` is not positive, or ``boxes`` is not one per frame (what
        :func:`read_flaws` refuses).
    OSError
        When the folder of ``path`` does not exist.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "flaws.json"
    >>> write_flaws(path, [{"id": 1, "position_mm": [0, 0, -20], "size_mm": [3, 3, 3],
    ...                     "frames": [1, 2]}])
    >>> read_flaws(path)[0]["frames"]
    [1, 2]
    """
    path = Path(path)
    records = []
    for flaw in flaws:
        records.append({
            "id": int(flaw["id"]),
            "kind": str(flaw.get("kind", "pore")),
            "position_mm": [float(v) for v in np.asarray(flaw["position_mm"]).reshape(3)],
            "size_mm": [float(v) for v in np.asarray(flaw["size_mm"]).reshape(-1)],
            "frames": [int(v) for v in flaw.get("frames", [])],
        })
        if flaw.get("equivalent_diameter_mm") is not None:
            records[-1]["equivalent_diameter_mm"] = float(flaw["equivalent_diameter_mm"])
        if flaw.get("boxes") is not None:
            records[-1]["boxes"] = [[int(v) if float(v).is_integer() else float(v)
                                     for v in np.asarray(box, dtype=np.float64).reshape(4)]
                                    for box in flaw["boxes"]]
    _check_records(copy.deepcopy(records), path)  # never a file that read_flaws refuses
    # one flaw per line
    write_text_atomic(path, "[\n" + ",\n".join(json.dumps(r) for r in records) + "\n]\n")


def read_flaws(path) -> list[dict]:
    """Read flaws.json, checking each record.

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    list of dict
        The records, numbers converted (``frames`` as int, the rest float), ``kind``
        ``"pore"`` and ``frames`` empty where missing.

    Raises
    ------
    OSError
        When the file does not exist.
    ValueError
        Naming the file and the record when a field is missing or malformed.
    """
    path = Path(path)
    records = read_json(path, "flaws file")
    if not isinstance(records, list):
        raise ValueError(f"{path}: expected a JSON list of flaws")
    _check_records(records, path)
    return records


def _check_records(records: list[dict], path: Path) -> None:
    """Convert the numbers of flaw records in place and check them, naming the record."""
    for k, record in enumerate(records):
        try:
            record["id"] = int(record["id"])
            record["position_mm"] = [float(v) for v in record["position_mm"]]
            record["size_mm"] = [float(v) for v in record["size_mm"]]
            record["frames"] = [int(v) for v in record.get("frames", [])]
            record.setdefault("kind", "pore")
            if record.get("equivalent_diameter_mm") is not None:
                record["equivalent_diameter_mm"] = float(record["equivalent_diameter_mm"])
            if record.get("boxes") is not None:
                record["boxes"] = [[float(v) for v in box] for box in record["boxes"]]
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{path}: flaw record {k} is malformed ({error!r})") from None
        if len(record["position_mm"]) != 3:
            raise ValueError(f"{path}: flaw record {k}: position_mm needs 3 values")
        diameter = record.get("equivalent_diameter_mm")
        if diameter is not None and not (np.isfinite(diameter) and diameter > 0):
            raise ValueError(f"{path}: flaw record {k}: equivalent_diameter_mm must be a "
                             f"positive number, not {diameter}")
        boxes = record.get("boxes")
        if boxes is not None and (len(boxes) != len(record["frames"])
                                  or any(len(box) != 4 for box in boxes)):
            raise ValueError(f"{path}: flaw record {k}: boxes needs one [x1, y1, x2, y2] "
                             f"for each of its {len(record['frames'])} frames")
