"""Polling for what real processes, sessions and servers do in their own time.

Every fixed timeout of the suite goes through `scaled`: ``AVSTUDIO_TEST_TIMEOUT_SCALE``
(default 1) multiplies them all, so a slow or heavily loaded machine can run the suite with,
say, ``AVSTUDIO_TEST_TIMEOUT_SCALE=3 make test`` without any test changing. A timeout is only a
bound on a hang: tests wait for a condition, never for a stretch of time, so a larger scale
makes no passing test slower.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
TIMEOUT_SCALE_ENV = "AVSTUDIO_TEST_TIMEOUT_SCALE"


@functools.cache
def timeout_scale() -> float:
    """The factor from ``AVSTUDIO_TEST_TIMEOUT_SCALE`` (read once; a bad value fails loudly)."""
    raw = os.environ.get(TIMEOUT_SCALE_ENV, "1")
    try:
        scale = float(raw)
    except ValueError:
        scale = float("nan")
    if not scale > 0:
        raise ValueError(f"{TIMEOUT_SCALE_ENV}={raw!r}: give a positive number, e.g. 2")
    return scale


def scaled(seconds: float) -> float:
    """A test timeout in seconds, stretched by ``AVSTUDIO_TEST_TIMEOUT_SCALE``."""
    return seconds * timeout_scale()


def wait_for(
    predicate: Callable[[], T], timeout: float = 30.0, every: float = 0.1, what: str = "condition"
) -> T:
    """Poll ``predicate`` until it returns something truthy, and return that.

    ``timeout`` is scaled (`scaled`). On timeout the test fails with ``what`` and the last value
    seen, so a hang reads as what never happened rather than as a bare ``assert False``.
    """
    limit = scaled(timeout)
    deadline = time.monotonic() + limit
    last = predicate()
    while not last and time.monotonic() < deadline:
        time.sleep(every)
        last = predicate()
    if not last:
        raise AssertionError(f"timed out after {limit:g} s waiting for {what} (last: {last!r})")
    return last
