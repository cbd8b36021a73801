"""The trainer service's Zenoh side: the keys it declares, how it answers them, what it puts.

Kept out of `trainer.service` so that file is the scheduler (jobs queued, run, reaped, resumed)
and this one the key space of `trainer.service_wire` as the service serves it: jobs arrive on
`{prefix}/train/jobs/{id}` (a put, or a get carrying the job that is answered with its status),
cancels on `{prefix}/train/cancel/{id}`, and the progress and policy keys are served from disk
for clients that start late. Submits and cancels run one at a time on the inbox thread, never
on Zenoh's; a handler never raises into Zenoh: an error is a `reply_err`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh

from trainer.jobs import JobQueue
from trainer.policies import PolicyRegistry
from trainer.service_wire import (
    JSON,
    POLICY_ENCODING,
    CancelRefused,
    dumps,
    policy_key,
    progress_key,
    service_token,
    status_message,
)

log = logging.getLogger("trainer.service")  # the service's one log, as before the split


class ServiceBus:
    """One service's subscriber, queryables and puts; `submit` / `cancel` are the service's."""

    def __init__(
        self,
        session: zenoh.Session,
        prefix: str,
        jobs: JobQueue,
        registry: PolicyRegistry,
        signing_key: bytes | None,
        stop: threading.Event,
        submit: Callable[[bytes, str], dict[str, Any]],
        cancel: Callable[[str], dict[str, Any]],
    ) -> None:
        self.session, self.prefix = session, prefix
        self.jobs, self.registry, self.signing_key = jobs, registry, signing_key
        self._stop, self._submit, self._cancel = stop, submit, cancel
        self.inbox = ThreadPoolExecutor(max_workers=1, thread_name_prefix="train-jobs")
        self._entities: list[Any] = []

    def declare(self) -> None:
        """The job subscriber and the queryables (the liveliness token comes with `announce`)."""
        session, p = self.session, self.prefix
        self._entities += [
            session.declare_subscriber(f"{p}/train/jobs/*", self._on_job_put),
            session.declare_queryable(f"{p}/train/jobs/*", self._on_job_query, complete=True),
            session.declare_queryable(f"{p}/train/cancel/*", self._on_cancel_query, complete=True),
            session.declare_queryable(f"{p}/train/progress/*", self._on_progress_query),
            session.declare_queryable(f"{p}/policy/*", self._on_policy_query),
        ]

    def announce(self) -> None:
        """Declare the service's liveliness token (once its statuses are out)."""
        self._entities.append(self.session.liveliness().declare_token(service_token(self.prefix)))

    def undeclare(self) -> None:
        for entity in self._entities:
            entity.undeclare()
        self._entities.clear()

    # -- jobs and cancels in ------------------------------------------------------------------
    def _on_job_put(self, sample: zenoh.Sample) -> None:
        job_id = str(sample.key_expr).rsplit("/", 1)[-1]
        payload = sample.payload.to_bytes()
        self.inbox.submit(self._guard, self._submit, payload, job_id)

    def _on_job_query(self, query: zenoh.Query) -> None:
        job_id = str(query.key_expr).rsplit("/", 1)[-1]
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            if not payload:  # a plain get: the job's status
                row = self.jobs.get(job_id)
                if row is not None:
                    query.reply(query.key_expr, dumps(status_message(row)), encoding=JSON)
                return
            status = self.inbox.submit(self._submit, payload, job_id).result(30)
            query.reply(query.key_expr, dumps(status), encoding=JSON)
        except Exception as exc:  # a bad query must never kill the Zenoh thread
            query.reply_err(dumps({"error": str(exc)}))

    def _on_cancel_query(self, query: zenoh.Query) -> None:
        job_id = str(query.key_expr).rsplit("/", 1)[-1]
        try:  # through the inbox: a cancel right after a submit finds the job
            status = self.inbox.submit(self._cancel, job_id).result(30)
            query.reply(query.key_expr, dumps(status), encoding=JSON)
        except CancelRefused as exc:
            row = status_message(exc.row) if exc.row is not None else None
            query.reply_err(dumps({"error": str(exc), "code": exc.code, "status": row}))
        except Exception as exc:
            query.reply_err(dumps({"error": str(exc)}))

    def _guard(self, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception as exc:
            log.warning("trainer service: %s", exc)
            return None

    # -- status and policies out --------------------------------------------------------------
    def publish_status(self, row: dict[str, Any] | None) -> None:
        if row is None or self._stop.is_set():
            return
        self.session.put(
            progress_key(self.prefix, row["id"]), dumps(status_message(row)), encoding=JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )  # fmt: skip

    def publish_policy(self, version: str) -> None:
        if self.signing_key is None:  # an unsigned bundle is refused anyway (trainer.service)
            log.warning("policy %s not published: this service has no signing key", version)
            return
        info = self.registry.get(version)
        self.session.put(
            policy_key(self.prefix, version), self.registry.bundle(version, self.signing_key),
            encoding=POLICY_ENCODING, attachment=dumps(info.to_dict()),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )  # fmt: skip

    def _on_progress_query(self, query: zenoh.Query) -> None:
        try:
            rows = self.jobs.list()
            for row in rows:
                key = progress_key(self.prefix, row["id"])
                if zenoh.KeyExpr(key).intersects(query.key_expr):
                    query.reply(key, dumps(status_message(row)), encoding=JSON)
        except Exception as exc:
            query.reply_err(dumps({"error": str(exc)}))

    def _on_policy_query(self, query: zenoh.Query) -> None:
        if self.signing_key is None:
            query.reply_err(dumps({"error": "this trainer service has no policy signing key"}))
            return
        try:
            newest = max(1, min(int(query.parameters.get("newest") or 1), 100))
            infos = [
                i
                for i in self.registry.list()
                if zenoh.KeyExpr(policy_key(self.prefix, i.version)).intersects(query.key_expr)
            ]
            for info in infos[-newest:]:
                query.reply(
                    policy_key(self.prefix, info.version),
                    self.registry.bundle(info.version, self.signing_key),
                    encoding=POLICY_ENCODING, attachment=dumps(info.to_dict()),
                )  # fmt: skip
        except Exception as exc:
            query.reply_err(dumps({"error": str(exc)}))
