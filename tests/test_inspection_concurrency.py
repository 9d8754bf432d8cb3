"""Per-frame work on threads: the same results, in the same order, as one after the other."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from epiray.inspection import C0001_VOLUME, inspect_sequence
from epiray.inspection.concurrency import available_cores, thread_map
from inspection_synth import synthetic_sequence


def test_thread_map_keeps_the_order_and_uses_several_threads():
    seen = set()
    barrier = threading.Barrier(2, timeout=10)

    def square(x):
        seen.add(threading.get_ident())
        if x < 2:
            barrier.wait()  # the first two calls can only return if they run at once
        return x * x

    assert thread_map(square, range(8), threads=2) == [x * x for x in range(8)]
    assert len(seen) == 2
    assert thread_map(square, [3, 4], threads=1) == [9, 16]
    assert thread_map(square, [], threads=2) == []


def test_thread_map_raises_what_a_call_raises_and_refuses_zero_threads():
    def fail_on_three(x):
        if x == 3:
            raise OSError(f"frame {x}: unreadable")
        return x

    with pytest.raises(OSError, match="frame 3"):
        thread_map(fail_on_three, range(6), threads=2)
    with pytest.raises(ValueError, match="at least 1"):
        thread_map(fail_on_three, range(6), threads=0)
    with pytest.raises(ValueError):  # sequences of different lengths
        thread_map(pow, [1, 2], [1], threads=2)
    assert available_cores() >= 1


def test_inspection_on_threads_equals_the_one_thread_result():
    images, poses, model, _ = synthetic_sequence(seed=2)
    one = inspect_sequence(images, poses, model, C0001_VOLUME, threads=1)
    two = inspect_sequence(images, poses, model, C0001_VOLUME, threads=2)
    assert len(one.flaws) == len(two.flaws) >= 3
    for a, b in zip(one.flaws, two.flaws, strict=True):
        assert a.frames == b.frames
        np.testing.assert_array_equal(a.position_mm, b.position_mm)
    for f in one.frames:
        np.testing.assert_array_equal(one.single_view[f], two.single_view[f])
        np.testing.assert_array_equal(one.evidence[f].response, two.evidence[f].response)
