"""The studio's side of the trainer service: submit jobs, follow progress, receive policies.

    client = TrainingClient(session, prefix="avstudio")
    job_id = client.submit({"method": "ref", "steps": 200_000})   # JobRejectedError if refused
    client.progress(job_id)        # latest status dict (see trainer.service_wire), or None
    client.cancel(job_id)          # its `cancelled` status (JobNotFoundError, JobEndedError)
    client.follow_into(registry, public_key=trainer_public_key)   # verified, then active

`submit` asks the service with a Zenoh query (the job rides as its payload) and returns once
the service has stored the job, so a job is never put into the void: with no service running
it raises `TrainerUnavailableError` (answer 503). `progress` answers from the statuses this
client has seen on `{prefix}/train/progress/*`, asking the service when it has none (or when
`refresh=True`). `on_policy` callbacks get every policy version once: live puts, plus the
newest one the service holds whenever the service (re)appears, so a studio that starts after
the training finished still gets it. Callbacks run on one client thread, never on a Zenoh
thread; an exception in a callback is logged and the version may be offered again later.
`follow_into` adds only bundles signed by the trainer's key (`trainer.policy_bundle`); a refused
one is logged as a warning (one line, no traceback) and never added or made active.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh

from demos_store.bus import DEFAULT_PREFIX, check_prefix
from trainer.errors import TrainerError
from trainer.jobs import JOB_ID_RE, JobSpec, new_job_id
from trainer.policy_errors import PolicyError
from trainer.service_wire import (
    CANCEL_ENDED,
    CANCEL_UNKNOWN,
    JSON,
    cancel_key,
    dumps,
    job_key,
    loads,
    policy_key,
    progress_key,
    service_token,
)

log = logging.getLogger(__name__)
PolicyCallback = Callable[[bytes, dict[str, Any]], Any]


class TrainingClientError(TrainerError, RuntimeError):
    """Base of the client's errors."""


class TrainerUnavailableError(TrainingClientError):
    """No trainer service answered (not running, or not connected to this Zenoh network)."""


class JobRejectedError(TrainingClientError, ValueError):
    """The service refused the job; the message says why."""


class JobNotFoundError(TrainingClientError, LookupError):
    """The service has no job with that id."""


