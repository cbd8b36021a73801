"""Q-filtered and advantage-weighted BC: a demo step pulls only where it beats the policy.

Nair et al. (2018) keep a BC sample only where the demo action's Q exceeds the policy's;
on the PPO path the critic is a value function, so the demo's own discounted return-to-go
`G_demo(s)` stands in for `Q(s, a_demo)` and `V(s)` for the policy's:

- `mode="q"`: weight `1[G_demo(s) > V(s)]` (a demo step the policy already matches or beats
  in value adds nothing: the pull fades by itself as the policy improves, no schedule cliff);
- `mode="awac"`: weight `min(exp((G_demo(s) - V(s)) / beta), max_weight)` (AWAC-style, Nair
  et al. 2020), smooth instead of a step.

The critic learns whatever reward the env pays: while the twin's potential-based shaping is
on, `V` estimates the *shaped* return, which is the sparse one minus `dense_scale × phi(s)`
(`phi = 0` at terminals; Ng et al. 1999). Demo rewards are the sparse outcome (the store
records them with shaping off), so `G_demo` gets the same offset while shaping is on
(`SHAPING_POTENTIALS`, per env id; `shaping_offset`). An env not in the table is compared on
its rewards as recorded. With GAIL on, the critic also learns the GAIL reward (and the
absorbing state's bonus at terminals): `G_demo` then adds the current discriminator's reward
on the demo steps, recomputed before every BC update (`HybridPPO`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch as th

from trainer.demos import DemoArrays, DemosError

ValueFn = Callable[[th.Tensor], th.Tensor]
OffsetFn = Callable[[th.Tensor], th.Tensor | float]

# env id -> observation columns (distance, angle) of the shaping potential
# phi = -(distance + dense_angle_weight × angle) (twin.env_v2.BinPickingEnvV2, "Rewards")
SHAPING_POTENTIALS: dict[str, tuple[int, int]] = {
    "avstudio/BinPicking-v2": (24, 25),
    "avstudio/BinPicking-v3": (24, 25),  # v2's potential, v2's layout
}


@dataclass(frozen=True)
class QFilterSettings:
    """:param mode: "q" (a 0/1 filter) or "awac" (exp-advantage weights)
    :param beta: AWAC temperature, in return units (the twin's success is worth 1)
    :param max_weight: AWAC weights are clipped here (a few huge weights would be plain BC)
    """

    mode: Literal["q", "awac"] = "q"
    beta: float = 0.1
    max_weight: float = 20.0


def discounted_returns(rewards: np.ndarray, episode_index: np.ndarray, gamma: float) -> np.ndarray:
    """Each demo step's discounted return-to-go within its episode (rows in episode order,
    an episode's rows contiguous, as `demos_store.datasets.build_dataset` writes them)."""
    rewards = np.asarray(rewards, dtype=np.float64).reshape(-1)
    episodes = np.asarray(episode_index).reshape(-1)
    out = np.zeros_like(rewards)
    running = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        if i == len(rewards) - 1 or episodes[i + 1] != episodes[i]:
            running = 0.0
        running = rewards[i] + gamma * running
        out[i] = running
    return out.astype(np.float32)


def demo_episodes(demos: DemoArrays) -> np.ndarray:
    """Each demo row's episode: `episode_index` (the store's) or else counted from `dones` /
    `truncations` (an episode ends after such a row)."""
    episodes = getattr(demos, "episode_index", None)
    if episodes is not None:
        return np.asarray(episodes)
    ends = np.asarray(demos.dones, dtype=bool).copy()
    truncations = getattr(demos, "truncations", None)
    if truncations is not None:
        ends |= np.asarray(truncations, dtype=bool)
    return np.concatenate([[0], np.cumsum(ends[:-1])])


def demo_rewards(demos: DemoArrays) -> np.ndarray:
    rewards = getattr(demos, "rewards", None)
    if rewards is None:
        raise DemosError("Q-filtered BC needs the demos' rewards (the store's datasets have them)")
    return np.asarray(rewards, dtype=np.float32).reshape(-1)


def demo_returns(demos: DemoArrays, gamma: float, extra: np.ndarray | None = None) -> np.ndarray:
    """`discounted_returns` of a demo set's `rewards` (+ `extra` per row: the GAIL reward the
    critic also learns, so G_demo and V count the same rewards)."""
    rewards = demo_rewards(demos)
    if extra is not None:
        rewards = rewards + np.asarray(extra, dtype=np.float32).reshape(-1)
    return discounted_returns(rewards, demo_episodes(demos), gamma)


class QFilter:
    """Per-sample BC weights from the demo returns and the critic (see the module docstring).

    :param returns: `G_demo` per demo step (N,), on the policy's device
    :param value_fn: obs -> V(obs) (N,) or (N, 1); called without gradients
    :param offset_fn: obs -> what to add to `G_demo` so it is on V's reward basis (shaping)
    """

    def __init__(
        self,
        settings: QFilterSettings,
        returns: th.Tensor,
        value_fn: ValueFn,
        offset_fn: OffsetFn | None = None,
    ) -> None:
        if settings.beta <= 0 or settings.max_weight <= 0:
            raise ValueError(f"invalid Q-filter settings: {settings}")
        self.settings, self.returns = settings, returns
        self.value_fn, self.offset_fn = value_fn, offset_fn
        self.last_kept = 1.0  # share of the last minibatch with a positive advantage

    def advantages(self, idx: th.Tensor, obs: th.Tensor) -> th.Tensor:
        """`G_demo(s) + offset(s) - V(s)` of the demo steps `idx` (observations `obs`)."""
        with th.no_grad():
            target = self.returns[idx]
            if self.offset_fn is not None:
                target = target + self.offset_fn(obs)
            return target - self.value_fn(obs).reshape(-1)

    def weights(self, idx: th.Tensor, obs: th.Tensor) -> th.Tensor:
        adv = self.advantages(idx, obs)
        self.last_kept = float((adv > 0).float().mean()) if len(adv) else 0.0
        if self.settings.mode == "q":
            return (adv > 0).to(self.returns.dtype)
        return th.clamp(th.exp(adv / self.settings.beta), max=self.settings.max_weight)


def shaping_offset(
    env_id: str | None,
    dense_scale: float,
    angle_weight: float,
    dense_on: Callable[[], bool],
) -> OffsetFn | None:
    """`-dense_scale × phi(obs)` while shaping is on (0 otherwise), for a twin id in
    `SHAPING_POTENTIALS`; None for any other env."""
    columns = SHAPING_POTENTIALS.get(env_id or "")
    if columns is None:
        return None
    dist, angle = columns

    def offset(obs: th.Tensor) -> th.Tensor | float:
        if not dense_on():
            return 0.0
        return dense_scale * (obs[:, dist] + angle_weight * obs[:, angle])

    return offset
