"""The inference runner (the paper's Scene C): the active policy in the twin, failures → faults.

``InferenceRunner(studio)`` runs policy episodes on one worker thread of its own (never on a
session's control thread, so teleop keeps its rate):

- **on demand**: ``submit(episodes=n, seed=s)`` queues a run of ``n`` episodes of the policy
  active at submit time, on reset seeds ``s, s+1, ...`` (random ones without ``s``);
- **continuously**: ``submit(continuous=True)`` runs episodes until ``stop(run_id)``, each with
  the version active when it starts (a hot-reloaded policy takes over at the next episode).
  On-demand runs go first; a continuous run fills the time between them.

Every episode starts from a freshly settled fill (``options={"fresh_fill": True}``), with the
policy's deterministic action, dense shaping off. A failed grasp (collision or step limit)
becomes, in the studio's store:

- a **scene**: the start-of-episode snapshot; with ``perception`` (default on) the snapshot is
  what the twin's depth camera sees of that scene, with the point cloud and the 6DoF pose
  estimates (``twin.perception.generate.snapshot_from_env``), so the fault's AV session shows
  the fused view. Measured: ≈ 3 s and 2.2 MB per fault against ≈ 0.25 s for a whole 200-step
  episode; it runs only for failures (the start is restored into the env afterwards);
- a **rollout episode** (mode ``rollout``, every step labelled robot 0, source ``policy``);
- a **fault** (``store.faults.report``, ``required_demos`` clearance demos, default 10), put on
  the bus as its JSON record (``server.core.views.fault_view``) on ``{prefix}/faults/{id}``.

Every episode is counted in ``InferenceStats`` (``<data>/inference.sqlite``), per policy
version: episodes, successes, success rate with its Wilson 95 % interval, mean length; each
run's record is saved there as it changes, so runs outlive a restart (``interrupted`` if the
studio stopped in the middle of one).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from demos_store import LABELS
from demos_store.rollouts import report_fault
from server.core.errors import Conflict, NotFound
from server.core.inference_stats import InferenceStats, wilson
from twin.rollout import Rollout
from twin.rollout import record as record_rollout

log = logging.getLogger("avstudio.inference")
MAX_RUNS_KEPT = 200
NO_POLICY = "no active policy: activate a policy first: POST /api/policies/{version}/activate"


def publish_fault(studio, fault) -> None:
    """Put a new fault's JSON record (``Fault`` of docs/api.md + ``meta``) on the bus."""
    from server.core.views import fault_view

    record = {**fault_view(studio.store, fault), "meta": fault.meta}
    studio.publish_json(f"faults/{fault.id}", json.dumps(record).encode())


@dataclass
class InferenceRun:
    """One run (on demand or continuous) and its progress."""

    id: str
    episodes: int | None  # None: continuous
    seed: int | None
    perception: bool
    required_demos: int
    policy_version: str | None  # fixed for on-demand runs; the newest used for continuous ones
    status: str = "queued"  # queued -> running -> done | stopped | failed | interrupted
    done: int = 0
    successes: int = 0
    steps: int = 0
    faults: list[str] = field(default_factory=list)
    versions: dict[str, int] = field(default_factory=dict)
    error: str | None = None
    created_at: float = field(default_factory=time.time)
    started_at: float | None = None
    finished_at: float | None = None
    stop_requested: bool = False

    @property
    def continuous(self) -> bool:
        return self.episodes is None

    @property
    def finished(self) -> bool:
        return self.status in ("done", "stopped", "failed", "interrupted")

    def record(self) -> dict[str, Any]:
        """What is saved of a run (everything but a pending stop request)."""
        out = dataclasses.asdict(self)
        out.pop("stop_requested")
        return out

    def view(self) -> dict[str, Any]:
        low, high = wilson(self.successes, self.done)
        return {
            "id": self.id,
            "continuous": self.continuous,
            "episodes": self.episodes,
            "seed": self.seed,
            "perception": self.perception,
            "required_demos": self.required_demos,
            "policy_version": self.policy_version,
            "status": self.status,
            "done": self.done,
            "successes": self.successes,
            "success_rate": self.successes / self.done if self.done else None,
            "wilson_95": [low, high],
            "mean_length": self.steps / self.done if self.done else None,
            "faults": list(self.faults),
            "versions": dict(self.versions),
            "error": self.error,
            "created_at": self.created_at,
            "started_at": self.started_at,
            "finished_at": self.finished_at,
        }


