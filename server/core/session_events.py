"""What a session tells its observers: one typed event per step and state change.

Observers (the viser tab, the XR socket, the training panel, tests) decide by ``kind`` and the
typed fields, never by parsing ``detail``, which is a line for a person only.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

log = logging.getLogger("avstudio.session")

EventKind = Literal["step", "reset", "recording", "stored", "autopilot", "closed"]


@dataclass(frozen=True)
class SessionEvent:
    """One step or state change of a session.

    ``kind``: ``step`` (the env stepped), ``reset`` (a new episode), ``recording`` (the
    recording state changed, or a store refused the steps), ``stored`` (a finished episode
    stopped the recording and was stored), ``autopilot`` (who drives changed), ``closed``.
    """

    kind: EventKind
    state: dict[str, Any]  # `Session.state()` after the change
    source: str | None = None  # step: the source of the input applied
    t: float | None = None  # step: the client's time of that input, when it sent one
    detail: str = ""  # a line for a person; never parsed
    autopilot: dict[str, Any] | None = None  # autopilot: `Session.autopilot_state()`
    restarted: bool = False  # the env went back to a scene's start: redraw the parts


Listener = Callable[[SessionEvent], None]


class Listeners:
    """The observers of one session; a broken one is logged, never stops the caller."""

    def __init__(self, session_id: str) -> None:
        self._session_id = session_id
        self._lock = threading.Lock()
        self._listeners: list[Listener] = []

    def add(self, listener: Listener) -> Callable[[], None]:
        """Subscribe; returns the unsubscribe."""
        with self._lock:
            self._listeners.append(listener)

        def remove() -> None:
            with self._lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return remove

    def notify(self, event: SessionEvent) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for listener in listeners:
            try:
                listener(event)
            except Exception:  # one broken observer must not stop the loop
                log.exception("session %s: listener failed", self._session_id)

    def clear(self) -> None:
        with self._lock:
            self._listeners.clear()
