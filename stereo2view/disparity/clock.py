"""Wall seconds per named stage of a backend's last call (benchmarks and ``--debug`` logs read
them): the stages as they ran on the real maps, not as they run alone on stand-in inputs."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["StageClock"]


class StageClock:
    """Seconds per stage name, summed over the call's row strips; :meth:`reset` starts a call."""

    def __init__(self) -> None:
        self._seconds: dict[str, float] = {}

    def reset(self) -> None:
        self._seconds = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._seconds[name] = self._seconds.get(name, 0.0) + time.perf_counter() - t0

    @property
    def seconds(self) -> dict[str, float]:
        """A copy, in the order the stages first ran."""
        return dict(self._seconds)
