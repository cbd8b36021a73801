"""The trainer service's jobs as Ray tasks (`avstudio trainer-service --backend ray`).

Imported lazily by `trainer.service`, only with `--backend ray`: the local worker processes
(`trainer.worker_process.Worker`) stay the default and Ray is not imported without it.

`RayJobs.start(job, run_dir)` returns a `RayJob` with the interface the service's scheduler
uses for a local `Worker` (`drain`, `is_alive`, `exitcode`, `join`, `stop`). The service
resolves the job's config and reads its demos here, in its own process, and puts the arrays
into the object store; the task (`run_job_on_node`) trains in a temporary folder on whichever
node Ray picks and reads nothing from this machine's disk. Progress reports (the same JSON
the local worker writes) and checkpoints (as data, `trainer.checkpoint_data`) come back
through the `RunBoard` actor; the finished run's data files (policy as safetensors +
`policy.json`, `metrics.json`, `config.yaml`) are the task's result and are written into the
job's run folder, which `PolicyRegistry.add_run` then registers as for a local run. A task
whose node dies is submitted again (up to `max_retries` times) with the newest checkpoint that
reached the run folder as an argument; after a service restart the job resumes from it too.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from trainer.demos import FIELDS, from_store
from trainer.ray_backend import CHECKPOINT_DIR, connect
from trainer.ray_worker import RUN_FILES, BoardCallback, RunBoard, _unpack
from trainer.run_storage import RunStorage


class _BoardReports:
    """The local worker's `Reports.put`, onto the board."""

    def __init__(self, board: Any, key: str) -> None:
        self.board, self.key = board, key

    def put(self, report: dict[str, Any]) -> None:
        self.board.post.remote(self.key, report)


def run_job_on_node(
    job_id: str, config_text: str, demos: Any, board: Any, latest: dict | None
) -> dict[str, Any]:
    """One service job on this node, from checkpoint `latest` if given; returns its data
    files (what `add_run` reads). No `ray.get` here (see `trainer.ray_worker.run_on_node`)."""
    import torch as th

    from trainer.config import load_config
    from trainer.service_worker import progress_callback
    from trainer.train import train

    th.set_num_threads(1)
    arrays = SimpleNamespace(**demos) if demos is not None else None
    with tempfile.TemporaryDirectory(prefix="avstudio-job-") as tmp:
        path = Path(tmp) / "config.yaml"
        path.write_text(config_text)
        config = load_config(path)
        run_dir = Path(tmp) / "run"
        run_dir.mkdir()
        if latest:
            _unpack(latest, config, arrays, run_dir)
        callbacks = [
            progress_callback(job_id, config.max_steps, _BoardReports(board, job_id)),
            BoardCallback(board, job_id, run_dir),
        ]
        train(config, out_dir=run_dir, demos=arrays, resume=True, progress_bar=False,
              torch_threads=1, callbacks=callbacks)  # fmt: skip
        return {n: (run_dir / n).read_bytes() for n in RUN_FILES if (run_dir / n).is_file()}


