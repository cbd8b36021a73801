"""A training checkpoint as data, so it can leave the machine that trained it.

A local checkpoint is an SB3 `step_<N>.zip`, which holds cloudpickled entries: it never crosses
a process or network boundary (`load_model` would run whatever it holds). The Ray backend
(`trainer.ray_backend`) ships a checkpoint to the driver / storage as two data files instead:

    checkpoint.safetensors   every tensor of `model.get_parameters()` (policy, optimizers, the
                             BC / GAIL modules), keyed by its path in that nested dict
    checkpoint.json          {"kind": "avstudio-checkpoint", "version": 1, "num_timesteps": N,
                             "n_updates": n, "tree": the same dict with each tensor replaced by
                             {"tensor": key} and each dict by {"items": [[key, value], ...]}}

`restore_zip` turns them back into a local SB3 zip on the machine that resumes: a fresh model
built from the run's config (same architecture, schedules, IL terms) gets the tensors, then
saves itself, so `trainer.train(resume=True)` resumes from it as from any local checkpoint.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch as th
from safetensors import SafetensorError
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

KIND = "avstudio-checkpoint"
WEIGHTS = "checkpoint.safetensors"
STATE = "checkpoint.json"
_SCALARS = (bool, int, float, str, type(None))


class CheckpointDataError(ValueError):
    """A checkpoint's data files are damaged or hold something that is not data."""


def _flatten(obj: Any, path: str, tensors: dict[str, th.Tensor]) -> Any:
    if isinstance(obj, th.Tensor):
        tensors[path] = obj.detach().cpu().contiguous().clone()
        return {"tensor": path}
    if isinstance(obj, dict):
        for key in obj:
            if not isinstance(key, str | int):
                raise CheckpointDataError(f"{path}: a key of type {type(key).__name__}")
        return {"items": [[k, _flatten(v, f"{path}/{k}", tensors)] for k, v in obj.items()]}
    if isinstance(obj, list | tuple):
        return [_flatten(v, f"{path}/{i}", tensors) for i, v in enumerate(obj)]
    if isinstance(obj, _SCALARS):
        return obj
    raise CheckpointDataError(f"{path}: a {type(obj).__name__} is not data")


def _unflatten(obj: Any, tensors: dict[str, th.Tensor]) -> Any:
    if isinstance(obj, dict) and set(obj) == {"tensor"}:
        if obj["tensor"] not in tensors:
            raise CheckpointDataError(f"tensor {obj['tensor']!r} is missing")
        return tensors[obj["tensor"]]
    if isinstance(obj, dict) and set(obj) == {"items"}:
        return {k: _unflatten(v, tensors) for k, v in obj["items"]}
    if isinstance(obj, list):
        return [_unflatten(v, tensors) for v in obj]
    if isinstance(obj, _SCALARS):
        return obj
    raise CheckpointDataError("checkpoint.json holds an unknown node")


def checkpoint_files(model: Any) -> dict[str, bytes]:
    """The two data files of a model's current training state."""
    tensors: dict[str, th.Tensor] = {}
    tree = _flatten(model.get_parameters(), "", tensors)
    state = {
        "kind": KIND,
        "version": 1,
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "tree": tree,
    }
    return {WEIGHTS: save_tensors(tensors), STATE: json.dumps(state).encode()}


def read_checkpoint(files: dict[str, bytes]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(parameters for `set_parameters`, state) of a checkpoint's data files."""
    try:
        state = json.loads(files[STATE])
    except (KeyError, ValueError, TypeError) as exc:
        raise CheckpointDataError(f"unreadable checkpoint: {exc}") from None
    if not isinstance(state, dict) or state.get("kind") != KIND or state.get("version") != 1:
        raise CheckpointDataError("not an avstudio checkpoint (kind/version)")
    try:
        tensors = load_tensors(bytes(files[WEIGHTS]))
    except (KeyError, ValueError, TypeError, SafetensorError) as exc:
        raise CheckpointDataError(f"unreadable checkpoint tensors: {exc}") from None
    params = _unflatten(state["tree"], tensors)
    if not isinstance(params, dict):
        raise CheckpointDataError("checkpoint.json: the tree is not a dict")
    return params, state


def restore_zip(
    files: dict[str, bytes],
    config: Any,
    demos: Any,
    path: Path,
    best_weights: bytes | None = None,
    best_path: Path | None = None,
) -> int:
    """Rebuild the model of `config` from checkpoint data and save it as the local SB3 zip
    `path` (written here, by this process); with `best_weights`, also the validated best
    policy as `best_path`. Returns the checkpoint's env steps."""
    from trainer.train import build_model, build_vec_env

    params, state = read_checkpoint(files)
    venv = build_vec_env(config.env.id, config.env.n_envs, config.seed, "dummy", config.env.kwargs)
    try:
        model = build_model(config, venv, demos)
        model.set_parameters(params, exact_match=True)
        model.num_timesteps = int(state["num_timesteps"])
        model._n_updates = int(state.get("n_updates", 0))
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
        if best_weights is not None and best_path is not None:
            model.policy.load_state_dict(load_tensors(bytes(best_weights)), strict=True)
            best_path.parent.mkdir(parents=True, exist_ok=True)
            model.save(best_path)
    finally:
        venv.close()
    return int(state["num_timesteps"])
