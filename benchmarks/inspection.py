"""Speed of the multiple-view inspection: frames per second, and the ratio to only reading
and decoding the frames.

Runs on the real C0001 frames when $EPIRAY_GDXRAY points at them (36 frames, 768 x 572),
otherwise on a synthetic 36-frame sequence of the same size written to a temporary folder.
Prints the best of a few repetitions (the machine is shared).

    EPIRAY_GDXRAY=/path/to/gdxray .venv/bin/python benchmarks/inspection.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from epiray.inspection import evaluate_boxes, inspect_series
from epiray.io import load_gdxray

REPEATS = 5


def _synthetic_series(folder: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from epiray.io.gdxray import write_hyperbolic_model, write_manipulator_positions
    from epiray.io.images import write_image
    from inspection_synth import synthetic_sequence

    images, poses, model, _ = synthetic_sequence(n_frames=36)
    folder.mkdir(parents=True)
    for frame, image in images.items():
        write_image(folder / f"S0001_{frame:04d}.png", image)
    write_hyperbolic_model(folder / "HyperbolicModel.txt", model)
    write_manipulator_positions(folder / "ManipulatorPosition.txt",
                                [poses[f] for f in sorted(poses)])
    return folder


def _best(fn) -> tuple[float, object]:
    best, value = np.inf, None
    for _ in range(REPEATS):
        start = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - start)
    return best, value


def main() -> None:
    root = os.environ.get("EPIRAY_GDXRAY")
    path = Path(root) / "C0001" if root else None
    with tempfile.TemporaryDirectory() as tmp:
        if path is None or not path.is_dir():
            path = _synthetic_series(Path(tmp) / "S0001")
        series = load_gdxray(path)
        n = len(series.frames)
        read, _ = _best(lambda: [series.image(f) for f in series.frames])
        total, (result, _, _) = _best(lambda: inspect_series(series))
        w, h = series.image_size
        print(f"series {series.name}: {n} frames of {w} x {h}")
        print(f"read + decode only : {read:6.3f} s  ({n / read:6.1f} frames/s)")
        print(f"inspection (total) : {total:6.3f} s  ({n / total:6.1f} frames/s), "
              f"{total / read:.1f} x reading")
        print("stages (last run)  : " + ", ".join(f"{k} {v:.3f} s"
                                                 for k, v in result.timings.items()))
        print(f"target             : < 1.5 s for 36 frames, >= 25 frames/s -> "
              f"{'met' if total < 1.5 * n / 36 else 'NOT met'}")
        if series.has_ground_truth:
            truth = {f: series.ground_truth(f) for f in series.frames}
            s = evaluate_boxes(result.detections, truth)
            print(f"(tracked recall {s.recall:.3f}, precision {s.precision:.3f})")


if __name__ == "__main__":
    main()
