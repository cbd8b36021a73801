"""Team safety in the studio: take-over and discard of a fault, and who may review its demos.

The store decides (`demos_store.fault_holds`: a claimed fault is its holder's, a take-over is
explicit); the studio then tells the live sessions that lost the fault (`Session.fault_lost`):
their tabs show why, their later recordings no longer count for it, and after a take-over
their accept answers 409 "fault ... taken over by ...".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from demos_store import Claim, Fault
from server.core.session_links import taken_over_message

if TYPE_CHECKING:
    from server.core.session import Session
    from server.core.studio import Studio


def _sessions_of(studio: Studio, fault_id: str, keep_token: str | None = None) -> list[Session]:
    return [
        s
        for s in list(studio.sessions.values())
        if s.fault_id == fault_id and (keep_token is None or s.claim_token != keep_token)
    ]


def take_over_fault(studio: Studio, fault_id: str, operator: str) -> Claim:
    """Take the fault for ``operator``; the previous holder's sessions are told at once."""
    claim = studio.store.faults.take_over(fault_id, operator)
    if claim.taken_from is not None:
        detail = taken_over_message(fault_id, operator)
        for session in _sessions_of(studio, fault_id, keep_token=claim.token):
            session.fault_lost(detail, taken_over_by=operator)
    return claim


def discard_fault(
    studio: Studio, fault_id: str, reason: str, *, by: str, token: str | None
) -> Fault:
    """Discard as the holder (or an open fault as anyone); the fault's sessions are told."""
    fault = studio.store.faults.discard(fault_id, reason, by=by, token=token)
    detail = f"fault {fault_id} was discarded ({reason}): recordings here no longer count for it"
    for session in _sessions_of(studio, fault_id):
        session.fault_lost(detail)
    return fault


def check_review(studio: Studio, demo_id: str, reviewer: str, verb: str) -> None:
    """409 (the store's ClaimError) if the demo counts for a fault someone else holds."""
    studio.store.faults.check_review(demo_id, reviewer, verb)
