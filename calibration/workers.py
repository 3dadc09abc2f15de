"""Independent jobs of a solve (one image's detection, a group of leave-one-out folds) run side by side on
threads.

OpenCV's detection, PnP and hand-eye solvers release Python's global lock while they work, and the
numpy of a refinement does for its larger products, so threads overlap well enough; processes would
cost more to start than a whole solve. Results come back in the order of the jobs, so a solve gives the
same numbers whatever the number of threads.

While the jobs run, OpenCV's own threads are switched off (restored afterwards): each job is one image
or a few folds, and OpenCV splitting a small job across the same cores only makes the threads queue. For the
same reason a whole solve runs with one BLAS thread (:func:`blas_single_threaded`): its matrices are a few
thousand rows by 12, and OpenBLAS's default threads, waking and spinning for each of them, cost more CPU
than the products (on the 20-sample benchmark set 3.3 s of CPU against 2.0 s with one thread).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import TypeVar

import cv2
from threadpoolctl import threadpool_limits

T = TypeVar("T")
R = TypeVar("R")

#: More threads than this gain nothing on jobs of a few milliseconds.
MAX_WORKERS = 4


def default_workers() -> int:
    """The CPUs this process may run on (its affinity, e.g. under ``taskset``), at most :data:`MAX_WORKERS`."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not every platform has affinity
        n = os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, n))


@contextmanager
def opencv_single_threaded() -> Iterator[None]:
    """OpenCV's own parallel loops off for the block (the previous setting restored after)."""
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


@contextmanager
def blas_single_threaded() -> Iterator[None]:
    """The BLAS library (numpy's OpenBLAS) on one thread for the block, restored after."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def map_ordered(fn: Callable[[T], R], items: Sequence[T], workers: int | None = None) -> list[R]:
    """``[fn(x) for x in items]`` on up to ``workers`` threads (None: :func:`default_workers`); an
    exception of a job is raised when its result is reached, as the plain loop would."""
    n = default_workers() if workers is None else max(1, int(workers))
    if n == 1 or len(items) < 2:
        return [fn(x) for x in items]
    with opencv_single_threaded(), ThreadPoolExecutor(min(n, len(items)), thread_name_prefix="deftrack-solve") as ex:
        return list(ex.map(fn, items))
