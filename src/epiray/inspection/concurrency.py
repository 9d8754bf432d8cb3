"""Per-frame work on a few threads.

The per-frame stages of an inspection (reading and decoding the images, the flaw-free
references from the symmetric copies, the blob responses and their evidence tables) do not
depend on each other and spend their time in OpenCV and numpy, which release the GIL while
they work. Threads therefore run them about as many times faster as there are cores,
without copying an image between processes, and each frame's result is exactly what one
thread computes: the order of the frames is kept and nothing is shared but read-only input.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor


def available_cores() -> int:
    """The number of CPU cores this process may run on (its affinity where the OS says).

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> available_cores() >= 1
    True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def thread_map(function: Callable, *iterables: Iterable, threads: int | None = None) -> list:
    """``list(map(function, *iterables))`` with the calls spread over a pool of threads.

    Parameters
    ----------
    function : callable
        Called once per item; it must not modify anything the other calls read.
    *iterables : iterable
        As for :func:`map`; they are consumed up front.
    threads : int, optional
        Number of threads (default :func:`available_cores`); 1 runs the calls one after
        the other in this thread.

    Returns
    -------
    list
        The results, in the order of the items. The first exception a call raises is
        raised here.

    Raises
    ------
    ValueError
        When ``threads`` is less than 1.

    Examples
    --------
    >>> thread_map(pow, [2, 3, 4], [2, 2, 2], threads=2)
    [4, 9, 16]
    """
    if threads is None:
        threads = available_cores()
    if threads < 1:
        raise ValueError(f"threads must be at least 1, not {threads}")
    items = list(zip(*iterables, strict=True))
    if threads == 1 or len(items) < 2:
        return [function(*item) for item in items]
    with ThreadPoolExecutor(max_workers=min(threads, len(items))) as pool:
        return list(pool.map(lambda item: function(*item), items))
