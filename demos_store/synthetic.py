"""Synthetic episodes for tests and benchmarks: valid by construction, seeded, any size."""

from __future__ import annotations

from typing import Any

import numpy as np

from demos_store.episode import Episode

# The bin-picking twin's replay state is the TCP position + quaternion.
STATE_DIM = 7


def synthetic_episode(
    steps: int = 50,
    *,
    obs_dim: int = 24,
    act_dim: int = 6,
    state_dim: int = STATE_DIM,
    seed: int = 0,
    mode: str = "vr",
    terminated: bool = True,
    label: int = -1,
    **meta: Any,
) -> Episode:
    """A random but contract-valid episode; ``meta`` overrides any metadata field."""
    rng = np.random.default_rng(seed)
    terminations = np.zeros(steps, dtype=bool)
    truncations = np.zeros(steps, dtype=bool)
    (terminations if terminated else truncations)[-1] = True
    start = 1.7e9 + seed
    meta.setdefault("operator", "tester")
    meta.setdefault("input_device", "scripted")
    meta.setdefault("created_at", start)
    return Episode(
        observations=rng.standard_normal((steps + 1, obs_dim), dtype=np.float32),
        actions=rng.uniform(-1, 1, (steps, act_dim)).astype(np.float32),
        rewards=rng.uniform(-0.01, 0.01, steps).astype(np.float32),
        terminations=terminations,
        truncations=truncations,
        labels=np.full(steps, label, dtype=np.int8),
        wall_time=start + np.arange(steps) * 0.05,
        input_latency=rng.uniform(0, 0.03, steps).astype(np.float32),
        mj_state=rng.standard_normal((steps, state_dim)),
        mode=mode,
        **meta,
    )
