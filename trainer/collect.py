"""What the experiment records into the store: random-scene demos, faults and their clearance.

Three recordings stand in for the paper's people and robot cell (`trainer.experiment` calls
them in this order):

1. `record_random_demos`: the scripted demonstrator in fresh random scenes (mode `vr`),
   accepted when it grasps, rejected otherwise, until enough are accepted;
2. `search_faults`: the RL policy runs on fault-search seeds; each failed grasp keeps its
   start-of-episode snapshot as a scene, its rollout (mode `rollout`) and a fault that asks for
   clearance demos;
3. `clear_faults`: the demonstrator replays each fault's scene from its snapshot (mode `av`,
   `fault_id` set) until the fault has its demos accepted, which resolves it.

Episode and fault ids are derived from their seeds, so a second call on the same store skips
what is there and records only what is missing. Demonstrators are labelled as simulated
operators (`trainer.recording.SIM_OPERATOR`); reviews are automatic (`AUTO_REVIEWER`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from demos_store.rollouts import report_fault
from trainer.evaluate import policy_episodes, seeds
from trainer.recording import demo_episode, put_snapshot

AUTO_REVIEWER = "auto:demonstrator-success"  # an automatic check, not a person
Tick = Callable[[int], None]
# seed -> (start snapshot, rollout): who plays the episodes (default: `env` in this process;
# with --backend ray, Ray tasks: trainer.ray_collect). The loops below stay the driver's.
Episodes = Callable[[int], tuple[Any, Any]]
# (fault, attempt) -> that clearance try's rollout (default: `env` here; Ray: trainer.ray_collect)
Clearances = Callable[[Any, int], Any]


def _noop(_: int) -> None:
    return None


def _review(store: Any, episode: Any) -> bool:
    """Store an episode and accept it if it grasped, reject it otherwise."""
    store.put(episode)
    if episode.success:
        store.accept(episode.id, reviewer=AUTO_REVIEWER, note="grasp succeeded")
    else:
        store.reject(episode.id, reviewer=AUTO_REVIEWER, note="grasp failed")
    return bool(episode.success)


def _demonstrate(env: Any, demonstrator: Any, rng_seed: Any, **reset: Any) -> tuple[Any, Any]:
    """One demonstrator episode: (start snapshot, rollout), reproducible from `rng_seed`."""
    from twin.rollout import record

    demonstrator.rng = np.random.default_rng(rng_seed)
    holder: list[Any] = []

    def on_reset() -> None:
        holder.append(env.unwrapped.snapshot())
        demonstrator.reset()

    rollout = record(env, demonstrator.act, on_reset=on_reset, **reset)
    return holder[0], rollout


def _random_scene(env: Any, demonstrator: Any, seed: int) -> tuple[Any, Any]:
    """The demonstrator in the fresh random scene of `seed` (a random-scene demo)."""
    return _demonstrate(env, demonstrator, seed, seed=seed, options={"fresh_fill": True})


def _policy_episode(model: Any, env: Any, seed: int) -> tuple[Any, Any]:
    """The policy in the fresh scene of `seed`, deterministic actions (a fault-search try)."""
    _, snapshot, rollout = next(policy_episodes(model, env, [seed]))
    return snapshot, rollout


def record_random_demos(
    store: Any,
    env: Any,
    wanted: int,
    *,
    max_attempts: int | None = None,
    tick: Tick = _noop,
    episodes: Episodes | None = None,
    choose_held: bool = True,
) -> dict[str, Any]:
    """Make sure the store holds `wanted` accepted random-scene demos (`vr-<seed>`);
    `episodes` (then `env` may be None) plays them elsewhere."""
    from demos_store import NotFoundError

    if episodes is None:
        episodes = functools.partial(_random_scene, env, demonstrator_for(env, choose_held))
    max_attempts = max_attempts if max_attempts is not None else 2 * wanted + 20
    accepted = rejected = recorded = 0
    for seed in seeds("demos", max_attempts):
        if accepted >= wanted:
            break
        episode_id = f"vr-{seed}"
        try:
            ok = store.info(episode_id).status == "accepted"
        except NotFoundError:
            snapshot, rollout = episodes(seed)
            scene = put_snapshot(store, snapshot, scene_id=f"scene-{seed}", seed=seed)
            episode = demo_episode(
                rollout, mode="vr", scene_id=scene, episode_id=episode_id, extra={"seed": seed}
            )
            ok = _review(store, episode)
            recorded += 1
        accepted += ok
        rejected += not ok
        if ok:
            tick(1)
    return {
        "wanted": wanted,
        "accepted": accepted,
        "rejected": rejected,
        "recorded_now": recorded,
        "attempts": accepted + rejected,
    }


def search_faults(
    store: Any,
    model: Any,
    env: Any,
    *,
    policy_version: str,
    wanted: int,
    budget: int,
    demos_per_fault: int,
    tick: Tick = _noop,
    episodes: Episodes | None = None,
) -> dict[str, Any]:
    """Run the policy on fault-search seeds until `wanted` failed grasps or `budget` episodes
    (`episodes`: played elsewhere, then `model` and `env` may be None).

    Every failure becomes a scene (its start snapshot), a `rollout` episode and a fault
    requiring `demos_per_fault` clearance demos. Seeds whose fault is stored already are not
    re-run; the search itself is deterministic, so a second call finds the same faults.
    """
    from demos_store import NotFoundError

    if episodes is None:
        episodes = functools.partial(_policy_episode, model, env)
    faults: list[Any] = []
    tried, successes = 0, 0
    for seed in seeds("fault_search", budget):
        if len(faults) >= wanted:
            break
        tried += 1
        fault_id = f"fault-{seed}"
        try:
            known = store.faults.get(fault_id)
        except NotFoundError:
            known = None
        if known is not None:
            if known.policy_version != policy_version:
                raise ValueError(
                    f"{store.path} holds {fault_id} of policy {known.policy_version}, the "
                    f"search now runs {policy_version}: use a new output folder"
                )
            faults.append(fault_id)
            tick(1)
            continue
        snapshot, rollout = episodes(seed)
        if rollout.success:
            successes += 1
            continue
        report_fault(
            store,
            rollout,
            snapshot,
            policy_version=policy_version,
            fault_id=fault_id,
            scene_id=f"scene-{seed}",
            episode_id=f"rollout-{seed}",
            required_demos=demos_per_fault,
            scene_extra={"seed": seed},
            episode_extra={"seed": seed},
            fault_meta={"seed": seed},
        )
        faults.append(fault_id)
        tick(1)
    return {
        "wanted": wanted,
        "found": len(faults),
        "episodes": tried,
        "budget": budget,
        "policy_version": policy_version,
        "seeds": [int(f.rsplit("-", 1)[1]) for f in faults],
        "faults": faults,
        "short": len(faults) < wanted,
    }


def clearance_attempt(env: Any, demonstrator: Any, snapshot: Any, seed: int, attempt: int) -> Any:
    """One clearance try: the demonstrator from the fault's snapshot, reproducible from the
    fault's seed and the attempt number (the local and the Ray backend both play it so)."""
    _, rollout = _demonstrate(env, demonstrator, [seed, attempt], options={"snapshot": snapshot})
    return rollout


