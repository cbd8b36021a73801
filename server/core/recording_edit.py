"""Fixing a take before it is accepted: undo the last N steps, re-record, trim to [a, b).

An operator who overshoots should not have to throw away 40 good steps for 3 bad ones
(LeRobot's and robosuite's teleop let you re-record an episode; here the twin can also go
back in time, since within an episode only the TCP moves):

- **undo N** (while recording): the twin goes back to the state it had N steps ago
  (`twin.step_state.restore`, to the bit) and the recording drops those steps; queued inputs
  and the TCP target are dropped too, so nothing drives the TCP on toward the undone pose.
- **re-record** (while recording or in review): the current take is thrown away (a stored
  pending one is rejected with the note ``re-recorded``, so the effort still counts) and a new
  recording starts from the episode's start state.
- **trim a b** (while recording or in review): keep steps [a, b) of the take. While recording
  the steps from b on are undone and the first a are dropped when the take is stored; in
  review the stored pending episode is replaced by a trimmed copy under a new id (the old one
  is deleted: it was never accepted) and the session reviews the new one.

`Before` and `StepHistory` are what the session keeps per step; the pure part of a trim is
`server.core.episode_trim`; `RecordingEdits` is a part of `server.core.session.Session` (its
base class, like `server.core.session_autopilot.AutopilotControls`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.core.episode_trim import EditError, check_bounds
from server.core.errors import Conflict
from server.core.session_events import SessionEvent
from server.core.session_inputs import InputQueue
from server.core.session_recording import Recording
from twin.step_state import StepState, capture, restore


@dataclass(frozen=True)
class Before:
    """The session just before one env step: what an undo to that step puts back."""

    env: StepState
    obs: np.ndarray
    reward: float
    return_: float
    collision: str | None
    success: bool
    done: bool


class StepHistory:
    """The `Before` of every step of the current episode (cleared at every new episode)."""

    def __init__(self) -> None:
        self._before: list[Before] = []

    def __len__(self) -> int:
        return len(self._before)

    def push(self, before: Before) -> None:
        self._before.append(before)

    def clear(self) -> None:
        self._before.clear()

    def rewind(self, n: int) -> Before:
        """Drop the last `n` steps; the state before the first of them."""
        before = self._before[-n]
        del self._before[-n:]
        return before


class RecordingEdits:
    """Undo, re-record and trim on a session (see the module docstring)."""

    # what it uses of `Session` (declared for the type checker; Session sets them)
    env: Any
    _lock: Any  # the session's RLock
    _cv: threading.Condition
    _inputs: InputQueue
    _recording: Recording
    _history: StepHistory
    _handoff: Any
    _obs: np.ndarray
    _step: int
    _reward: float
    _return: float
    _collision: str | None
    _success: bool
    _done: bool
    operator: str
    state: Callable[[], dict[str, Any]]
    _notify: Callable[[SessionEvent], None]
    _restart: Callable[[], None]

    def _before_step(self) -> Before:
        """Called by the control loop right before `env.step` (under the lock)."""
        return Before(
            capture(self.env), self._obs.copy(), self._reward, self._return,
            self._collision, self._success, self._done,
        )  # fmt: skip

    def undo(self, steps: int) -> dict[str, Any]:
        """Go back `steps` steps of the recording in progress; returns the state."""
        with self._lock:
            if self._recording.status != "recording":
                raise Conflict(
                    f"undo works while recording (recording state is {self._recording.status}):"
                    " trim a stopped take instead"
                )
            self._undo(steps)
            state = self.state()
        self._handoff.step(self.env, "operator")  # the robot follows the twin back
        self._notify(SessionEvent("recording", state, detail=f"undid {steps} steps"))
        return state

    def _undo(self, steps: int) -> None:
        can = min(self._recording.recorded_steps, len(self._history))
        if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= can:
            raise EditError(
                f"can undo 1..{can} steps (the recording has {can}), not {steps!r}"
                if can
                else "nothing to undo: the recording has no steps yet"
            )
        before = self._history.rewind(steps)
        self._inputs.clear()  # a target or queued keys would drive on toward the undone pose
        restore(self.env, before.env)
        self._obs = before.obs
        self._step = before.env.step
        self._reward, self._return = before.reward, before.return_
        self._collision, self._success, self._done = before.collision, before.success, before.done
        self._recording.undo(steps)

    def rerecord(self) -> dict[str, Any]:
        """Throw the take away and record again from the episode's start; returns the state."""
        with self._lock:
            status = self._recording.status
            if status == "idle":
                raise Conflict("nothing to re-record: start a recording first")
            dropped = self._recording.drop_take(self.operator)
            self._restart()
            self._recording.start(self._obs, self.env.replay_state(), self._recording.device)
            state = self.state()
        detail = f"re-recording ({dropped})"
        self._notify(SessionEvent("recording", state, detail=detail, restarted=True))
        return state

    def trimmed_elsewhere(self, old: str, new: str, steps: int) -> None:
        """`POST /api/demos/{old}/trim` replaced this session's take in review by `new`."""
        with self._lock:
            if not self._recording.trimmed_elsewhere(old, new, steps):
                return
            state = self.state()
        self._notify(SessionEvent("recording", state, detail=f"{old} trimmed: now {new}"))

    def trim(self, start: int, end: int) -> dict[str, Any]:
        """Keep steps [start, end) of the take (recording or in review); returns the state."""
        with self._lock:
            status = self._recording.status
            if status == "recording":
                steps = self._recording.recorded_steps
                check_bounds(start, end, steps)
                if end < steps:
                    self._undo(steps - end)
                self._recording.drop_head(start)
                detail = f"trimmed to steps {start}..{end}"
            elif status == "review":
                episode_id = self._recording.trim_stored(start, end)
                detail = f"trimmed to steps {start}..{end}: now {episode_id} (pending)"
            else:
                raise Conflict("nothing to trim: record a take first")
            state = self.state()
        if status == "recording":
            self._handoff.step(self.env, "operator")
        self._notify(SessionEvent("recording", state, detail=detail))
        return state
