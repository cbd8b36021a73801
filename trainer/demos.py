"""Demonstrations as the trainer sees them, and their per-sample weights.

Any object with the fields of `demos_store.datasets.TrainingArrays` works (duck typing: a
dataclass, a `SimpleNamespace`, the arrays of an `.npz` file), so the algorithms never import
`demos_store`. Row i must hold the action taken *in* `obs[i]` (not the previous step's action,
a fault of the ML-Agents recorder), and actions are in the env's action space.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces

from trainer.errors import TrainerError

FIELDS = ("obs", "actions", "next_obs", "dones", "labels", "weights")

# Provenance labels of a step (as in Sirius): who chose the action.
DEMO, ROBOT, INTERVENTION, PRE_INTERVENTION = -1, 0, 1, -10

# Intervention-weighted defaults in the spirit of Sirius: human corrections count most, the
# robot steps just before a person took over (what led into the fault) count least.
SIRIUS_LABEL_WEIGHTS: dict[int, float] = {
    DEMO: 1.0,
    ROBOT: 1.0,
    INTERVENTION: 2.0,
    PRE_INTERVENTION: 0.1,
}


class DemosError(TrainerError, ValueError):
    """Demos the trainer cannot use (missing fields, wrong shapes, actions out of space)."""


class DemoArrays(Protocol):
    """What the trainer needs of a demonstration set (one row per step)."""

    obs: np.ndarray  # (N, *obs_shape) float32
    actions: np.ndarray  # (N, act_dim) float32, env action space
    next_obs: np.ndarray  # (N, *obs_shape) float32
    dones: np.ndarray  # (N,) bool
    labels: np.ndarray  # (N,) int8 provenance label
    weights: np.ndarray  # (N,) float32


def check_demos(demos: Any, observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Refuse demos that cannot be compared with the policy, with a message that says why."""
    missing = [f for f in FIELDS if not hasattr(demos, f)]
    if missing:
        raise DemosError(f"demos lack field(s) {missing}; expected an object with {list(FIELDS)}")
    n = len(demos.obs)
    if n == 0:
        raise DemosError("demos are empty: select at least one demonstration step")
    for name in FIELDS:
        if len(getattr(demos, name)) != n:
            raise DemosError(f"demos.{name} has {len(getattr(demos, name))} rows, obs has {n}")
    if tuple(demos.obs.shape[1:]) != tuple(observation_space.shape or ()):
        raise DemosError(
            f"demos.obs rows have shape {demos.obs.shape[1:]}, the env observes "
            f"{observation_space.shape}: were the demos recorded with another env version?"
        )
    if not isinstance(action_space, spaces.Box):
        raise DemosError(f"only Box action spaces are supported, got {action_space}")
    if tuple(demos.actions.shape[1:]) != tuple(action_space.shape):
        raise DemosError(
            f"demos.actions rows have shape {demos.actions.shape[1:]}, "
            f"the env acts in {action_space.shape}"
        )
    for name in ("obs", "actions"):
        if not np.all(np.isfinite(getattr(demos, name))):
            raise DemosError(f"demos.{name} contains NaN or inf")
    tol = 1e-4
    below = demos.actions < action_space.low - tol
    above = demos.actions > action_space.high + tol
    if below.any() or above.any():
        raise DemosError(
            "demos.actions lie outside the env action space "
            f"[{action_space.low.min()}, {action_space.high.max()}] (max |a| = "
            f"{np.abs(demos.actions).max():.3g}): demo actions must be in the space the policy "
            "acts in, not a scaled or raw controller space"
        )


def sample_weights(demos: Any, by_label: Mapping[int, float] | None) -> np.ndarray:
    """Per-sample IL weights, normalised to mean 1 so loss scales do not change.

    Step i weighs `demos.weights[i] × by_label[labels[i]]` (labels missing from the mapping
    weigh 1). `by_label=None`, the default of every config, leaves the dataset's own weights,
    which `demos_store.datasets.build_dataset` sets to 1 unless given label weights: apply label
    weights in one of the two places, not both.
    """
    n = len(demos.obs)
    w = np.asarray(demos.weights, dtype=np.float64).copy()
    if by_label is not None:
        labels = np.asarray(demos.labels).astype(np.int64)
        w *= np.array([by_label.get(int(label), 1.0) for label in labels], dtype=np.float64)
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise DemosError("sample weights must be finite and >= 0")
    if w.sum() <= 0:
        raise DemosError(f"every demo step has weight 0 under label weights {by_label}")
    return (w * (n / w.sum())).astype(np.float32)


def from_store(
    data_dir: str | Path,
    selection: Iterable[Any],
    strict: bool = True,
    method: str | None = None,
) -> Any:
    """The `demos_store` dataset a config's demo selection names (`{mode, status, fault, limit}`).

    Parts are taken in order, oldest episodes first, without repeats (see
    `demos_store.datasets`); with `strict`, a part the store cannot fill is an error. A
    selection the store cannot meet (no episode at all, or strict and short) is a `DemosError`
    in operator words from `trainer.demo_requirements` (what `method` needs, what there is).
    Imported lazily: the algorithms never need `demos_store`.
    """
    from demos_store import DemoStore, EpisodeFilter, Part, build_dataset
    from trainer.demo_requirements import check

    selection = list(selection)
    parts = [
        Part(EpisodeFilter(mode=s.mode, status=s.status, has_fault=s.fault), s.limit)
        for s in selection
    ]
    if not parts:
        raise DemosError("empty demo selection")
    store = DemoStore(data_dir)
    try:
        needs = check(store, selection, strict=strict, method=method)
        if not needs.ready:
            raise DemosError(needs.message)
        return build_dataset(store, parts, strict=strict)
    finally:
        store.close()


def load_npz(path: str | Path) -> SimpleNamespace:
    """Read demos saved by `save_npz` (or any `.npz` with the six fields)."""
    with np.load(path) as data:
        missing = [f for f in FIELDS if f not in data]
        if missing:
            raise DemosError(f"{path}: missing array(s) {missing}; expected {list(FIELDS)}")
        return SimpleNamespace(**{f: data[f] for f in FIELDS})


def save_npz(path: str | Path, demos: Any) -> None:
    """Write demos as an `.npz` with the six fields (what `avstudio train --demos` reads)."""
    arrays: dict[str, Any] = {f: np.asarray(getattr(demos, f)) for f in FIELDS}
    np.savez_compressed(path, **arrays)
