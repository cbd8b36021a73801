"""The algorithm sections of a method config: the env to train in, SB3's PPO or SAC arguments
(`hyperparameters`, picked by `trainer_type`) and the actor/critic MLPs (`network_settings`).

Kept out of `trainer.config` so that file holds the IL keys (reward signals, BC, schedules,
demos), the cross-key checks and the loader; `TrainerConfig` holds these as `env`,
`hyperparameters` and `network_settings`, and `trainer.config` re-exports them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
PositiveInt = Annotated[int, Field(ge=1)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class TrainingEnvSettings(_Model):
    """Which env to train in and how many copies step in parallel."""

    id: str = "avstudio/BinPicking-v1"
    n_envs: PositiveInt = 8
    vec_env: Literal["dummy", "subproc"] = "dummy"
    kwargs: dict[str, Any] = Field(default_factory=dict)


class PPOHyperparameters(_Model):
    """SB3 PPO arguments (the discount lives in `reward_signals.extrinsic.gamma`)."""

    trainer_type: Literal["ppo"] = Field(default="ppo", exclude=True)
    learning_rate: Annotated[float, Field(gt=0)] = 3e-4
    learning_rate_schedule: Literal["constant", "linear"] = "linear"
    n_steps: PositiveInt = 1024
    batch_size: PositiveInt = 512
    n_epochs: PositiveInt = 3
    gae_lambda: Fraction = 0.95
    clip_range: Annotated[float, Field(gt=0)] = 0.2
    ent_coef: Annotated[float, Field(ge=0)] = 0.005
    vf_coef: Annotated[float, Field(ge=0)] = 0.5
    max_grad_norm: Annotated[float, Field(gt=0)] = 0.5
    normalize_advantage: bool = True


class SACHyperparameters(_Model):
    """SB3 SAC arguments (the discount lives in `reward_signals.extrinsic.gamma`)."""

    trainer_type: Literal["sac"] = Field(default="sac", exclude=True)
    learning_rate: Annotated[float, Field(gt=0)] = 3e-4
    learning_rate_schedule: Literal["constant", "linear"] = "constant"
    buffer_size: PositiveInt = 1_000_000
    learning_starts: Annotated[int, Field(ge=0)] = 1000
    batch_size: PositiveInt = 256
    tau: Annotated[float, Field(gt=0, le=1)] = 0.005
    train_freq: PositiveInt = 1
    gradient_steps: PositiveInt = 1
    ent_coef: float | Literal["auto"] = "auto"


Hyperparameters = Annotated[
    Annotated[PPOHyperparameters, Tag("ppo")] | Annotated[SACHyperparameters, Tag("sac")],
    Discriminator(lambda v: v.get("trainer_type") if isinstance(v, dict) else v.trainer_type),
]


class NetworkSettings(_Model):
    """Actor and critic MLPs (ML-Agents `network_settings`)."""

    hidden_units: PositiveInt = 128
    num_layers: PositiveInt = 2
    activation: Literal["tanh", "relu", "swish"] = "tanh"
    log_std_init: float = 0.0
    log_std_min: float | None = None  # PPO: a floor under log σ (None: no floor)
