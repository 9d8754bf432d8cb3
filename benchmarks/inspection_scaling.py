"""How the cost of the multiple-view inspection grows with the number of frames and with the
number of candidates per frame.

Issue 5 asks for a cost that grows about linearly with the frames, not combinatorially with
the candidates. This simulates one full turn of the wheel (72 frames, 5 degrees apart, 12
flaws: the density of flaws per frame of the 36-frame half turns) and cuts it into windows
of N = 9, 18, 36 and 72 consecutive frames, each inspected on its own, so that every N
covers the same frames: with a cost linear in the frames, the summed cost is the same for
every N. Once without references and once with the wheel's five-fold symmetry (each view
against its copies, the views a whole number of spokes away: a 9-frame window holds none,
a full turn up to four per view; the table counts them), each followed by the whole turn's
flaws against the simulation's truth. Then it inspects the first 36
frames with 15 to 240 seeds per frame (``seeds_per_frame``, the candidates each frame offers
the epipolar matching; 60 by default). Each run is the best of a few on one thread (the
per-frame stages spread over the cores otherwise), with its stages and the count of what
each stage handles. The last line of a table is the growth of the cost per frame from the
first size to the last, as the exponent of a power law: 0 is linear, 1 quadratic.

    .venv/bin/python benchmarks/inspection_scaling.py [--series-dir DIR] [--repeats 3]

Generating the sequence takes about a minute; ``--series-dir`` keeps it for the next run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from epiray.inspection import inspect_series
from epiray.inspection.background import copy_views
from epiray.inspection.parameters import InspectionParameters
from epiray.io import load_gdxray

FULL_TURN_FRAMES = 72
STEP_DEG = 5.0
FLAWS = 12  # six per half turn, as the benchmark's 36-frame sequences
FRAME_COUNTS = (9, 18, 36, 72)
SEED_COUNTS = (15, 30, 60, 120, 240)
NO_SYMMETRY = InspectionParameters(symmetry_order=1)  # the simulator declares 5
SYMMETRY = InspectionParameters(symmetry_order=5)
STAGES = ("references", "potential_flaws", "matching", "tracking", "collect_flaws",
          "without_flaws")


def _sequence(folder: Path) -> Path:
    """The full turn, simulated once into ``folder`` (reused when already there)."""
    from epiray.simulation import simulate_wheel_sequence

    out = folder / "S0001"
    if not (out / "flaws.json").is_file():
        simulate_wheel_sequence(out, n_frames=FULL_TURN_FRAMES, step_deg=STEP_DEG,
                                n_flaws=FLAWS, seed=0, size_mm=(2.0, 8.0))
    return out


def _measure(series, params: InspectionParameters, frames: list[int], repeats: int
             ) -> tuple[dict, object]:
    """Best total time of ``repeats`` runs on ``frames``, that run's stage times and counts;
    and that run's InspectionResult."""
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        run, _, _ = inspect_series(series, params, frames=frames, threads=1)
        elapsed = time.perf_counter() - start
        if elapsed < best:
            best, result = elapsed, run
    copies = copy_views([series.pose(f) for f in frames], params.symmetry_order,
                        params.copy_offset_deg)  # none without a symmetry
    row = {"total": best, **{s: result.timings.get(s, 0.0) for s in STAGES},
           "copies": sum(len(c) for c in copies),
           "seeds": sum(min(len(e.peaks), params.seeds_per_frame)
                        for e in result.evidence.values()),
           "hypotheses": result.hypotheses,
           "refined": sum(len(t.views) >= 2 for t in result.tracks),
           "flaws": len(result.flaws)}
    return row, result


def _windows(series, params: InspectionParameters, size: int, repeats: int
             ) -> tuple[dict, list]:
    """The turn cut into consecutive windows of ``size`` frames, each inspected on its own:
    times and counts summed over the windows (the same frames for every size), and each
    window's InspectionResult."""
    frames = series.frames
    rows, results = zip(*(_measure(series, params, frames[i:i + size], repeats)
                          for i in range(0, len(frames) - size + 1, size)), strict=True)
    summed = {key: sum(row[key] for row in rows) for key in rows[0]}
    return summed | {"windows": len(rows)}, list(results)


