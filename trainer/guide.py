"""A frozen BC policy: the Kickstarting teacher of the demo anchor and JSRL's guide.

`pretrain_bc_policy` copies the learner's policy (same network, so it loads the same way),
fits its **mean** action to the demo actions with its own Adam for a fixed number of
minibatches (log σ and the critic untouched) and freezes it. Its shuffling uses its own
generator, so building it does not move the learner's random stream.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy


def pretrain_bc_policy(
    policy: ActorCriticPolicy,
    obs: th.Tensor,
    actions: th.Tensor,
    weights: th.Tensor,
    *,
    steps: int,
    lr: float,
    batch_size: int,
    seed: int,
) -> ActorCriticPolicy:
    """A frozen copy of `policy` after `steps` mean-MSE Adam steps on the demos."""
    from trainer.ppo import actor_parameters  # ppo imports this module's users

    teacher = copy.deepcopy(policy)
    teacher.set_training_mode(True)
    params = actor_parameters(teacher)
    optimizer = th.optim.Adam(params, lr=lr)
    generator = th.Generator().manual_seed(int(seed))
    n = len(obs)
    batch = min(batch_size, n)
    for _ in range(steps):
        idx = th.randint(n, (batch,), generator=generator).to(obs.device)
        mean = teacher.get_distribution(obs[idx]).get_actions(deterministic=True)
        loss = (((mean - actions[idx]) ** 2).mean(dim=1) * weights[idx]).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    teacher.set_training_mode(False)
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher


def numpy_actor(policy: ActorCriticPolicy) -> Callable[[np.ndarray], np.ndarray]:
    """obs (obs_dim,) -> the policy's mean action, clipped to its Box (what the env runs)."""
    space = policy.action_space
    assert isinstance(space, spaces.Box)  # continuous control: PPO's guide acts in a Box
    low, high = space.low, space.high

    def act(obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            x = th.as_tensor(np.asarray(obs, dtype=np.float32)[None], device=policy.device)
            mean = policy.get_distribution(x).get_actions(deterministic=True)
        return np.clip(mean.cpu().numpy()[0], low, high)

    return act
