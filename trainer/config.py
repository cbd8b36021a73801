"""Method configs: one YAML file per method, in the spirit of ML-Agents trainer configs.

Schedules are given as fractions of the run (`steps_fraction`, `until_fraction`) so that
`--steps N` scales them, or as absolute env steps (`steps`, `until_step`). `load_config`
validates everything and raises one exception type, `ConfigError`, whose message names each bad
key ("behavioral_cloning.steps: ..."). See docs/trainer.md for every key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from trainer.algorithm_config import (
    Hyperparameters,
    NetworkSettings,
    PPOHyperparameters,
    SACHyperparameters,
    TrainingEnvSettings,
)
from trainer.bc import BCSettings
from trainer.demos import SIRIUS_LABEL_WEIGHTS
from trainer.errors import TrainerError
from trainer.gail import GAILSettings
from trainer.guidance_config import AnchorConfig, JSRLConfig, QFilterConfig, guidance_problems
from trainer.rlpd_config import RLPDConfig, rlpd_problems

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
PositiveInt = Annotated[int, Field(ge=1)]


class ConfigError(TrainerError, ValueError):
    """A config that cannot run; `errors` lists (key, message) pairs."""

    def __init__(self, source: str, errors: list[tuple[str, str]]) -> None:
        self.source = source
        self.errors = errors
        lines = [f"{key}: {msg}" if key else msg for key, msg in errors]
        super().__init__(
            f"{source}: "
            + ("\n  ".join(["invalid config:", *lines]) if len(lines) > 1 else lines[0])
        )


class _CrossKeyError(ValueError):
    """Problems that involve several keys, raised from the top-level validator."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        super().__init__("; ".join(f"{key}: {msg}" for key, msg in problems))
        self.problems = problems


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class ExtrinsicSignal(_Model):
    """The env's own reward, at the env's scale (weigh the IL terms instead)."""

    strength: float = 1.0
    gamma: Annotated[float, Field(gt=0, le=1)] = 0.99

    @field_validator("strength")
    @classmethod
    def _unit_strength(cls, value: float) -> float:
        if value != 1.0:
            raise ValueError(
                "only 1.0 is supported: keep the env's reward scale, weigh the IL terms"
            )
        return value


class GAILSignal(_Model):
    """GAIL reward signal; see `trainer.gail.GAILSettings` for each field."""

    strength: Annotated[float, Field(ge=0)] = 0.1
    gamma: Annotated[float, Field(gt=0, le=1)] = 0.99
    use_actions: bool = False
    use_vail: bool = False
    learning_rate: Annotated[float, Field(gt=0)] = 3e-4
    hidden_units: PositiveInt = 128
    num_layers: PositiveInt = 2
    gradient_penalty: Annotated[float, Field(ge=0)] = 10.0
    batch_size: PositiveInt | None = None  # None: the RL minibatch (ML-Agents)
    num_epoch: PositiveInt | None = None  # None: PPO's n_epochs (ML-Agents); PPO only
    absorbing: bool = True  # DAC absorbing states for terminal steps; False: ML-Agents' GAIL
    time_feature: bool = False  # let D see the env's t / max_steps (ML-Agents: it did)
    ignore_obs: list[Annotated[int, Field(ge=0)]] = Field(default_factory=list)

    def settings(self) -> GAILSettings:
        data = self.model_dump(exclude={"gamma"})
        return GAILSettings(**data | {"ignore_obs": tuple(data["ignore_obs"])})


class RewardSignals(_Model):
    extrinsic: ExtrinsicSignal = Field(default_factory=ExtrinsicSignal)
    gail: GAILSignal | None = None


class BehavioralCloningConfig(_Model):
    """BC term; the rate decays to 0 at `steps` (absolute) or `steps_fraction` of the run."""

    strength: Annotated[float, Field(ge=0)] = 1.0
    steps: Annotated[int, Field(ge=0)] | None = None
    steps_fraction: Fraction | None = None
    loss: Literal["mse", "nll"] = "mse"
    num_epoch: PositiveInt = 3
    batch_size: PositiveInt = 512
    samples_per_update: Annotated[int, Field(ge=0)] = 0
    q_filter: QFilterConfig | None = None  # PPO: pull only where the demo beats V(s)
    pretrain_steps: Annotated[int, Field(ge=0)] = 0  # PPO: start at the clone (mean-MSE steps)

    @model_validator(mode="after")
    def _one_schedule(self) -> BehavioralCloningConfig:
        if self.steps is not None and self.steps_fraction is not None:
            raise ValueError("give either steps or steps_fraction, not both")
        return self

    def resolved_steps(self, max_steps: int) -> int:
        if self.steps_fraction is not None:
            return round(self.steps_fraction * max_steps)
        return self.steps or 0

    def settings(self, max_steps: int) -> BCSettings:
        fields = self.model_dump(exclude={"steps", "steps_fraction", "q_filter"})
        q_filter = self.q_filter.settings() if self.q_filter is not None else None
        return BCSettings(steps=self.resolved_steps(max_steps), q_filter=q_filter, **fields)