class InferenceRunner:
    """Runs policy episodes on its own thread; see the module docstring."""

    def __init__(self, studio) -> None:
        self.studio = studio
        self.stats = InferenceStats(studio.data_dir / "inference.sqlite")
        self._runs: dict[str, InferenceRun] = {}
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._policies: dict[str, Any] = {}  # version -> LoadedPolicy
        self._envs: dict[str, Any] = {}  # env key -> env
        self._rngs: dict[str, np.random.Generator] = {}
        self._load_lock = threading.Lock()
        for record in self.stats.runs(MAX_RUNS_KEPT):
            run = InferenceRun(**record)
            if not run.finished:  # the studio stopped without closing the run (a crash)
                run.status, run.finished_at = "interrupted", time.time()
                run.error = "the studio stopped during this run"
                self.stats.save_run(run.record())
            self._runs[run.id] = run

    # -- public --------------------------------------------------------------------------
    def submit(
        self,
        *,
        episodes: int | None = None,
        seed: int | None = None,
        continuous: bool = False,
        perception: bool = True,
        required_demos: int = 10,
    ) -> InferenceRun:
        """Queue a run; `Conflict` without an active policy (or with a continuous one going)."""
        if continuous == (episodes is not None):
            raise ValueError("give either episodes (a number) or continuous: true")
        policy = self._active_policy()  # Conflict / PolicyError now, not later on the thread
        run = InferenceRun(
            id="inf-" + uuid.uuid4().hex[:10],
            episodes=None if continuous else episodes,
            seed=seed,
            perception=perception,
            required_demos=required_demos,
            policy_version=policy.version,
        )
        with self._cv:
            if self._closed:
                raise Conflict("the studio is shutting down")
            if continuous:
                going = [r for r in self._runs.values() if r.continuous and not r.finished]
                if going:
                    raise Conflict(
                        f"continuous run {going[0].id} is going: stop it first "
                        f"(POST /api/inference/{going[0].id}/stop)"
                    )
            self._runs[run.id] = run
            self.stats.save_run(run.record())
            self._forget_old()
            self._start_thread()
            self._cv.notify_all()
        return run

    def get(self, run_id: str) -> InferenceRun:
        run = self._runs.get(run_id)
        if run is None:
            raise NotFound(f"no inference run {run_id!r}")
        return run

    def list(self) -> list[InferenceRun]:
        return sorted(self._runs.values(), key=lambda r: r.created_at)

    def stop(self, run_id: str) -> InferenceRun:
        """Stop a run after its current episode (a queued run stops at once)."""
        run = self.get(run_id)
        with self._cv:
            if run.finished:
                raise Conflict(f"inference run {run_id} is {run.status} already")
            run.stop_requested = True
            if run.status == "queued":
                self._finish(run, "stopped")
            self._cv.notify_all()
        return run

    def wait(self, run_id: str, timeout: float | None = None) -> InferenceRun:
        """Block until a run has finished (tests, the benchmark)."""
        run = self.get(run_id)
        with self._cv:
            self._cv.wait_for(lambda: run.finished, timeout)
        return run

    def close(self) -> None:
        with self._cv:
            self._closed = True
            for run in self._runs.values():
                if not run.finished:
                    run.stop_requested = True
            self._cv.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=30)
        for env in self._envs.values():
            env.close()
        self._envs.clear()
        self.stats.close()

    # -- policy --------------------------------------------------------------------------
    def _active_policy(self):
        registry = self.studio.policies
        if registry is None or registry.active() is None:
            raise Conflict(NO_POLICY)
        version = registry.active().version
        return self._policy(version)

    def _policy(self, version: str):
        with self._load_lock:
            return self._load(version)

    def _load(self, version: str):
        if version not in self._policies:
            policy = self.studio.policies.load(version)
            env = self._env_for(policy)
            if not hasattr(env.unwrapped, "snapshot"):
                raise Conflict(
                    f"policy {version} acts in {policy.env_id}, not the twin: its failures "
                    "cannot become faults"
                )
            self._policies = {version: policy, **dict(list(self._policies.items())[-3:])}
        return self._policies[version]

    def _env_for(self, policy):
        key = json.dumps([policy.env_id, policy.env_kwargs], sort_keys=True, default=str)
        if key not in self._envs:
            self._envs[key] = policy.make_env(dense_reward=False)
        return self._envs[key]

    # -- the worker ----------------------------------------------------------------------
    def _start_thread(self) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._work, name="inference", daemon=True)
            self._thread.start()

    def _next(self) -> InferenceRun | None:
        pending = [r for r in self.list() if not r.finished]
        on_demand = [r for r in pending if not r.continuous]
        candidates = on_demand or pending
        return candidates[0] if candidates else None

    def _work(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._closed or self._next() is not None)
                if self._closed:
                    for run in self._runs.values():
                        if not run.finished:
                            self._finish(run, "stopped")
                    return
                found = self._next()
                assert found is not None  # wait_for just saw one, under the same lock
                run = found
                if run.stop_requested:
                    self._finish(run, "stopped")
                    continue
                if run.status == "queued":
                    run.status, run.started_at = "running", time.time()
                    self.stats.save_run(run.record())
            try:
                self._one_episode(run)
            except Exception as exc:  # a broken policy or env fails its run, not the studio
                log.exception("inference run %s failed", run.id)
                with self._cv:
                    run.error = f"{type(exc).__name__}: {exc}"
                    self._finish(run, "failed")
                continue
            with self._cv:
                if run.stop_requested:
                    self._finish(run, "stopped")
                elif run.episodes is not None and run.done >= run.episodes:  # on demand
                    self._finish(run, "done")
                self._cv.notify_all()

    def _finish(self, run: InferenceRun, status: str) -> None:
        run.status, run.finished_at = status, time.time()
        self.stats.save_run(run.record())
        self._cv.notify_all()

    def _seed(self, run: InferenceRun) -> int:
        if run.seed is not None:
            return run.seed + run.done
        rng = self._rngs.setdefault(run.id, np.random.default_rng())
        return int(rng.integers(0, 2**31 - 1))

    def _one_episode(self, run: InferenceRun) -> None:
        if run.continuous:  # the newest active version, hot reload included
            policy = self._active_policy()
            run.policy_version = policy.version
        else:
            assert run.policy_version is not None  # start() fixes an on-demand run's version
            policy = self._policy(run.policy_version)
        env = self._env_for(policy)
        seed = self._seed(run)
        start: list = []
        rollout = record_rollout(
            env, policy.act, seed=seed, options={"fresh_fill": True},
            on_reset=lambda: start.append(env.unwrapped.snapshot()), stop=lambda: self._closed,
            label=LABELS["robot"], source="policy",
        )  # fmt: skip
        if rollout.stopped:  # shutting down: an unfinished episode is neither fault nor stat
            return
        success = rollout.success
        result = {
            "success": success,
            "length": rollout.length,
            "return": rollout.episode_return,
            "collision": rollout.collision,
        }
        fault_id = None
        if not success:
            fault_id = self._report(run, policy.version, seed, env, start[0], rollout)
            result["fault_id"] = fault_id
        self.stats.add(run.id, policy.version, seed, result)
        with self._cv:
            run.done += 1
            run.successes += success
            run.steps += rollout.length
            run.versions[policy.version] = run.versions.get(policy.version, 0) + 1
            if fault_id is not None:
                run.faults.append(fault_id)
            self.stats.save_run(run.record())

    def _report(self, run, version: str, seed: int, env, start, rollout: Rollout) -> str:
        """Scene + rollout episode + fault for one failed grasp, and the fault on the bus."""
        base, key = env.unwrapped, f"{run.id}-{run.done:04d}"
        snapshot = start
        if run.perception:
            from twin.perception.generate import snapshot_from_env  # heavy: only for failures

            start.restore(base)
            snapshot = snapshot_from_env(base, seed=seed)
        fault = report_fault(
            self.studio.store,
            rollout,
            snapshot,
            policy_version=version,
            fault_id=f"fault-{key}",
            scene_id=f"scene-{key}",
            required_demos=run.required_demos,
            scene_extra={"inference_run": run.id, "policy_version": version, "seed": int(seed)},
            episode_extra={"inference_run": run.id, "seed": int(seed)},
            fault_meta={"source": "inference", "inference_run": run.id, "seed": int(seed)},
        )
        publish_fault(self.studio, fault)
        return fault.id

    def _forget_old(self) -> None:
        finished = [r for r in self.list() if r.finished]
        for run in finished[: max(0, len(self._runs) - MAX_RUNS_KEPT)]:
            self._runs.pop(run.id, None)
            self._rngs.pop(run.id, None)
