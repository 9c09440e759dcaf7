"""Stage overlap helpers: order, back-pressure, errors raised in the caller, early exit."""

from __future__ import annotations

import gc
import threading
import time
import weakref
from collections.abc import Iterator

import pytest

from stereo2view.stages import OrderedWorker, prefetch


def test_prefetch_keeps_order_and_times_each_item():
    times = []
    with prefetch(iter(range(20)), 2, times.append) as items:
        assert list(items) == list(range(20))
    assert len(times) == 21  # 20 items and the end


def _recorded(n: int, taken: list[int]) -> Iterator[int]:
    """``0 .. n - 1``, each appended to ``taken`` when it is made."""
    for i in range(n):
        taken.append(i)
        yield i


def test_prefetch_reads_ahead_at_most_depth_items():
    taken: list[int] = []
    with prefetch(_recorded(100, taken), 2) as items:
        assert next(items) == 0
        time.sleep(0.3)
        assert len(taken) == 3  # one consumed, two ahead (none waits beside a full queue)
    assert len(taken) <= 4  # leaving early stopped the thread


def test_prefetch_of_depth_one_decodes_the_next_item_only_when_one_is_taken():
    taken: list[int] = []
    with prefetch(_recorded(10, taken), 1) as items:
        time.sleep(0.2)
        assert taken == [0]
        assert next(items) == 0
        time.sleep(0.2)
        assert taken == [0, 1]
        assert list(items) == list(range(1, 10))
    with pytest.raises(ValueError, match="depth"), prefetch(_recorded(1, []), 0):
        pass


def test_prefetch_raises_the_producers_error_in_the_consumer():
    def gen():
        yield 1
        raise OSError("bad packet")

    with pytest.raises(OSError, match="bad packet"), prefetch(gen(), 2) as items:
        assert next(items) == 1
        next(items)


def test_worker_runs_calls_in_order_in_one_other_thread():
    seen, threads = [], set()
    with OrderedWorker(2) as w:
        for i in range(50):
            w.submit(lambda i=i: (seen.append(i), threads.add(threading.get_ident())))
    assert seen == list(range(50)) and w.completed == 50
    assert threads and threading.get_ident() not in threads


def test_worker_error_reaches_the_submitter():
    def boom():
        raise ValueError("disk full")

    with pytest.raises(ValueError, match="disk full"), OrderedWorker(1) as w:
        w.submit(boom)
        for _ in range(100):
            w.submit(time.sleep, 0.001)


def test_worker_exit_by_an_exception_drops_queued_calls():
    gate, seen = threading.Event(), []
    with pytest.raises(KeyError), OrderedWorker(3) as w:
        w.submit(gate.wait, 5)
        for i in range(3):
            w.submit(seen.append, i)
        threading.Timer(0.2, gate.set).start()  # the running call ends after the exit began
        raise KeyError("stop")
    assert seen == []


class _Frame:
    """Stands for a decoded frame: only its lifetime matters."""


def _freed(ref: weakref.ref, timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        gc.collect()
        if ref() is None:
            return True
        time.sleep(0.02)
    return False


def test_stages_do_not_hold_an_item_once_it_is_done_with():
    """A frame is freed once its consumer and its writer call are done with it, not held by the
    threads while they wait for the next one (a 1080p pair and its maps: about 90 MB)."""
    first = _Frame()
    ref = weakref.ref(first)
    with OrderedWorker(1) as worker:
        worker.submit(lambda frame: None, first)
        del first
        assert _freed(ref)  # the writer waits for its next call
    refs: list[weakref.ref] = []

    def made() -> Iterator[_Frame]:
        for _ in range(3):
            frame = _Frame()
            refs.append(weakref.ref(frame))
            yield frame
            del frame

    with prefetch(made(), 1) as items:
        assert next(items) is not None  # taken and dropped by the consumer
        second = next(items)
        assert _freed(refs[0])  # neither the reading thread nor the iterator holds the first
        assert second is refs[1]()
