"""What changed, flaw by flaw, between two runs of ``inspection.py --accuracy --flaws-out``.

    python benchmarks/compare_flaws.py BEFORE.jsonl AFTER.jsonl [--min-size MM]

Both files must hold the same series (the same seeds, kept with ``--series-dir``). Prints,
per kind of series (superimposed with and without the symmetry, simulated), the true flaws
found, those within 1 mm and the false flaws of each run, then every true flaw that was
gained or lost, crossed 1 mm either way or moved by more than ``--moved`` mm, and every
false flaw that came or went (the same false flaw: one within 3 mm in the same series).
``--min-size`` keeps the true flaws of at least that equivalent diameter (section 9 of
``docs/inspection.md``: the issue's "2 mm and more").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

SAME_FALSE_MM = 3.0  # two runs' false flaws this close in one series are the same one


def read_rows(path: Path) -> list[dict]:
    """The records of a ``--flaws-out`` file, one dict per line.

    Raises
    ------
    SystemExit
        With a message naming the file, where it cannot be read or a line is not JSON.
    """
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        sys.exit(f"{path}: cannot be read ({error.strerror})")
    rows = []
    for number, line in enumerate(lines, 1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as error:
            sys.exit(f"{path}, line {number}: not a JSON record ({error.msg})")
    return rows


def group_of(series: str) -> str:
    """"superimposed seed 4, symmetry 5" -> "superimposed, symmetry 5"."""
    kind, _, rest = series.partition(" seed ")
    return kind + ("".join(rest.partition(",")[1:]) if "," in rest else "")


def _key(row: dict) -> tuple[str, int]:
    return row["series"], row["truth"]


def _within(row: dict | None) -> bool:
    return bool(row and row["found"] and row["error_mm"] <= 1.0)


def _line(before: dict, after: dict) -> str:
    """One true flaw's line: which it is, and its error in each run."""
    def error(r):
        return f"{r['error_mm']:.2f} mm" if r["found"] else "missed"

    size = before.get("diameter_mm") or before.get("largest_mm") or float("nan")
    return (f"  {before['series']} #{before['truth'] + 1} ({before['kind']}, {size:.1f} mm, "
            f"in {before['views']} frames): {error(before)} -> {error(after)}")


def _errors(rows: list[dict]) -> str:
    """Mean and median error of the found flaws among ``rows``, and how many are beyond
    1, 1.5 and 2 mm."""
    errors = np.array([r["error_mm"] for r in rows if r["found"]])
    if not errors.size:
        return "none found"
    beyond = "/".join(str(int((errors > limit).sum())) for limit in (1.0, 1.5, 2.0))
    return (f"mean {errors.mean():.3f} mm, median {np.median(errors):.3f} mm, beyond "
            f"1/1.5/2 mm {beyond}")


def compare(before: list[dict], after: list[dict], *, min_size_mm: float = 0.0,
            moved_mm: float = 0.5) -> list[str]:
    """The lines :func:`main` prints (see the module's docstring)."""
    def truths(rows):
        return {_key(r): r for r in rows if not r.get("false")
                and (min_size_mm <= 0 or (r.get("diameter_mm") or 0.0) >= min_size_mm)}

    old, new = truths(before), truths(after)
    if set(old) != set(new):
        only = sorted(set(old) ^ set(new))[:3]
        raise ValueError(f"the runs hold different series or flaws (e.g. {only})")
    lines = []
    for group in sorted({group_of(s) for s, _ in old}):
        keys = [k for k in old if group_of(k[0]) == group]
        figures = []
        for rows, run in ((old, before), (new, after)):
            false = sum(1 for r in run if r.get("false") and group_of(r["series"]) == group)
            figures.append(f"{sum(rows[k]['found'] for k in keys)} found, "
                           f"{sum(_within(rows[k]) for k in keys)} within 1 mm, {false} false")
        lines.append(f"{group} ({len(keys)} true flaws): {figures[0]} -> {figures[1]}")
        lines.append("  errors of the flaws found: " + " -> ".join(
            _errors([rows[k] for k in keys]) for rows in (old, new)))
    changes = defaultdict(list)
    for key in sorted(old):
        a, b = old[key], new[key]
        if a["found"] != b["found"]:
            changes["gained" if b["found"] else "lost"].append(_line(a, b))
        elif _within(a) != _within(b):
            changes["now within 1 mm" if _within(b) else "now beyond 1 mm"].append(_line(a, b))
        elif a["found"] and abs(a["error_mm"] - b["error_mm"]) > moved_mm:
            changes[f"moved by more than {moved_mm:g} mm"].append(_line(a, b))
    for label, one, other in (("false flaws gone", before, after),
                              ("false flaws new", after, before)):
        for row in (r for r in one if r.get("false")):
            twins = [np.linalg.norm(np.subtract(r["position_mm"], row["position_mm"]))
                     for r in other if r.get("false") and r["series"] == row["series"]]
            if not twins or min(twins) > SAME_FALSE_MM:
                changes[label].append(f"  {row['series']}: {row['position_mm']} mm, "
                                      f"{row['frames']} frames, score {row['score']}")
    for label, entries in changes.items():
        lines.append(f"{label} ({len(entries)}):")
        lines.extend(entries)
    if not changes:
        lines.append("no flaw changed")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--min-size", type=float, default=0.0,
                        help="only true flaws of this equivalent diameter and more, mm")
    parser.add_argument("--moved", type=float, default=0.5,
                        help="list found flaws whose error changed by more than this, mm")
    args = parser.parse_args()
    try:
        lines = compare(read_rows(args.before), read_rows(args.after),
                        min_size_mm=args.min_size, moved_mm=args.moved)
    except (KeyError, TypeError, ValueError) as error:
        sys.exit(f"{args.before}, {args.after}: cannot be compared ({error})")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