def demonstrator_for(env: Any, choose_held: bool = True) -> Any:
    """The scripted demonstrator the recordings use; `choose_held=False` grasps the pose the
    observation shows instead of one the lift check prefers (`twin.demonstrator`)."""
    from twin.demonstrator import DemonstratorConfig, ScriptedDemonstrator

    return ScriptedDemonstrator(env, DemonstratorConfig(choose_held=choose_held))


def _local_clearances(store: Any, env: Any, choose_held: bool) -> Clearances:
    """Clearance tries played by `env` in this process, one fault's snapshot read at a time."""
    from twin.snapshot import Snapshot

    demonstrator = demonstrator_for(env, choose_held)
    current: dict[str, Any] = {}

    def play(fault: Any, attempt: int) -> Any:
        if fault.id not in current:
            current.clear()
            current[fault.id] = Snapshot.from_bytes(store.get_scene(fault.scene_id)[0])
        seed = int(fault.meta.get("seed", 0))
        return clearance_attempt(env, demonstrator, current[fault.id], seed, attempt)

    return play


def clear_faults(
    store: Any,
    env: Any,
    fault_ids: list[str],
    *,
    max_attempts_factor: int = 3,
    tick: Tick = _noop,
    episodes: Clearances | None = None,
    choose_held: bool = True,
) -> dict[str, Any]:
    """Record clearance demos from each fault's snapshot until it resolves (or give up);
    `episodes` (then `env` may be None) plays the tries elsewhere.

    A fault needs `required_demos` accepted demos; the demonstrator tries at most
    `max_attempts_factor` times as many (the scenes are the hard ones the policy failed in).
    """
    from demos_store import NotFoundError

    if episodes is None:
        episodes = _local_clearances(store, env, choose_held)
    per_fault: dict[str, dict[str, int | str]] = {}
    for fault_id in fault_ids:
        fault = store.faults.get(fault_id)
        accepted = rejected = 0
        for attempt in range(max_attempts_factor * fault.required_demos):
            if accepted >= fault.required_demos:
                break
            episode_id = f"{fault_id}-demo-{attempt:02d}"
            try:
                ok = store.info(episode_id).status == "accepted"
            except NotFoundError:
                episode = demo_episode(
                    episodes(fault, attempt),
                    mode="av",
                    scene_id=fault.scene_id,
                    fault_id=fault_id,
                    episode_id=episode_id,
                    extra={"attempt": attempt},
                )
                ok = _review(store, episode)
            accepted += ok
            rejected += not ok
            if ok:
                tick(1)
        per_fault[fault_id] = {
            "accepted": accepted,
            "rejected": rejected,
            "status": store.faults.get(fault_id).status,
        }
    return {
        "faults": len(fault_ids),
        "resolved": sum(1 for f in per_fault.values() if f["status"] == "resolved"),
        "demos_accepted": sum(int(f["accepted"]) for f in per_fault.values()),
        "demos_rejected": sum(int(f["rejected"]) for f in per_fault.values()),
        "per_fault": per_fault,
    }