def _flaw_line(series, result) -> str:
    """The whole turn inspected at once (its InspectionResult), against the simulation's
    truth (flaws.json)."""
    from epiray.inspection.evaluation import FLAW_DISTANCE_MM, evaluate_flaws
    from epiray.io.flaws import read_flaws

    truth = np.array([r["position_mm"] for r in read_flaws(series.path / "flaws.json")])
    found = np.array([f.position_mm for f in result.flaws]).reshape(-1, 3)
    s = evaluate_flaws(found, truth)
    errors = np.array(s.errors_mm)
    return (f"the whole turn: {s.found} of {s.truth} flaws found (within "
            f"{FLAW_DISTANCE_MM:g} mm), {len(result.flaws) - s.correct} false, "
            f"{int((errors <= 1).sum())} within 1 mm")


def _exponent(sizes, values) -> float:
    """Slope of log(value) against log(size) between the first and the last size."""
    return float(np.log(values[-1] / values[0]) / np.log(sizes[-1] / sizes[0]))


def _table(title: str, size_name: str, sizes, rows: list[dict], frames: list[int]) -> None:
    """One line per size (``frames``: the frames each covers), then the growth of the cost
    per frame from the first size to the last, as the exponent of a power law."""
    print(f"\n{title}")
    print(f"{size_name:>8s} {'runs':>4s} {'total s':>8s} {'ms/frame':>8s} "
          + " ".join(f"{s[:12]:>12s}" for s in STAGES)
          + f" {'copies':>6s} {'seeds':>6s} {'hypoth.':>8s} {'refined':>7s} {'flaws':>5s}")
    for size, row, n in zip(sizes, rows, frames, strict=True):
        print(f"{size:8d} {row.get('windows', 1):4d} {row['total']:8.3f} "
              f"{1000 * row['total'] / n:8.1f} "
              + " ".join(f"{row[s]:12.3f}" for s in STAGES)
              + f" {row['copies'] / n:6.2f} {row['seeds']:6d} {row['hypotheses']:8d}"
              f" {row['refined']:7d} {row['flaws']:5d}")
    growth = [(name, _exponent(sizes, [r[name] / n for r, n in zip(rows, frames,
                                                                      strict=True)]))
              for name in ("total", *STAGES, "hypotheses", "refined")
              if all(r[name] > 0 for r in rows)]
    print(f"growth of the cost per frame with {size_name.split()[0]} (exponent; 0: constant): "
          + ", ".join(f"{k} {v:+.2f}" for k, v in growth))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--series-dir", type=Path, default=None,
                        help="keep the simulated full turn here (and reuse it)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        series = load_gdxray(_sequence(args.series_dir or Path(scratch)))
        n = len(series.frames)
        print(f"simulated wheel, full turn: {n} frames of "
              f"{series.image_size[0]} x {series.image_size[1]}, {STEP_DEG:g} deg apart, "
              f"{FLAWS} flaws; one thread, best of {args.repeats} per run")
        for name, params in (("no references (symmetry not used)", NO_SYMMETRY),
                             ("symmetric references (order 5)", SYMMETRY)):
            rows, results = zip(*(_windows(series, params, size, args.repeats)
                                  for size in FRAME_COUNTS), strict=True)
            _table(f"{name}: the turn in windows of N frames, summed", "frames N",
                   FRAME_COUNTS, list(rows), [n] * len(rows))
            (whole,) = results[-1]  # the last window size is the whole turn
            print(_flaw_line(series, whole))
        rows = [_measure(series, replace(NO_SYMMETRY, seeds_per_frame=k),
                         series.frames[:36], args.repeats)[0] for k in SEED_COUNTS]
        _table("no references, the first 36 frames: K seeds per frame", "seeds K",
               SEED_COUNTS, rows, [36] * len(rows))


if __name__ == "__main__":
    main()
