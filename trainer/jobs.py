"""Training jobs: what a job asks for (`JobSpec`) and where its state lives (`JobQueue`).

A job names a method config (`rl`, `rl_il`, `ref`, `rlpd`, ...: a YAML file of the service's
configs folder, `trainer.methods`) and may change its length, seed, any config key
(`overrides`, dotted keys as in `TrainerConfig.with_overrides`) and the demo selection.
`resolve_config` turns it into the exact `TrainerConfig` the worker will run, so a bad job is
refused before it is queued.

`JobQueue` is one SQLite file (WAL) in the service's data folder; a job's row is written before
its status is published, so a crash can leave a job `running` but never lose it. Statuses:

    queued → running → done | failed        (running → queued again when resumed after a crash)
    queued | running → cancelled            (asked on {prefix}/train/cancel/{id}; final, never
                                             resumed)
"""

from __future__ import annotations

import contextlib
import json
import re
import sqlite3
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from trainer.config import ConfigError, DemoSelection, TrainerConfig, load_config
from trainer.errors import TrainerError
from trainer.methods import METHOD_RE, unknown_method_message

JOB_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
STATUSES = ("queued", "running", "done", "failed", "cancelled")
# Fields of the studio's own job record (server/jobs.py) that may ride along on a put:
# `job_id` is the id, the others are the studio's bookkeeping and are ignored here.
_STUDIO_FIELDS = ("status", "created_at", "progress")
MAX_STEPS = 1_000_000_000


class JobError(TrainerError, ValueError):
    """A job that cannot run; the message says which field and why."""


class JobSpec(BaseModel):
    """A training job as it arrives on `{prefix}/train/jobs/{id}` (JSON)."""

    model_config = ConfigDict(extra="forbid")

    id: str | None = Field(None, description="job id; default: the last chunk of the key")
    method: str = Field(
        description="config name: rl, rl_il, ref, rlpd, ... (a YAML in the configs folder)"
    )
    steps: int | None = Field(None, ge=1, le=MAX_STEPS, description="env steps (max_steps)")
    seed: int | None = Field(None, ge=0, le=2**31 - 1)
    overrides: dict[str, Any] = Field(default_factory=dict, description="dotted config keys")
    demos: list[DemoSelection] | None = Field(None, description="replaces the config's demos")
    strict_demos: bool = Field(
        True, description="every demo part filled in full (else: take what the store has)"
    )
    source: dict[str, Any] = Field(default_factory=dict, description="who asked (kept in meta)")


def new_job_id() -> str:
    return f"job-{uuid.uuid4().hex[:12]}"


def parse_job(payload: bytes | str | dict[str, Any], job_id: str | None = None) -> JobSpec:
    """Validate a job message; `JobError` names every problem."""
    try:
        data = json.loads(payload) if isinstance(payload, bytes | str) else payload
    except (ValueError, UnicodeDecodeError) as exc:
        raise JobError(f"a job must be a JSON object: {exc}") from None
    if not isinstance(data, dict):
        raise JobError("a job must be a JSON object")
    data = {k: v for k, v in data.items() if k not in _STUDIO_FIELDS}
    if "job_id" in data:
        if data.get("id", data["job_id"]) != data["job_id"]:
            raise JobError("job: id and job_id differ")
        data["id"] = data.pop("job_id")
    try:
        spec = JobSpec.model_validate(data)
    except ValidationError as exc:
        problems = [f"{'.'.join(map(str, e['loc'])) or 'job'}: {e['msg']}" for e in exc.errors()]
        raise JobError("invalid job: " + "; ".join(problems)) from None
    if job_id is not None:
        if spec.id not in (None, job_id):
            raise JobError(f"job id {spec.id!r} differs from the key's {job_id!r}")
        spec = spec.model_copy(update={"id": job_id})
    if spec.id is None:
        spec = spec.model_copy(update={"id": new_job_id()})
    if spec.id is None or not JOB_ID_RE.match(spec.id):
        raise JobError(f"invalid job id {spec.id!r}: letters, digits, '_' and '-', at most 64")
    if not METHOD_RE.match(spec.method):
        raise JobError(f"invalid method {spec.method!r}: a config name like rl, rl_il or ref")
    return spec


