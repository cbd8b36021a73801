"""Human effort per operator, read from the store alone (Fleet-DAgger's "human effort").

What a person spent is measured twice over, and never counted twice:

- **teleop seconds** of a demo (vr or av, never a rollout), the first of:
  ``extra.recording_s`` (the recorder's record press → last step, undone steps included;
  episodes since issue 16), else the stored ``duration`` (first → last step's wall clock:
  older episodes), else ``n_steps × extra.control_dt`` (episodes without a wall-clock span:
  one step, or imported with a constant wall time). `EpisodeEffort.timing` says which; the steps
  a policy drove (``extra.input_sources["policy"]``, the autopilot before a takeover) are not
  a person's, so the seconds are scaled by the share of steps a person gave.
- **claim seconds** of a fault: each claim from ``claimed_at`` to its end (resolved, released,
  expired, discarded; a claim still held: its last heartbeat). Claim-to-accept seconds are those
  of the claims that ended with the fault resolved, i.e. by the accept of its last demo.

An operator's **human seconds** are the teleop seconds of their demos outside faults plus, per
fault they worked on, the larger of their claim seconds and their demos' teleop seconds there
(a demo recorded inside a claim is not counted on top of the claim). A fault's share is spread
over that operator's demos of the fault by their teleop seconds: that is the human time each
demo cost (`EpisodeEffort.human_s`), which `demos_store.effort_versions` sums per policy
version. Everything here is read-only and pure over the store's rows and episode headers.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from demos_store.episode import read_meta
from demos_store.errors import StoreError

if TYPE_CHECKING:
    from demos_store.store import DemoStore

TIMINGS = ("recording", "wall_time", "steps", "untimed")
POLICY_SOURCE = "policy"  # the input source of steps an autopilot drove (server.core.takeover)


@dataclass(frozen=True)
class EpisodeEffort:
    """One demo's cost in human time."""

    id: str
    operator: str
    mode: str
    status: str
    fault_id: str | None
    n_steps: int
    teleop_s: float  # the person's driving time (see the module docstring for the fallbacks)
    timing: str  # which of TIMINGS measured it
    human_s: float  # teleop_s, or its share of the operator's time on its fault
    created_at: float


@dataclass(frozen=True)
class OperatorEffort:
    """One operator's demos, time and faults."""

    operator: str
    demos_recorded: int
    demos_accepted: int
    demos_rejected: int
    demos_pending: int
    teleop_s: float
    fault_claims: int
    claim_s: float
    claim_to_accept_s: float
    faults_cleared: int
    human_s: float
    accepted_per_hour: float | None  # accepted demos per human hour; None without time
    timing: dict[str, int] = field(default_factory=dict)  # demos per TIMINGS entry
    first_at: float | None = None
    last_at: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class _Claim:
    fault_id: str
    operator: str
    seconds: float
    resolved: bool


def _seconds(value: Any) -> float | None:
    """A non-negative number of seconds from an episode's extra, else None."""
    if isinstance(value, int | float) and not isinstance(value, bool) and value >= 0:
        return float(value)
    return None


def _teleop_seconds(row: dict[str, Any], meta: dict[str, Any] | None) -> tuple[float, str]:
    extra = (meta or {}).get("extra") or {}
    recording, dt = _seconds(extra.get("recording_s")), _seconds(extra.get("control_dt"))
    if recording is not None:
        seconds, timing = recording, "recording"
    elif row["duration"] > 0:
        seconds, timing = float(row["duration"]), "wall_time"
    elif dt:
        seconds, timing = row["n_steps"] * dt, "steps"
    else:
        seconds, timing = 0.0, "untimed"
    sources = extra.get("input_sources")
    if isinstance(sources, dict) and sources:
        counts = [v for v in sources.values() if isinstance(v, int) and v >= 0]
        total, robot = sum(counts), sources.get(POLICY_SOURCE, 0)
        if total > 0 and isinstance(robot, int):
            seconds *= (total - robot) / total
    return seconds, timing


def _demo_rows(store: DemoStore) -> list[dict[str, Any]]:
    """Every demo (vr/av) with its first fault (its own, else the first it was attached to)."""
    rows = store._conn().execute(
        "SELECT e.id, e.operator, e.mode, e.status, e.n_steps, e.duration, e.created_at, e.blob, "
        "COALESCE(e.fault_id, (SELECT d.fault_id FROM fault_demos d WHERE d.episode_id = e.id "
        "ORDER BY d.attached_at, d.fault_id LIMIT 1)) "
        "FROM episodes e WHERE e.mode != 'rollout' ORDER BY e.created_at, e.id"
    )
    keys = ("id", "operator", "mode", "status", "n_steps", "duration", "created_at", "blob")
    return [dict(zip((*keys, "fault_id"), r, strict=True)) for r in rows.fetchall()]


