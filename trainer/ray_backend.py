"""The experiment's training runs as Ray tasks (`avstudio experiment --backend ray`).

Imported lazily, only with `--backend ray`: the local process pool (`trainer.runs.RunPool`)
stays the embedded default and must work without Ray being imported or even installed.

`RayRunPool` has `RunPool`'s interface (`submit`, `wait`, `close`, plus `notes`), so
`trainer.experiment` drives either. Where things travel (no shared filesystem assumed):

- demo arrays (one set per demo selection): `ray.put` once by the driver, every task gets
  the reference;
- a run's config: its YAML text inside the task's arguments;
- progress and checkpoints: the `RunBoard` actor on the driver's node (`trainer.ray_worker`),
  drained by the driver into storage;
- a finished run: the task's result, its summary and data files (safetensors, JSON, YAML),
  written by the driver;
- storage: `trainer.run_storage.RunStorage`, the run folders under `raw/runs` by default, or
  `--storage DIR|URI`;
- demo recording, the fault search's episodes and the reference controllers: Ray tasks of
  `collect` (`trainer.ray_collect`), results as plain data, written into the store by the
  driver.

Failures: a run whose node or worker died is submitted again by the driver (up to
`max_retries` times), with the newest checkpoint that reached storage as an argument, and
resumes from it. Not Ray's own task retries: those rerun a task with its first arguments, so
the checkpoint would have to be fetched with a `ray.get` inside the task, and a task blocked
in `ray.get` hands its CPU back (the raylet then starts a second run on that core). A new
driver (after the old one died) finds the checkpoints in storage the same way. A run that
failed with an exception is not retried: it stops the experiment, as it does locally.
`notes()` says which runs were retried.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
from rich.progress import Progress

from trainer.config import dump_config, load_config
from trainer.demos import FIELDS, from_store
from trainer.ray_collect import RayCollect
from trainer.ray_worker import RUN_FILES, RunBoard, run_on_node
from trainer.run_storage import RunStorage

CHECKPOINT_DIR = "ray-checkpoint"
RESULT = "result.json"  # written last: a finished run
START_ATTEMPTS = 3  # a local instance that timed out starting is started again


def connect(address: str | None, cpus: int) -> bool:
    """Join the cluster at `address` (`auto`: the one `ray start` made here) or start a local
    instance of `cpus` CPUs. Returns whether this call connected (so it should disconnect)."""
    if ray.is_initialized():
        return False
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                               "logging_level": "WARNING"}  # fmt: skip
    if address:
        ray.init(address=address, **options)
    else:
        # "local": always a new instance (no address would join a `ray start` cluster found
        # on this machine, and that is not what the user asked for). Ray runs its workers at
        # nice 15 by default: beside any busy process a training run then gets ~3 % of a core
        # and stalls (seen with two CPU-bound processes on 2 cores). Training is the work.
        os.environ.setdefault("RAY_worker_niceness", "0")
        for attempt in range(START_ATTEMPTS):
            try:
                ray.init(address="local", num_cpus=cpus, **options)
                break
            except Exception as exc:  # Ray raises a bare Exception for a slow start
                # Ray gives a new node a fixed 30 s to register (its raylet 20 s for its
                # agents): on a machine busy with other work that is not always enough.
                ray.shutdown()
                if "timed out during startup" not in str(exc) or attempt + 1 == START_ATTEMPTS:
                    raise
    return True


class RayRunPool:
    """Training runs as Ray tasks, one CPU each by default; reports advance `progress`."""

    def __init__(
        self,
        workers: int,
        progress: Progress,
        address: str | None = None,
        storage: str | None = None,
        cpus_per_run: float = 1.0,
        gpus_per_run: float = 0.0,
        max_retries: int = 3,
    ) -> None:
        self._owns = connect(address, workers)
        here = ray.get_runtime_context().get_node_id()
        # mypy keeps a decorated class as the class; @ray.remote made RunBoard an ActorClass
        self.board = RunBoard.options(  # type: ignore[attr-defined]
            scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=False)
        ).remote()
        self.storage_uri = storage
        self.options = {"num_cpus": cpus_per_run, "num_gpus": gpus_per_run, "max_retries": 0}
        self.max_retries = max_retries
        self.progress = progress
        self.tasks: dict[str, Any] = {}
        self.seen: dict[str, int] = {}
        self.demos: dict[str, Any] = {}
        self.jobs: dict[str, dict[str, Any]] = {}  # key -> job (and its demos, config)
        self.current: dict[str, Any] = {}  # key -> the ObjectRef of its latest attempt
        self.results: dict[str, dict[str, Any]] = {}
        self.attempts: dict[str, int] = {}
        self.storages: dict[Path, RunStorage] = {}
        # demo recording, fault search, reference controllers: Ray tasks too (one CPU each)
        self.collect = RayCollect(self.get, cpus=max(cpus_per_run, 1.0))

    def get(self, ref: Any) -> Any:
        """`ray.get(ref)`, draining the board meanwhile (bars and checkpoints keep flowing)."""
        while not ray.wait([ref], timeout=0.5)[0]:
            self._drain()
        return ray.get(ref)

    def _storage(self, out: Path) -> RunStorage:
        root = Path(out) / "runs"
        if root not in self.storages:
            self.storages[root] = RunStorage(self.storage_uri or root)
        return self.storages[root]

    def _demo_ref(self, config: Any, data: Path) -> Any:
        """The object-store reference of a config's demo arrays, put once per selection."""
        key = json.dumps([s.model_dump() for s in config.demos], sort_keys=True)
        if key not in self.demos:
            arrays = from_store(data, config.demos)
            self.demos[key] = ray.put({f: getattr(arrays, f) for f in FIELDS})
        return self.demos[key]

    def _finished(self, store: RunStorage, rel: str, config_text: str, n_eval: int) -> Any:
        """The stored result of a run that finished with this config and test size, or None."""
        stored = store.read(f"{rel}/{RESULT}")
        if stored is None or store.read(f"{rel}/config.yaml") != config_text.encode():
            return None
        result = json.loads(stored)
        test = store.read(f"{rel}/test.json")
        if n_eval and (test is None or json.loads(test).get("key", {}).get("n") != n_eval):
            return None
        return result | {"reused": True}

    def submit(
        self,
        method: str,
        config: Path,
        steps: int,
        k: int,
        out: Path,
        eval_episodes: int = 0,
        folder: str | None = None,
    ) -> list[Any]:
        """Queue runs of seeds 0..k-1 (like `RunPool.submit`); a run already finished in
        storage with the same config is reused, an interrupted one resumes."""
        folder = folder or method
        self.tasks[folder] = self.progress.add_task(f"train {folder} ({k} runs)", total=k * steps)
        store = self._storage(out)
        futures: list[Any] = []
        for seed in range(k):
            run_config = load_config(config, seed=seed)
            probe = Path(out) / "configs" / f".{folder}.seed-{seed}.yaml"
            dump_config(run_config, probe)
            text = probe.read_text()
            probe.unlink()
            rel = f"{folder}/seed-{seed}"
            run_dir = Path(out) / "runs" / rel
            done = self._finished(store, rel, text, eval_episodes)
            if done is not None:
                self._write_local(run_dir, store, rel)
                futures.append(self._localize(done, run_dir))
                self._advance(rel, done["num_timesteps"])
                continue
            demos = (
                self._demo_ref(run_config, Path(out) / "data") if run_config.uses_demos else None
            )
            job = {
                "config_text": Path(config).read_text(), "seed": seed, "key": rel,
                "eval_episodes": eval_episodes, "task": folder, "run_dir": str(run_dir),
                "device": "cuda" if self.options["num_gpus"] else "cpu",
            }  # fmt: skip
            self.jobs[rel] = job | {"_demos": demos, "_config": run_config}
            self._launch(rel)
            futures.append(rel)  # `wait` follows the key through any resubmission
        return futures

    def _launch(self, key: str) -> None:
        """Submit (or resubmit) a run's task from the newest checkpoint in storage."""
        job = self.jobs[key]
        latest = self._checkpoint(key, job["_config"])
        task = {k: v for k, v in job.items() if not k.startswith("_")}
        remote = ray.remote(run_on_node).options(**self.options)
        self.current[key] = remote.remote(task, job["_demos"], self.board, latest)
        self.attempts[key] = self.attempts.get(key, 0) + 1

    def _checkpoint(self, rel: str, config: Any) -> dict[str, bytes] | None:
        """This very run's newest checkpoint in storage (same method, seed and length)."""
        from trainer.checkpoint_data import STATE, WEIGHTS

        store = next(iter(self.storages.values()))
        files = store.read_set(f"{rel}/{CHECKPOINT_DIR}")  # one whole checkpoint, or None
        if files is None or not {WEIGHTS, STATE, "metrics.json"} <= files.keys():
            return None
        meta = json.loads(files["metrics.json"])
        same = (meta.get("method"), meta.get("seed"), meta.get("max_steps")) == (
            config.method, config.seed, config.max_steps,
        )  # fmt: skip
        return files if same else None

    def _write_local(self, run_dir: Path, store: RunStorage, rel: str) -> None:
        """Copy a run's data files to the experiment folder when storage is elsewhere."""
        if self.storage_uri is None:
            return
        for name in RUN_FILES:
            data = store.read(f"{rel}/{name}")
            if data is not None:
                (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
                (run_dir / name).write_bytes(data)

    @staticmethod
    def _localize(result: dict[str, Any], run_dir: Path) -> dict[str, Any]:
        # the deployed SB3 zip never leaves the node: `policy` names where it would be locally
        return result | {"run_dir": str(run_dir), "policy": str(run_dir / "policy.zip")}

    def _advance(self, key: str, steps: int) -> None:
        task = key.rsplit("/", 1)[0]
        delta = steps - self.seen.get(key, 0)
        self.seen[key] = steps
        if delta > 0 and task in self.tasks:
            self.progress.advance(self.tasks[task], delta)

    def _drain(self) -> None:
        steps, fresh = ray.get(self.board.drain.remote())
        for key, n in steps.items():
            self._advance(key, n)
        for key, files in fresh.items():
            if key in self.results:
                continue
            store = next(iter(self.storages.values()))
            store.write_set(f"{key}/{CHECKPOINT_DIR}", files)  # manifest last: whole or refused

    def _land(self, key: str) -> dict[str, Any] | None:
        """Store a finished run's files (result.json last) and return its summary; None when
        its node died and it was submitted again."""
        job = self.jobs[key]
        try:
            result = ray.get(self.current[key])
        except ray.exceptions.RayTaskError:
            raise  # the run's own error stops the experiment, as locally
        except ray.exceptions.RayError:  # its node or worker died
            if self.attempts[key] > self.max_retries:
                raise
            self._drain()  # the newest checkpoint into storage first
            self._launch(key)
            return None
        files = result.pop("files")
        key, run_dir = job["key"], Path(job["run_dir"])
        store = next(iter(self.storages.values()))
        for name, data in files.items():
            store.write(f"{key}/{name}", data)
            if self.storage_uri is not None:
                (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
                (run_dir / name).write_bytes(data)
        result = self._localize(result, run_dir)
        result["attempts"] = self.attempts.get(key, 1)
        store.write(f"{key}/{RESULT}", json.dumps(result).encode())
        self.results[key] = result
        self._advance(key, result["num_timesteps"])
        return result

    def wait(self, futures: list[Any]) -> list[dict[str, Any]]:
        """The runs' results, in order, updating the bars meanwhile; a failed run raises."""
        keys = [f for f in futures if isinstance(f, str)]
        while pending := [k for k in keys if k not in self.results]:
            refs = {self.current[k]: k for k in pending}
            ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0.5)
            self._drain()
            for ref in ready:
                self._land(refs[ref])
        self._drain()
        return [self.results[f] if isinstance(f, str) else f for f in futures]

    def notes(self) -> list[str]:
        """One line per run that needed more than one attempt (a node or worker died)."""
        lines = []
        for key, result in sorted(self.results.items()):
            if result.get("attempts", 1) > 1:
                start = result.get("resumed_from") or 0
                how = f"resumed from step {start}" if start else "started over (no checkpoint"
                how += "" if start else " had reached the driver)"
                lines.append(
                    f"Run {key} was retried on Ray: {result['attempts']} attempts (a node or "
                    f"worker failed); the last one {how}."
                )
        return lines

    def close(self) -> None:
        """Cancel what is still queued (after a failure) and leave the cluster."""
        self.collect.close()
        for key, ref in self.current.items():
            if key not in self.results:
                ray.cancel(ref, force=True)
        ray.kill(self.board)
        if self._owns:
            ray.shutdown()
