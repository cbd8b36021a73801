"""The autopilot half of `server.core.session.Session`: a policy drives, an operator takes over.

`AutopilotControls` is a part of `Session` (its base class), kept apart for size: it uses the
session's lock, inputs, recording and listeners, and its `_autopilot`. What the autopilot is
and how takeovers are labelled: `server.core.takeover`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from server.core.errors import Conflict
from server.core.session_events import SessionEvent
from server.core.session_inputs import Input, InputQueue
from server.core.session_recording import Recording
from server.core.takeover import (
    INTERVENTION,
    OFF,
    POLICY_SOURCE,
    PRE_INTERVENTION,
    ROBOT,
    Autopilot,
)

log = logging.getLogger("avstudio.session")


class AutopilotControls:
    """Engage, disengage, hand back; the takeover on operator input (see the module)."""

    # what it uses of `Session` (declared for the type checker; Session sets them)
    id: str
    _autopilot: Autopilot | None
    _cv: threading.Condition
    _lock: Any  # the RLock under _cv
    _inputs: InputQueue
    _recording: Recording
    _obs: np.ndarray
    _step: int
    _done: bool
    state: Callable[[], dict[str, Any]]
    _notify: Callable[[SessionEvent], None]

    @property
    def autopilot(self) -> Autopilot | None:
        return self._autopilot

    def autopilot_state(self) -> dict[str, Any]:
        pilot = self._autopilot
        return pilot.view() if pilot is not None else dict(OFF)

    def engage_autopilot(self, policy, window: int | None = None) -> dict[str, Any]:
        """Let `policy` (``act(obs)``) drive whenever the operator does not."""
        with self._cv:
            if self._inputs.closed:
                raise Conflict(f"session {self.id} is closed")
            policy.act(self._obs)  # a policy of another env fails here, not on the loop
            self._autopilot = Autopilot(policy) if window is None else Autopilot(policy, window)
            self._inputs.clear()
            self._cv.notify()
            state = self.autopilot_state()
        self._notify_autopilot(f"policy {self._autopilot.version} drives")
        return state

    def disengage_autopilot(self) -> dict[str, Any]:
        with self._cv:
            self._autopilot = None
            state = self.autopilot_state()
        self._notify_autopilot("autopilot off: the operator drives")
        return state

    def hand_back(self) -> dict[str, Any]:
        """Give the wheel back to the policy after a takeover (drops pending operator input)."""
        with self._cv:
            pilot = self._autopilot
            if pilot is None:
                raise Conflict("no policy drives this session: switch the autopilot on first")
            if pilot.driver != "policy":
                pilot.driver = "policy"
                pilot.handbacks += 1
                self._inputs.clear()
                self._cv.notify()
            state = self.autopilot_state()
        self._notify_autopilot("handed back: the policy drives")
        return state

    def _notify_autopilot(self, detail: str) -> None:
        event = SessionEvent(
            "autopilot", self.state(), autopilot=self.autopilot_state(), detail=detail
        )
        self._notify(event)

    def _input_label(self, source: str, label: int) -> int:
        """An operator input while a policy drives takes over (see server.core.takeover)."""
        pilot = self._autopilot
        if pilot is None or source == POLICY_SOURCE:
            return label
        took_over = False
        with self._lock:
            if pilot.driver == "policy":
                pilot.driver = "operator"
                relabelled = self._recording.relabel_tail(pilot.window, ROBOT, PRE_INTERVENTION)
                pilot.takeovers.append({"step": self._step, "pre_intervention": relabelled})
                took_over = True
        if took_over:
            self._notify_autopilot(f"operator took over ({source})")
        return INTERVENTION

    def _policy_turn(self) -> bool:
        pilot = self._autopilot
        return pilot is not None and pilot.driver == "policy" and not self._done

    def _policy_input(self) -> Input | None:
        """The autopilot's action for the current observation as an input (robot label)."""
        t_in = time.perf_counter()
        pilot = self._autopilot
        if pilot is None:
            return None
        try:
            action = np.asarray(pilot.act(self._obs), dtype=np.float32).reshape(6)
        except Exception as exc:
            log.exception("session %s: the policy failed to act", self.id)
            self._autopilot = None
            self._notify_autopilot(f"autopilot off: the policy failed ({exc})")
            return None
        return Input(POLICY_SOURCE, ROBOT, t_in, action=np.clip(action, -1, 1))