class DenseRewardSchedule(_Model):
    """Dense shaping from step 0 until `until_step` / `until_fraction` (default: the whole run)."""

    enabled: bool = True
    until_step: Annotated[int, Field(ge=0)] | None = None
    until_fraction: Fraction | None = None

    @model_validator(mode="after")
    def _one_switch(self) -> DenseRewardSchedule:
        if self.until_step is not None and self.until_fraction is not None:
            raise ValueError("give either until_step or until_fraction, not both")
        return self

    def switch_step(self, max_steps: int) -> int:
        """Env step at which dense shaping goes off (0 if disabled)."""
        if not self.enabled:
            return 0
        if self.until_fraction is not None:
            return round(self.until_fraction * max_steps)
        return self.until_step if self.until_step is not None else max_steps


class SampleWeights(_Model):
    """Provenance-label IL weights (Sirius-style); off by default = uniform."""

    enabled: bool = False
    by_label: dict[int, Annotated[float, Field(ge=0)]] = Field(
        default_factory=lambda: dict(SIRIUS_LABEL_WEIGHTS)
    )

    def mapping(self) -> dict[int, float] | None:
        return dict(self.by_label) if self.enabled else None


class DemoSelection(_Model):
    """Which stored episodes to train on: filters plus the number of episodes to take."""

    mode: Literal["vr", "av", "rollout"]
    status: Literal["pending", "accepted", "rejected"] = "accepted"
    fault: bool | None = None  # True: fault-clearance demos only; False: random scenes only
    limit: PositiveInt | None = None


class ValidationConfig(_Model):
    """Validated deployment (`trainer.validation`): every `checkpoint_every` env steps and at
    the end, the policy plays `episodes` validation scenes; the best one is deployed.
    Either 0: no validation, the final policy is deployed."""

    checkpoint_every: Annotated[int, Field(ge=0)] = 50_000
    episodes: Annotated[int, Field(ge=0)] = 100

    @property
    def enabled(self) -> bool:
        return self.checkpoint_every > 0 and self.episodes > 0


class TrainerConfig(_Model):
    """One method: algorithm, hyperparameters, reward signals, BC, schedules and demos."""

    method: str
    description: str = ""
    trainer_type: Literal["ppo", "sac"] = "ppo"
    max_steps: PositiveInt = 1_000_000
    seed: int = 0
    env: TrainingEnvSettings = Field(default_factory=TrainingEnvSettings)
    hyperparameters: Hyperparameters = Field(default_factory=PPOHyperparameters)
    network_settings: NetworkSettings = Field(default_factory=NetworkSettings)
    reward_signals: RewardSignals = Field(default_factory=RewardSignals)
    behavioral_cloning: BehavioralCloningConfig | None = None
    dense_reward: DenseRewardSchedule = Field(default_factory=DenseRewardSchedule)
    sample_weights: SampleWeights = Field(default_factory=SampleWeights)
    demos: list[DemoSelection] = Field(default_factory=list)
    rlpd: RLPDConfig | None = None  # SAC in the RLPD recipe (trainer/rlpd.py)
    checkpoint_interval: PositiveInt = 100_000
    keep_checkpoints: PositiveInt = 5
    validation: ValidationConfig = Field(default_factory=ValidationConfig)
    demo_anchor: AnchorConfig | None = None  # PPO: decaying DAPG / Kickstarting term
    jsrl: JSRLConfig | None = None  # PPO: BC-guide roll-ins on a shrinking curriculum

    @model_validator(mode="before")
    @classmethod
    def _tag_hyperparameters(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("hyperparameters", {}), dict):
            tag = data.get("trainer_type", "ppo")
            data = {
                **data,
                "hyperparameters": {**data.get("hyperparameters", {}), "trainer_type": tag},
            }
        return data

    @model_validator(mode="after")
    def _schedules_fit_the_run(self) -> TrainerConfig:
        problems = schedule_problems(self) + rlpd_problems(self)
        if problems:
            raise _CrossKeyError(problems)
        return self

    @property
    def uses_demos(self) -> bool:
        if self.rlpd is not None and self.rlpd.demo_fraction > 0:
            return True
        bc = self.behavioral_cloning is not None and self.behavioral_cloning.strength > 0
        gail = self.reward_signals.gail is not None and self.reward_signals.gail.strength > 0
        return bc or gail or self.demo_anchor is not None or self.jsrl is not None

    def bc_settings(self) -> BCSettings | None:
        return self.behavioral_cloning.settings(self.max_steps) if self.behavioral_cloning else None

    def gail_settings(self) -> GAILSettings | None:
        return self.reward_signals.gail.settings() if self.reward_signals.gail else None

    def with_overrides(self, **overrides: Any) -> TrainerConfig:
        """A re-validated copy, e.g. `with_overrides(max_steps=N, seed=S)`; dotted keys nest."""
        data = self.model_dump(mode="python")
        data["hyperparameters"] = self.hyperparameters.model_dump()
        for key, value in overrides.items():
            if value is None:
                continue
            *parents, leaf = key.split(".")
            node = data
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
        return validate_config(data, source=f"{self.method} (overridden)")


