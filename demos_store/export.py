"""Export episodes as a Minari dataset (for tools that speak D4RL/Minari).

Minari is imported lazily and writes HDF5 through ``h5py``: install the ``minari`` extra.
Arrays are written as they are stored (float32 observations/actions/rewards, bool dones).
Per-step data Minari has no field for goes into step infos, following Minari's convention
that ``infos[k]`` has T+1 rows, row 0 belonging to the reset and row t+1 to step t; row 0
repeats step 0's value. Episode metadata (our ids, mode, operator, ...) is written next to
the dataset as ``avstudio_episodes.json``, in Minari episode order, and the human effort behind
them (per operator, per policy version when `versions` are given, per exported episode) as
``avstudio_effort.json``.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from demos_store.datasets import Part, select_ids
from demos_store.effort_versions import VersionInput, effort_report
from demos_store.errors import SelectionError
from demos_store.store import DemoStore

INFO_KEYS = ("label", "wall_time", "input_latency", "mj_state")
SIDE_FILE = "avstudio_episodes.json"
EFFORT_FILE = "avstudio_effort.json"  # beside it: who spent how much time (docs/server.md)


def _with_reset_row(values: np.ndarray) -> np.ndarray:
    return np.concatenate([values[:1], values])


def export_minari(
    store: DemoStore,
    out_dir: str | Path,
    *,
    parts: Iterable[Part] | None = None,
    ids: list[str] | None = None,
    dataset_id: str = "avstudio/demos-v0",
    description: str | None = None,
    versions: Sequence[VersionInput] = (),
) -> dict[str, Any]:
    """Write the selection (default: every accepted episode) under ``out_dir``.

    Read it back with ``MINARI_DATASETS_PATH=out_dir`` and ``minari.load_dataset(dataset_id)``.
    """
    try:
        import gymnasium as gym
        import minari
        from minari.data_collector.episode_buffer import EpisodeBuffer
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SelectionError(
            f"Minari export needs the 'minari' extra (minari, h5py): {exc}"
        ) from exc
    if ids is None:
        ids, _ = select_ids(store, parts or [Part.of(None)], strict=False)
    if not ids:
        raise SelectionError("nothing to export: the selection matches no episodes")
    episodes = [store.get(i) for i in ids]
    dims = {(e.observations.shape[1], e.actions.shape[1]) for e in episodes}
    if len(dims) != 1:
        raise SelectionError(f"cannot export episodes with different (obs, act) dims {dims}")
    obs_dim, act_dim = dims.pop()
    buffers = [
        EpisodeBuffer(
            id=index,
            observations=e.observations,
            actions=e.actions,
            rewards=e.rewards,
            terminations=e.terminations,
            truncations=e.truncations,
            infos={
                "label": _with_reset_row(e.labels),
                "wall_time": _with_reset_row(e.wall_time),
                "input_latency": _with_reset_row(e.input_latency),
                "mj_state": _with_reset_row(e.mj_state),
            },
        )
        for index, e in enumerate(episodes)
    ]
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(out)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "no env spec": we have no gym id
            dataset = minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                observation_space=gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
                action_space=gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
                description=description or f"AV Studio episodes exported from {store.path}",
                algorithm_name="avstudio",
                jpeg_encoding=False,
            )
    except ValueError as exc:
        raise SelectionError(f"Minari refused the export: {exc}") from exc
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
    side = out.joinpath(*dataset_id.split("/")) / SIDE_FILE
    records = [dict(store.info(i).as_dict(), minari_episode=n) for n, i in enumerate(ids)]
    side.write_text(json.dumps(records, indent=1))
    effort = side.with_name(EFFORT_FILE)
    effort.write_text(json.dumps(effort_file(store, ids, versions), indent=1, allow_nan=False))
    return {
        "dataset_id": dataset_id,
        "path": str(out),
        "episodes": int(dataset.total_episodes),
        "steps": int(dataset.total_steps),
        "metadata_file": str(side),
        "effort_file": str(effort),
    }


def effort_file(
    store: DemoStore, ids: list[str], versions: Sequence[VersionInput] = ()
) -> dict[str, Any]:
    """What ``avstudio_effort.json`` holds: the store's operators and policy versions
    (`demos_store.effort_versions`) and the human cost of each exported episode."""
    report = effort_report(store, versions)
    out = report.as_dict()
    exported = set(ids)
    out["episodes"] = [asdict(e) for e in report.episodes if e.id in exported]
    out["generated_at"] = time.time()
    out["store"] = store.uid
    return out
