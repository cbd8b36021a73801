"""What an experiment is asked to do: `ExperimentOptions` (the CLI's flags) and its refusal."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from trainer.errors import TrainerError

METHODS = ("rl", "rl_il", "ref")
ENV_ALIASES = {
    "v1": "avstudio/BinPicking-v1",
    "v2": "avstudio/BinPicking-v2",
    "v3": "avstudio/BinPicking-v3",
}
# --demo-grasp: which grasp the scripted demonstrator records (twin.demonstrator.choose_held)
DEMO_GRASPS = {"held": True, "observed": False}


class ExperimentError(TrainerError, ValueError):
    """The experiment cannot run as asked (bad method list, configs that disagree, ...)."""


@dataclass
class ExperimentOptions:
    """Knobs of one experiment; the counts default to the paper's."""

    out: Path
    methods: tuple[str, ...] = METHODS
    seeds: int = 10  # K training runs per method
    steps: int | None = None  # env steps per run (None: each config's max_steps)
    workers: int = 1
    config_dir: Path = Path("configs")
    n_envs: int | None = None
    demos: int = 350  # accepted random-scene demos (RL-IL uses all, REF its config's share)
    demo_grasp: str = "held"  # the demonstrator's grasp: "held" (lift-checked) or "observed"
    faults: int = 25
    demos_per_fault: int = 10
    eval_episodes: int = 200  # fresh-fill test episodes per run (deployed and final policy)
    val_episodes: int | None = None  # validation episodes per checkpoint (None: the configs')
    checkpoint_every: int | None = None  # env steps between validations (None: the configs')
    budgets: tuple[int, ...] = ()  # env steps per run, one set of runs each (() : `steps`)
    env: str | None = None  # "v1", "v2", "v3" or an env id for every method (None: the configs')
    references: bool = True  # score the reference controllers (twin envs only)
    fault_search_episodes: int = 1000  # budget of RL episodes to find the faults in
    progress: bool = True
    backend: str = "local"  # "local" (spawned process pool) or "ray" (trainer.ray_backend)
    ray_address: str | None = None  # None: a local Ray instance; "auto" or host:port: a cluster
    storage: str | None = None  # Ray: where runs and checkpoints go (None: raw/runs)
    ray_cpus: float = 1.0  # Ray: CPUs each run's task asks for
    ray_gpus: float = 0.0  # Ray: GPUs each run's task asks for (> 0: it trains on cuda)
    command: str = ""  # the command line, for the report
    notes: list[str] = field(default_factory=list)

    @property
    def choose_held(self) -> bool:
        """`demo_grasp` as the demonstrator's `choose_held` (checked by the experiment first)."""
        return DEMO_GRASPS[self.demo_grasp]
