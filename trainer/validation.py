"""Validated deployment: checkpoints scored on validation scenes, the best one deployed.

Every `checkpoint_every` env steps (and once at the end) `ValidatedCheckpoints` runs the
current policy, deterministically and with dense shaping off, on `episodes` fixed validation
scenes: fresh fills from the validation seed range (`trainer.evaluate.SEED_RANGES`, disjoint
from training, demos, fault search and test), the same scenes at every checkpoint, so the
checkpoints are compared on equal terms. The best success rate so far is kept in
`<run>/best/` (its `policy.zip`, `policy.safetensors`, `policy.json`, `validated.json`); a tie
keeps the earlier checkpoint (`select_deployed`). `trainer.train` deploys it: the run's
top-level policy files are the validated best, `final/` holds the last policy.

The test range is never looked at here: a report's test success of the deployed policy is an
unbiased estimate because the choice was made on other scenes.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from trainer.evaluate import EpisodeResult, seeds
from trainer.policy_model import save_policy

BEST = "best"
FINAL = "final"
POLICY_FILES = ("policy.zip", "policy.safetensors", "policy.json")


def select_deployed(points: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The validation point with the highest success rate; a tie goes to the earlier step."""
    best = None
    for point in sorted(points, key=lambda p: p["timesteps"]):
        if best is None or point["success_rate"] > best["success_rate"]:
            best = point
    return best


class Scenes:
    """Fixed episodes from one seed range, the same every time they are played.

    The first play of seed i resets with that seed (a fresh fill, where the env settles one)
    and keeps the env's snapshot; later plays restore the snapshot (no settling again). An env
    without snapshots (a test env) is simply reset with the seed each time.
    """

    def __init__(self, env: Any, kind: str, n: int, offset: int = 0) -> None:
        self.env = env
        self.seeds = list(seeds(kind, n, offset))
        self._snapshots: dict[int, Any] = {}

    def _reset(self, seed: int) -> np.ndarray:
        base = self.env.unwrapped
        if not hasattr(base, "snapshot"):
            return self.env.reset(seed=seed)[0]
        if seed in self._snapshots:
            obs = self.env.reset(options={"snapshot": self._snapshots[seed]})[0]
        else:
            obs = self.env.reset(seed=seed, options={"fresh_fill": True})[0]
            self._snapshots[seed] = base.snapshot()
        if hasattr(base, "set_dense_reward"):
            base.set_dense_reward(False)
        return obs

    def play(self, act: Callable[[np.ndarray], Any], reset: Callable[[], None] | None = None):
        """One `EpisodeResult` per scene; `reset` is called before each (a controller's)."""
        control_dt = float(getattr(self.env.unwrapped, "control_dt", 0.0))
        results = []
        for seed in self.seeds:
            obs = self._reset(seed)
            if reset is not None:
                reset()
            total, length, info = 0.0, 0, {}
            while True:
                obs, reward, terminated, truncated, info = self.env.step(act(obs))
                total += float(reward)
                length += 1
                if terminated or truncated:
                    break
            results.append(
                EpisodeResult(
                    seed=seed,
                    success=bool(info.get("is_success", False)),
                    return_=total,
                    length=length,
                    grasp_duration=length * control_dt,
                    collision=info.get("collision"),
                )
            )
        return results


_SHARED: dict[tuple[str, str, str, int], Scenes] = {}


def shared_scenes(env_id: str, kwargs: dict[str, Any], kind: str, n: int) -> Scenes:
    """The first `n` scenes of a seed range for an env id, made once per process (a worker
    that trains or scores several runs settles each fill once); dense shaping off."""
    from trainer.train import make_scoring_env

    key = (env_id, json.dumps(kwargs, sort_keys=True, default=str), kind, n)
    if key not in _SHARED:
        _SHARED[key] = Scenes(make_scoring_env(env_id, dict(kwargs)), kind, n)
    return _SHARED[key]


def point_of(timesteps: int, episodes: list[EpisodeResult]) -> dict[str, Any]:
    """One validation point: step, N, successes, rate, mean length and return."""
    wins = sum(e.success for e in episodes)
    return {
        "timesteps": int(timesteps),
        "n": len(episodes),
        "successes": wins,
        "success_rate": wins / len(episodes),
        "mean_length": float(np.mean([e.length for e in episodes])),
        "mean_return": float(np.mean([e.return_ for e in episodes])),
    }


