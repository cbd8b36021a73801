"""Twin rollouts become store episodes here, and only here.

`twin.rollout.record` gives the arrays of one episode (a `Rollout`); `demos_store.Episode` is
the contract on disk and on the wire. The experiment, and later the server, turn one into the
other with `episode_from_rollout`, so the pairing rule holds everywhere: row t of
`observations` is the observation the action of step t was taken in, and the last row is the
observation after the final step (the `Rollout` already keeps it that way, so nothing shifts).

Who recorded an episode is metadata, never guessed: simulated operators are labelled as such
(`SIM_OPERATOR`, input device `SCRIPTED`), so a scripted demo is never mistaken for a person's.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from demos_store import Episode
from trainer.demos import DEMO, ROBOT

SIM_OPERATOR = "sim-demonstrator"  # the scripted demonstrator standing in for an operator
SCRIPTED = "scripted"  # its input device
POLICY_OPERATOR = "policy"  # autonomous rollouts: the robot acted, no person
POLICY_DEVICE = "policy"

_DEFAULT_LABEL = {"vr": DEMO, "av": DEMO, "rollout": ROBOT}


class RolloutLike(Protocol):
    """What `episode_from_rollout` reads (the fields of `twin.rollout.Rollout`)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    mj_state: np.ndarray
    wall_time: np.ndarray
    input_latency: np.ndarray
    success: bool
    collision: str | None
    control_dt: float


def episode_from_rollout(
    rollout: RolloutLike,
    *,
    mode: str,
    operator: str = "",
    input_device: str = "",
    labels: int | np.ndarray | None = None,
    scene_id: str | None = None,
    fault_id: str | None = None,
    policy_version: str | None = None,
    status: str = "pending",
    episode_id: str | None = None,
    extra: dict[str, Any] | None = None,
) -> Episode:
    """One `Episode` from one `Rollout`; the store's own checks run on construction.

    `labels`: one provenance label for every step, or one per step; default demo (−1) for
    `vr`/`av` recordings and robot (0) for `rollout`. `success` comes from the rollout and the
    return from its rewards; `extra` gains the collision kind and the control period, so grasp
    durations can be computed from the store alone.
    """
    n = len(rollout.actions)
    if len(rollout.observations) != n + 1:
        raise ValueError(
            f"rollout has {len(rollout.observations)} observations for {n} actions: "
            "expected one more (the observation after the last step)"
        )
    if labels is None:
        if mode not in _DEFAULT_LABEL:
            raise ValueError(f"mode {mode!r} is not one of {sorted(_DEFAULT_LABEL)}")
        labels = _DEFAULT_LABEL[mode]
    label_array = np.asarray(labels, dtype=np.int8)
    if label_array.ndim == 0:
        label_array = np.full(n, int(label_array), dtype=np.int8)
    info = {"collision": rollout.collision, "control_dt": float(rollout.control_dt)}
    kwargs: dict[str, Any] = {} if episode_id is None else {"id": episode_id}
    return Episode(
        observations=rollout.observations,
        actions=rollout.actions,
        rewards=rollout.rewards,
        terminations=rollout.terminations,
        truncations=rollout.truncations,
        labels=label_array,
        wall_time=rollout.wall_time,
        input_latency=rollout.input_latency,
        mj_state=rollout.mj_state,
        mode=mode,
        operator=operator,
        input_device=input_device,
        scene_id=scene_id,
        fault_id=fault_id,
        policy_version=policy_version,
        success=bool(rollout.success),
        status=status,
        extra={**info, **(extra or {})},
        **kwargs,
    )


def demo_episode(rollout: RolloutLike, *, mode: str = "vr", **meta: Any) -> Episode:
    """A scripted demonstration, labelled as a simulated operator (never as a person)."""
    meta.setdefault("operator", SIM_OPERATOR)
    meta.setdefault("input_device", SCRIPTED)
    return episode_from_rollout(rollout, mode=mode, **meta)


def rollout_episode(rollout: RolloutLike, *, policy_version: str, **meta: Any) -> Episode:
    """An autonomous policy rollout (e.g. the failing grasp of a fault), labelled robot."""
    meta.setdefault("operator", POLICY_OPERATOR)
    meta.setdefault("input_device", POLICY_DEVICE)
    return episode_from_rollout(rollout, mode="rollout", policy_version=policy_version, **meta)


def put_snapshot(store: Any, snapshot: Any, scene_id: str | None = None, **meta: Any) -> str:
    """Keep a twin `Snapshot` as a store scene (its `to_bytes()`); returns the scene id."""
    info = {"source": "twin", "target": int(snapshot.target), "fill_seed": int(snapshot.fill_seed)}
    return store.put_scene(snapshot.to_bytes(), {**info, **meta}, scene_id=scene_id)
