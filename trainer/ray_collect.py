"""The driver's side of the experiment's non-training work on Ray (`--backend ray`).

`RayCollect` hands the work of `trainer.collect` and `trainer.scoring` to the cluster and
keeps the bookkeeping where it is: `record_random_demos`, `search_faults` and `clear_faults`
run their usual
loops on the driver (which seed next, accept or reject, when to stop, what to write into the
SQLite store), and only the episodes are played by Ray tasks (`trainer.ray_tasks`), in chunks
of consecutive seeds submitted ahead of the loop and handed back in seed order. Episodes are
deterministic per seed, so the store ends up holding exactly what the local backend writes;
chunks recorded past the point where the loop stops are dropped (at most `ahead` chunks of
work). A fault's clearance tries are chunks of its `required_demos` attempts, the first chunk
of every fault submitted at once (faults clear in parallel; a fault that needs more tries asks
for its next chunk then). The reference controllers are one task each.

While it waits, the driver keeps draining the training pool's board (`wait` below), so the
progress bars and checkpoints of runs training meanwhile keep flowing.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ray

from trainer.evaluate import Evaluation
from trainer.ray_tasks import clearance_chunk, demo_chunk, policy_chunk, reference_score
from trainer.scoring import REFERENCES

POLICY_FILES = ("policy.safetensors", "policy.json", "config.yaml")


def _rollout(data: dict[str, Any]) -> Any:
    from twin.rollout import Rollout

    return Rollout(**data)


def _snapshot(blob: bytes) -> Any:
    from twin.snapshot import Snapshot

    return Snapshot.from_bytes(blob)  # checked: bytes from another node are read, not trusted


class Played:
    """A fault-search success: only counted, so its task sent no arrays."""

    success = True


class ChunkedEpisodes:
    """`source(seed)` -> (snapshot, rollout): episodes played by Ray tasks in chunks of
    `chunk` consecutive seeds, `ahead` chunks beyond the one asked for kept in flight."""

    def __init__(
        self,
        submit: Callable[[list[int]], Any],
        unpack: Callable[[dict[str, Any]], tuple[Any, Any]],
        wait: Callable[[Any], Any],
        chunk: int,
        ahead: int,
    ) -> None:
        self.submit, self.unpack, self.wait = submit, unpack, wait
        self.chunk, self.ahead = max(1, chunk), max(0, ahead)
        self.refs: dict[int, Any] = {}  # first seed of a chunk -> its task, not taken yet
        self.submitted: set[int] = set()
        self.done: dict[int, dict[str, Any]] = {}  # seed -> its entry, not asked for yet
        self.origin: int | None = None  # chunks are laid from the first seed asked for

    def prefetch(self, seed: int) -> int:
        """Submit the chunk of `seed` and the `ahead` ones after it (those not yet submitted);
        returns the chunk's first seed."""
        if self.origin is None:
            self.origin = seed
        first = seed - (seed - self.origin) % self.chunk
        for k in range(self.ahead + 1):
            start = first + k * self.chunk
            if start not in self.submitted:
                self.submitted.add(start)
                self.refs[start] = self.submit(list(range(start, start + self.chunk)))
        return first

    def __call__(self, seed: int) -> tuple[Any, Any]:
        first = self.prefetch(seed)
        if seed not in self.done:
            for entry in self.wait(self.refs.pop(first)):
                self.done[entry["seed"]] = entry
        return self.unpack(self.done.pop(seed))

    def close(self) -> None:
        """Cancel the chunks nobody asked for (the loop stopped before them)."""
        for ref in self.refs.values():
            ray.cancel(ref, force=True)
        self.refs.clear()


def _demo_entry(entry: dict[str, Any]) -> tuple[Any, Any]:
    return _snapshot(entry["snapshot"]), _rollout(entry["rollout"])


def _clearance_entry(entry: dict[str, Any]) -> tuple[Any, Any]:
    return None, _rollout(entry["rollout"])