def copy_policy(src: Path, dst: Path) -> None:
    """Copy a policy's three files (zip, safetensors, spec) from folder `src` into `dst`."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in POLICY_FILES:
        shutil.copy2(src / name, dst / name)


class ValidatedCheckpoints(BaseCallback):
    """Validate every `every` env steps and at the end; keep the best in `out/best/`.

    Validations happen when a rollout starts (right after an update, like the rotating
    checkpoints). `metrics` (a `TrainingMetrics`) gets the points as `meta["validation"]`, so
    `metrics.json` has them even after a crash. On resume pass the earlier points as
    `history` (those up to the checkpoint); a best newer than the checkpoint is dropped with
    the steps it came from, and validation starts over from there. `make_env` is a factory,
    or (env id, kwargs) to share the scenes with the process's other runs (`shared_scenes`).
    """

    def __init__(
        self,
        out_dir: str | Path,
        every: int,
        episodes: int,
        make_env: Callable[[], Any] | tuple[str, dict[str, Any]],
        metrics: Any = None,
        history: list[dict[str, Any]] | None = None,
    ) -> None:
        super().__init__()
        self.out = Path(out_dir)
        self.every, self.episodes = int(every), int(episodes)
        self.make_env, self.metrics = make_env, metrics
        self.points: list[dict[str, Any]] = list(history or [])
        self.best: dict[str, Any] | None = None
        self._env: Any = None
        self._scenes: Scenes | None = None
        self._last = 0

    @property
    def best_dir(self) -> Path:
        return self.out / BEST

    def _on_training_start(self) -> None:
        start = self.num_timesteps
        self._last = start - start % self.every if self.every else start
        stored = self.best_dir / "validated.json"
        best = json.loads(stored.read_text()) if stored.exists() else None
        if best is not None and best["timesteps"] > start:
            shutil.rmtree(self.best_dir, ignore_errors=True)
            best, self.points = None, []
        self.points = [p for p in self.points if p["timesteps"] <= start]
        self.best = best
        self._publish()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.every and self.num_timesteps - self._last >= self.every:
            self._last = self.num_timesteps - self.num_timesteps % self.every
            self.validate()

    def _on_training_end(self) -> None:
        if not self.points or self.points[-1]["timesteps"] != self.num_timesteps:
            self.validate()
        if self._env is not None:  # an env of its own (a shared one stays for the next run)
            self._env.close()

    def validate(self) -> dict[str, Any]:
        """Score the current policy on the validation scenes; keep it if it is the best."""
        make_env = self.make_env
        if self._scenes is None and isinstance(make_env, tuple):
            self._scenes = shared_scenes(*make_env, "validation", self.episodes)
        elif self._scenes is None and callable(make_env):
            self._env = make_env()
            self._scenes = Scenes(self._env, "validation", self.episodes)

        def act(obs: np.ndarray) -> np.ndarray:
            return self.model.predict(obs, deterministic=True)[0]

        assert self._scenes is not None  # make_env is a factory or (env id, kwargs)
        point = point_of(self.num_timesteps, self._scenes.play(act))
        self.points.append(point)
        if self.best is None or point["success_rate"] > self.best["success_rate"]:
            self.best = point
            self.best_dir.mkdir(parents=True, exist_ok=True)
            self.model.save(self.best_dir / "policy.zip")
            save_policy(self.model, self.best_dir)
            (self.best_dir / "validated.json").write_text(json.dumps(point))
        if getattr(self.model, "_logger", None) is not None:  # none before a learn() call
            self.logger.record("validation/success_rate", point["success_rate"])
        self._publish()
        return point

    def _publish(self) -> None:
        if self.metrics is not None:
            self.metrics.meta["validation"] = list(self.points)
            self.metrics.write()


def deploy(
    out: Path, best: dict[str, Any] | None, final_step: int, validation: dict[str, Any]
) -> dict[str, Any]:
    """Make the run's top-level policy files the deployed ones; returns `metrics["deployed"]`.

    `out/final/` holds the last policy (written by `trainer.train`); the deployed policy is
    the validated best (`out/best/`) or, without validation, the final one.
    """
    source = out / BEST if best is not None and (out / BEST / "policy.zip").exists() else None
    copy_policy(source or out / FINAL, out)
    if source is None or best is None:
        return {"selected": "final", "timesteps": int(final_step), **validation}
    return {
        "selected": "validated",
        "timesteps": best["timesteps"],
        "validation_success": best["success_rate"],
        "validation_successes": best["successes"],
        "validation_episodes": best["n"],
        **validation,
    }
