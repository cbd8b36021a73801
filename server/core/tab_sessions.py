"""Sessions that live as long as a browser tab: closed once nobody has been attached for a while.

A page that opens a session for a tab (the start page's VR buttons, the queue's Claim) asks for
``close_with_tab``; every client that shows the session (a viser tab, an XR socket) attaches
while it is connected. A watched session with no client for ``grace_s`` seconds is closed by
`sweep`; before its first client ever came it waits ``first_grace_s`` (10 min at least) from
its creation, since a tab opened on a busy machine can take minutes to connect and must not
find its session gone. `sweep` closes it as
``DELETE /api/sessions/{id}`` would: a recording in progress is stored as pending, an AV
session's claim is given back. A reload, or a socket that drops and reconnects within the grace,
keeps the session. The clock is injected, so tests move time instead of sleeping.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable

from server.core.errors import NotFound

log = logging.getLogger("avstudio.sessions")
DEFAULT_GRACE_S = 60.0
FIRST_TAB_GRACE_S = 600.0  # the least a new session waits for its first tab
SWEEP_EVERY_S = 5.0


class TabSessions:
    """Who is attached to which session, and the close of watched sessions left alone."""

    def __init__(
        self,
        close: Callable[[str], None],
        *,
        grace_s: float = DEFAULT_GRACE_S,
        first_grace_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if grace_s <= 0:
            raise ValueError("grace_s must be positive")
        self._close, self.grace_s, self._clock = close, float(grace_s), clock
        self.first_grace_s = max(
            self.grace_s, FIRST_TAB_GRACE_S if first_grace_s is None else first_grace_s
        )
        self._never_attached: set[str] = set()
        self._lock = threading.Lock()
        self._clients: dict[str, int] = {}  # session id -> clients attached now
        self._alone_since: dict[str, float] = {}  # watched session id -> nobody since (clock)
        self._watched: set[str] = set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def watch(self, session_id: str) -> None:
        """Close this session once no client has been attached for the grace period."""
        with self._lock:
            self._watched.add(session_id)
            if not self._clients.get(session_id):
                self._alone_since[session_id] = self._clock()
                self._never_attached.add(session_id)

    def watched(self, session_id: str) -> bool:
        with self._lock:
            return session_id in self._watched

    def attach(self, session_id: str) -> Callable[[], None]:
        """A client shows the session; call the returned detach when it goes (once is enough)."""
        with self._lock:
            self._clients[session_id] = self._clients.get(session_id, 0) + 1
            self._alone_since.pop(session_id, None)
            self._never_attached.discard(session_id)
        done = threading.Event()

        def detach() -> None:
            if done.is_set():
                return
            done.set()
            with self._lock:
                left = self._clients.get(session_id, 0) - 1
                if left > 0:
                    self._clients[session_id] = left
                    return
                self._clients.pop(session_id, None)
                if session_id in self._watched:
                    self._alone_since[session_id] = self._clock()

        return detach

    def clients(self, session_id: str) -> int:
        """How many clients (viser tabs, XR sockets) show the session now."""
        with self._lock:
            return self._clients.get(session_id, 0)

    def forget(self, session_id: str) -> None:
        """The session is closed: stop watching it."""
        with self._lock:
            self._watched.discard(session_id)
            self._alone_since.pop(session_id, None)
            self._never_attached.discard(session_id)

    def due(self) -> list[str]:
        """The watched sessions alone for at least their grace period, longest alone first."""
        now = self._clock()
        with self._lock:
            alone = sorted(self._alone_since.items(), key=lambda item: item[1])
            first = set(self._never_attached)
        return [
            sid
            for sid, since in alone
            if now - since >= (self.first_grace_s if sid in first else self.grace_s)
        ]

    def sweep(self) -> list[str]:
        """Close every session that is due; returns their ids."""
        closed = []
        for session_id in self.due():
            self.forget(session_id)
            with contextlib.suppress(NotFound):  # closed meanwhile by someone else
                self._close(session_id)
                closed.append(session_id)
                log.info("session %s closed: no tab for %.0f s", session_id, self.grace_s)
        return closed

    def start(self, every_s: float = SWEEP_EVERY_S) -> None:
        """Sweep in a daemon thread every ``every_s`` seconds (``avstudio serve`` does)."""
        if self._thread is not None:
            return

        def run() -> None:
            while not self._stop.wait(every_s):
                try:
                    self.sweep()
                except Exception:  # the sweeper must outlive one failed close
                    log.exception("closing sessions left without a tab failed")

        self._thread = threading.Thread(target=run, name="tab-sessions", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
