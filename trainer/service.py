"""The trainer service: demos in over Zenoh, jobs in, progress and policies out.

`avstudio trainer-service` runs one `TrainerService` in its own process with its own data
folder::

    <data>/demos/           a DemoStore: every episode published on {prefix}/demos/** (live,
                            and caught up from each publishing store after any downtime)
    <data>/jobs.sqlite      job rows (status, progress, attempts, policy version, error)
    <data>/jobs/<id>/run/   the job's training run (checkpoints, metrics, policy.zip)
    <data>/policies/        a PolicyRegistry of every policy the service trained

Jobs arrive on `{prefix}/train/jobs/{id}` (see `trainer.service_wire`) and are validated at
once: a bad job gets a `failed` status with the reason, never a crash. Valid jobs are queued
and run one at a time (`workers`) in worker processes (`trainer.worker_process`), so the
service keeps answering while it trains. Each status change is written to SQLite first and then
put on `{prefix}/train/progress/{id}`; a finished job's policy is added to the registry and put
on `{prefix}/policy/{version}` as a bundle signed with the service's Ed25519 `signing_key`
(`trainer.policy_bundle`; without a key the service trains and keeps policies but publishes
none, and says so in its log: studios refuse unsigned bundles anyway). Puts to nobody are
lost, so the same keys are also queryables served from disk: a client that starts late (or
after a restart of either side) asks for the newest policy and the latest status of its jobs. A
get on `{prefix}/train/cancel/{id}` cancels a queued or running job: its worker is ended, the
job is `cancelled` for good, no policy. The Zenoh side (those keys' handlers and puts) is
`trainer.service_bus`; this module is the scheduler.

On start, any worker a dead service left behind is killed first (`end_stray_workers`), then a
job left `running` by a crash is resumed from its newest checkpoint (or from the
start without one) up to `max_attempts` times in all, then marked failed; a finished run whose
policy was not yet registered is registered. No job is silently lost.
"""

from __future__ import annotations

import json
import logging
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from demos_store import DemoStore
from demos_store.bus import DEFAULT_PREFIX, check_prefix
from demos_store.stream import EpisodeSubscriber
from trainer.jobs import JOB_ID_RE, JobError, JobQueue, JobSpec, parse_job, resolve_config
from trainer.policies import PolicyError, PolicyRegistry
from trainer.service_bus import ServiceBus
from trainer.service_wire import CANCEL_ENDED, CANCEL_UNKNOWN, CancelRefused, status_message
from trainer.worker_process import Worker, end_stray_workers

if TYPE_CHECKING:  # Ray is imported only with --backend ray
    from trainer.ray_service import RayJob

