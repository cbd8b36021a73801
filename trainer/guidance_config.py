"""Config sections of the demo-guided PPO methods beyond the paper (issue 14, (a)-(c)).

Kept out of `trainer.config` so that file stays the paper's keys; `TrainerConfig` holds these
as `behavioral_cloning.q_filter`, `demo_anchor` and `jsrl`. Each is absent (off) by default.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from trainer.anchor import AnchorSettings
from trainer.jsrl import JSRLSettings
from trainer.qfilter import QFilterSettings

if TYPE_CHECKING:
    from trainer.config import TrainerConfig

PositiveInt = Annotated[int, Field(ge=1)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class QFilterConfig(_Model):
    """BC pulls only where the demo's return beats V(s) (`trainer.qfilter`)."""

    mode: Literal["q", "awac"] = "q"
    beta: Annotated[float, Field(gt=0)] = 0.1
    max_weight: Annotated[float, Field(gt=0)] = 20.0

    def settings(self) -> QFilterSettings:
        return QFilterSettings(**self.model_dump())


class AnchorConfig(_Model):
    """A decaying demo term inside PPO's objective (`trainer.anchor`): DAPG or Kickstarting."""

    kind: Literal["dapg", "kl"] = "dapg"
    weight: Annotated[float, Field(ge=0)] = 0.1
    decay: Literal["linear", "exponential"] = "linear"
    steps: Annotated[int, Field(ge=0)] | None = None
    steps_fraction: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    batch_size: PositiveInt = 256
    pretrain_steps: Annotated[int, Field(ge=0)] = 2000

    @model_validator(mode="after")
    def _one_schedule(self) -> AnchorConfig:
        if self.steps is not None and self.steps_fraction is not None:
            raise ValueError("give either steps or steps_fraction, not both")
        return self

    def settings(self, max_steps: int) -> AnchorSettings:
        steps = (
            round(self.steps_fraction * max_steps)
            if self.steps_fraction is not None
            else self.steps or 0
        )
        fields = self.model_dump(exclude={"steps", "steps_fraction"})
        return AnchorSettings(steps=steps, **fields)


class JSRLConfig(_Model):
    """Guide roll-ins from a BC policy with a shrinking horizon (`trainer.jsrl`)."""

    horizon: Annotated[int, Field(ge=0)] = 40
    stages: PositiveInt = 4
    success_threshold: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    window: PositiveInt = 50
    pretrain_steps: Annotated[int, Field(ge=0)] = 2000

    def settings(self) -> JSRLSettings:
        return JSRLSettings(**self.model_dump())


def guidance_problems(config: TrainerConfig) -> list[tuple[str, str]]:
    """Cross-key contradictions of these sections (for `trainer.config.schedule_problems`)."""
    ppo = config.trainer_type == "ppo"
    bc = config.behavioral_cloning
    problems = []
    if not ppo and config.demo_anchor is not None:
        problems.append(("demo_anchor", "applies to PPO only (trainer_type: ppo)"))
    if not ppo and config.jsrl is not None:
        problems.append(("jsrl", "applies to PPO only (trainer_type: ppo)"))
    if not ppo and bc is not None and bc.q_filter is not None:
        problems.append(("behavioral_cloning.q_filter", "applies to PPO only (its V(s))"))
    if config.jsrl is not None and config.env.vec_env != "dummy":
        problems.append(("jsrl", "needs env.vec_env: dummy (the guide runs in this process)"))
    return problems
