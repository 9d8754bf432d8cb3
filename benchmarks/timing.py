"""Wall-clock timing shared by the benchmark scripts (run them as ``python benchmarks/X.py``)."""

from __future__ import annotations

import time

import numpy as np


def run_timed(function, repeats: int = 7, *, warmup: bool = False):
    """Call ``function`` ``repeats`` times; return (seconds per call array, last result)."""
    if warmup:
        function()  # first-call costs: imports, lookup tables, caches
    times, value = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        value = function()
        times.append(time.perf_counter() - start)
    return np.array(times), value


def best_time(function, repeats: int = 7) -> float:
    """Fastest of ``repeats`` calls, seconds."""
    return float(run_timed(function, repeats)[0].min())


def median_time(function, repeats: int = 7, *, warmup: bool = False) -> float:
    """Median of ``repeats`` calls, seconds."""
    return float(np.median(run_timed(function, repeats, warmup=warmup)[0]))
