"""A take cut to steps [start, end): the pure part of a trim (`server.core.recording_edit`).

Its own module because both the recording (which stores trimmed takes) and the session's edit
controls use it, and neither may import the other's module for it. `trim_pending` is the store
side: a pending episode replaced by its trimmed copy (the session's take in review, or any
pending demo through ``POST /api/demos/{id}/trim``).
"""

from __future__ import annotations

import dataclasses
import uuid
from typing import Any

from demos_store import DemoStore, Episode
from server.core.errors import Conflict
from server.core.storage import storing


class EditError(Conflict, ValueError):
    """An undo or trim this take cannot do (bounds past its length, or keeping no step): 409
    with what would be accepted. A conflict with the take, not a malformed body: the same
    request fits a longer take, and the OpenAPI can only bound each number alone."""


def check_bounds(start: int, end: int, steps: int) -> None:
    """EditError unless 0 <= start < end <= steps (a trim keeps at least one step)."""
    if not (0 <= start < end <= steps):
        raise EditError(
            f"trim keeps steps [start, end) with 0 <= start < end <= {steps} (the take has "
            f"{steps} steps), got start={start} end={end}"
        )


def trim_episode(episode: Episode, start: int, end: int, *, episode_id: str) -> Episode:
    """A copy of `episode` with only steps [start, end) (observations start..end).

    Its end flags and success are the kept last step's (a trimmed-off success is no success);
    ``extra["trimmed"]`` says what it was cut from, so a replay knows it does not begin at
    the scene's start.
    """
    n = episode.n_steps
    check_bounds(start, end, n)
    arrays: dict[str, Any] = {
        name: (value[start : end + 1] if name == "observations" else value[start:end]).copy()
        for name, value in episode.arrays().items()
    }
    trimmed = {"from": episode.id, "start": start, "end": end, "steps": n}
    return dataclasses.replace(
        episode,
        **arrays,
        id=episode_id,
        success=episode.success and end == n,
        return_=None,
        status="pending",
        extra={**episode.extra, "trimmed": trimmed},
    )


def new_episode_id() -> str:
    return uuid.uuid4().hex


def trim_pending(store: DemoStore, episode_id: str, start: int, end: int) -> Episode:
    """Replace the pending episode `episode_id` by its steps [start, end) under a new id.

    The untrimmed one is deleted (it was never accepted, so nothing learnt from it or synced
    it); Conflict (409) for an episode that is reviewed already, EditError (422) for bounds.
    """
    episode = store.get(episode_id)
    if episode.status != "pending":
        raise Conflict(f"episode {episode_id} is {episode.status} already: only pending takes trim")
    trimmed = trim_episode(episode, start, end, episode_id=new_episode_id())
    with storing(f"store the trimmed {episode_id}", keep="the untrimmed take stays pending"):
        store.put(trimmed)
        store.delete(episode_id)
    return trimmed