log = logging.getLogger(__name__)
DEFAULT_CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@dataclass
class _Running:
    process: Worker | RayJob  # a local worker process or a Ray task, the same interface
    started: float
    done: dict[str, Any] | None = None
    failed: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class TrainerService:
    """See the module docstring; `close()` stops workers and undeclares everything."""

    def __init__(
        self,
        session: zenoh.Session,
        data_dir: str | Path,
        *,
        prefix: str = DEFAULT_PREFIX,
        configs_dir: str | Path = DEFAULT_CONFIGS,
        workers: int = 1,
        max_attempts: int = 3,
        resync_s: float | None = 10.0,
        torch_threads: int = 1,
        tick_s: float = 0.2,
        signing_key: bytes | None = None,
        backend: str = "local",
        ray_address: str | None = None,
    ) -> None:
        self.session, self.prefix = session, check_prefix(prefix)
        self.data = Path(data_dir)
        self.signing_key = _checked_key(signing_key)
        if self.signing_key is None:
            log.warning(
                "trainer service: no policy signing key: trained policies are kept in %s but "
                "never published (studios refuse unsigned ones); start with --credentials FILE",
                self.data / "policies",
            )
        self.data.mkdir(parents=True, exist_ok=True)
        self.configs_dir = Path(configs_dir)
        self.workers, self.max_attempts = workers, max_attempts
        self.torch_threads, self.tick_s = torch_threads, tick_s
        self.store = DemoStore(self.data / "demos")
        self.jobs = JobQueue(self.data / "jobs.sqlite")
        self.registry = PolicyRegistry(self.data / "policies")
        self._running: dict[str, _Running] = {}
        self._stop = threading.Event()
        self._lock = threading.RLock()  # the scheduler's tick and cancels, one at a time
        self._bus = ServiceBus(
            session, self.prefix, self.jobs, self.registry, self.signing_key, self._stop,
            submit=self.submit, cancel=self.cancel,
        )  # fmt: skip
        self.stray_workers = end_stray_workers(self.data / "jobs")  # before any job resumes
        self._ray = None
        if backend == "ray":  # imported here: without --backend ray, Ray is never imported
            from trainer.ray_service import RayJobs

            self._ray = RayJobs(ray_address, workers)
        elif backend != "local" or ray_address:
            raise ValueError(f"backend {backend!r} (ray address {ray_address!r}): local or ray")
        self.recovered = self._recover()
        self.demos = EpisodeSubscriber(session, self.store, prefix=prefix, resync_s=resync_s)
        self._bus.declare()
        for row in self.jobs.list():  # statuses as they are now, for anyone already listening
            self._bus.publish_status(row)
        self._bus.announce()
        self._loop = threading.Thread(target=self._run, daemon=True, name="train-scheduler")
        self._loop.start()

    # -- jobs in --------------------------------------------------------------------------------
    def submit(self, payload: bytes | str | dict[str, Any], job_id: str | None = None) -> dict:
        """Validate and queue a job; returns its status (`failed` with the reason if refused)."""
        try:
            spec = parse_job(payload, job_id)
            resolve_config(spec, self.configs_dir)
        except JobError as exc:
            fallback = job_id if job_id and JOB_ID_RE.match(job_id) else None
            if fallback is None:
                raise
            row = self.jobs.add_failed(fallback, _text(payload), str(exc))
            self._bus.publish_status(row)
            if row["error"] != str(exc):  # the id was already taken by a real job
                raise JobError(f"job id {fallback} is taken: {exc}") from None
            return status_message(row)
        row, new = self.jobs.add(spec)
        if new:
            log.info("job %s queued: %s", spec.id, spec.model_dump_json())
            self._bus.publish_status(row)
        return status_message(row)

    def cancel(self, job_id: str) -> dict[str, Any]:
        """Cancel a queued or running job (its worker is ended); returns its `cancelled` status.

        The row is written first, so a crash right after never resumes the job; no policy is
        registered or published for it. `CancelRefused` for an unknown or ended job.
        """
        with self._lock:
            row = self.jobs.get(job_id) if JOB_ID_RE.match(job_id) else None
            if row is None:
                raise CancelRefused(CANCEL_UNKNOWN, f"no training job {job_id!r}")
            if row["status"] not in ("queued", "running"):
                raise CancelRefused(CANCEL_ENDED, f"job {job_id} is {row['status']} already", row)
            running = self._running.pop(job_id, None)
            note = "cancelled while running" if running else "cancelled before it started"
            row = self.jobs.update(job_id, status="cancelled", message=note)
            if running is not None:
                running.process.stop()
            log.info("job %s %s", job_id, note)
        self._bus.publish_status(row)
        return status_message(row)  # type: ignore[arg-type]

    # -- running ----------------------------------------------------------------------------
    def _run_dir(self, job_id: str) -> Path:
        return self.data / "jobs" / job_id / "run"

    def _recover(self) -> list[str]:
        """Jobs a crash left `running`: register, resume, or fail them (see module docstring)."""
        touched = []
        for row in self.jobs.list("running"):
            job_id, run_dir = row["id"], self._run_dir(row["id"])
            touched.append(job_id)
            # policy.zip locally, policy.safetensors when the run came back from Ray
            finished = any((run_dir / f).exists() for f in ("policy.zip", "policy.safetensors"))
            if finished and (run_dir / "config.yaml").exists():
                self._finish(job_id, note="registered after a restart")
            elif row["attempts"] >= self.max_attempts:
                self.jobs.update(
                    job_id,
                    status="failed",
                    error=f"interrupted {row['attempts']} times (service crash or kill)",
                )
            else:
                checkpoints = sorted((run_dir / "checkpoints").glob("step_*.zip"))
                note = (
                    f"resumed after a restart from checkpoint {checkpoints[-1].stem}"
                    if checkpoints
                    else "restarted from the beginning after a restart (no checkpoint yet)"
                )
                progress = _attempt_progress(row, run_dir)  # none of the cut attempt's ETA
                self.jobs.update(job_id, status="queued", message=note, progress=progress)
                log.warning("job %s: %s", job_id, note)
        return touched

    def _start(self, row: dict[str, Any]) -> None:
        job_id = row["id"]
        run_dir = self._run_dir(job_id)
        if row["attempts"] == 0 and run_dir.exists():  # leftovers of an unrelated earlier try
            shutil.rmtree(run_dir, ignore_errors=True)
        job = {
            "id": job_id,
            "spec": row["spec"],
            "configs_dir": str(self.configs_dir),
            "demos_dir": str(self.store.path),
            "run_dir": str(run_dir),
            "torch_threads": self.torch_threads,
        }
        updated = self.jobs.update(
            job_id, status="running", attempts=row["attempts"] + 1,
            progress=_attempt_progress(row, run_dir),
        )  # fmt: skip
        # from this thread: it lives as long as the service (or a Ray task: trainer.ray_service)
        process = Worker(job, run_dir) if self._ray is None else self._ray.start(job, run_dir)
        self._running[job_id] = _Running(process=process, started=time.monotonic())
        self._bus.publish_status(updated)

    def _finish(self, job_id: str, note: str | None = None) -> None:
        row = self.jobs.get(job_id)
        assert row is not None
        source = {"job": job_id, **dict((row["spec"] or {}).get("source") or {})}
        try:  # the run's top-level policy is the deployed (validated) one; say which it is
            info = self.registry.add_run(
                self._run_dir(job_id),
                meta={"source": source, "deployed": _deployed(self._run_dir(job_id))},
            )
        except PolicyError as exc:
            self._bus.publish_status(self.jobs.update(job_id, status="failed", error=str(exc)))
            return
        progress = dict(row["progress"])
        progress["step"] = info.metrics.get("num_timesteps", progress.get("step"))
        progress |= {"eta_s": 0.0, "success": info.metrics.get("final_success")}
        progress["mean_reward"] = info.metrics.get("final_reward")
        notes = {"message": note} if note else {}
        updated = self.jobs.update(
            job_id, status="done", policy_version=info.version, progress=progress, **notes
        )
        self._bus.publish_policy(info.version)
        self._bus.publish_status(updated)
        log.info("job %s done: policy %s", job_id, info.version)

    def _handle(self, report: dict[str, Any]) -> None:
        job_id, event = report.get("job"), report.get("event")
        running = self._running.get(job_id)  # type: ignore[arg-type]
        if running is None:
            return
        if event == "progress":
            row = self.jobs.get(job_id)  # type: ignore[arg-type]
            if row is not None and row["status"] == "running":
                keys = ("step", "total", "mean_reward", "success", "fps", "eta_s")
                progress = {k: report.get(k) for k in keys}
                self._bus.publish_status(self.jobs.update(job_id, progress=progress))  # type: ignore[arg-type]
        elif event == "done":
            running.done = report
        elif event == "failed":
            running.failed = str(report.get("error"))

    def _reap(self) -> None:
        for job_id, running in list(self._running.items()):
            for report in running.process.drain():
                self._handle(report)
            if running.process.is_alive() and running.done is None and running.failed is None:
                continue
            running.process.join(timeout=5)
            if running.process.is_alive() and running.failed is None:
                continue  # done and exiting: the next tick
            running.process.stop()  # a failed job trains no further, nor does anything it started
            for report in running.process.drain():  # what it wrote just before it exited
                self._handle(report)
            del self._running[job_id]
            if running.done is not None and running.process.exitcode == 0:
                self._finish(job_id)
            else:
                error = running.failed or f"worker exited with code {running.process.exitcode}"
                self._bus.publish_status(self.jobs.update(job_id, status="failed", error=error))
                log.warning("job %s failed: %s", job_id, error)

    def _tick(self) -> None:
        with self._lock:
            self._tick_locked()

    def _tick_locked(self) -> None:
        self._reap()
        if len(self._running) < self.workers:
            for row in self.jobs.list("queued")[: self.workers - len(self._running)]:
                self._start(row)

    def _run(self) -> None:
        while not self._stop.wait(self.tick_s):
            try:
                self._tick()
            except Exception:
                log.exception("trainer service: scheduler tick failed")

    # -- queries for callers in the same process -------------------------------------------------
    def status(self, job_id: str) -> dict[str, Any] | None:
        row = self.jobs.get(job_id)
        return status_message(row) if row is not None else None

    def close(self) -> None:
        """Stop accepting, end the workers (their jobs stay `running`: resumed next start)."""
        self._stop.set()
        self._loop.join(timeout=10)
        self._bus.undeclare()
        self.demos.close()
        self._bus.inbox.shutdown(wait=True, cancel_futures=True)
        for running in self._running.values():
            running.process.stop()
        self._running.clear()
        if self._ray is not None:
            self._ray.close()
        self.jobs.close()
        self.store.close()


