"""Evaluate a saved policy on held-out scenes, and the statistics the report compares with.

A policy is judged where it never trained: every evaluation episode starts from a freshly
settled fill drawn from its own seed range, so neither the training envs (which draw from the
config's fixed fill pool), the recorded demos nor the fault search ever saw that scene.
Actions are deterministic (the mean of the policy), dense shaping is off, so the return is
the sparse outcome: the success reward, minus the collision penalty, or 0 on time-out.

Seed ranges (`SEED_RANGES`; reset seeds, disjoint by construction):

| range | use |
|---|---|
| [0, 1e6) | training: run seed k seeds its envs k, k+1, ... (fills from the config's pool) |
| [1e6, 2e6) | random-scene demonstrations of the scripted demonstrator (fresh fills) |
| [2e6, 3e6) | fault search: the RL policy's episodes whose failures become faults (fresh fills) |
| [3e6, 4e6) | test: the evaluation a report states (fresh fills; `"eval"`) |
| [4e6, 5e6) | validation: which checkpoint is deployed (`trainer.validation`; fresh fills) |

The test range is the one the reference controllers' bench (`bench/controllers.py`) and every
report evaluate on; the validation range chooses checkpoints and is never reported as a test
figure. Training envs draw their fills from the config's pool, settled from `pool_seed`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

SEED_RANGES: dict[str, tuple[int, int]] = {
    "train": (0, 1_000_000),
    "demos": (1_000_000, 2_000_000),
    "fault_search": (2_000_000, 3_000_000),
    "eval": (3_000_000, 4_000_000),  # the test range
    "validation": (4_000_000, 5_000_000),
}


def seeds(kind: str, n: int, offset: int = 0) -> range:
    """`n` reset seeds of one range, from `offset` on; refuses to spill into the next range."""
    start, stop = SEED_RANGES[kind]
    if offset < 0 or n < 0 or start + offset + n > stop:
        raise ValueError(f"{n} {kind} seeds from offset {offset} leave [{start}, {stop})")
    return range(start + offset, start + offset + n)


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluation episode."""

    seed: int
    success: bool
    return_: float
    length: int
    grasp_duration: float  # s of robot time: steps × control_dt
    collision: str | None


@dataclass
class Evaluation:
    """A policy's results over `n_episodes` held-out episodes."""

    policy: str
    n_episodes: int
    successes: int
    success_rate: float
    wilson_95: tuple[float, float]
    mean_return: float
    mean_length: float
    mean_grasp_duration: float | None  # successful episodes only; None without a success
    seeds: tuple[int, int]  # first and last seed
    episodes: list[EpisodeResult] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["wilson_95"] = list(self.wilson_95)
        for ep in out["episodes"]:
            ep["return"] = ep.pop("return_")
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Evaluation:
        """Read back `to_dict` (keys added beside it, like the experiment's, are ignored)."""
        data = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        data["wilson_95"] = tuple(data["wilson_95"])
        data["seeds"] = tuple(data["seeds"])
        data["episodes"] = [
            EpisodeResult(**{("return_" if k == "return" else k): v for k, v in ep.items()})
            for ep in data["episodes"]
        ]
        return cls(**data)


def summarize(policy: str, episodes: list[EpisodeResult]) -> Evaluation:
    """Aggregate episode results (grasp duration over the successful ones)."""
    if not episodes:
        raise ValueError("no episodes to summarize")
    n = len(episodes)
    wins = [e for e in episodes if e.success]
    return Evaluation(
        policy=policy,
        n_episodes=n,
        successes=len(wins),
        success_rate=len(wins) / n,
        wilson_95=wilson_interval(len(wins), n),
        mean_return=float(np.mean([e.return_ for e in episodes])),
        mean_length=float(np.mean([e.length for e in episodes])),
        mean_grasp_duration=float(np.mean([e.grasp_duration for e in wins])) if wins else None,
        seeds=(episodes[0].seed, episodes[-1].seed),
        episodes=episodes,
    )


def make_eval_env(run_dir: str | Path) -> Any:
    """The env a run trained in (its `config.yaml`: env id and kwargs), dense shaping off."""
    from trainer.config import load_config
    from trainer.train import make_env

    config = load_config(Path(run_dir) / "config.yaml")
    env = make_env(config.env.id, dict(config.env.kwargs))
    if hasattr(env.unwrapped, "set_dense_reward"):
        env.unwrapped.set_dense_reward(False)
    return env


