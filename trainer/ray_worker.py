"""What runs on the Ray nodes: one training run per task, and the board actor on the driver.

Imported only with `--backend ray` (through `trainer.ray_backend`): `import ray` costs a second
and starts nothing, but the local default must not depend on Ray at all.

`run_on_node(job, demos, board)` trains one run in a temporary folder on whichever node Ray
picked. It reads nothing from a shared filesystem: the config comes as text in `job`, the demo
arrays from the object store (`ray.put` once by the driver, shared by every run), the last
checkpoint that reached the driver as an argument (the driver retries a run whose node
died, `trainer.ray_backend`). It sends back only data: the progress (env
steps after every rollout) and each new checkpoint (`trainer.checkpoint_data`: safetensors +
JSON, with the run's `metrics.json` and validated best so far) to the board, and, as the task's
result, the run's summary and its data files (policies as safetensors + `policy.json`,
`metrics.json`, `config.yaml`, `test.json`). SB3 zips stay on the node that wrote them.

`RunBoard` is an actor pinned to the driver's node (it must outlive a worker node): the driver
drains it every half second to advance the progress bars and to store checkpoints.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import ray
from stable_baselines3.common.callbacks import BaseCallback

RUN_FILES = (
    "policy.safetensors", "policy.json", "final/policy.safetensors", "final/policy.json",
    "metrics.json", "config.yaml", "test.json",
)  # fmt: skip
BEST_FILES = ("best/validated.json", "best/policy.safetensors", "best/policy.json")


@ray.remote(num_cpus=0, max_restarts=0)
class RunBoard:
    """Per-run progress and newest checkpoint (keyed `<folder>/seed-<k>`), service reports."""

    def __init__(self) -> None:
        self.steps: dict[str, int] = {}
        self.latest: dict[str, dict[str, bytes]] = {}
        self.fresh: list[str] = []
        self.events: dict[str, list[dict[str, Any]]] = {}

    def report(self, key: str, steps: int) -> None:
        self.steps[key] = max(steps, self.steps.get(key, 0))

    def checkpoint(self, key: str, files: dict[str, bytes]) -> None:
        self.latest[key] = files
        self.fresh.append(key)

    def post(self, key: str, event: dict[str, Any]) -> None:
        """A trainer-service progress report (`trainer.ray_service`)."""
        self.events.setdefault(key, []).append(event)

    def take_events(self) -> tuple[dict[str, list[dict[str, Any]]], dict[str, dict[str, bytes]]]:
        """(reports per job, checkpoints not taken yet): the trainer service's drain."""
        events, self.events = self.events, {}
        fresh = {key: self.latest[key] for key in dict.fromkeys(self.fresh)}
        self.fresh = []
        return events, fresh

    def drain(self) -> tuple[dict[str, int], dict[str, dict[str, bytes]]]:
        """(env steps per run, checkpoints not drained yet)."""
        fresh = {key: self.latest[key] for key in dict.fromkeys(self.fresh)}
        self.fresh = []
        return dict(self.steps), fresh


class BoardCallback(BaseCallback):
    """Reports env steps after each rollout; ships each new rotating checkpoint as data."""

    def __init__(self, board: Any, key: str, run_dir: Path) -> None:
        super().__init__()
        self.board, self.key, self.run_dir = board, key, run_dir
        self._shipped = 0

    def _newest(self) -> int:
        from trainer.callbacks import list_checkpoints

        found = list_checkpoints(self.run_dir / "checkpoints")
        return found[-1][0] if found else 0

    def _on_training_start(self) -> None:
        self._shipped = self._newest()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.board.report.remote(self.key, int(self.num_timesteps))

    def _on_rollout_start(self) -> None:
        # runs after RotatingCheckpoint and the validation of the same moment (callback order)
        newest = self._newest()
        if newest > self._shipped and newest == self.num_timesteps:
            from trainer.checkpoint_data import checkpoint_files

            files = checkpoint_files(self.model)
            for name in ("metrics.json", *BEST_FILES):
                if (self.run_dir / name).is_file():
                    files[name] = (self.run_dir / name).read_bytes()
            self.board.checkpoint.remote(self.key, files)
            self._shipped = newest


def _unpack(files: dict[str, bytes], config: Any, demos: Any, run_dir: Path) -> int:
    """Lay a shipped checkpoint out as a local interrupted run (what `train_job` resumes)."""
    from trainer.checkpoint_data import STATE, WEIGHTS, read_checkpoint, restore_zip

    step = int(read_checkpoint(files)[1]["num_timesteps"])
    for name, data in files.items():
        if name not in (WEIGHTS, STATE):
            (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
            (run_dir / name).write_bytes(data)
    best = files.get("best/policy.safetensors")
    restore_zip(
        files, config, demos, run_dir / "checkpoints" / f"step_{step:010d}.zip",
        best, run_dir / "best" / "policy.zip" if best is not None else None,
    )  # fmt: skip
    return step


def run_on_node(
    job: dict[str, Any], demos: dict[str, Any] | None, board: Any, latest: dict | None = None
) -> dict[str, Any]:
    """One training run (and its test scoring) on this node, from checkpoint `latest` if
    given; returns summary + data files. No `ray.get` in here: a task blocked in one hands
    its CPU back to the raylet, which then starts another run on it (two runs on one core)."""
    key = job["key"]
    import torch as th

    from trainer.config import load_config
    from trainer.runs import train_job

    th.set_num_threads(1)
    arrays = SimpleNamespace(**demos) if demos is not None else None
    with tempfile.TemporaryDirectory(prefix="avstudio-run-") as tmp:
        config_path = Path(tmp) / "config.yaml"
        config_path.write_text(job["config_text"])
        run_dir = Path(tmp) / "run"
        run_dir.mkdir()
        resumed = 0
        if latest:
            resumed = _unpack(latest, load_config(config_path, seed=job["seed"]), arrays, run_dir)
        local = job | {"config": str(config_path), "run_dir": str(run_dir)}
        result = train_job(local, arrays, [BoardCallback(board, key, run_dir)])
        result["files"] = {
            name: (run_dir / name).read_bytes() for name in RUN_FILES if (run_dir / name).is_file()
        }
    result["resumed_from"] = resumed
    result["node"] = ray.get_runtime_context().get_node_id()
    return result
