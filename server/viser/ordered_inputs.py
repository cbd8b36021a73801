"""One tab's inputs, applied in the order its browser sent them.

viser hands every plain (sync) callback to a shared 32-thread pool, so two inputs that arrive
back to back may run in either order: a key pressed just before "New scene" could step the new
episode, and a burst of keys could land shuffled. An ``async`` callback, by contrast, is awaited
on viser's event loop in arrival order. So the callbacks made here are async and only enqueue;
one thread per tab applies them, first in, first out, and a slow one (a reset) never blocks
viser's event loop.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Awaitable, Callable
from typing import Any

log = logging.getLogger("avstudio.viser")
_STOP = object()


class OrderedInputs:
    """A FIFO of one tab's input handlers and the one thread that runs them."""

    def __init__(self, name: str) -> None:
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"inputs-{name}", daemon=True)
        self._thread.start()

    def callback(self, handler: Callable[[Any], None]) -> Callable[[Any], Awaitable[None]]:
        """A viser callback that queues ``handler(event)`` behind the inputs before it."""

        async def enqueue(event: Any) -> None:
            if not self._closed:
                self._queue.put((handler, event))

        return enqueue

    def drain(self, timeout: float | None = None) -> bool:
        """Wait until every input queued so far was applied (False: timed out)."""
        done = threading.Event()
        self._queue.put((lambda _: done.set(), None))
        return done.wait(timeout)

    def close(self) -> None:
        """Drop inputs that arrive from now on; the ones queued still run, then the thread ends."""
        self._closed = True
        self._queue.put(_STOP)

    def _run(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            handler, event = item
            try:
                handler(event)
            except Exception:  # one failing input must not stop the ones behind it
                log.exception("viser input failed")
