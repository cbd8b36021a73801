"""Which engine runs the training runs: the local process pool (default) or Ray.

`make_pool` returns `trainer.runs.RunPool` for `local` and `trainer.ray_backend.RayRunPool` for
`ray`; both take `submit` / `wait` / `close`. Ray is imported only inside the `ray` branch, so a
local experiment or trainer service never imports it (tests/trainer/test_backends.py checks
`sys.modules`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

BACKENDS = ("local", "ray")


def check_backend(backend: str, address: str | None, storage: str | None) -> None:
    """Refuse a backend name we do not know and Ray options without Ray (ValueError)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r}: give one of {', '.join(BACKENDS)}")
    if backend == "local" and (address or storage):
        raise ValueError("--ray-address and --storage need --backend ray")
    if storage:
        from trainer.run_storage import RunStorage

        RunStorage(storage)  # a URI without pyarrow, or one pyarrow cannot open: StorageError


def make_pool(
    backend: str,
    workers: int,
    progress: Any,
    address: str | None,
    storage: str | None,
    resources: tuple[float, float] = (1.0, 0.0),
) -> Any:
    """The runs' pool for `backend` (checked by `check_backend`); `resources`: (CPUs, GPUs)
    each Ray task asks for."""
    check_backend(backend, address, storage)
    if backend == "local":
        from trainer.runs import RunPool

        return RunPool(workers, progress)
    # Imported here, not at the top: without --backend ray nothing imports Ray (issue 19).
    from trainer.ray_backend import RayRunPool

    cpus, gpus = resources
    return RayRunPool(workers, progress, address=address, storage=storage, cpus_per_run=cpus,
                      gpus_per_run=gpus)  # fmt: skip


def load_policy(run: dict[str, Any]) -> Any:
    """A run's deployed policy, for predicting in this process: the run's local SB3 zip, or,
    for a run that came back from Ray (data files only), the policy rebuilt from
    `policy.safetensors` + `policy.json` + `config.yaml` (`trainer.policy_model.rebuild`)."""
    from trainer.config import load_config
    from trainer.train import load_model

    path = Path(run["policy"])
    if path.exists():
        return load_model(path)
    from trainer.policy_model import rebuild

    run_dir = Path(run["run_dir"])
    return rebuild(
        (run_dir / "policy.safetensors").read_bytes(),
        (run_dir / "policy.json").read_text(),
        load_config(run_dir / "config.yaml"),
    )
