"""Independent jobs of a solve (one image's detection, the leave-one-out folds of a method) run side by side:
on threads (:func:`map_ordered`) or in forked processes (:class:`Forked`).

OpenCV's detection, PnP and hand-eye solvers release Python's global lock while they work, so the images'
detection runs on threads. The numpy of a refinement or a closed form holds the lock for most of its time
(its arrays are a few thousand rows: the work between the calls is Python's), so two numpy jobs on
threads only take turns at it; a child process forked from the solve (its memory a copy, nothing sent to
it; about 7 ms to fork and collect) has a lock of its own and runs on another CPU. Results come back in
the order of the jobs and are the same arithmetic, so a solve gives the same numbers whatever the number
of threads and processes.

While the jobs run, OpenCV's own threads are switched off (restored afterwards): each job is one image
or a few folds, and OpenCV splitting a small job across the same cores only makes the threads queue. For the
same reason a whole solve runs with one BLAS thread (:func:`blas_single_threaded`): its matrices are a few
thousand rows by 12, and OpenBLAS's default threads, waking and spinning for each of them, cost more CPU
than the products (on the 20-sample benchmark set 3.3 s of CPU against 2.0 s with one thread).
"""

from __future__ import annotations

import os
import pickle
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Generic, TypeVar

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


class Forked(Generic[T, R]):
    """``fn(arg)`` computed in a child process forked from this one (its memory a copy of this one's, so
    nothing is sent to it), its result or exception sent back through a pipe and given by :meth:`result`,
    which waits for it. Numpy work in two threads takes turns at Python's lock; in a process of its own
    it runs beside the threads on another CPU, and the result is the same arithmetic's. The child has only the
    forking thread: it should run numpy, Python and OpenCV's single-threaded solvers only (no logging,
    nothing written), whose locks (Python's own, the allocator's, OpenBLAS's) are reset at a fork, so that
    another thread of the process holding one at that moment does not matter; OpenCV runs on one thread
    there."""

    def __init__(self, fn: Callable[[T], R], arg: T) -> None:
        read_fd, write_fd = os.pipe()
        # OpenCV's own threads are not in the child: it runs OpenCV single-threaded (set here, kept there).
        with opencv_single_threaded():
            pid = os.fork()
        if pid == 0:  # the child: compute, send, and end without running the parent's exit handlers
            try:
                os.close(read_fd)
                try:
                    payload = pickle.dumps((True, fn(arg)))
                except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
                    payload = _pickled_error(exc)
                with os.fdopen(write_fd, "wb") as pipe:
                    pipe.write(payload)
            finally:
                os._exit(0)
        os.close(write_fd)
        self._pid, self._read_fd = pid, read_fd
        self._outcome: tuple[bool, object] | None = None

    def cancel(self) -> None:
        """Stop the child if it still runs (its result no longer wanted) and wait for its end."""
        if self._outcome is None:
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.close(self._read_fd)
            os.waitpid(self._pid, 0)
            self._outcome = (False, RuntimeError("cancelled"))

    @staticmethod
    def available() -> bool:
        """Whether this platform can fork (POSIX)."""
        return hasattr(os, "fork")

    def result(self) -> R:
        """The child's ``fn(arg)``, or the exception it raised, raised here."""
        if self._outcome is None:
            with os.fdopen(self._read_fd, "rb") as pipe:
                data = pipe.read()
            _, status = os.waitpid(self._pid, 0)
            lost = RuntimeError(f"worker process {self._pid} ended (status {status}) without a result")
            self._outcome = pickle.loads(data) if data else (False, lost)
        ok, value = self._outcome
        if not ok:
            raise value  # type: ignore[misc]
        return value  # type: ignore[return-value]


def _pickled_error(exc: Exception) -> bytes:
    try:
        return pickle.dumps((False, exc))
    except Exception:  # noqa: BLE001 - an exception that cannot be pickled is sent as its text
        return pickle.dumps((False, RuntimeError(f"{exc.__class__.__name__}: {exc}")))