def _keep(base: Any, into: list[Any]) -> None:
    """The scene at reset, kept beside its rollout (a rollout's on_reset)."""
    into.append(base.snapshot())


def policy_episodes(
    model: Any, env: Any, episode_seeds: Iterable[int], *, fresh_fill: bool = True
) -> Iterator[tuple[int, Any, Any]]:
    """(seed, start-of-episode snapshot, `Rollout`) of each episode, deterministic actions.

    The snapshot is taken right after reset, before the first action: restoring it replays
    the scene the policy failed in (what a fault keeps).
    """
    from twin.rollout import record

    base = env.unwrapped
    options = {"fresh_fill": True} if fresh_fill else None

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    for seed in episode_seeds:
        start: list[Any] = []
        rollout = record(
            env, act, seed=seed, options=options, on_reset=functools.partial(_keep, base, start)
        )
        yield seed, start[0], rollout


def evaluate(
    policy: str | Path | Any,
    n_episodes: int = 51,
    *,
    run_dir: str | Path | None = None,
    env: Any = None,
    seed_offset: int = 0,
    on_episode: Callable[[EpisodeResult], None] | None = None,
) -> Evaluation:
    """Run a policy (a `policy.zip` path or a loaded model) on `n_episodes` evaluation seeds.

    The env is `env`, else the one of `run_dir` (default: the policy file's folder).
    """
    from trainer.train import load_model

    name = str(policy) if isinstance(policy, str | Path) else type(policy).__name__
    model = load_model(policy) if isinstance(policy, str | Path) else policy
    own_env = env is None
    if own_env:
        if run_dir is None and not isinstance(policy, str | Path):
            raise ValueError("pass run_dir or env with a loaded model")
        env = make_eval_env(run_dir if run_dir is not None else Path(policy).parent)
    results = []
    try:
        for seed, _, rollout in policy_episodes(model, env, seeds("eval", n_episodes, seed_offset)):
            result = EpisodeResult(
                seed=seed,
                success=bool(rollout.success),
                return_=rollout.episode_return,
                length=rollout.length,
                grasp_duration=rollout.grasp_duration,
                collision=rollout.collision,
            )
            results.append(result)
            if on_episode is not None:
                on_episode(result)
    finally:
        if own_env:
            env.close()
    return summarize(name, results)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate: honest near 0 % and 100 %, unlike p ± z·SE."""
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= successes <= n:
        raise ValueError(f"{successes} successes out of {n} episodes")
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def fisher_p_value(successes_a: int, n_a: int, successes_b: int, n_b: int) -> float:
    """Two-sided Fisher exact p-value that two methods' success rates differ.

    Exact for the small counts of an evaluation (51 episodes), where a χ² test is not.
    """
    table = [[successes_a, n_a - successes_a], [successes_b, n_b - successes_b]]
    if min(min(row) for row in table) < 0:
        raise ValueError(f"impossible counts {table}")
    return float(stats.fisher_exact(table, alternative="two-sided").pvalue)


def final_value(metrics: dict[str, Any], key: str = "success_rate", tail: float = 0.1) -> float:
    """A run's final training `key` (`success_rate`, `reward_mean`, `length_mean`): the mean
    over its curve points in the last `tail` of the run's steps (at least the last point).

    One rollout's value is noisy; the tail is what "final" means (the paper's "final mean
    reward" is the same kind of number, read off the training curve).
    """
    curve = metrics.get("curve") or []
    if not curve:
        return float("nan")
    last = curve[-1]["timesteps"]
    cut = last - tail * metrics.get("max_steps", last)
    return float(np.mean([p[key] for p in curve if p["timesteps"] >= cut]))


def representative(final: dict[Any, float]) -> Any:
    """The run whose final success is closest to the median of all runs (ties: first key)."""
    if not final:
        raise ValueError("no runs")
    values = np.array([v if math.isfinite(v) else -1.0 for v in final.values()])
    median = float(np.median(values))
    keys = list(final)
    distance = np.abs(values - median)
    return keys[int(np.flatnonzero(distance <= distance.min() + 1e-9)[0])]