def resolve_config(spec: JobSpec, configs_dir: str | Path) -> TrainerConfig:
    """The config a job runs: `<configs>/<method>.yaml` with the job's changes, validated."""
    path = Path(configs_dir) / f"{spec.method}.yaml"
    unknown = unknown_method_message(spec.method, configs_dir)
    if unknown is not None or not path.is_file():
        raise JobError(unknown or f"unknown method {spec.method!r}")
    try:
        config = load_config(path, steps=spec.steps, seed=spec.seed)
        changes = dict(spec.overrides)
        if spec.demos is not None:
            changes["demos"] = [d.model_dump() for d in spec.demos]
        return config.with_overrides(**changes) if changes else config
    except ConfigError as exc:
        raise JobError(str(exc)) from None
    except (TypeError, AttributeError) as exc:  # an override that walks into a non-mapping
        raise JobError(f"invalid overrides: {exc}") from None


class JobQueue:
    """Job rows in `<data>/jobs.sqlite`; thread-safe (one connection behind a lock)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            """CREATE TABLE IF NOT EXISTS jobs (
                id TEXT PRIMARY KEY, spec TEXT NOT NULL, status TEXT NOT NULL,
                created_at REAL NOT NULL, updated_at REAL NOT NULL,
                attempts INTEGER NOT NULL DEFAULT 0, progress TEXT NOT NULL DEFAULT '{}',
                policy_version TEXT, error TEXT, message TEXT)"""
        )

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def add(self, spec: JobSpec) -> tuple[dict[str, Any], bool]:
        """Insert a queued job; (its row, True) or (the existing row, False) for a known id."""
        now = time.time()
        with self._lock:
            cur = self._db.execute(
                "INSERT OR IGNORE INTO jobs (id, spec, status, created_at, updated_at) "
                "VALUES (?, ?, 'queued', ?, ?)",
                (spec.id, spec.model_dump_json(), now, now),
            )
            return self.get(spec.id), cur.rowcount == 1  # type: ignore[arg-type, return-value]

    def add_failed(self, job_id: str, payload: Any, error: str) -> dict[str, Any]:
        """Record a refused job (so a later query still says why), unless the id is taken."""
        now = time.time()
        text = payload if isinstance(payload, str) else json.dumps(payload, default=str)
        with self._lock:
            self._db.execute(
                "INSERT OR IGNORE INTO jobs (id, spec, status, created_at, updated_at, error) "
                "VALUES (?, ?, 'failed', ?, ?, ?)",
                (job_id, text[:10_000], now, now, error),
            )
            return self.get(job_id)  # type: ignore[return-value]

    def update(self, job_id: str, **fields: Any) -> dict[str, Any] | None:
        """Change columns (`status`, `progress` (dict), `attempts`, `policy_version`, ...)."""
        if "status" in fields and fields["status"] not in STATUSES:
            raise ValueError(f"unknown job status {fields['status']!r}")
        if "progress" in fields:
            fields["progress"] = json.dumps(fields["progress"])
        fields["updated_at"] = time.time()
        columns = ", ".join(f"{k} = ?" for k in fields)
        with self._lock:
            self._db.execute(f"UPDATE jobs SET {columns} WHERE id = ?", [*fields.values(), job_id])
            return self.get(job_id)

    def get(self, job_id: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _row(row) if row is not None else None

    def list(self, status: str | None = None) -> list[dict[str, Any]]:
        query, args = "SELECT * FROM jobs", tuple[str, ...]()
        if status is not None:
            query, args = query + " WHERE status = ?", (status,)
        with self._lock:
            rows = self._db.execute(query + " ORDER BY created_at, id", args).fetchall()
        return [_row(r) for r in rows]


def _row(row: sqlite3.Row) -> dict[str, Any]:
    out = dict(row)
    out["progress"] = json.loads(out["progress"] or "{}")
    with contextlib.suppress(ValueError):
        out["spec"] = json.loads(out["spec"])
    return out
