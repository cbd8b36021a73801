"""A clock the test moves by hand, injected where code asks for the time (no sleeps)."""

from __future__ import annotations


class Clock:
    """`clock()` is `clock.now`; a test sets or advances `now` to pass time."""

    def __init__(self, now: float = 1_000_000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now
