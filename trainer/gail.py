"""GAIL: a discriminator between demo and policy steps whose confusion becomes a reward.

As in ML-Agents (which the paper used): a 2×128 Swish MLP on the observation (and, with
`use_actions`, the action), trained with binary cross-entropy plus a gradient penalty
(`gradient_penalty` × (‖∇D‖ − 1)² on random interpolations of expert and policy inputs); with
`use_vail` a variational information bottleneck (VAIL) whose β adapts to keep the KL at
`vail_mutual_information`. The reward is `strength × −log(1 − D(s, a))`, always ≥ 0 (so keep
the strength low against a sparse extrinsic reward: a positive reward per step favours long
episodes). The algorithms add it to the extrinsic reward before advantages / TD targets, and run
one discriminator step per RL minibatch through `update`.

Actions fed to the discriminator are in the env's action space for both demos and policy (the
algorithms clip or unscale their stored actions first). Per-sample weights scale the expert
term of the loss.

**Absorbing states** (DAC, Kostrikov et al. 2019; `absorbing`, on by default): an episode that
*terminates* (a grasp, a collision: the env's `terminated`, a demo's `dones`) continues, for
the discriminator, into an absorbing state that loops on itself forever. D's input carries an
indicator column, 0 for every real step and 1 for the absorbing state (whose observation and
action columns are zeros); each terminal step of the demos and of the policy adds one
absorbing sample to its side. The absorbing state's reward `r_abs` is learnt like any other,
and the algorithms add its discounted infinite tail, `γ / (1 − γ) × r_abs`
(`terminal_bonus`), to the reward of a terminal step. A *truncated* episode (time-out) is not
terminal: no absorbing sample, no bonus, the RL algorithm bootstraps it as before. Without
absorbing states a reward that is never negative pays for staying in the episode (hovering);
with them, ending the episode is worth what the discriminator thinks of ending it.

**No time feature**: `drop_obs` columns (the twin's obs[31] = t / max_steps, see
`TIME_FEATURES`) are removed from D's input, for demos and policy alike; otherwise D pays
the demonstrator's pace (issue 14, item 4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

EPSILON = 1e-7  # ML-Agents' bound on D inside the log
_Weights = TypeVar("_Weights", th.Tensor, None)  # expert samples carry weights, policy ones none

# Observation columns that tell the discriminator how far into the episode a step is: the
# elapsed fraction t / max_steps (obs[31] of the twin, v1 to v3; see their class docstrings).
TIME_FEATURES: dict[str, tuple[int, ...]] = {
    "avstudio/BinPicking-v1": (31,),
    "avstudio/BinPicking-v2": (31,),
    "avstudio/BinPicking-v3": (31,),
}


def time_features(env_id: str | None) -> tuple[int, ...]:
    """The time-feature columns of an env id (none for an env this table does not know)."""
    return TIME_FEATURES.get(env_id or "", ())


@dataclass(frozen=True)
class GAILSettings:
    """Discriminator and reward hyperparameters (ML-Agents names and defaults).

    :param strength: factor of the GAIL reward added to the extrinsic reward
    :param use_actions: discriminate (obs, action) pairs instead of observations alone
    :param use_vail: variational bottleneck on the discriminator's encoding
    :param learning_rate: Adam learning rate of the discriminator
    :param hidden_units: width of each hidden layer
    :param num_layers: number of hidden layers
    :param gradient_penalty: weight of the gradient penalty
    :param batch_size: policy (and expert) samples per discriminator step; None = the RL
        algorithm's minibatch, as in ML-Agents. Smaller is cheaper: the step count stays one
        per RL minibatch, each looks at a random part of it.
    :param num_epoch: passes over the rollout per update; None = the RL algorithm's epochs,
        i.e. one discriminator step per RL minibatch (ML-Agents). The discriminator's steps
        are the main IL cost (a gradient penalty needs a double backward), so fewer passes
        than PPO's 10 epochs keep the overhead down; PPO-only.
    :param absorbing: absorbing states for terminal steps (DAC; see the module docstring);
        False: ML-Agents' GAIL, where an episode's end is invisible to the discriminator
    :param time_feature: let D see the env's time feature (`TIME_FEATURES`); False drops it
    :param ignore_obs: further observation columns D never sees (an env of your own)
    :param vail_z_size: size of the VAIL encoding
    :param vail_mutual_information: KL target of the bottleneck
    :param vail_beta_lr: step size of the adaptive β
    """

    strength: float = 0.1
    use_actions: bool = False
    use_vail: bool = False
    learning_rate: float = 3e-4
    hidden_units: int = 128
    num_layers: int = 2
    gradient_penalty: float = 10.0
    batch_size: int | None = None
    num_epoch: int | None = None
    absorbing: bool = True
    time_feature: bool = False
    ignore_obs: tuple[int, ...] = ()
    vail_z_size: int = 128
    vail_mutual_information: float = 0.5
    vail_beta_lr: float = 1e-4


class Discriminator(nn.Module):
    """MLP with Swish (SiLU) returning a logit, plus the VAIL encoding mean when enabled."""

    def __init__(self, in_dim: int, settings: GAILSettings) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = in_dim
        for _ in range(settings.num_layers):
            layers += [nn.Linear(width, settings.hidden_units), nn.SiLU()]
            width = settings.hidden_units
        self.encoder = nn.Sequential(*layers)
        self.use_vail = settings.use_vail
        if self.use_vail:
            self.z_mu = nn.Linear(width, settings.vail_z_size)
            self.z_log_sigma = nn.Parameter(th.zeros(settings.vail_z_size))
            width = settings.vail_z_size
        self.head = nn.Linear(width, 1)

    def forward(
        self, x: th.Tensor, noise: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Logit of D(x) (and the VAIL mean); `noise` samples the bottleneck, None uses its mean."""
        hidden = self.encoder(x)
        if not self.use_vail:
            return self.head(hidden).squeeze(-1), None
        mu = self.z_mu(hidden)
        z = mu if noise is None else mu + noise * self.z_log_sigma.exp()
        return self.head(z).squeeze(-1), mu


