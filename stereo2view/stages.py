"""Stage overlap for the frame loop: a decode thread ahead of the loop, a writer thread behind it.

The pipeline's stages run in three threads joined by bounded queues (``depth`` frames each), so
on a video both cores stay busy while the stateful part (disparity and the temporal filter, in
frame order) runs on the caller's thread::

    decode thread --pairs--> caller: disparity, temporal filter --frames--> writer: views, sinks

Order is kept (one thread per stage, FIFO queues); memory stays flat (at most ``depth`` frames
wait in each queue; ahead of the caller, the one being decoded counts). An exception in a thread
is re-raised in the caller at its next call (:func:`prefetch` on ``next``,
:meth:`OrderedWorker.submit` / ``close``); leaving either context early (an error, a stop
request) stops its thread without running what was still queued. The heavy stage work releases
the GIL (OpenCV, the numba kernels, PyAV's codecs).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

__all__ = ["prefetch", "OrderedWorker"]

T = TypeVar("T")
_END = object()
_POLL_S = 0.1


class _Failure:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


@contextlib.contextmanager
def prefetch(
    items: Iterator[T], depth: int = 2, timed: Callable[[float], None] | None = None
) -> Iterator[Iterator[T]]:
    """``items`` consumed by a thread up to ``depth`` ahead; yields an iterator over them, in
    order. At most ``depth`` items exist ahead of the consumer, the one being made included: the
    thread takes the next item only when a slot is free (a decoded 1080p pair is 47 MiB, so none
    waits blocked beside a full queue). ``timed(seconds)`` gets the time of each ``next(items)``
    (the decode time, measured in the thread that decodes). Exceptions of ``items`` are raised by
    the yielded iterator."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    q: queue.Queue = queue.Queue()  # bounded by the slots
    slots = threading.Semaphore(depth)
    cancel = threading.Event()

    def produce() -> None:
        try:
            while not cancel.is_set():
                if not slots.acquire(timeout=_POLL_S):
                    continue
                t0 = time.perf_counter()
                item = next(items, _END)
                if timed is not None:
                    timed(time.perf_counter() - t0)
                q.put(item)
                if item is _END:
                    return
                del item  # the consumer's now: not held while the next is made
        except BaseException as e:  # re-raised in the consumer
            q.put(_Failure(e))

    thread = threading.Thread(target=produce, name="s2v-decode", daemon=True)
    thread.start()

    def consume() -> Iterator[T]:
        while True:
            item = q.get()
            slots.release()
            if item is _END:
                return
            if isinstance(item, _Failure):
                raise item.exc
            yield item
            del item  # not held while the next is awaited

    try:
        yield consume()
    finally:
        cancel.set()
        thread.join()


class OrderedWorker:
    """One thread running submitted calls in submission order, at most ``depth`` waiting.

    Use as a context manager: a normal exit waits for every call (and raises the first error);
    an exit by an exception drops the calls not yet started. ``completed``: calls finished.
    """

    def __init__(self, depth: int = 2, name: str = "s2v-writer") -> None:
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._cancel = threading.Event()
        self._error: BaseException | None = None
        self.completed = 0
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            task = self._q.get()
            if task is _END or self._cancel.is_set():
                return
            fn, args = task
            del task
            try:
                fn(*args)
            except BaseException as e:  # re-raised in the submitting thread
                self._error = e
                return
            # Not held while the next call is awaited: a frame, its pair and maps (1080p: 90 MB).
            del fn, args
            self.completed += 1

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Queue ``fn(*args)`` (blocks while ``depth`` calls wait); raises an earlier call's error."""
        while True:
            self._raise()
            if not self._thread.is_alive():
                raise RuntimeError("the writer thread has stopped")
            try:
                self._q.put((fn, args), timeout=_POLL_S)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        """Wait for every queued call; raise the first error."""
        while self._thread.is_alive():
            try:
                self._q.put(_END, timeout=_POLL_S)
                break
            except queue.Full:
                continue
        self._thread.join()
        self._raise()

    def abort(self) -> None:
        """Drop the calls not yet started and stop the thread (the running call finishes)."""
        self._cancel.set()
        with contextlib.suppress(queue.Full):
            self._q.put_nowait(_END)
        self._thread.join()

    def __enter__(self) -> OrderedWorker:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
