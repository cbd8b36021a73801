"""Training jobs requested through ``POST /api/train``: one JSON record each under the data dir.

The studio writes a job's record (status ``submitting``) *before* it asks the trainer service,
so no job is ever lost silently: the service queues it (the record takes the service's first
status), refuses it (``failed`` with the service's reason) or does not answer (``failed`` with
"no trainer service ..."; a late answer from the service still brings the record back to life).

After that the trainer service owns the job's state; :meth:`JobStore.follow` keeps the records
in sync with it: every status it puts on ``{prefix}/train/progress/{id}`` (arriving on a Zenoh
thread) is queued and applied on one thread of its own, and whenever the service (re)appears
the studio asks it for the status of every job, so progress made while the studio was down is
caught up. Records are replaced atomically, so a reader never sees half a job.

While the service's liveliness token is gone (its heartbeat stopped: killed, or the bus is
down), a queued or running record reads `"service_unreachable_since": <unix time>` and a
`message` "trainer service unreachable since ..." beside the last status the service sent. A
status of a new attempt (after a resume) replaces the progress: the previous attempt's step,
ETA and rate are never shown as the current one's.

Record: ``{"job_id", "status", "method", "steps", "seed", "overrides", "demos", "selection",
"strict_demos", "created_at", "updated_at", "progress": {"step", "total", "mean_reward",
"success", "eta_s", "fps"}, "policy_version", "error", "message", "attempt"}``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from demos_store.atomic import write_atomic
from server.core.errors import Conflict, Invalid, NotFound, StudioError

log = logging.getLogger("avstudio.jobs")
JOB_STATUSES = ("submitting", "queued", "running", "done", "failed", "cancelled")
FINAL = ("done", "failed", "cancelled")
PROGRESS_KEYS = ("step", "total", "mean_reward", "success", "eta_s", "fps")
Listener = Callable[[dict[str, Any]], None]
NO_SERVICE = (
    "no trainer service is reachable on the bus: start `avstudio trainer-service` connected to "
    "this studio's Zenoh network (e.g. `avstudio trainer-service --zenoh-connect "
    "tcp/127.0.0.1:7447`, see docs/closed_loop.md) and try again"
)
NO_BUS = (
    "this studio runs without a Zenoh bus (--zenoh-listen off), so no trainer service can "
    "be reached: restart `avstudio serve` with a Zenoh endpoint"
)
SPEC_FIELDS = ("method", "steps", "seed", "overrides", "demos", "strict_demos", "source")
FIRST_SIGHT_S = 3.0  # how long a fresh studio waits for the service's token before it tells


class Unavailable(StudioError):
    """A part the request needs is not running (answered 503)."""

    status_code = 503


class JobStore:
    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        self._inbox: queue.Queue[dict[str, Any] | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self.unreachable_since: float | None = None  # set while following an absent service

    def _path(self, job_id: str) -> Path:
        return self.root / f"{job_id}.json"

    # -- records --------------------------------------------------------------------------
    def create(self, job_id: str, request: dict[str, Any]) -> dict[str, Any]:
        """The record of a job about to be submitted (status ``submitting``)."""
        now = time.time()
        job = {
            "job_id": job_id,
            "status": "submitting",
            "method": request.get("method"),
            "steps": request.get("steps"),
            "seed": request.get("seed"),
            "overrides": request.get("overrides") or {},
            "demos": request.get("demos"),
            "selection": request.get("selection"),
            "strict_demos": request.get("strict_demos", True),
            "created_at": now,
            "updated_at": now,
            "progress": {"step": 0, "total": request.get("steps")},
            "policy_version": None,
            "error": None,
            "message": None,
            "attempt": 0,
        }
        with self._lock:
            self._write(job)
        return job

    def submit(self, client, request: dict[str, Any]) -> dict[str, Any]:
        """Record a job, then hand it to the trainer service through `client`
        (a `TrainingClient`, None without a bus); returns the record as the service left it.

        Raises `Invalid` (422) when the service refuses the job, `Unavailable` (503) when no
        service answers; either way the record stays, marked failed with the reason.
        """
        # here, not at the top: the trainer's modules pull in torch (seconds to import), and
        # only a submit needs them
        from trainer.jobs import new_job_id
        from trainer.service_client import JobRejectedError, TrainerUnavailableError

        job_id = new_job_id()
        self.create(job_id, request)
        spec = {"id": job_id, **{k: request[k] for k in SPEC_FIELDS if request.get(k) is not None}}
        if client is None:
            self.fail(job_id, NO_BUS)
            raise Unavailable(NO_BUS)
        try:
            client.submit(spec)
        except JobRejectedError as exc:
            self.fail(job_id, f"refused by the trainer service: {exc}")
            raise Invalid(f"the trainer service refused the job: {exc}") from None
        except TrainerUnavailableError:
            self.fail(job_id, NO_SERVICE)
            raise Unavailable(NO_SERVICE) from None
        status = client.progress(job_id)
        if status is not None:
            self.apply(status)
        return self.get(job_id)

    def cancel(self, client, job_id: str) -> dict[str, Any]:
        """Ask the trainer service to cancel a queued or running job; returns the record, now
        ``cancelled``. `NotFound` (404) for an unknown job, `Conflict` (409) for one that has
        ended, `Unavailable` (503) when no service answers."""
        from trainer.service_client import (  # here: it pulls in torch (see submit)
            JobEndedError,
            JobNotFoundError,
            TrainerUnavailableError,
            TrainingClientError,
        )

        job = self._read(job_id)
        if job["status"] in FINAL:
            raise Conflict(f"training job {job_id} is {job['status']} already: nothing to cancel")
        if client is None:
            raise Unavailable(NO_BUS)
        try:
            status = client.cancel(job_id)
        except JobNotFoundError:
            raise NotFound(f"the trainer service has no training job {job_id!r}") from None
        except JobEndedError as exc:  # the service knew better than this record
            if exc.status is not None:
                self.apply(exc.status)
            raise Conflict(f"training job {job_id} has ended: {exc}") from None
        except TrainerUnavailableError:
            raise Unavailable(NO_SERVICE) from None
        except TrainingClientError as exc:
            raise Unavailable(f"the trainer service could not cancel the job: {exc}") from None
        self.apply(status)
        return self.get(job_id)

    def get(self, job_id: str) -> dict[str, Any]:
        return self._view(self._read(job_id))

    def _read(self, job_id: str) -> dict[str, Any]:
        path = self._path(job_id)
        if "/" in job_id or job_id.startswith(".") or not path.is_file():
            raise NotFound(f"no training job {job_id!r}")
        return json.loads(path.read_text())

    def list(self) -> list[dict[str, Any]]:
        jobs = []
        for path in self.root.glob("*.json"):
            with contextlib.suppress(OSError, ValueError):
                jobs.append(self._view(json.loads(path.read_text())))
        return sorted(jobs, key=lambda j: j.get("created_at", 0))

    def _view(self, job: dict[str, Any]) -> dict[str, Any]:
        """The record as a reader should see it: says so when its service is unreachable."""
        since = self.unreachable_since
        if since is None or job.get("status") not in ("queued", "running"):
            return job
        when = datetime.fromtimestamp(since, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        note = f"trainer service unreachable since {when}: this is the last status it sent"
        return {**job, "service_unreachable_since": since, "message": note}

    def fail(self, job_id: str, error: str) -> dict[str, Any]:
        """Mark a job failed by the studio (refused, or no service answered)."""
        with self._lock:
            job = self._read(job_id)
            job.update(status="failed", error=error, updated_at=time.time())
            self._write(job)
        self._tell(job)
        return job

    def apply(self, status: dict[str, Any]) -> dict[str, Any] | None:
        """Merge a trainer-service status message (see `trainer.service_wire`) into its record.

        The service is the authority on its jobs: its statuses replace the studio's own, in
        the order of the service's ``updated_at`` (an older status never undoes a newer one).
        A job the studio did not submit (another client's) gets a record too.
        """
        job_id = status.get("job_id")
        if not isinstance(job_id, str) or "/" in job_id or job_id.startswith("."):
            return None
        if status.get("status") not in JOB_STATUSES:
            return None
        stamp = status.get("updated_at") or 0.0
        with self._lock:
            try:
                job = self._read(job_id)
            except NotFound:
                job = {"job_id": job_id, "created_at": status.get("created_at") or time.time()}
                job |= {"steps": status.get("total"), "seed": None, "overrides": {}, "demos": None}
            if (job.get("service_updated_at") or 0.0) > stamp:
                return job
            attempt = status.get("attempt", job.get("attempt", 0))
            same_attempt = attempt == job.get("attempt", 0)
            progress = dict(job.get("progress") or {}) if same_attempt else {}
            progress |= {k: status.get(k) for k in PROGRESS_KEYS if k in status}
            job.update(
                status=status["status"],
                method=status.get("method") or job.get("method"),
                progress=progress,
                policy_version=status.get("policy_version"),
                error=status.get("error"),
                message=status.get("message"),
                attempt=attempt,
                service_updated_at=stamp,
                updated_at=time.time(),
            )
            self._write(job)
        self._tell(job)
        return job

    def _write(self, job: dict[str, Any]) -> None:
        write_atomic(self._path(job["job_id"]), json.dumps(job))

    # -- live updates ---------------------------------------------------------------------
    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """``listener(record)`` after every change (on the jobs thread); returns a remover."""
        with self._lock:
            self._listeners.append(listener)

        def remove() -> None:
            with self._lock, contextlib.suppress(ValueError):
                self._listeners.remove(listener)

        return remove

    def _tell(self, job: dict[str, Any]) -> None:
        for listener in list(self._listeners):
            try:
                listener(job)
            except Exception:
                log.exception("job listener failed")

    def follow(self, client) -> None:
        """Keep the records in sync with a `trainer.service_client.TrainingClient`."""
        client.on_status(self._inbox.put)  # a Zenoh thread: only hand the status over
        self._thread = threading.Thread(
            target=self._run, args=(client,), daemon=True, name="studio-jobs"
        )
        self._thread.start()

    def _run(self, client) -> None:
        alive, started = False, time.time()
        while True:
            try:
                status = self._inbox.get(timeout=0.5)
            except queue.Empty:
                status = {}
            if status is None:
                return
            if status:
                try:
                    self.apply(status)
                except Exception:
                    log.exception("could not apply a job status")
            now_alive = client.service_alive.is_set()
            if now_alive:
                self.unreachable_since = None
            elif alive:  # its token went: killed, or the bus is down
                self.unreachable_since = time.time()
            elif self.unreachable_since is None and time.time() - started > FIRST_SIGHT_S:
                self.unreachable_since = started  # not seen since this studio started
            if now_alive and not alive:  # the service (re)appeared: catch up on every job
                try:
                    for known in client.jobs():
                        self.apply(known)
                except Exception:
                    log.exception("could not ask the trainer service for its jobs")
            alive = now_alive

    def close(self) -> None:
        if self._thread is not None:
            self._inbox.put(None)
            self._thread.join(timeout=5)
            self._thread = None