class GAIL:
    """The discriminator, its optimizer and the reward it gives.

    :param expert_obs: demo observations (N, ...) on the device
    :param expert_actions: demo actions (N, act_dim) in env space
    :param weights: per-sample weights of the demo steps (N,), mean 1
    :param settings: hyperparameters
    :param seed: seeds minibatch sampling, interpolation and VAIL noise
    :param expert_dones: (N,) bool, True where a demo step *terminated* its episode (the
        demos' `dones`: terminations only); with `settings.absorbing`, each adds an absorbing
        sample to the expert side
    :param gamma: the RL discount, for the absorbing state's tail (`terminal_bonus`)
    :param drop_obs: observation columns D never sees (resolved by the algorithm: the env's
        time feature unless `settings.time_feature`, plus `settings.ignore_obs`)
    """

    def __init__(
        self,
        expert_obs: th.Tensor,
        expert_actions: th.Tensor,
        weights: th.Tensor,
        settings: GAILSettings,
        seed: int,
        *,
        expert_dones: th.Tensor | None = None,
        gamma: float = 0.99,
        drop_obs: tuple[int, ...] = (),
    ) -> None:
        if settings.absorbing and not 0.0 < gamma < 1.0:
            raise ValueError(f"absorbing states need a discount in (0, 1), got {gamma!r}")
        self.settings, self.gamma = settings, float(gamma)
        self.expert_obs, self.expert_actions, self.weights = expert_obs, expert_actions, weights
        self.device = expert_obs.device
        n_obs = int(np.prod(expert_obs.shape[1:]))
        bad = [i for i in drop_obs if not 0 <= i < n_obs]
        if bad:
            raise ValueError(f"drop_obs {bad} outside the observation's {n_obs} columns")
        keep = [i for i in range(n_obs) if i not in set(drop_obs)]
        self.keep = th.as_tensor(keep, dtype=th.long, device=self.device)
        self.dropped = tuple(sorted(set(drop_obs)))
        if expert_dones is None:
            expert_dones = th.zeros(len(expert_obs), dtype=th.bool, device=self.device)
        self.expert_dones = expert_dones.to(self.device).bool()
        self.expert_x, self.expert_w = self._with_absorbing(
            self._inputs(expert_obs, expert_actions), weights, self.expert_dones
        )
        self.discriminator = Discriminator(self.expert_x.shape[1], settings).to(self.device)
        self.optimizer = th.optim.Adam(self.discriminator.parameters(), lr=settings.learning_rate)
        self.generator = th.Generator().manual_seed(int(seed))
        self.beta = 0.0

    def _inputs(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """D's input for real steps: kept observation columns (+ action) (+ indicator 0)."""
        flat = obs.reshape(len(obs), -1).float().index_select(1, self.keep.to(obs.device))
        parts = [flat, actions.float()] if self.settings.use_actions else [flat]
        if self.settings.absorbing:
            parts.append(th.zeros((len(obs), 1), device=obs.device))
        return th.cat(parts, dim=1)

    def absorbing_inputs(self, n: int) -> th.Tensor:
        """`n` copies of the absorbing state's input: zeros, indicator 1."""
        width = len(self.keep) + (self.expert_actions.shape[1] if self.settings.use_actions else 0)
        x = th.zeros((n, width + 1), device=self.device)
        x[:, -1] = 1.0
        return x

    def _with_absorbing(
        self, x: th.Tensor, w: _Weights, terminals: th.Tensor | None
    ) -> tuple[th.Tensor, _Weights]:
        """Append one absorbing sample per terminal step (weighted as that step)."""
        if not self.settings.absorbing or terminals is None or not bool(terminals.any()):
            return x, w
        mask = terminals.to(x.device).bool().reshape(-1)
        x = th.cat([x, self.absorbing_inputs(int(mask.sum()))])
        return x, None if w is None else th.cat([w, w[mask]])

    def _noise(self, n: int) -> th.Tensor | None:
        if not self.settings.use_vail:
            return None
        return th.randn((n, self.settings.vail_z_size), generator=self.generator).to(self.device)

    def _reward_of(self, x: th.Tensor) -> th.Tensor:
        logit, _ = self.discriminator(x)
        return -self.settings.strength * th.log(1.0 - th.sigmoid(logit) * (1.0 - EPSILON))

    @th.no_grad()
    def reward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """strength × −log(1 − D(s, a)) per sample (the bottleneck's mean, no noise)."""
        return self._reward_of(self._inputs(obs, actions))

    @th.no_grad()
    def terminal_bonus(self) -> float:
        """What a terminal step earns on top of its own reward: the absorbing state's reward
        for ever after, γ / (1 − γ) × r_abs; 0 without absorbing states."""
        if not self.settings.absorbing:
            return 0.0
        r_abs = float(self._reward_of(self.absorbing_inputs(1))[0])
        return self.gamma / (1.0 - self.gamma) * r_abs

    def loss(
        self, expert_x: th.Tensor, expert_w: th.Tensor, policy_x: th.Tensor
    ) -> tuple[th.Tensor, dict[str, float]]:
        """BCE (+ VAIL) + gradient penalty on one pair of minibatches; also the accuracies."""
        n = len(expert_x)
        logits, mus = self.discriminator(
            th.cat([expert_x, policy_x]), self._noise(n + len(policy_x))
        )
        e_logit, p_logit = logits[:n], logits[n:]
        # −log D(expert) − log(1 − D(policy)), written with logits for stability
        bce = (F.softplus(-e_logit) * expert_w).mean() + F.softplus(p_logit).mean()
        loss = bce
        with th.no_grad():
            stats = {
                "gail/expert_acc": (e_logit > 0).float().mean().item(),
                "gail/policy_acc": (p_logit < 0).float().mean().item(),
                "gail/expert_estimate": th.sigmoid(e_logit).mean().item(),
                "gail/policy_estimate": th.sigmoid(p_logit).mean().item(),
            }
        if self.settings.use_vail:
            assert mus is not None
            log_sigma = self.discriminator.z_log_sigma
            mu_sq = mus.pow(2)
            kl = 0.5 * (mu_sq + (2 * log_sigma).exp() - 1.0 - 2 * log_sigma).sum(dim=1).mean()
            gap = kl - self.settings.vail_mutual_information
            loss = loss + self.beta * gap
            self.beta = max(0.0, self.beta + self.settings.vail_beta_lr * gap.item())
            stats |= {"gail/kl": kl.item(), "gail/beta": self.beta}
        if self.settings.gradient_penalty > 0:
            m = min(n, len(policy_x))
            alpha = th.rand((m, 1), generator=self.generator).to(self.device)
            mixed = (alpha * expert_x[:m] + (1 - alpha) * policy_x[:m]).requires_grad_(True)
            logit, _ = self.discriminator(mixed, self._noise(m))
            (grad,) = th.autograd.grad(th.sigmoid(logit).sum(), mixed, create_graph=True)
            penalty = ((grad.pow(2).sum(dim=1) + EPSILON).sqrt() - 1.0).pow(2).mean()
            loss = loss + self.settings.gradient_penalty * penalty
            stats["gail/grad_penalty"] = penalty.item()
        stats["gail/bce"] = bce.item()
        stats["gail/loss"] = loss.item()
        return loss, stats

    def update(
        self,
        policy_obs: th.Tensor,
        policy_actions: th.Tensor,
        n_steps: int,
        batch_size: int,
        terminals: th.Tensor | None = None,
    ) -> dict[str, float]:
        """`n_steps` discriminator steps, each on a policy minibatch and an expert minibatch.

        Policy minibatches walk through shuffled `policy_obs` (like the RL epochs do); expert
        minibatches of the same size are drawn uniformly from the demos. `batch_size` is the
        RL minibatch size, used unless the settings give their own. `terminals` (bool per
        policy step: terminated, not truncated) add the policy's absorbing samples.
        """
        policy_x, _ = self._with_absorbing(
            self._inputs(policy_obs, policy_actions), None, terminals
        )
        n_policy, n_expert = len(policy_x), len(self.expert_x)
        batch = min(self.settings.batch_size or batch_size, n_policy)
        per_pass = n_policy // batch
        order = th.empty(0, dtype=th.long)
        history: list[dict[str, float]] = []
        for step in range(n_steps):
            if step % per_pass == 0:
                order = th.randperm(n_policy, generator=self.generator)
            p_idx = order[(step % per_pass) * batch : (step % per_pass + 1) * batch].to(self.device)
            e_idx = th.randint(n_expert, (batch,), generator=self.generator).to(self.device)
            loss, stats = self.loss(self.expert_x[e_idx], self.expert_w[e_idx], policy_x[p_idx])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            history.append(stats)
        if not history:
            return {}
        out = {k: float(np.mean([h[k] for h in history])) for k in history[0]}
        if self.settings.absorbing:
            out["gail/terminal_bonus"] = self.terminal_bonus()
        return out

    def state_dict(self) -> dict[str, Any]:
        """Discriminator, optimizer, β and RNG, for checkpoints."""
        return {
            "discriminator": self.discriminator.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "beta": self.beta,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        """Restore `state_dict()` output (SB3's `set_parameters` calls this)."""
        self.discriminator.load_state_dict(state["discriminator"], strict=strict)
        self.optimizer.load_state_dict(state["optimizer"])
        self.beta = float(state["beta"])
        self.generator.set_state(state["generator"])
