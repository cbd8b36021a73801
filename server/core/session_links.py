"""A session's two links to the outside: the fault claim it keeps alive and the robot hand-off.

Neither may stop the control loop: a lost claim is forgotten, a failed publish is logged.
"""

from __future__ import annotations

import contextlib
import logging
import time

from demos_store import ClaimError, DemoStore
from server.core.errors import Conflict
from server.core.takeover import POLICY_SOURCE

log = logging.getLogger("avstudio.session")
LEASE_S = 300.0


def taken_over_message(fault_id: str | None, by: str) -> str:
    """What the previous holder's tabs are told."""
    return (
        f"fault {fault_id} taken over by {by}: recordings here no longer count for it, "
        "and an accept is refused"
    )


class ClaimLease:
    """An AV session's claim on its fault: renewed while the loop idles, released at close.

    A take-over (`demos_store.fault_holds`) ends the claim: the store says who took it
    (`sync`), or the studio tells the session at once (`lose`). From then on the session's
    demos no longer count for the fault and an accept is refused (`check_accept`).
    """

    def __init__(self, store: DemoStore, token: str | None, fault_id: str | None = None) -> None:
        self.store = store
        self.token = token
        self.fault_id = fault_id
        self.lost: str | None = None  # why the fault is no longer this session's (a sentence)
        self.taken_over_by: str | None = None
        self._renewed = time.monotonic()

    def heartbeat(self) -> None:
        """Renew the claim when a third of its lease has passed."""
        if self.token is None or time.monotonic() - self._renewed < LEASE_S / 3:
            return
        self._renewed = time.monotonic()
        try:
            self.store.faults.renew(self.token, lease_s=LEASE_S)
        except ClaimError:
            self.sync()
            self.token = None  # resolved or lost: nothing to renew

    def lose(self, detail: str, taken_over_by: str | None = None) -> bool:
        """The fault was taken over or discarded; False if this was known already."""
        if self.lost is not None:
            return False
        self.lost, self.taken_over_by, self.token = detail, taken_over_by, None
        return True

    def sync(self) -> bool:
        """Ask the store whether the claim was taken over (maybe by another process); True
        when that is news."""
        if self.lost is not None or self.token is None:
            return False
        try:
            by = self.store.faults.taken_over_by(self.token)
        except Exception:  # a store hiccup must not stop the session: ask again next time
            log.exception("could not ask the store about claim of fault %s", self.fault_id)
            return False
        return by is not None and self.lose(taken_over_message(self.fault_id, by), by)

    def check_accept(self) -> None:
        """Conflict (409) after a take-over: the demo would count for a fault someone else has."""
        if self.taken_over_by is not None:
            raise Conflict(
                f"fault {self.fault_id} taken over by {self.taken_over_by}: this session's demos "
                "no longer count for it (discard the recording, or ask them to review it)"
            )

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
