"""Polling for what real processes, sessions and servers do in their own time."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(
    predicate: Callable[[], T], timeout: float = 30.0, every: float = 0.1, what: str = "condition"
) -> T:
    """Poll ``predicate`` until it returns something truthy, and return that.

    On timeout the test fails with ``what`` and the last value seen, so a hang reads as what
    never happened rather than as a bare ``assert False``.
    """
    deadline = time.monotonic() + timeout
    last = predicate()
    while not last and time.monotonic() < deadline:
        time.sleep(every)
        last = predicate()
    if not last:
        raise AssertionError(f"timed out after {timeout} s waiting for {what} (last: {last!r})")
    return last
