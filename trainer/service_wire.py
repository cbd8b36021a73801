"""The trainer service's key space and messages, shared by the service and its clients.

Keys (``{p}`` is the prefix, default ``avstudio``):

* ``{p}/train/jobs/{id}``: a job (JSON `JobSpec`). Put it, or get with the job as payload:
  the reply is its first status, or an error reply that says why it was refused.
* ``{p}/train/cancel/{id}``: get (no payload) to cancel a queued or running job: the reply is
  its ``cancelled`` status, or an error reply ``{"error", "code": "unknown"|"ended",
  "status"}`` (no such job / it has ended already; ``status``: its status, for ``ended``).
* ``{p}/train/progress/{id}``: a job's status (JSON, below), put on every change; also a
  queryable: the latest status of one job, or of all with ``*``.
* ``{p}/policy/{version}``: a policy bundle (`PolicyRegistry.bundle`) with its meta.json as
  the attachment, put when trained; also a queryable: ``?newest=N`` (default 1) or one version.
* ``{p}/@train/service``: liveliness token of a running service; clients re-query when it
  appears.

Status message: ``{"job_id", "status": queued|running|done|failed|cancelled, "method", "step",
"total", "mean_reward", "success", "eta_s", "fps", "attempt", "policy_version", "error",
"message", "created_at", "updated_at"}`` (numbers may be null before the first rollout).
"""

from __future__ import annotations

import json
from typing import Any

import zenoh

from trainer.errors import TrainerError

POLICY_ENCODING = zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema("avstudio-policy-bundle")
JSON = zenoh.Encoding.APPLICATION_JSON
CANCEL_UNKNOWN, CANCEL_ENDED = "unknown", "ended"  # codes of a refused cancel's error reply


class CancelRefused(TrainerError):
    """A cancel that cannot be done: `code` is CANCEL_UNKNOWN or CANCEL_ENDED (`row`: the job)."""

    def __init__(self, code: str, message: str, row: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.code, self.row = code, row


def job_key(prefix: str, job_id: str) -> str:
    return f"{prefix}/train/jobs/{job_id}"


def cancel_key(prefix: str, job_id: str) -> str:
    return f"{prefix}/train/cancel/{job_id}"


def progress_key(prefix: str, job_id: str) -> str:
    return f"{prefix}/train/progress/{job_id}"


def policy_key(prefix: str, version: str) -> str:
    return f"{prefix}/policy/{version}"


def service_token(prefix: str) -> str:
    return f"{prefix}/@train/service"


def status_message(row: dict[str, Any]) -> dict[str, Any]:
    """The public status of a `JobQueue` row."""
    progress = row.get("progress") or {}
    spec = row["spec"] if isinstance(row.get("spec"), dict) else {}
    return {
        "job_id": row["id"],
        "status": row["status"],
        "method": spec.get("method"),
        "step": progress.get("step", 0),
        "total": progress.get("total", spec.get("steps")),
        "mean_reward": progress.get("mean_reward"),
        "success": progress.get("success"),
        "eta_s": progress.get("eta_s"),
        "fps": progress.get("fps"),
        "attempt": row.get("attempts", 0),
        "policy_version": row.get("policy_version"),
        "error": row.get("error"),
        "message": row.get("message"),
        "created_at": row.get("created_at"),
        "updated_at": row.get("updated_at"),
    }


def dumps(message: Any) -> bytes:
    return json.dumps(message, allow_nan=False, default=str).encode()


def loads(payload: Any) -> Any:
    """JSON of a Zenoh payload (`ZBytes` or bytes); None if it is not JSON."""
    if payload is None:
        return None
    raw = payload.to_bytes() if hasattr(payload, "to_bytes") else bytes(payload)
    try:
        return json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return None
