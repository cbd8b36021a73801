"""RLPD's symmetric sampling: every batch is half demo transitions, half online ones.

`RLPDReplayBuffer` is SB3's `ReplayBuffer` (it stores and samples the online transitions
exactly as SB3 does) plus a fixed demo set. Without demos, or with `demo_fraction` 0,
`sample` *is* SB3's. With demos, a batch of B holds `round(demo_fraction × B)` demo rows drawn
with replacement with probability proportional to their weights (the project's per-sample
weights: Sirius label weights act as *sampling* weights here, not loss weights) from the
buffer's own NumPy generator (so SB3's global random stream is unchanged), then the online
rows from SB3's sampler; demo rows come first.

Demo actions are stored in the space SAC's actor acts in ([-1, 1], SB3's `scale_action`) as
SB3 stores its own; demo `dones` are terminations only, as SB3's sampled `dones` are.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

_DEMO_FIELDS = ("observations", "actions", "next_observations", "dones", "rewards")


class RLPDReplayBuffer(ReplayBuffer):
    """SB3's replay buffer plus a demo set sampled as a fixed fraction of every batch."""

    demo_fraction: float = 0.0
    _demo: dict[str, th.Tensor] | None = None
    _demo_p: np.ndarray | None = None
    _demo_rng: np.random.Generator | None = None

    def set_demos(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        next_obs: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
        weights: np.ndarray,
        demo_fraction: float,
        seed: int,
    ) -> None:
        """Attach demo transitions (`actions` already in [-1, 1]) and their sampling weights."""
        n = len(obs)
        if not 0.0 <= demo_fraction <= 1.0:
            raise ValueError(f"demo_fraction must be in [0, 1], got {demo_fraction}")
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if len(w) != n or np.any(w < 0) or not np.isfinite(w).all() or w.sum() <= 0:
            raise ValueError("demo sampling weights must be n finite values >= 0, not all 0")
        arrays = (obs, actions, next_obs, np.asarray(dones).reshape(-1, 1), rewards)
        self._demo = {
            name: th.as_tensor(np.asarray(a, dtype=np.float32), device=self.device).reshape(n, -1)
            for name, a in zip(_DEMO_FIELDS, arrays, strict=True)
        }
        self._demo_p = w / w.sum()
        self._demo_rng = np.random.default_rng(seed)
        self.demo_fraction = float(demo_fraction)

    @property
    def n_demos(self) -> int:
        return 0 if self._demo is None else len(self._demo["observations"])

    def demo_batch_size(self, batch_size: int) -> int:
        """How many rows of a batch of `batch_size` come from the demos."""
        if self._demo is None:
            return 0
        return min(batch_size, round(self.demo_fraction * batch_size))

    def sample_demo_indices(self, n: int) -> np.ndarray:
        """`n` demo rows, with replacement, probability ∝ weight."""
        assert self._demo_rng is not None and self._demo_p is not None
        return self._demo_rng.choice(len(self._demo_p), size=n, replace=True, p=self._demo_p)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        n_demo = self.demo_batch_size(batch_size)
        if n_demo == 0:
            return super().sample(batch_size, env=env)
        if env is not None and env.norm_obs:
            raise ValueError("demo observations are raw: VecNormalize(norm_obs=True) unsupported")
        assert self._demo is not None
        idx = th.as_tensor(self.sample_demo_indices(n_demo), device=self.device)
        demo = [self._demo[name][idx] for name in _DEMO_FIELDS]
        if n_demo == batch_size:
            return ReplayBufferSamples(*demo)
        online = super().sample(batch_size - n_demo, env=env)
        parts = [th.cat([d, o], dim=0) for d, o in zip(demo, online[:5], strict=True)]
        return ReplayBufferSamples(*parts)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()  # demos are re-attached by the algorithm, never pickled
        for key in ("_demo", "_demo_p", "_demo_rng"):
            state.pop(key, None)
        return state
