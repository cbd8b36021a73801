"""A smooth demo anchor inside PPO's policy-gradient step, and a floor under log σ.

The paper's BC is a separate optimizer whose rate falls to 0 at a fixed step: the policy it
holds is not a PPO optimum, and it is let go at once. The anchor is a term of PPO's own
objective, `L_PPO + w(t) × L_anchor`, whose weight decays smoothly (`AnchorSettings.weight_at`):

- `kind="dapg"` (Rajeswaran et al. 2018): `L_anchor` = −log π(a_demo | s) on a demo
  minibatch, with σ held fixed (the gradient moves the mean only: `Σ (μ − a)² / 2σ²`, so the
  anchor cannot shrink the exploration noise; issue 14, item 3);
- `kind="kl"` (Kickstarting, Schmitt et al. 2018): KL(π_teacher ‖ π) on states of the current
  rollout, the teacher a frozen BC policy (`trainer.guide`), σ again held at the learner's:
  `Σ (μ_teacher − μ) / 2σ²`.

How it enters PPO without forking `PPO.train`: a pre-step hook on the policy's optimizer adds
`∇(w × L_anchor)` to the gradients PPO's minibatch left there (after PPO clipped its own to
`max_grad_norm`; the anchor's is clipped to the same norm on its own). At weight 0 the hook
returns before touching anything, so the run is PPO's, step for step.

`LogStdFloor` is a post-step hook that clamps PPO's log σ to `log_std_min` (and at setup).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy


@dataclass(frozen=True)
class AnchorSettings:
    """:param kind: "dapg" (demo NLL) or "kl" (KL to a frozen BC teacher on rollout states)
    :param weight: w at step 0
    :param decay: "linear" (w reaches 0 at `steps`) or "exponential" (halves every `steps`)
    :param steps: env steps of the decay; 0 keeps w constant
    :param batch_size: demo (dapg) or rollout (kl) samples per PPO minibatch step
    :param pretrain_steps: Adam steps of the teacher's BC fit (kl)
    """

    kind: Literal["dapg", "kl"] = "dapg"
    weight: float = 0.1
    decay: Literal["linear", "exponential"] = "linear"
    steps: int = 0
    batch_size: int = 256
    pretrain_steps: int = 2000

    def weight_at(self, num_timesteps: int) -> float:
        """w(t): the configured decay; exactly 0 from `steps` on when linear."""
        if self.steps <= 0:
            return self.weight
        if self.decay == "linear":
            return self.weight * max(0.0, 1.0 - num_timesteps / self.steps)
        return self.weight * 0.5 ** (num_timesteps / self.steps)


def gaussian_mean_nll(mean: th.Tensor, target: th.Tensor, log_std: th.Tensor) -> th.Tensor:
    """Per-sample Σ (mean − target)² / 2σ², σ held fixed (the NLL's gradient on the mean)."""
    var = th.exp(2.0 * log_std.detach())
    return (((mean - target) ** 2) / (2.0 * var)).sum(dim=-1)


class DemoAnchor:
    """The anchor term and its optimizer hook; see the module docstring.

    :param targets: (obs, weights) -> (batch obs, target actions, sample weights): demo
        minibatch (dapg) or rollout states with the teacher's means (kl)
    :param clock: the algorithm's `num_timesteps`
    """

    def __init__(
        self,
        settings: AnchorSettings,
        policy: ActorCriticPolicy,
        parameters: list[th.nn.Parameter],
        targets: Callable[[], tuple[th.Tensor, th.Tensor, th.Tensor] | None],
        clock: Callable[[], int],
        max_grad_norm: float,
    ) -> None:
        self.settings, self.policy, self.parameters = settings, policy, parameters
        self.targets, self.clock, self.max_grad_norm = targets, clock, max_grad_norm
        self.last_loss = 0.0
        self.n_steps = 0

    @property
    def weight(self) -> float:
        return self.settings.weight_at(self.clock())

    def loss(self, obs: th.Tensor, target: th.Tensor, weights: th.Tensor) -> th.Tensor:
        mean = self.policy.get_distribution(obs).get_actions(deterministic=True)
        log_std = getattr(self.policy, "log_std", th.zeros(mean.shape[-1]))
        return (gaussian_mean_nll(mean, target, log_std) * weights).mean()

    def pre_step(self, optimizer: th.optim.Optimizer, args: tuple, kwargs: dict) -> None:
        """Add ∇(w × L_anchor) to the gradients of PPO's minibatch (before `step`)."""
        w = self.weight
        if w <= 0.0:
            return
        batch = self.targets()
        if batch is None:
            return
        loss = w * self.loss(*batch)
        grads = th.autograd.grad(loss, self.parameters, allow_unused=True)
        pairs = [(p, g) for p, g in zip(self.parameters, grads, strict=True) if g is not None]
        norm = th.sqrt(sum(((g**2).sum() for _, g in pairs), th.zeros(())))
        scale = min(1.0, self.max_grad_norm / (float(norm) + 1e-6))
        for p, g in pairs:
            p.grad = g * scale if p.grad is None else p.grad + g * scale
        self.last_loss = float(loss.detach()) / w
        self.n_steps += 1


class LogStdFloor:
    """Keeps PPO's state-independent log σ at or above `minimum` after every step."""

    def __init__(self, log_std: th.nn.Parameter, minimum: float) -> None:
        self.log_std, self.minimum = log_std, float(minimum)
        self.clamp()

    def clamp(self) -> None:
        with th.no_grad():
            self.log_std.clamp_(min=self.minimum)

    def post_step(self, optimizer: th.optim.Optimizer, args: tuple, kwargs: dict) -> None:
        self.clamp()