def schedule_problems(config: TrainerConfig) -> list[tuple[str, str]]:
    """Schedules that cannot happen within `max_steps`, and other cross-key contradictions."""
    total, hp = config.max_steps, config.hyperparameters
    bc, dense, gail = config.behavioral_cloning, config.dense_reward, config.reward_signals.gail
    beyond = f"is beyond the run (max_steps {total})"
    rollout = hp.n_steps * config.env.n_envs if isinstance(hp, PPOHyperparameters) else 0
    bc_end = bc.resolved_steps(total) if bc is not None else 0
    starts = hp.learning_starts if isinstance(hp, SACHyperparameters) else 0
    checks = [
        (
            bc is not None and bc.steps is not None and bc_end > total,
            "behavioral_cloning.steps",
            f"{bc_end} {beyond}",
        ),
        (
            dense.until_step is not None and dense.until_step > total,
            "dense_reward.until_step",
            f"{dense.until_step} {beyond}",
        ),
        (
            gail is not None and gail.gamma != config.reward_signals.extrinsic.gamma,
            "reward_signals.gail.gamma",
            "must equal reward_signals.extrinsic.gamma (one value head)",
        ),
        (
            isinstance(hp, PPOHyperparameters) and hp.batch_size > rollout,
            "hyperparameters.batch_size",
            f"{hp.batch_size} exceeds a rollout (n_steps × n_envs = {rollout})",
        ),
        (
            bc is not None and bc.pretrain_steps > 0 and not isinstance(hp, PPOHyperparameters),
            "behavioral_cloning.pretrain_steps",
            "applies to PPO only (SAC's BC pulls from its first update)",
        ),
        (
            gail is not None
            and gail.num_epoch is not None
            and not isinstance(hp, PPOHyperparameters),
            "reward_signals.gail.num_epoch",
            "applies to PPO only (SAC trains the discriminator once per gradient step)",
        ),
        (
            0 < bc_end <= starts,
            "behavioral_cloning.steps",
            f"BC ends at step {bc_end}, before SAC's learning_starts {starts}",
        ),
        (
            config.uses_demos and not config.demos,
            "demos",
            "behavioral_cloning / reward_signals.gail need a demo selection",
        ),
        (
            bool(config.demos) and not config.uses_demos,
            "demos",
            "demos are selected but neither behavioral_cloning nor reward_signals.gail is on",
        ),
    ]
    problems = [(key, message) for failed, key, message in checks if failed]
    return problems + guidance_problems(config)


def _key(loc: tuple[Any, ...]) -> str:
    parts = [
        str(p)
        for i, p in enumerate(loc)
        if not (i > 0 and loc[i - 1] == "hyperparameters" and p in ("ppo", "sac"))
    ]
    return ".".join(parts)


_MESSAGES = {"extra_forbidden": "unknown key", "missing": "required key is missing"}


def validate_config(data: Any, source: str = "config") -> TrainerConfig:
    """Validate a parsed mapping; every problem becomes one line of a `ConfigError`."""
    if not isinstance(data, dict):
        raise ConfigError(source, [("", f"expected a mapping of keys, got {type(data).__name__}")])
    try:
        return TrainerConfig.model_validate(data)
    except ValidationError as exc:
        errors = []
        for err in exc.errors():
            msg = _MESSAGES.get(err["type"], err["msg"])
            cause = err.get("ctx", {}).get("error")
            if isinstance(cause, _CrossKeyError):
                errors.extend(cause.problems)
                continue
            msg = msg.removeprefix("Value error, ")
            if (
                err["type"] not in _MESSAGES
                and "input" in err
                and not isinstance(err["input"], dict)
            ):
                msg = f"{msg} (got {err['input']!r})"
            errors.append((_key(err["loc"]), msg))
        raise ConfigError(source, errors) from None


def load_config(
    path: str | Path, steps: int | None = None, seed: int | None = None
) -> TrainerConfig:
    """Read and validate a method YAML; `steps` replaces `max_steps` before checking schedules."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), [("", f"cannot read: {exc.strerror}")]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), [("", f"not valid YAML: {exc}")]) from None
    if isinstance(data, dict):
        if steps is not None:
            data["max_steps"] = steps
        if seed is not None:
            data["seed"] = seed
    return validate_config(data, source=str(path))


def dump_config(config: TrainerConfig, path: str | Path) -> None:
    """Write a config as YAML that `load_config` reads back to an equal config."""
    data = config.model_dump(mode="json")
    data["hyperparameters"] = config.hyperparameters.model_dump(mode="json")
    if data.get("rlpd") is None:  # off: the text of configs from before the key existed
        data.pop("rlpd", None)
    _drop_unset_guidance(data)
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


def _drop_unset_guidance(data: dict[str, Any]) -> None:
    """Leave the optional guidance keys out when off, so a config from before they existed
    dumps to the same text (the experiment reuses a run by comparing its config.yaml)."""
    for section, key in ((data, "demo_anchor"), (data, "jsrl"),
                         (data.get("network_settings") or {}, "log_std_min"),
                         (data.get("behavioral_cloning") or {}, "q_filter")):  # fmt: skip
        if key in section and section[key] is None:
            del section[key]
