"""Twin rollouts become store episodes here, and failed ones become faults here, only here.

``twin.rollout`` records an episode as a ``Rollout`` (observations, actions, rewards, replay
states, per-step labels and sources when it has them); :func:`episode_from_rollout` turns it
into the :class:`~demos_store.episode.Episode` of the store and the wire, so the pairing rule
holds everywhere: row t of ``observations`` is the observation the action of step t was taken
in, and the last row is the observation after the final step (the Rollout keeps it so already).

:func:`report_fault` is the one "failed rollout → scene + rollout episode + fault" of the
project: the studio's inference runner, its example fault and the experiment's fault search
all report through it. demos_store does not import twin: a rollout and a snapshot are read by
their fields (:class:`RolloutLike`, :class:`SnapshotLike`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np

from demos_store.contract import LABELS
from demos_store.episode import Episode
from demos_store.errors import ConflictError

if TYPE_CHECKING:
    from demos_store.faults import Fault
    from demos_store.store import DemoStore

POLICY_OPERATOR = "policy"  # autonomous rollouts: the robot acted, no person
POLICY_DEVICE = "policy"
DEFAULT_LABEL = {"vr": LABELS["demo"], "av": LABELS["demo"], "rollout": LABELS["robot"]}


class RolloutLike(Protocol):
    """What :func:`episode_from_rollout` reads (the fields of ``twin.rollout.Rollout``)."""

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

    @property
    def length(self) -> int: ...


class SnapshotLike(Protocol):
    """What :func:`report_fault` reads of a scene snapshot (``twin.snapshot.Snapshot``)."""

    target: int
    fill_seed: int
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]

    def to_bytes(self) -> bytes: ...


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

    `labels`: one provenance label for every step, or one per step; default the rollout's own
    (when it recorded them), else demo (−1) for `vr`/`av` and robot (0) for `rollout`.
    `success` comes from the rollout and the return from its rewards; `extra` gains the
    collision kind and the control period (so grasp durations can be computed from the store
    alone) and, when the rollout kept them, the input source of every step and their counts.
    """
    n = len(rollout.actions)
    if len(rollout.observations) != n + 1:
        raise ValueError(
            f"rollout has {len(rollout.observations)} observations for {n} actions: "
            "expected one more (the observation after the last step)"
        )
    if labels is None:
        labels = getattr(rollout, "labels", None)
    if labels is None:
        if mode not in DEFAULT_LABEL:
            raise ValueError(f"mode {mode!r} is not one of {sorted(DEFAULT_LABEL)}")
        labels = DEFAULT_LABEL[mode]
    label_array = np.asarray(labels, dtype=np.int8)
    if label_array.ndim == 0:
        label_array = np.full(n, int(label_array), dtype=np.int8)
    info: dict[str, Any] = {"collision": rollout.collision, "control_dt": float(rollout.control_dt)}
    sources = getattr(rollout, "sources", None)
    if sources is not None:
        counts: dict[str, int] = {}
        for source in sources:
            counts[source] = counts.get(source, 0) + 1
        info |= {"input_sources": counts, "step_sources": list(sources)}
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


def scene_meta(snapshot: SnapshotLike, **meta: Any) -> dict[str, Any]:
    """A twin snapshot's scene metadata: source, target, fill seed (+ perception counts)."""
    info: dict[str, Any] = {
        "source": "twin",
        "target": int(snapshot.target),
        "fill_seed": int(snapshot.fill_seed),
    }
    perception = (snapshot.meta or {}).get("perception")
    if perception is not None:  # what the twin's depth camera saw of it
        info["n_points"] = len(snapshot.arrays["cloud"])
        info["n_estimates"] = len(perception["estimates"])
    return {**info, **meta}


def report_fault(
    store: DemoStore,
    rollout: RolloutLike,
    snapshot: SnapshotLike,
    *,
    policy_version: str,
    fault_id: str | None = None,
    scene_id: str | None = None,
    episode_id: str | None = None,
    required_demos: int = 10,
    scene_extra: dict[str, Any] | None = None,
    episode_extra: dict[str, Any] | None = None,
    fault_meta: dict[str, Any] | None = None,
    on_scene_conflict: Literal["raise", "new_id"] = "raise",
) -> Fault:
    """A failed rollout as a fault: its start ``snapshot`` as a scene, the rollout as a
    ``rollout`` episode (robot labels, operator and device ``policy``), then the fault.

    A report cut short by a crash can be made again with the same ids: the same scene bytes are
    one scene, an episode stored already is kept, and the fault is added (a fault reported
    already raises ``InvalidTransitionError``: look it up first). A scene id that holds other
    bytes raises ConflictError, or with ``on_scene_conflict="new_id"`` stores this scene under
    a fresh id. The fault's meta
    gains the rollout's collision kind and length; the episode's ``fault_id`` stays None (the
    fault points at its rollout: the episodes of a fault are its clearance demos).
    """
    blob = snapshot.to_bytes()
    meta = scene_meta(snapshot, fault=True, **(scene_extra or {}))
    try:
        scene = store.put_scene(blob, meta, scene_id=scene_id)
    except ConflictError:
        if on_scene_conflict != "new_id":
            raise
        scene = store.put_scene(blob, meta)
    episode = episode_from_rollout(
        rollout,
        mode="rollout",
        operator=POLICY_OPERATOR,
        input_device=POLICY_DEVICE,
        scene_id=scene,
        policy_version=policy_version,
        episode_id=episode_id,
        extra=episode_extra,
    )
    if not store.has(episode.id):
        store.put(episode)
    return store.faults.report(
        fault_id=fault_id,
        scene_id=scene,
        policy_version=policy_version,
        rollout_episode_id=episode.id,
        required_demos=required_demos,
        meta={"collision": rollout.collision, "length": rollout.length, **(fault_meta or {})},
    )
