"""A 3-2-1 countdown before a recording starts, on an injectable scheduler.

Why: an operator who presses Start needs a moment to put a hand on the keys or the controller
before the first recorded step; the countdown gives it and the panel shows it. Time comes from a
`Scheduler`, so the same code runs on threads in the studio (`ThreadScheduler`) and on a clock a
test advances by hand (`ManualScheduler`): no test sleeps through a countdown.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from collections.abc import Callable
from typing import Protocol

from server.core.errors import Conflict

COUNTDOWN_S = 3  # seconds, one tick a second


class Scheduler(Protocol):
    """Runs ``fn`` once after ``delay`` seconds; the returned callable cancels it."""

    def call_later(self, delay: float, fn: Callable[[], None]) -> Callable[[], None]: ...


class ThreadScheduler:
    """The studio's scheduler: one daemon `threading.Timer` per call."""

    def call_later(self, delay: float, fn: Callable[[], None]) -> Callable[[], None]:
        timer = threading.Timer(delay, fn)
        timer.daemon = True
        timer.start()
        return timer.cancel


class ManualScheduler:
    """A scheduler on a clock that moves only when `advance` is called (tests, replays)."""

    def __init__(self) -> None:
        self.now = 0.0
        self._due: list[tuple[float, int, Callable[[], None]]] = []
        self._cancelled: set[int] = set()
        self._ids = itertools.count()
        self._lock = threading.Lock()

    def call_later(self, delay: float, fn: Callable[[], None]) -> Callable[[], None]:
        with self._lock:
            ident = next(self._ids)
            heapq.heappush(self._due, (self.now + delay, ident, fn))

        def cancel() -> None:
            with self._lock:
                self._cancelled.add(ident)

        return cancel

    @property
    def pending(self) -> int:
        with self._lock:
            return sum(1 for _, i, _ in self._due if i not in self._cancelled)

    def advance(self, seconds: float) -> None:
        """Move the clock on, running what falls due in order (callbacks may schedule more)."""
        end = self.now + seconds
        while True:
            with self._lock:
                if not self._due or self._due[0][0] > end:
                    self.now = end
                    return
                when, ident, fn = heapq.heappop(self._due)
                self.now = when
                if ident in self._cancelled:
                    continue
            fn()


class Countdown:
    """``start`` calls ``on_tick(3)``, ``on_tick(2)``, ``on_tick(1)`` a second apart, then
    ``on_done()``; ``cancel`` stops it (``on_tick(0)`` says so). Callbacks run on the
    scheduler's thread."""

    def __init__(
        self,
        scheduler: Scheduler,
        on_tick: Callable[[int], None],
        on_done: Callable[[], None],
        seconds: int = COUNTDOWN_S,
    ) -> None:
        if seconds < 0:
            raise ValueError("a countdown is 0 or more seconds")
        self._scheduler, self._on_tick, self._on_done = scheduler, on_tick, on_done
        self.seconds = seconds
        self._lock = threading.Lock()
        self._remaining: int | None = None
        self._cancel: Callable[[], None] | None = None
        self._generation = 0

    @property
    def remaining(self) -> int | None:
        """Seconds left, or None when no countdown runs."""
        with self._lock:
            return self._remaining

    def start(self) -> None:
        with self._lock:
            if self._remaining is not None:
                raise Conflict("a countdown is already running")
            self._generation += 1
            if self.seconds == 0:
                done_now = True
            else:
                done_now = False
                self._remaining = self.seconds
                self._schedule(self._generation)
        if done_now:
            self._on_done()
        else:
            self._on_tick(self.seconds)

    def _schedule(self, generation: int) -> None:
        self._cancel = self._scheduler.call_later(1.0, lambda: self._tick(generation))

    def _tick(self, generation: int) -> None:
        with self._lock:
            if generation != self._generation or self._remaining is None:
                return  # cancelled meanwhile
            self._remaining -= 1
            left = self._remaining
            if left == 0:
                self._remaining = None
            else:
                self._schedule(generation)
        if left == 0:
            self._on_done()
        else:
            self._on_tick(left)

    def cancel(self) -> bool:
        """Stop a running countdown; False when none ran."""
        with self._lock:
            if self._remaining is None:
                return False
            self._remaining = None
            self._generation += 1
            if self._cancel is not None:
                self._cancel()
        self._on_tick(0)
        return True
