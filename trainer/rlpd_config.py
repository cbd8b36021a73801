"""The `rlpd:` section of a method config (SAC only): RLPD's options, see `trainer.rlpd`.

Update-to-data is SB3's `hyperparameters.gradient_steps` (critic steps per env step with
`train_freq: 1` and one env); the demo rows' sampling weights are `sample_weights`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from trainer.rlpd import RLPDSettings


class RLPDConfig(BaseModel):
    """RLPD's options; the defaults are the paper's (10 LayerNorm critics, 2-of-10 target)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    demo_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    n_critics: Annotated[int, Field(ge=1, le=64)] = 10
    target_subset: Annotated[int, Field(ge=1)] = 2
    layer_norm: bool = True
    actor_q: Literal["mean", "min"] = "mean"
    actor_every_step: bool = False

    def settings(self) -> RLPDSettings:
        return RLPDSettings(**self.model_dump())


def rlpd_problems(config: Any) -> list[tuple[str, str]]:
    """What a config with an `rlpd` section cannot do (TrainerConfig's cross-key check)."""
    rlpd = getattr(config, "rlpd", None)
    if rlpd is None:
        return []
    checks = [
        (config.trainer_type != "sac", "rlpd", "needs trainer_type: sac"),
        (
            rlpd.target_subset > rlpd.n_critics,
            "rlpd.target_subset",
            f"{rlpd.target_subset} exceeds rlpd.n_critics {rlpd.n_critics}",
        ),
        (
            config.behavioral_cloning is not None or config.reward_signals.gail is not None,
            "rlpd",
            "learns from demos by sampling them: leave behavioral_cloning and gail out",
        ),
    ]
    return [(key, message) for failed, key, message in checks if failed]
