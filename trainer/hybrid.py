"""What HybridPPO and HybridSAC share: demos, the BC and GAIL modules, and their persistence.

An algorithm mixes this in *before* its SB3 base (`class HybridPPO(HybridMixin, PPO)`), calls
`_init_imitation` in `__init__` and `_setup_imitation` at the end of `_setup_model`, and then
only decides *where* the two terms enter its update.

Checkpoints: BC and GAIL state (optimizers, discriminator, RNGs) are saved in the SB3 zip next
to the policy. Demos are not: pass them again to `load(path, env=..., demos=...)` to resume
training. Loading without demos gives a model for inference only (IL state dropped), and
training such a model raises instead of silently running plain RL.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from gymnasium import spaces

from trainer.bc import BCSettings, BehavioralCloning, LogProbFn, SampleFn, policy_space_actions
from trainer.demos import check_demos, sample_weights
from trainer.gail import GAIL, GAILSettings, time_features

_MODULES = ("bc", "gail")

if TYPE_CHECKING:  # the mixin always sits before an SB3 algorithm (see the module docstring)
    from stable_baselines3.common.base_class import BaseAlgorithm as _AlgorithmBase
else:
    _AlgorithmBase = object


class HybridMixin(_AlgorithmBase):
    """Holds the IL terms of a hybrid algorithm; see the module docstring."""

    demos: Any
    bc_settings: BCSettings | None
    gail_settings: GAILSettings | None
    label_weights: dict[int, float] | None
    bc: BehavioralCloning | None
    gail: GAIL | None
    gamma: float  # the discount of the algorithm it is mixed into

    def _init_imitation(
        self,
        demos: Any,
        behavioral_cloning: BCSettings | None,
        gail: GAILSettings | None,
        label_weights: Mapping[int, float] | None,
    ) -> None:
        """Store the IL options; a term with strength 0 counts as switched off."""
        self.demos = demos
        self.bc_settings = behavioral_cloning
        self.gail_settings = gail
        self.label_weights = dict(label_weights) if label_weights is not None else None
        self.bc = None
        self.gail = None
        self._imitation_detached = False

    @property
    def uses_demos(self) -> bool:
        """Whether any IL term is switched on."""
        return self.bc_settings is not None or self.gail_settings is not None

    def _setup_imitation(
        self,
        actor_parameters: Iterable[th.nn.Parameter],
        sample_fn: SampleFn,
        log_prob_fn: LogProbFn,
    ) -> None:
        """Build the BC and GAIL modules on the (new) policy; called by `_setup_model`."""
        self.bc = None
        self.gail = None
        self._imitation_detached = False
        if self.bc_settings is not None and self.bc_settings.strength <= 0:
            self.bc_settings = None
        if self.gail_settings is not None and self.gail_settings.strength <= 0:
            self.gail_settings = None
        if not self.uses_demos:
            return
        if self.demos is None:
            self._imitation_detached = True  # e.g. `load(path)` for inference
            return
        check_demos(self.demos, self.observation_space, self.action_space)
        vec_normalize = self.get_vec_normalize_env()
        if vec_normalize is not None and vec_normalize.norm_obs:
            raise ValueError(
                "BC and GAIL compare raw demo observations with the policy's: "
                "VecNormalize(norm_obs=True) is not supported with demos"
            )
        device = self.device
        obs = th.as_tensor(np.asarray(self.demos.obs, dtype=np.float32), device=device)
        env_actions = np.asarray(self.demos.actions, dtype=np.float32)
        weights = th.as_tensor(sample_weights(self.demos, self.label_weights), device=device)
        seed = int(self.seed) if self.seed is not None else int(np.random.randint(2**31 - 1))
        if self.bc_settings is not None:
            actions = policy_space_actions(self.policy, env_actions, self.bc_settings.loss)
            self.bc = BehavioralCloning(
                actor_parameters,
                sample_fn,
                log_prob_fn,
                obs,
                th.as_tensor(actions, device=device),
                weights,
                self.bc_settings,
                base_lr=self.lr_schedule(1.0),
                seed=seed + 1,
            )
        if self.gail_settings is not None:
            settings = self.gail_settings
            drop = set(settings.ignore_obs)
            if not settings.time_feature:
                drop |= set(time_features(self._env_id()))
            self.gail = GAIL(
                obs,
                th.as_tensor(env_actions, device=device),
                weights,
                settings,
                seed=seed + 2,
                expert_dones=th.as_tensor(np.asarray(self.demos.dones, dtype=bool), device=device),
                gamma=float(self.gamma),
                drop_obs=tuple(sorted(drop)),
            )

    def _env_id(self) -> str | None:
        """The Gymnasium id of the training env (its `spec`), None when it has none."""
        env = getattr(self, "env", None)
        if env is None:
            return None
        try:
            spec = env.get_attr("spec", [0])[0]
        except (AttributeError, IndexError):
            return None
        return getattr(spec, "id", None)

    def _check_imitation_attached(self) -> None:
        if self._imitation_detached:
            raise RuntimeError(
                f"{type(self).__name__} was loaded without demos but its config uses "
                "behavioral cloning / GAIL: pass demos=... to load() to keep training"
            )

    def _record(self, stats: dict[str, float]) -> None:
        for key, value in stats.items():
            self.logger.record(key, value)

    def _env_actions(self, policy_actions: th.Tensor, squashed: bool) -> th.Tensor:
        """Stored policy actions → the env-space actions the env executed."""
        space = self.action_space
        assert isinstance(space, spaces.Box)  # check_demos refuses any other action space
        low = th.as_tensor(space.low, device=policy_actions.device)
        high = th.as_tensor(space.high, device=policy_actions.device)
        if squashed:  # SB3 stores actions scaled to [-1, 1] and unscales before env.step
            return low + 0.5 * (policy_actions + 1.0) * (high - low)
        return th.clamp(policy_actions, low, high)  # SB3 clips Gaussian samples to the Box

    # --- SB3 persistence hooks -----------------------------------------------------------

    def _excluded_save_params(self) -> list[str]:
        transient = ["demos", *_MODULES, "_imitation_detached", "_gail_batch", "_gail_rewards"]
        return [*super()._excluded_save_params(), *transient]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [
            *state_dicts,
            *(m for m in _MODULES if getattr(self, m, None) is not None),
        ], variables

    def set_parameters(
        self,
        load_path_or_dict: str | dict[str, Any],
        exact_match: bool = True,
        device: Any = "auto",
    ) -> None:
        """SB3's `set_parameters`, dropping BC/GAIL state when loaded for inference only."""
        if isinstance(load_path_or_dict, dict):
            load_path_or_dict = {
                k: v
                for k, v in load_path_or_dict.items()
                if k not in _MODULES or getattr(self, k, None) is not None
            }
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)


def count_minibatches(n_samples: int, batch_size: int) -> int:
    """How many minibatches SB3's rollout `get(batch_size)` yields per epoch."""
    return -(-n_samples // batch_size)
