"""Back-pressure for fits: at most ``workers`` requests fit at once, the rest wait in arrival
order, and past ``depth`` waiting the service answers 503 with ``Retry-After``.

A fit is seconds of CPU; 16 matches let in together share the cores and every caller waits as
long as the whole batch (measured before this gate: p50 165 s against 7-8 s for one alone).
With the gate the first caller is served at once and each later one waits its turn, in the
order the requests arrived (``reserve`` takes the place before the uploads are decoded): with
2 workers and a 7 s match, the 5th in line starts after about 2 x 7 s. ``Retry-After`` is that
estimate for one more caller: (waiting + 1) / workers x the recent time a slot is held,
rounded up to whole seconds (at least 1).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager

from engine.core.errors import VmatchError


class ServiceBusy(VmatchError):
    """Every fit slot is taken and the queue is full -> 503 with ``Retry-After`` seconds."""

    def __init__(self, message: str, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class FitGate:
    """A FIFO gate of ``workers`` slots with at most ``depth`` callers waiting (thread-safe)."""

    def __init__(self, workers: int, depth: int) -> None:
        if workers < 1 or depth < 0:
            raise ValueError("a fit gate needs workers >= 1 and depth >= 0")
        self.workers, self.depth = workers, depth
        self._cond = threading.Condition()
        self._running = 0
        self._queue: deque[object] = deque()
        self._held_s = 5.0  # running mean of how long a slot is held (starts at a typical match)
        self._local = threading.local()  # this thread's last wait (the route puts it in a header)

    @property
    def waiting(self) -> int:
        return len(self._queue)

    @property
    def running(self) -> int:
        return self._running

    def last_wait_s(self) -> float:
        """How long this thread's last ``slot`` waited for its turn (0 before any)."""
        return float(getattr(self._local, "waited_s", 0.0))

    def reset_wait(self) -> None:
        """Forget this thread's last wait (a request that never took a slot reports none)."""
        self._local.waited_s = 0.0

    def retry_after_s(self) -> int:
        """Seconds until one more caller would likely start (module docstring)."""
        return max(1, math.ceil((len(self._queue) + 1) / self.workers * self._held_s))

    def _enqueue(self) -> object:
        """A place at the end of the line; ServiceBusy when ``workers + depth`` are admitted."""
        with self._cond:
            if self._running + len(self._queue) >= self.workers + self.depth:
                raise ServiceBusy(
                    f"The server is busy: {self._running} requests are being fitted and "
                    f"{len(self._queue)} are waiting; try again in {self.retry_after_s()} s.",
                    self.retry_after_s(),
                )
            ticket = object()
            self._queue.append(ticket)
            return ticket

    def _cancel(self, ticket: object) -> None:
        with self._cond:
            if ticket in self._queue:
                self._queue.remove(ticket)
                self._cond.notify_all()

    @contextmanager
    def reserve(self) -> Iterator[None]:
        """Take this request's place in line now, before its uploads are read and decoded, so
        requests are served in the order they arrived (a later one that decodes faster does not
        overtake); ``slot`` inside the block waits for that place. ServiceBusy at once when the
        line is full; the place is given up if the block ends without using it (a bad upload)."""
        ticket = self._enqueue()
        self._local.ticket, self._local.since = ticket, time.monotonic()
        try:
            yield
        finally:
            self._local.ticket = None
            self._cancel(ticket)

    @contextmanager
    def slot(self) -> Iterator[float]:
        """Hold one slot for the ``with`` body, in line order (this thread's ``reserve`` place,
        else a new place at the end); yields the seconds waited since the place was taken."""
        ticket = getattr(self._local, "ticket", None)
        if ticket is None:
            ticket, t0 = self._enqueue(), time.monotonic()
        else:
            self._local.ticket, t0 = None, self._local.since  # the reservation is used now
        try:
            with self._cond:
                while self._queue[0] is not ticket or self._running >= self.workers:
                    self._cond.wait()
                self._queue.popleft()
                self._running += 1
                self._cond.notify_all()
        except BaseException:
            self._cancel(ticket)
            raise
        started = time.monotonic()
        self._local.waited_s = started - t0
        try:
            yield started - t0
        finally:
            with self._cond:
                self._running -= 1
                self._held_s = 0.8 * self._held_s + 0.2 * (time.monotonic() - started)
                self._cond.notify_all()
