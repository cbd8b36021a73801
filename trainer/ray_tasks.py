"""The experiment's other work on Ray nodes: demo recording, fault-search episodes, references.

Imported only with `--backend ray` (through `trainer.ray_collect`). Each function here is the
body of one Ray task (`ray.remote(...)` is applied by the driver) and is deterministic per
seed: an episode of seed s is the same whichever node plays it and whatever it played before,
which is what lets the driver hand chunks of seeds to any node and still store exactly what
the local backend stores (`tests/trainer/test_ray_collect.py` compares the two).

What crosses the wire is plain data only, both ways: env ids and kwargs, seeds, a policy as
its data files (`policy.safetensors`, `policy.json`, `config.yaml`: never an SB3 zip, which
holds pickles), and back a scene snapshot as its own bytes (`Snapshot.to_bytes`, read back by
the checked `Snapshot.from_bytes`) and a rollout as a dict of numpy arrays and scalars. Nothing
here touches the demo store: the driver writes every episode, scene and fault itself, so the
SQLite store stays in one place (and crash-safe as it is locally).
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

_ENVS: dict[str, Any] = {}  # one env per (id, kwargs) per worker process, as the driver keeps one


def _env(env_id: str, kwargs: dict[str, Any]) -> Any:
    """The env with dense shaping off (stored returns are sparse outcomes), made once here."""
    from trainer.train import make_scoring_env

    key = json.dumps([env_id, kwargs], sort_keys=True, default=str)
    if key not in _ENVS:
        _ENVS[key] = make_scoring_env(env_id, dict(kwargs))
    return _ENVS[key]


def rollout_data(rollout: Any) -> dict[str, Any]:
    """A `twin.rollout.Rollout` as a plain dict (numpy arrays, bools, floats, strings)."""
    return dataclasses.asdict(rollout)


def demo_chunk(
    env_id: str, kwargs: dict[str, Any], seeds: list[int], choose_held: bool = True
) -> list[dict[str, Any]]:
    """The scripted demonstrator in the fresh random scene of each seed (as
    `trainer.collect.record_random_demos` plays it): [{seed, snapshot bytes, rollout}]."""
    from trainer.collect import _random_scene, demonstrator_for

    env = _env(env_id, kwargs)
    demonstrator = demonstrator_for(env, choose_held)
    out = []
    for seed in seeds:
        snapshot, rollout = _random_scene(env, demonstrator, seed)
        out.append(
            {"seed": seed, "snapshot": snapshot.to_bytes(), "rollout": rollout_data(rollout)}
        )
    return out


def clearance_chunk(
    env_id: str, kwargs: dict[str, Any], choose_held: bool, snapshot: bytes, seed: int,
    attempts: list[int],
) -> list[dict[str, Any]]:  # fmt: skip
    """The scripted demonstrator's clearance tries of one fault (its snapshot's bytes and
    seed), as `trainer.collect.clear_faults` plays them: [{seed: attempt, rollout}]."""
    from trainer.collect import clearance_attempt, demonstrator_for
    from twin.snapshot import Snapshot

    env = _env(env_id, kwargs)
    demonstrator = demonstrator_for(env, choose_held)
    start = Snapshot.from_bytes(snapshot)  # checked: bytes from the driver are read, not trusted
    out = []
    for attempt in attempts:
        rollout = clearance_attempt(env, demonstrator, start, seed, attempt)
        out.append({"seed": attempt, "rollout": rollout_data(rollout)})
    return out


def policy_chunk(files: dict[str, bytes], seeds: list[int]) -> list[dict[str, Any]]:
    """A policy (its data files) on fault-search seeds, deterministic actions, as
    `trainer.collect.search_faults` plays them: [{seed, success[, snapshot, rollout]}], the
    snapshot and rollout only for a failure (a success is only counted)."""
    import yaml

    from trainer.config import validate_config
    from trainer.evaluate import policy_episodes
    from trainer.policy_model import rebuild

    config = validate_config(yaml.safe_load(files["config.yaml"]), source="config.yaml")
    model = rebuild(files["policy.safetensors"], files["policy.json"], config)
    env = _env(config.env.id, dict(config.env.kwargs))
    out: list[dict[str, Any]] = []
    for seed, snapshot, rollout in policy_episodes(model, env, seeds):
        entry: dict[str, Any] = {"seed": seed, "success": bool(rollout.success)}
        if not rollout.success:
            entry |= {"snapshot": snapshot.to_bytes(), "rollout": rollout_data(rollout)}
        out.append(entry)
    return out


def reference_score(
    env_id: str, kwargs: dict[str, Any], n: int, name: str, choose_held: bool = True
) -> dict[str, Any]:
    """One reference controller on the first `n` test scenes (`Evaluation.to_dict()`), as
    `trainer.scoring.score_references` scores it."""
    from trainer.evaluate import summarize
    from trainer.scoring import reference_controllers, scenes_for

    scenes = scenes_for(env_id, kwargs, n)
    controller = reference_controllers(scenes.env, choose_held)[name]
    return summarize(name, scenes.play(controller.act, reset=controller.reset)).to_dict()
