"""The fault queue: failed grasps waiting for clearance demonstrations.

Lifecycle ``open -> claimed -> resolved | discarded`` (a released or expired claim goes back to
``open``). A claim is one UPDATE inside a ``BEGIN IMMEDIATE`` transaction, so across threads and
processes exactly one operator wins; the winner gets a token and a lease that must be renewed,
or the fault reopens for the next operator. A fault resolves itself once ``required_demos`` of
its attached demos are accepted. Each claim is logged so the human effort spent per fault can be
weighed against the demos it produced.
"""

from __future__ import annotations

import json
import secrets
import sqlite3
import uuid
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from demos_store import fault_holds
from demos_store.episode import ID_RE
from demos_store.errors import ClaimError, InvalidTransitionError, NotFoundError

if TYPE_CHECKING:
    from demos_store.store import DemoStore

FAULT_STATUSES = ("open", "claimed", "resolved", "discarded")
DEFAULT_LEASE_S = 300.0
_COUNTS = (
    "(SELECT COUNT(*) FROM fault_demos d WHERE d.fault_id = f.id), "
    "(SELECT COUNT(*) FROM fault_demos d JOIN episodes e ON e.id = d.episode_id "
    "WHERE d.fault_id = f.id AND e.status = 'accepted')"
)
_FIELDS = (
    "id, status, scene_id, policy_version, rollout_episode_id, required_demos, created_at, "
    "updated_at, claimed_by, lease_expires, resolved_at, discard_reason, meta"
)
_SELECT = (
    f"SELECT {', '.join('f.' + c.strip() for c in _FIELDS.split(','))}, {_COUNTS} FROM faults f"
)


@dataclass(frozen=True)
class Fault:
    """One queued fault with its demo counts."""

    id: str
    status: str
    scene_id: str | None
    policy_version: str | None
    rollout_episode_id: str | None
    required_demos: int
    created_at: float
    updated_at: float
    claimed_by: str | None
    lease_expires: float | None
    resolved_at: float | None
    discard_reason: str | None
    meta: dict[str, Any]
    demos_attached: int
    demos_accepted: int

    @classmethod
    def from_row(cls, row: tuple) -> Fault:
        values = list(row)
        values[12] = json.loads(values[12])
        return cls(*values)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Claim:
    """Proof of holding a fault: pass the token to renew, release or discard."""

    fault_id: str
    operator: str
    token: str
    expires_at: float
    taken_from: str | None = None  # a take-over: the holder before


def link_episode(
    conn: sqlite3.Connection, episode_id: str, fault_id: str | None, mode: str, now: float
) -> None:
    """Attach a freshly stored demo to the fault named in its metadata, if we know the fault."""
    if fault_id is None or mode == "rollout":
        return
    if conn.execute("SELECT 1 FROM faults WHERE id = ?", (fault_id,)).fetchone() is None:
        return
    conn.execute("INSERT OR IGNORE INTO fault_demos VALUES (?, ?, ?)", (fault_id, episode_id, now))
    _maybe_resolve(conn, fault_id, now)


def resolve_for_episode(conn: sqlite3.Connection, episode_id: str, now: float) -> None:
    """After a review: resolve every fault this episode completes."""
    rows = conn.execute("SELECT fault_id FROM fault_demos WHERE episode_id = ?", (episode_id,))
    for (fault_id,) in rows.fetchall():
        _maybe_resolve(conn, fault_id, now)


def _maybe_resolve(conn: sqlite3.Connection, fault_id: str, now: float) -> None:
    row = conn.execute(
        f"SELECT f.status, f.required_demos, f.claim_token, {_COUNTS} FROM faults f WHERE f.id = ?",
        (fault_id,),
    ).fetchone()
    if row is None or row[0] not in ("open", "claimed") or row[4] < row[1]:
        return
    if row[2]:
        _end_claim(conn, row[2], now, "resolved")
    conn.execute(
        "UPDATE faults SET status='resolved', resolved_at=?, updated_at=?, claim_token=NULL, "
        "lease_expires=NULL WHERE id=?",
        (now, now, fault_id),
    )


def _end_claim(conn: sqlite3.Connection, token: str, end: float | None, outcome: str) -> None:
    conn.execute(
        "UPDATE fault_claims SET ended_at = COALESCE(?, last_seen), outcome = ? "
        "WHERE token = ? AND ended_at IS NULL",
        (end, outcome, token),
    )


