"""Training jobs requested through ``POST /api/train``: one JSON file each under the data dir.

The studio only queues a job (status ``queued``) and, when it has a Zenoh session, puts it on
``{prefix}/train/jobs/{id}``; the trainer service picks jobs up and reports progress, which it
(or the studio on its behalf) writes back with :meth:`JobStore.update`. Files are replaced
atomically, so a reader never sees half a job.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from server.errors import NotFound

JOB_STATUSES = ("queued", "running", "done", "failed", "cancelled")


class JobStore:
    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()

    def _path(self, job_id: str) -> Path:
        return self.root / f"{job_id}.json"

    def create(self, method: str, steps: int | None, seed: int | None) -> dict[str, Any]:
        job = {
            "job_id": uuid.uuid4().hex,
            "status": "queued",
            "method": method,
            "steps": steps,
            "seed": seed,
            "created_at": time.time(),
            "progress": {},
        }
        self._write(job)
        return job

    def get(self, job_id: str) -> dict[str, Any]:
        path = self._path(job_id)
        if "/" in job_id or not path.is_file():
            raise NotFound(f"no training job {job_id!r}")
        return json.loads(path.read_text())

    def list(self) -> list[dict[str, Any]]:
        jobs = [json.loads(p.read_text()) for p in self.root.glob("*.json")]
        return sorted(jobs, key=lambda j: j.get("created_at", 0))

    def update(
        self, job_id: str, *, status: str | None = None, progress: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        if status is not None and status not in JOB_STATUSES:
            raise ValueError(f"job status {status!r} is not one of {list(JOB_STATUSES)}")
        with self._lock:
            job = self.get(job_id)
            if status is not None:
                job["status"] = status
            if progress:
                job["progress"] = {**job.get("progress", {}), **progress}
            self._write(job)
        return job

    def _write(self, job: dict[str, Any]) -> None:
        fd, tmp = tempfile.mkstemp(dir=self.root, prefix=".job-", suffix=".tmp")
        with os.fdopen(fd, "w") as handle:
            json.dump(job, handle)
        os.replace(tmp, self._path(job["job_id"]))
