"""The 3-2-1 countdown on a clock the test moves: ticks, the start, cancel, restart."""

from __future__ import annotations

import pytest

from server.core.countdown import Countdown, ManualScheduler
from server.core.errors import Conflict


def _countdown(seconds: int = 3):
    clock = ManualScheduler()
    seen: list[object] = []
    countdown = Countdown(clock, seen.append, lambda: seen.append("go"), seconds=seconds)
    return clock, countdown, seen


def test_three_two_one_then_the_start():
    clock, countdown, seen = _countdown()
    countdown.start()
    assert seen == [3] and countdown.remaining == 3
    clock.advance(0.999)
    assert seen == [3]
    clock.advance(0.001)
    assert seen == [3, 2] and countdown.remaining == 2
    clock.advance(2.0)
    assert seen == [3, 2, 1, "go"] and countdown.remaining is None
    assert clock.pending == 0
    clock.advance(10)
    assert seen == [3, 2, 1, "go"]


def test_cancel_stops_it_and_a_new_one_starts_clean():
    clock, countdown, seen = _countdown()
    countdown.start()
    with pytest.raises(Conflict):
        countdown.start()
    clock.advance(1.0)
    assert countdown.cancel() and seen == [3, 2, 0]
    assert not countdown.cancel()
    clock.advance(5.0)
    assert seen == [3, 2, 0]  # the cancelled timer did nothing
    countdown.start()
    clock.advance(3.0)
    assert seen == [3, 2, 0, 3, 2, 1, "go"]


def test_a_zero_countdown_starts_at_once():
    _, countdown, seen = _countdown(seconds=0)
    countdown.start()
    assert seen == ["go"] and countdown.remaining is None
    with pytest.raises(ValueError):
        Countdown(ManualScheduler(), seen.append, lambda: None, seconds=-1)