def _claims(store: DemoStore) -> list[_Claim]:
    rows = store._conn().execute(
        "SELECT fault_id, operator, COALESCE(ended_at, last_seen) - started_at, outcome "
        "FROM fault_claims ORDER BY started_at"
    )
    return [_Claim(f, o, max(0.0, float(s)), out == "resolved") for f, o, s, out in rows]


def episode_efforts(store: DemoStore) -> list[EpisodeEffort]:
    """Every demo's teleop and human seconds, oldest first."""
    rows = _demo_rows(store)
    teleop: dict[str, tuple[float, str]] = {}
    for row in rows:
        try:
            meta: dict[str, Any] | None = read_meta(store.episodes_dir / row["blob"])
        except (OSError, StoreError):  # a damaged or missing blob: time it from its row
            meta = None
        teleop[row["id"]] = _teleop_seconds(row, meta)
    claim_s: dict[tuple[str, str], float] = defaultdict(float)
    for claim in _claims(store):
        claim_s[(claim.operator, claim.fault_id)] += claim.seconds
    group_teleop: dict[tuple[str, str], float] = defaultdict(float)
    group_count: dict[tuple[str, str], int] = defaultdict(int)
    for row in rows:
        if row["fault_id"] is not None:
            key = (row["operator"], row["fault_id"])
            group_teleop[key] += teleop[row["id"]][0]
            group_count[key] += 1
    out = []
    for row in rows:
        seconds, timing = teleop[row["id"]]
        human = seconds
        if row["fault_id"] is not None:
            key = (row["operator"], row["fault_id"])
            total = max(claim_s.get(key, 0.0), group_teleop[key])
            share = seconds / group_teleop[key] if group_teleop[key] > 0 else 1 / group_count[key]
            human = total * share
        out.append(
            EpisodeEffort(
                id=row["id"],
                operator=row["operator"],
                mode=row["mode"],
                status=row["status"],
                fault_id=row["fault_id"],
                n_steps=int(row["n_steps"]),
                teleop_s=seconds,
                timing=timing,
                human_s=human,
                created_at=float(row["created_at"]),
            )
        )
    return out


def operator_efforts(
    store: DemoStore, episodes: list[EpisodeEffort] | None = None
) -> list[OperatorEffort]:
    """One row per operator who recorded a demo or claimed a fault, most human time first."""
    episodes = episode_efforts(store) if episodes is None else episodes
    claims = _claims(store)
    resolved = {
        f for (f,) in store._conn().execute("SELECT id FROM faults WHERE status = 'resolved'")
    }
    names = sorted({e.operator for e in episodes} | {c.operator for c in claims})
    rows = []
    for name in names:
        mine = [e for e in episodes if e.operator == name]
        my_claims = [c for c in claims if c.operator == name]
        accepted = sum(e.status == "accepted" for e in mine)
        cleared = {c.fault_id for c in my_claims if c.resolved} | {
            e.fault_id for e in mine if e.status == "accepted" and e.fault_id in resolved
        }
        claimed_s: dict[str, float] = defaultdict(float)
        for c in my_claims:
            claimed_s[c.fault_id] += c.seconds
        demo_faults = {e.fault_id for e in mine if e.fault_id is not None}
        human = sum(e.human_s for e in mine) + sum(
            s
            for f, s in claimed_s.items()
            if f not in demo_faults  # claims without a demo
        )
        timing = {t: n for t in TIMINGS if (n := sum(e.timing == t for e in mine))}
        rows.append(
            OperatorEffort(
                operator=name,
                demos_recorded=len(mine),
                demos_accepted=accepted,
                demos_rejected=sum(e.status == "rejected" for e in mine),
                demos_pending=sum(e.status == "pending" for e in mine),
                teleop_s=sum(e.teleop_s for e in mine),
                fault_claims=len(my_claims),
                claim_s=sum(c.seconds for c in my_claims),
                claim_to_accept_s=sum(c.seconds for c in my_claims if c.resolved),
                faults_cleared=len(cleared),
                human_s=human,
                accepted_per_hour=accepted / (human / 3600.0) if human > 0 else None,
                timing=timing,
                first_at=min((e.created_at for e in mine), default=None),
                last_at=max((e.created_at for e in mine), default=None),
            )
        )
    return sorted(rows, key=lambda r: (-r.human_s, r.operator))
