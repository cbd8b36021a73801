"""A session's two links to the outside: the fault claim it keeps alive and the robot hand-off.

Neither may stop the control loop: a lost claim is forgotten, a failed publish is logged.
"""

from __future__ import annotations

import contextlib
import logging
import time

from demos_store import ClaimError, DemoStore
from server.core.takeover import POLICY_SOURCE

log = logging.getLogger("avstudio.session")
LEASE_S = 300.0


class ClaimLease:
    """An AV session's claim on its fault: renewed while the loop idles, released at close."""

    def __init__(self, store: DemoStore, token: str | None) -> None:
        self.store = store
        self.token = token
        self._renewed = time.monotonic()

    def heartbeat(self) -> None:
        """Renew the claim when a third of its lease has passed."""
        if self.token is None or time.monotonic() - self._renewed < LEASE_S / 3:
            return
        self._renewed = time.monotonic()
        try:
            self.store.faults.renew(self.token, lease_s=LEASE_S)
        except ClaimError:
            self.token = None  # resolved or lost: nothing to renew

    def release(self) -> None:
        if self.token is not None:
            with contextlib.suppress(ClaimError):
                self.store.faults.release(self.token)
            self.token = None


class HandOff:
    """Puts the TCP pose each step reached on the robot key (a TcpTargetPublisher, or off)."""

    def __init__(self, publisher, session_id: str) -> None:
        self.publisher = publisher  # server.core.handoff.TcpTargetPublisher or None
        self._session_id = session_id

    def step(self, env, source: str) -> None:
        if self.publisher is None:
            return
        try:
            position, rotation = env.tcp_pose()
            who = "policy" if source == POLICY_SOURCE else "operator"
            self.publisher.publish_pose_matrix(position, rotation, source=who)
        except Exception:  # the robot link must never stop the control loop
            log.exception("session %s: hand-off publish failed", self._session_id)