def _fault_entry(entry: dict[str, Any]) -> tuple[Any, Any]:
    if entry["success"]:
        return None, Played()
    return _snapshot(entry["snapshot"]), _rollout(entry["rollout"])


class RayCollect:
    """Demo recording, fault search and clearance, reference scoring as Ray tasks (1 CPU
    each)."""

    def __init__(self, wait: Callable[[Any], Any], chunk: int = 8, cpus: float = 1.0) -> None:
        self.wait = wait  # ray.get that keeps the training pool's board drained
        self.chunk = chunk
        self.options = {"num_cpus": cpus, "max_retries": 3}  # pure functions: safe to rerun
        self.sources: list[ChunkedEpisodes] = []

    def _ahead(self) -> int:
        """Chunks in flight beyond the current one: one per CPU of the cluster, at most 8 (the
        chunks past the loop's end are wasted, and training runs queue for the same CPUs)."""
        return min(int(ray.cluster_resources().get("CPU", 1)), 8)

    def demos(
        self, env_id: str, kwargs: dict[str, Any], choose_held: bool = True
    ) -> ChunkedEpisodes:
        """The `episodes` source of `record_random_demos` (the demonstrator, fresh fills)."""
        task = ray.remote(demo_chunk).options(**self.options)
        source = ChunkedEpisodes(
            lambda seeds: task.remote(env_id, dict(kwargs), seeds, choose_held),
            _demo_entry, self.wait, self.chunk, self._ahead(),
        )  # fmt: skip
        self.sources.append(source)
        return source

    def faults(self, run_dir: Path) -> ChunkedEpisodes:
        """The `episodes` source of `search_faults`: the run's deployed policy, sent as its
        data files once (`ray.put`) and rebuilt in each task."""
        files = ray.put({n: (Path(run_dir) / n).read_bytes() for n in POLICY_FILES})
        task = ray.remote(policy_chunk).options(**self.options)
        source = ChunkedEpisodes(
            lambda seeds: task.remote(files, seeds), _fault_entry, self.wait, self.chunk,
            self._ahead(),
        )  # fmt: skip
        self.sources.append(source)
        return source

    def clearances(
        self, env_id: str, kwargs: dict[str, Any], store: Any, fault_ids: list[str],
        choose_held: bool = True,
    ) -> Callable[[Any, int], Any]:  # fmt: skip
        """The `episodes` source of `clear_faults`: each fault's snapshot sent once
        (`ray.put`), the first `required_demos` tries of every fault started now."""
        task = ray.remote(clearance_chunk).options(**self.options)
        by_fault: dict[str, ChunkedEpisodes] = {}
        for fault_id in fault_ids:
            fault = store.faults.get(fault_id)
            blob = ray.put(store.get_scene(fault.scene_id)[0])
            seed = int(fault.meta.get("seed", 0))
            source = ChunkedEpisodes(
                functools.partial(task.remote, env_id, dict(kwargs), choose_held, blob, seed),
                _clearance_entry, self.wait, fault.required_demos, 0,
            )  # fmt: skip
            source.prefetch(0)
            by_fault[fault_id] = source
            self.sources.append(source)

        def play(fault: Any, attempt: int) -> Any:
            return by_fault[fault.id](attempt)[1]

        return play

    def references(
        self, env_id: str, kwargs: dict[str, Any], n: int, names: tuple[str, ...] = REFERENCES,
        choose_held: bool = True,
    ) -> Callable[[], dict[str, Evaluation]]:  # fmt: skip
        """Start one task per controller now; the returned call collects them (in order)."""
        task = ray.remote(reference_score).options(**self.options)
        refs = {name: task.remote(env_id, dict(kwargs), n, name, choose_held) for name in names}
        return lambda: {name: Evaluation.from_dict(self.wait(ref)) for name, ref in refs.items()}

    def close(self) -> None:
        """Cancel the chunks no loop asked for (after each phase, and at the end)."""
        for source in self.sources:
            source.close()
        self.sources.clear()