class FaultQueue:
    """Fault operations on a DemoStore (``store.faults``); every write is one transaction."""

    def __init__(self, store: DemoStore) -> None:
        self._store = store

    def _expire(self, conn: sqlite3.Connection, now: float) -> None:
        expired = conn.execute(
            "SELECT claim_token FROM faults WHERE status = 'claimed' AND lease_expires <= ?", (now,)
        ).fetchall()
        for (token,) in expired:
            _end_claim(conn, token, None, "expired")
        conn.execute(
            "UPDATE faults SET status='open', claimed_by=NULL, claim_token=NULL, "
            "lease_expires=NULL, updated_at=? WHERE status='claimed' AND lease_expires <= ?",
            (now, now),
        )

    def _row(self, conn: sqlite3.Connection, fault_id: str) -> Fault:
        row = conn.execute(f"{_SELECT} WHERE f.id = ?", (fault_id,)).fetchone()
        if row is None:
            raise NotFoundError(f"no fault {fault_id!r} in {self._store.path}")
        return Fault.from_row(row)

    def report(
        self,
        *,
        scene_id: str | None = None,
        policy_version: str | None = None,
        rollout_episode_id: str | None = None,
        required_demos: int = 10,
        fault_id: str | None = None,
        meta: dict[str, Any] | None = None,
    ) -> Fault:
        """Queue a failed grasp; the scene and rollout episode must already be stored."""
        fault_id = fault_id or uuid.uuid4().hex
        if not ID_RE.match(fault_id):
            raise ValueError(f"fault id {fault_id!r} is not valid (1-128 of A-Z a-z 0-9 _ -)")
        if isinstance(required_demos, bool) or not isinstance(required_demos, int):
            raise ValueError("required_demos must be an integer")
        if required_demos < 1:
            raise ValueError("required_demos must be at least 1")
        if scene_id is not None and not self._store.has_scene(scene_id):
            raise NotFoundError(f"fault refers to scene {scene_id!r}, which is not stored")
        if rollout_episode_id is not None and not self._store.has(rollout_episode_id):
            raise NotFoundError(f"fault refers to episode {rollout_episode_id!r}, not stored")
        meta_json = json.dumps(meta or {}, allow_nan=False)
        with self._store._tx() as conn:
            if conn.execute("SELECT 1 FROM faults WHERE id = ?", (fault_id,)).fetchone():
                raise InvalidTransitionError(f"fault {fault_id} was reported already")
            now = self._store.clock()
            conn.execute(
                "INSERT INTO faults VALUES (?, 'open', ?, ?, ?, ?, ?, ?, NULL, NULL, NULL, NULL, "
                "NULL, NULL, ?)",
                (fault_id, scene_id, policy_version, rollout_episode_id, required_demos, now, now,
                 meta_json),
            )  # fmt: skip
            demos = conn.execute("SELECT id, mode FROM episodes WHERE fault_id = ?", (fault_id,))
            for episode_id, mode in demos.fetchall():
                link_episode(conn, episode_id, fault_id, mode, now)
            return self._row(conn, fault_id)

    def get(self, fault_id: str) -> Fault:
        with self._store._tx() as conn:
            self._expire(conn, self._store.clock())
            return self._row(conn, fault_id)

    def list(
        self, status: str | None = None, *, newest_first: bool = False, limit: int | None = None
    ) -> list[Fault]:
        """Faults by status, oldest first (the queue order operators work in)."""
        if status is not None and status not in FAULT_STATUSES:
            raise ValueError(f"status {status!r} is not one of {list(FAULT_STATUSES)}")
        with self._store._tx() as conn:
            self._expire(conn, self._store.clock())
            order = "DESC" if newest_first else "ASC"
            rows = conn.execute(
                f"{_SELECT} WHERE (? IS NULL OR f.status = ?) "
                f"ORDER BY f.created_at {order}, f.id {order} LIMIT ?",
                (status, status, -1 if limit is None else limit),
            ).fetchall()
        return [Fault.from_row(r) for r in rows]

    def claim(self, fault_id: str, operator: str, *, lease_s: float = DEFAULT_LEASE_S) -> Claim:
        """Take a fault for ``lease_s`` seconds; ClaimError if someone else holds it."""
        _check_claimant(operator, lease_s, "a claim")
        with self._store._tx() as conn:
            now = self._store.clock()
            self._expire(conn, now)
            fault = self._row(conn, fault_id)
            if fault.status == "claimed":
                left = (fault.lease_expires or now) - now
                raise ClaimError(
                    f"fault {fault_id} is claimed by {fault.claimed_by} ({left:.0f} s left)"
                )
            if fault.status != "open":
                raise InvalidTransitionError(
                    f"fault {fault_id} is {fault.status}: nothing to claim"
                )
            token = secrets.token_hex(16)
            cur = conn.execute(
                "UPDATE faults SET status='claimed', claimed_by=?, claim_token=?, claimed_at=?, "
                "lease_expires=?, updated_at=? WHERE id=? AND status='open'",
                (operator, token, now, now + lease_s, now, fault_id),
            )
            if cur.rowcount != 1:  # cannot happen under the write lock; kept as a guard
                raise ClaimError(f"fault {fault_id} was claimed concurrently")
            conn.execute(
                "INSERT INTO fault_claims VALUES (?, ?, ?, ?, ?, NULL, NULL)",
                (fault_id, operator, token, now, now),
            )
        return Claim(fault_id, operator, token, now + lease_s)

    def claim_next(self, operator: str, *, lease_s: float = DEFAULT_LEASE_S) -> Claim | None:
        """Claim the oldest open fault, or None when the queue is empty."""
        for fault in self.list("open"):
            try:
                return self.claim(fault.id, operator, lease_s=lease_s)
            except (ClaimError, InvalidTransitionError):
                continue
        return None

    def _held(self, conn: sqlite3.Connection, token: str, now: float) -> Fault:
        self._expire(conn, now)
        row = conn.execute("SELECT id FROM faults WHERE claim_token = ?", (token,)).fetchone()
        if row is None:
            raise ClaimError("this claim is no longer held (lease expired, released or resolved)")
        return self._row(conn, row[0])

    def renew(self, token: str, *, lease_s: float = DEFAULT_LEASE_S) -> Claim:
        """Extend a held lease (the operator's client calls this as a heartbeat)."""
        with self._store._tx() as conn:
            now = self._store.clock()
            fault = self._held(conn, token, now)
            conn.execute("UPDATE faults SET lease_expires=? WHERE id=?", (now + lease_s, fault.id))
            conn.execute("UPDATE fault_claims SET last_seen=? WHERE token=?", (now, token))
        return Claim(fault.id, fault.claimed_by or "", token, now + lease_s)

    def release(self, token: str) -> Fault:
        """Give a claimed fault back to the queue."""
        with self._store._tx() as conn:
            now = self._store.clock()
            fault = self._held(conn, token, now)
            _end_claim(conn, token, now, "released")
            conn.execute(
                "UPDATE faults SET status='open', claimed_by=NULL, claim_token=NULL, "
                "lease_expires=NULL, updated_at=? WHERE id=?",
                (now, fault.id),
            )
            return self._row(conn, fault.id)

    def attach(self, fault_id: str, episode_id: str) -> Fault:
        """Count an episode as a clearance demo of this fault."""
        with self._store._tx() as conn:
            now = self._store.clock()
            fault = self._row(conn, fault_id)
            if fault.status == "discarded":
                raise InvalidTransitionError(f"fault {fault_id} is discarded: attach elsewhere")
            if (
                conn.execute("SELECT 1 FROM episodes WHERE id = ?", (episode_id,)).fetchone()
                is None
            ):
                raise NotFoundError(f"no episode {episode_id!r} in {self._store.path}")
            conn.execute(
                "INSERT OR IGNORE INTO fault_demos VALUES (?, ?, ?)", (fault_id, episode_id, now)
            )
            _maybe_resolve(conn, fault_id, now)
            return self._row(conn, fault_id)

    def take_over(self, fault_id: str, operator: str, *, lease_s: float = DEFAULT_LEASE_S) -> Claim:
        """Take a fault someone else holds (explicitly; an open one is simply claimed).

        The old claim ends as ``taken_over`` (`taken_over_by` tells its holder who has it now);
        the returned claim names the previous holder in ``taken_from``.
        """
        _check_claimant(operator, lease_s, "a take-over")
        with self._store._tx() as conn:
            now = self._store.clock()
            self._expire(conn, now)
            fault = self._row(conn, fault_id)
            if fault.status == "open":
                pass  # claimed below, outside this transaction
            elif fault.status != "claimed":
                raise InvalidTransitionError(
                    f"fault {fault_id} is {fault.status}: nothing to take over"
                )
            else:
                token, previous = fault_holds.take_over(conn, fault_id, operator, now, lease_s)
                return Claim(fault_id, operator, token, now + lease_s, taken_from=previous)
        return self.claim(fault_id, operator, lease_s=lease_s)

    def taken_over_by(self, token: str) -> str | None:
        """Who took over the fault this claim held (None: not taken over, or held still)."""
        with self._store._tx() as conn:
            return fault_holds.taken_over_by(conn, token)

    def check_review(self, episode_id: str, reviewer: str, what: str = "review") -> None:
        """ClaimError (409) if the demo counts for a fault someone other than `reviewer` holds."""
        with self._store._tx() as conn:
            self._expire(conn, self._store.clock())
            fault_holds.check_review(conn, episode_id, reviewer, what)

    def discard(
        self, fault_id: str, reason: str, *, by: str | None = None, token: str | None = None
    ) -> Fault:
        """Drop a fault that is not worth demos (say why: it is kept for reporting).

        A claimed fault is its holder's: pass the holder's ``token`` or name (``by``), or get a
        ClaimError naming the holder. Neither given is an administrative discard (the CLI).
        """
        if not reason or not reason.strip():
            raise InvalidTransitionError("discarding a fault needs a reason")
        with self._store._tx() as conn:
            now = self._store.clock()
            self._expire(conn, now)
            fault = self._row(conn, fault_id)
            if fault.status not in ("open", "claimed"):
                raise InvalidTransitionError(f"fault {fault_id} is {fault.status}: cannot discard")
            fault_holds.check_holder(conn, fault_id, by=by, token=token, what="discard it")
            row = conn.execute("SELECT claim_token FROM faults WHERE id=?", (fault_id,))
            held = row.fetchone()[0]
            if held:
                _end_claim(conn, held, now, "discarded")
            conn.execute(
                "UPDATE faults SET status='discarded', discard_reason=?, claim_token=NULL, "
                "lease_expires=NULL, updated_at=? WHERE id=?",
                (reason, now, fault_id),
            )
            return self._row(conn, fault_id)

    def effort(self, fault_id: str | None = None) -> dict[str, Any]:
        """Operator time spent vs demos produced, for one fault or all of them."""
        conn = self._store._conn()
        where, params = ("WHERE fault_id = ?", [fault_id]) if fault_id else ("", [])
        if fault_id is not None:
            self.get(fault_id)
        claims = conn.execute(
            "SELECT operator, COALESCE(ended_at, last_seen) - started_at "
            f"FROM fault_claims {where}",
            params,
        ).fetchall()
        demos = conn.execute(
            "SELECT e.status, e.duration FROM fault_demos d JOIN episodes e ON e.id = d.episode_id "
            + where.replace("fault_id", "d.fault_id"),
            params,
        ).fetchall()
        claim_s = sum(max(0.0, s) for _, s in claims)
        accepted = sum(1 for status, _ in demos if status == "accepted")
        per_operator: dict[str, float] = {}
        for operator, seconds in claims:
            per_operator[operator] = per_operator.get(operator, 0.0) + max(0.0, seconds)
        return {
            "fault_id": fault_id,
            "claims": len(claims),
            "claim_seconds": claim_s,
            "demo_seconds": sum(d for _, d in demos),
            "demos_attached": len(demos),
            "demos_accepted": accepted,
            "accepted_per_hour": accepted / (claim_s / 3600.0) if claim_s > 0 else None,
            "operator_seconds": per_operator,
        }


def _check_claimant(operator: str, lease_s: float, what: str) -> None:
    """What a claim and a take-over both refuse before touching the store."""
    if not operator or not operator.strip():
        raise ClaimError(f"{what} needs an operator name")
    if lease_s <= 0:
        raise ValueError("lease_s must be positive")