def _checked_key(key: bytes | None) -> bytes | None:
    """The raw Ed25519 private key that signs every published bundle (None: publish none)."""
    if key is not None and (not isinstance(key, bytes | bytearray) or len(key) != 32):
        raise ValueError("signing_key must be the raw 32-byte Ed25519 private key")
    return None if key is None else bytes(key)


def _attempt_progress(row: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """A new attempt's progress: the step it resumes from, nothing of the last one's rate."""
    checkpoints = sorted((run_dir / "checkpoints").glob("step_*.zip"))
    step = int(checkpoints[-1].stem.split("_")[-1]) if checkpoints and row["attempts"] else 0
    total = (row.get("progress") or {}).get("total") or (row.get("spec") or {}).get("steps")
    return {"step": step, "total": total}


def _text(payload: Any) -> str:
    if isinstance(payload, bytes):
        return payload.decode("utf-8", "replace")
    return payload if isinstance(payload, str) else str(payload)


__all__ = ["JobSpec", "TrainerService"]


def _deployed(run_dir: Path) -> dict[str, Any] | None:
    """`metrics.json`'s `deployed` (step, validation figure) of a finished run, if any."""
    try:
        return json.loads((run_dir / "metrics.json").read_text()).get("deployed")
    except (OSError, ValueError):
        return None