class JobEndedError(TrainingClientError):
    """The job has ended already (done, failed or cancelled); `status` is its status."""

    def __init__(self, message: str, status: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.status = status


class TrainingClient:
    """See the module docstring. Thread-safe; `close()` undeclares its subscriptions."""

    def __init__(
        self,
        session: zenoh.Session,
        prefix: str = DEFAULT_PREFIX,
        *,
        timeout_s: float = 10.0,
        newest_policies: int = 1,
    ) -> None:
        self.session, self.prefix = session, check_prefix(prefix)
        self.timeout_s, self.newest_policies = timeout_s, newest_policies
        self._lock = threading.Lock()
        self._status: dict[str, dict[str, Any]] = {}
        self._status_callbacks: list[Callable[[dict[str, Any]], Any]] = []
        self._policy_callbacks: list[PolicyCallback] = []
        self._seen: set[tuple[str, str]] = set()
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="training-client")
        self._entities: list[Any] = [
            session.declare_subscriber(f"{self.prefix}/train/progress/*", self._on_status),
        ]
        self._policy_sub: Any = None
        self.service_alive = threading.Event()
        self._entities.append(
            session.liveliness().declare_subscriber(
                service_token(self.prefix), self._on_token, history=True
            )
        )

    # -- jobs -----------------------------------------------------------------------------------
    def submit(self, job: dict[str, Any] | JobSpec) -> str:
        """Send a job; returns its id once the service has queued it."""
        data = job.model_dump(exclude_none=True) if isinstance(job, JobSpec) else dict(job)
        job_id = str(data.setdefault("id", new_job_id()))
        if not JOB_ID_RE.match(job_id):
            raise JobRejectedError(f"invalid job id {job_id!r}")
        self.service_alive.wait(min(self.timeout_s, 3.0))  # a fresh session may lack routes yet
        replies = list(
            self.session.get(
                job_key(self.prefix, job_id),
                payload=dumps(data),
                encoding=JSON,
                timeout=self.timeout_s,
                target=zenoh.QueryTarget.ALL_COMPLETE,
            )
        )
        for reply in replies:
            if reply.err is not None:
                error = loads(reply.err.payload) or {}
                raise JobRejectedError(str(error.get("error", "the trainer service refused it")))
            status = loads(reply.ok.payload) if reply.ok is not None else None
            if isinstance(status, dict):
                self._remember(status)
                if status.get("status") == "failed":
                    raise JobRejectedError(str(status.get("error")))
                return job_id
        raise TrainerUnavailableError(
            f"no trainer service answered on {job_key(self.prefix, job_id)} within "
            f"{self.timeout_s:g} s: start `avstudio trainer-service` on this Zenoh network"
        )

    def cancel(self, job_id: str) -> dict[str, Any]:
        """Cancel a queued or running job; returns its `cancelled` status once the service has
        ended its worker. `JobNotFoundError`, `JobEndedError`, `TrainerUnavailableError`."""
        if not JOB_ID_RE.match(job_id):
            raise JobNotFoundError(f"no training job {job_id!r} (not a job id)")
        self.service_alive.wait(min(self.timeout_s, 3.0))
        key = cancel_key(self.prefix, job_id)
        replies = list(
            self.session.get(key, timeout=self.timeout_s, target=zenoh.QueryTarget.ALL_COMPLETE)
        )
        for reply in replies:
            if reply.err is not None:
                error = loads(reply.err.payload) or {}
                message = str(error.get("error", "the trainer service could not cancel it"))
                status = error.get("status")
                status = self._remember(status) if isinstance(status, dict) else None
                if error.get("code") == CANCEL_UNKNOWN:
                    raise JobNotFoundError(message)
                if error.get("code") == CANCEL_ENDED:
                    raise JobEndedError(message, status)
                raise TrainingClientError(message)
            if reply.ok is not None and isinstance(status := loads(reply.ok.payload), dict):
                return self._remember(status)
        raise TrainerUnavailableError(
            f"no trainer service answered on {key} within {self.timeout_s:g} s: start "
            "`avstudio trainer-service` on this Zenoh network"
        )

    def progress(self, job_id: str, refresh: bool = False) -> dict[str, Any] | None:
        """The job's latest status, or None when no service knows the job."""
        with self._lock:
            known = self._status.get(job_id)
        if known is not None and not refresh:
            return known
        if not JOB_ID_RE.match(job_id):
            return None
        for status in self._query_status(progress_key(self.prefix, job_id)):
            if status.get("job_id") == job_id:
                return self._remember(status)
        return known

    def jobs(self) -> list[dict[str, Any]]:
        """Every job the service knows, oldest first (asks the service)."""
        found = self._query_status(f"{self.prefix}/train/progress/*")
        for status in found:
            self._remember(status)
        return sorted(found, key=lambda s: (s.get("created_at") or 0, s.get("job_id")))

    def on_status(self, callback: Callable[[dict[str, Any]], Any]) -> None:
        """`callback(status)` for every status put (on a Zenoh thread: keep it quick)."""
        self._status_callbacks.append(callback)

    def _query_status(self, selector: str) -> list[dict[str, Any]]:
        replies = self.session.get(selector, timeout=self.timeout_s)
        out = []
        for reply in replies:
            if reply.ok is not None and isinstance(status := loads(reply.ok.payload), dict):
                out.append(status)
        return out

    def _remember(self, status: dict[str, Any]) -> dict[str, Any]:
        job_id = status.get("job_id")
        if isinstance(job_id, str):
            with self._lock:
                old = self._status.get(job_id)
                # statuses of one job only move forward in time
                if old is None or (old.get("updated_at") or 0) <= (status.get("updated_at") or 0):
                    self._status[job_id] = status
                return self._status[job_id]
        return status

    def _on_status(self, sample: zenoh.Sample) -> None:
        status = loads(sample.payload)
        if not isinstance(status, dict):
            return
        status = self._remember(status)
        for callback in list(self._status_callbacks):
            try:
                callback(status)
            except Exception:
                log.exception("training client: status callback failed")

    # -- policies -----------------------------------------------------------------------------
    def on_policy(self, callback: PolicyCallback) -> None:
        """`callback(bundle_bytes, meta)` once per new policy version (see module docstring)."""
        self._policy_callbacks.append(callback)
        if self._policy_sub is None:
            self._policy_sub = self.session.declare_subscriber(
                f"{self.prefix}/policy/*", self._on_policy_sample
            )
            self._entities.append(self._policy_sub)
        self._submit(self._fetch_newest)

    def follow_into(
        self, registry: Any, activate: bool = True, public_key: bytes | None = None
    ) -> None:
        """Hot reload: add every published policy whose signature verifies under `public_key`
        (the trainer service's raw Ed25519 public key) to `registry` (a `PolicyRegistry`) and,
        with `activate`, make a version newer than the active one active at once.

        Without a key no policy from the bus is ever accepted (a warning says so, once).
        """
        from trainer.policies import sort_key

        if public_key is None:
            log.warning(
                "training client: no trusted policy signing key (credentials/policy-signing.pub"
                " in the data folder): policies from the bus are refused"
            )
            return

        def add(bundle: bytes, meta: dict[str, Any]) -> None:
            info = registry.add_bundle(bundle, public_key)
            active = registry.active()
            if activate and (active is None or sort_key(info.version) > sort_key(active.version)):
                registry.activate(info.version)
                log.info("training client: policy %s is active", info.version)

        self.on_policy(add)

    def _on_policy_sample(self, sample: zenoh.Sample) -> None:
        bundle, meta = sample.payload.to_bytes(), loads(sample.attachment) or {}
        self._submit(self._deliver, bundle, meta)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.service_alive.set()
            if self._policy_callbacks:
                self._submit(self._fetch_newest)
        else:
            self.service_alive.clear()

    def _submit(self, fn: Callable[..., Any], *args: Any) -> None:
        with contextlib.suppress(RuntimeError):  # closed meanwhile
            self._worker.submit(fn, *args)

    def _fetch_newest(self) -> None:
        try:
            replies = self.session.get(
                f"{policy_key(self.prefix, '*')}?newest={self.newest_policies}",
                timeout=self.timeout_s,
            )
            for reply in replies:
                if reply.ok is not None:
                    self._deliver(reply.ok.payload.to_bytes(), loads(reply.ok.attachment) or {})
        except Exception:
            log.exception("training client: fetching the newest policy failed")

    def _deliver(self, bundle: bytes, meta: dict[str, Any]) -> None:
        key = (str(meta.get("version")), str(meta.get("sha256")))
        if key in self._seen:
            return
        ok = True
        for callback in list(self._policy_callbacks):
            try:
                callback(bundle, meta)
            except PolicyError as exc:  # refused (unsigned, foreign key, changed, code ...)
                ok = False
                log.warning(
                    "training client: policy %r from the bus refused: %s", key[0][:128], exc
                )
            except Exception:
                ok = False
                log.exception("training client: policy callback failed for %s", key[0])
        if ok:
            self._seen.add(key)

    def close(self) -> None:
        for entity in self._entities:
            entity.undeclare()
        self._entities.clear()
        self._worker.shutdown(wait=True, cancel_futures=True)