class RayJob:
    """A job's Ray task, seen by the scheduler as a worker process."""

    def __init__(
        self, owner: RayJobs, job_id: str, run_dir: Path, args: tuple[str, str, Any, Any]
    ) -> None:
        """`args`: `run_job_on_node`'s job id, config text, demos and board (all but `latest`)."""
        self.owner, self.job_id, self.run_dir, self.args = owner, job_id, run_dir, args
        self._exitcode: int | None = None
        self._reports: list[dict[str, Any]] = []
        self.attempts = 0
        self.ref = self._launch()

    def _launch(self) -> Any:
        """Submit (again) from the newest checkpoint in the run folder."""
        self.attempts += 1
        task = ray.remote(run_job_on_node).options(num_cpus=1, max_retries=0)
        return task.remote(*self.args, self.owner.checkpoint(self.run_dir))

    def _settle(self) -> None:
        if self._exitcode is not None or not ray.wait([self.ref], timeout=0)[0]:
            return
        try:
            files = ray.get(self.ref)
        except ray.exceptions.RayTaskError as exc:  # the job's own error: not retried
            self._reports.append({"job": self.job_id, "event": "failed", "error": str(exc)})
            self._exitcode = 1
            return
        except ray.exceptions.RayError as exc:  # its node or worker died
            if self.attempts <= self.owner.max_retries:
                self.owner.pull()  # the newest checkpoint into the run folder first
                self.ref = self._launch()
                return
            self._reports.append({"job": self.job_id, "event": "failed", "error": str(exc)})
            self._exitcode = 1
            return
        for name, data in files.items():
            (self.run_dir / name).parent.mkdir(parents=True, exist_ok=True)
            (self.run_dir / name).write_bytes(data)
        self._reports.append({"job": self.job_id, "event": "done", "run_dir": str(self.run_dir)})
        self._exitcode = 0

    def drain(self) -> list[dict[str, Any]]:
        self.owner.pull()
        self._settle()
        out, self._reports = self.owner.take(self.job_id) + self._reports, []
        return out

    def is_alive(self) -> bool:
        self._settle()
        return self._exitcode is None

    @property
    def exitcode(self) -> int | None:
        return self._exitcode

    def join(self, timeout: float | None = None) -> None:
        if self._exitcode is None:
            ray.wait([self.ref], timeout=timeout)
            self._settle()

    def stop(self, grace_s: float = 5.0) -> None:
        if self._exitcode is None:
            ray.cancel(self.ref, force=True)
            self._exitcode = -9


class RayJobs:
    """The service's connection to Ray, its board actor and the jobs it started."""

    def __init__(self, address: str | None, cpus: int, max_retries: int = 3) -> None:
        self._owns = connect(address, cpus)
        here = ray.get_runtime_context().get_node_id()
        # mypy keeps a decorated class as the class; @ray.remote made RunBoard an ActorClass
        self.board = RunBoard.options(  # type: ignore[attr-defined]
            scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=False)
        ).remote()
        self.max_retries = max_retries
        self.run_dirs: dict[str, Path] = {}
        self.events: dict[str, list[dict[str, Any]]] = {}

    def start(self, job: dict[str, Any], run_dir: Path) -> RayJob:
        """Submit one job (`trainer.service`'s job dict) as a Ray task."""
        from trainer.config import dump_config
        from trainer.jobs import JobSpec, resolve_config

        spec = JobSpec.model_validate(job["spec"])
        config = resolve_config(spec, job["configs_dir"])
        run_dir.mkdir(parents=True, exist_ok=True)
        dump_config(config, run_dir / ".ray-job.yaml")
        text = (run_dir / ".ray-job.yaml").read_text()
        demos = None
        if config.uses_demos:
            arrays = from_store(
                job["demos_dir"], config.demos, strict=spec.strict_demos, method=config.method
            )
            demos = ray.put({f: getattr(arrays, f) for f in FIELDS})
        self.run_dirs[job["id"]] = run_dir
        return RayJob(self, job["id"], run_dir, (job["id"], text, demos, self.board))

    @staticmethod
    def checkpoint(run_dir: Path) -> dict[str, bytes] | None:
        """The newest checkpoint that reached the run folder (a retry or a restart resumes)."""
        files = RunStorage(run_dir).read_set(CHECKPOINT_DIR)  # one whole checkpoint, or None
        needed = {"checkpoint.safetensors", "checkpoint.json", "metrics.json"}
        return files if files is not None and needed <= set(files) else None

    def pull(self) -> None:
        """Drain the board: progress events per job, checkpoints into each run folder."""
        events, fresh = ray.get(self.board.take_events.remote())
        for key, items in events.items():
            self.events.setdefault(key, []).extend(items)
        for key, files in fresh.items():
            if key in self.run_dirs:  # manifest last: a restart sees a whole checkpoint
                RunStorage(self.run_dirs[key]).write_set(CHECKPOINT_DIR, files)

    def take(self, job_id: str) -> list[dict[str, Any]]:
        return self.events.pop(job_id, [])

    def close(self) -> None:
        ray.kill(self.board)
        if self._owns:
            ray.shutdown()
