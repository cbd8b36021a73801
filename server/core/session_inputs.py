"""A session's pending inputs: discrete actions in order, and at most one TCP target.

Every method runs under the session's lock (the condition ``cv`` shares it): the queue is the
session's state, this class only keeps its rules in one place. Each input carries the futures
of its callers, resolved with the session's state once the input was applied (or dropped).
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.core.errors import Conflict
from server.core.teleop import TeleopError, servo_action

log = logging.getLogger("avstudio.session")

MAX_QUEUED = 256


@dataclass
class Input:
    """One input: an action (applied once) or a target (servoed toward until reached)."""

    source: str
    label: int
    t_in: float
    action: np.ndarray | None = None
    target: tuple[np.ndarray, np.ndarray] | None = None
    t_client: float | None = None
    futures: list[Future] = field(default_factory=list)

    def resolve(self, state: dict[str, Any]) -> None:
        for future in self.futures:
            if not future.done():
                future.set_result(state)
        self.futures.clear()


class InputQueue:
    """The queue and the target of one session (see the module docstring)."""

    def __init__(self, session_id: str, cv, state: Callable[[], dict[str, Any]]) -> None:
        self._session_id = session_id
        self._cv = cv
        self._state = state
        self._queue: collections.deque[Input] = collections.deque()
        self.target: Input | None = None
        self.closed = False

    def __bool__(self) -> bool:
        """Anything to apply: a queued action or a target."""
        return bool(self._queue) or self.target is not None

    def _check_open(self) -> None:
        if self.closed:
            raise Conflict(f"session {self._session_id} is closed")

    def put_action(self, inp: Input) -> Future:
        future: Future = Future()
        inp.futures.append(future)
        with self._cv:
            self._check_open()
            if len(self._queue) >= MAX_QUEUED:
                raise Conflict("too many queued inputs: the session steps at most 25 per second")
            self._queue.append(inp)
            self._cv.notify()
        return future

    def put_target(self, inp: Input) -> Future:
        """Replace any target; a newer target takes the waiters of the old one."""
        future: Future = Future()
        inp.futures.append(future)
        with self._cv:
            self._check_open()
            if self.target is not None:
                inp.futures.extend(self.target.futures)
            self.target = inp
            self._cv.notify()
        return future

    def next(self) -> Input | None:
        """The next queued action, else the target, else None."""
        return self._queue.popleft() if self._queue else self.target

    def clear(self) -> None:
        """Drop every queued action and the target (a new episode, a change of driver)."""
        self._queue.clear()
        self.drop_target()

    def drop_target(self) -> None:
        """The target is reached or given up: its waiters get the state now."""
        if self.target is not None:
            state = None
            for future in self.target.futures:
                if not future.done():
                    state = state or self._state()
                    future.set_result(state)
            self.target = None

    def close(self) -> None:
        """No more inputs; every waiter gets a Conflict."""
        self.closed = True
        for inp in [*self._queue, *([self.target] if self.target else [])]:
            for future in inp.futures:
                if not future.done():
                    future.set_exception(Conflict(f"session {self._session_id} closed"))
        self._queue.clear()
        self.target = None


def new_input(source: str, label: int, **fields: Any) -> Input:
    """An input stamped with the time it arrived (for the step's input latency)."""
    return Input(source, label, time.perf_counter(), **fields)


def servo_step(env, inp: Input, session_id: str) -> np.ndarray | None:
    """The action toward `inp`'s target; None once reached or when it cannot be followed."""
    if inp.target is None:
        return None
    position, rotation = env.tcp_pose()
    goal_position, goal_rotation = inp.target
    try:
        return servo_action(
            position,
            rotation,
            goal_position,
            goal_rotation,
            env.config.max_translation,
            env.config.max_rotation,
        )
    except TeleopError:  # a target the servo cannot follow is dropped, not retried
        log.warning("session %s: dropped a target it cannot servo to", session_id)
        return None
