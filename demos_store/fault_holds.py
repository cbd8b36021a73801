"""Team safety on the fault queue: who holds a fault, and the explicit take-over.

A claimed fault belongs to its holder. Discarding it, or reviewing the demos that count for it,
is the holder's (their claim token or their operator name); anyone else gets a `ClaimError`
that names the holder and says how to take it over. A take-over is explicit: the old claim ends
with outcome ``taken_over`` and the new holder gets a fresh token, so the previous holder's
session can ask the store (`taken_over_by`) and stop attaching demos to the fault. The store is
the one source of truth: nothing here trusts what a session remembers.

These run inside the `FaultQueue`'s write transactions (``conn`` is under ``BEGIN IMMEDIATE``).
"""

from __future__ import annotations

import secrets
import sqlite3

from demos_store.errors import ClaimError

TAKEN_OVER = "taken_over"


def holder_error(fault_id: str, holder: str | None, what: str) -> ClaimError:
    """The refusal for someone who does not hold the fault: names the holder and the way out."""
    return ClaimError(
        f"fault {fault_id} is claimed by {holder}: only {holder} may {what} "
        f"(or take it over: POST /api/faults/{fault_id}/takeover)"
    )


def check_holder(
    conn: sqlite3.Connection,
    fault_id: str,
    *,
    by: str | None,
    token: str | None,
    what: str,
) -> None:
    """Refuse (`ClaimError`) unless the fault is not claimed, or ``token``/``by`` is its holder.

    ``by`` and ``token`` both None is an administrative call (the CLI): allowed. The web
    routes always pass ``by`` (an empty string when the caller named nobody).
    """
    if by is None and token is None:
        return
    row = conn.execute(
        "SELECT status, claimed_by, claim_token FROM faults WHERE id = ?", (fault_id,)
    ).fetchone()
    if row is None or row[0] != "claimed":
        return
    _, holder, held_token = row
    if token is not None and held_token is not None and secrets.compare_digest(token, held_token):
        return
    if by is not None and by == holder:
        return
    raise holder_error(fault_id, holder, what)


def check_review(conn: sqlite3.Connection, episode_id: str, reviewer: str, what: str) -> None:
    """Refuse a review of a demo that counts for a fault someone other than ``reviewer`` holds."""
    rows = conn.execute(
        "SELECT f.id, f.claimed_by FROM fault_demos d JOIN faults f ON f.id = d.fault_id "
        "WHERE d.episode_id = ? AND f.status = 'claimed'",
        (episode_id,),
    ).fetchall()
    for fault_id, holder in rows:
        if holder != reviewer:
            raise holder_error(fault_id, holder, f"{what} its demos")


def take_over(
    conn: sqlite3.Connection, fault_id: str, operator: str, now: float, lease_s: float
) -> tuple[str, str]:
    """End the held claim as ``taken_over`` and give the fault to ``operator``.

    Returns (the new token, the previous holder). The fault must be claimed (the caller checks).
    """
    held_token, previous = conn.execute(
        "SELECT claim_token, claimed_by FROM faults WHERE id = ?", (fault_id,)
    ).fetchone()
    conn.execute(
        "UPDATE fault_claims SET ended_at = ?, outcome = ? WHERE token = ? AND ended_at IS NULL",
        (now, TAKEN_OVER, held_token),
    )
    token = secrets.token_hex(16)
    conn.execute(
        "UPDATE faults SET claimed_by=?, claim_token=?, claimed_at=?, lease_expires=?, "
        "updated_at=? WHERE id=?",
        (operator, token, now, now + lease_s, now, fault_id),
    )
    conn.execute(
        "INSERT INTO fault_claims VALUES (?, ?, ?, ?, ?, NULL, NULL)",
        (fault_id, operator, token, now, now),
    )
    return token, previous or ""


def taken_over_by(conn: sqlite3.Connection, token: str) -> str | None:
    """Who took over the fault this (old) claim held; None if it was not taken over."""
    row = conn.execute(
        "SELECT rowid, fault_id, outcome FROM fault_claims WHERE token = ?", (token,)
    ).fetchone()
    if row is None or row[2] != TAKEN_OVER:
        return None
    after = conn.execute(
        "SELECT operator FROM fault_claims WHERE fault_id = ? AND rowid > ? ORDER BY rowid LIMIT 1",
        (row[1], row[0]),
    ).fetchone()
    return after[0] if after else None
