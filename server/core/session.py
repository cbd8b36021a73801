"""One operator session: an env, a control loop at a fixed rate, and a recording.

The control loop runs in its own thread at ``rate_hz`` (default 25 Hz = 1 / the env's
``control_dt``). Inputs are queued from any thread (viser callbacks, REST calls, the WebXR
socket, later a policy runner): discrete actions (key presses, REST actions) are applied one
per tick in order; a TCP target (gizmo, REST target, XR clutch) is servoed toward, one step a
tick within the action limits, until reached. A tick with nothing to do does not step the env,
so an operator who thinks does not eat the episode's 200 steps. After a finished episode
(success, collision, truncation) inputs are dropped until a reset or a new recording.

Hooks for other parts of the studio: :meth:`Session.submit_action` takes an action from any
source with a provenance label (a policy's steps are label 0, a human takeover 1), every step
is tagged with its source, and :meth:`Session.add_listener` sees every step and state change
as a typed `server.core.session_events.SessionEvent`. Readers from other threads use the
accessors (`state`, `tcp_pose`, `scene_geometry`, `observation_and_replay_state`), never the
lock. The parts: inputs (`session_inputs`), the recording state machine (`session_recording`),
autopilot and takeover (`session_autopilot`), the claim lease and robot hand-off
(`session_links`), undo / re-record / trim (`recording_edit`).

**Autopilot and takeover** (`server.core.takeover`): with :meth:`Session.engage_autopilot` the
policy drives whenever the operator does not, one step per tick; the first operator input
takes over (intervention 1, the last ``PRE_WINDOW`` policy steps become pre-intervention
−10), :meth:`Session.hand_back` gives the wheel back. **Hand-off**: with a
`server.core.handoff.TcpTargetPublisher`, every step puts the TCP pose it reached on the robot key
(source ``policy`` for the policy's steps, ``operator`` for the rest).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Literal

import numpy as np

from demos_store import LABELS, DemoStore
from server.core import geometry
from server.core.episode_feedback import FeedbackProbe
from server.core.errors import Conflict
from server.core.recording_edit import RecordingEdits, StepHistory
from server.core.session_autopilot import AutopilotControls
from server.core.session_events import Listener, Listeners, SessionEvent
from server.core.session_inputs import InputQueue, new_input, servo_step
from server.core.session_links import ClaimLease, HandOff
from server.core.session_recording import Recording, RecordingStatus
from server.core.storage import StorageUnavailable
from server.core.takeover import POLICY_SOURCE, Autopilot
from server.core.teleop import check_target, key_action
from twin.rotations import mat_to_quat

log = logging.getLogger("avstudio.session")
DEMO = LABELS["demo"]


class Session(AutopilotControls, RecordingEdits):
    """A VR or AV session around one env (see the module docstring)."""

    def __init__(
        self,
        *,
        session_id: str,
        mode: str,
        operator: str,
        input_device: str,
        env,
        store: DemoStore,
        scene_id: str | None = None,
        scene_snapshot=None,
        fault_id: str | None = None,
        claim_token: str | None = None,
        seed: int | None = None,
        rate_hz: float | None = None,
        on_review: Callable[[str, str], None] | None = None,
        handoff=None,
    ) -> None:
        self.id, self.mode, self.operator = session_id, mode, operator
        self.input_device = input_device
        self.env = env
        self.store = store
        self.scene_id, self.scene_snapshot = scene_id, scene_snapshot
        self.fault_id = fault_id
        self.rate_hz = float(rate_hz or 1.0 / env.control_dt)
        self.created_at = time.time()
        self._on_review = on_review
        self._lock = threading.RLock()
        self._cv = threading.Condition(self._lock)
        self._inputs = InputQueue(session_id, self._cv, self.state)
        self._listeners = Listeners(session_id)
        self._recording = Recording(
            store,
            session_id=session_id,
            mode=mode,
            operator=operator,
            scene_id=scene_id,
            fault_id=fault_id,
            control_dt=env.control_dt,
        )
        self._claim = ClaimLease(store, claim_token, fault_id)
        self._episode = 0
        self._last_step = 0.0
        self._autopilot: Autopilot | None = None
        self._history = StepHistory()  # the state before each step: what an undo restores
        self._handoff = HandOff(handoff, session_id)  # the robot link, or off
        self._feedback = FeedbackProbe(env)  # state()["feedback"]: budget, grasp error, gaps
        self._new_episode(seed)
        self._thread = threading.Thread(target=self._run, name=f"session-{session_id}", daemon=True)
        self._thread.start()

    # -- episodes ------------------------------------------------------------------------
    def _new_episode(self, seed: int | None) -> None:
        if self.scene_snapshot is not None:
            obs, _ = self.env.reset(options={"snapshot": self.scene_snapshot})
        else:
            obs, _ = self.env.reset(seed=seed)
        self._start = self.env.snapshot()
        self._begin(obs)

    def _begin(self, obs: np.ndarray) -> None:
        self._obs = obs
        self._episode += 1
        self._step = 0
        self._reward = 0.0
        self._return = 0.0
        self._collision: str | None = None
        self._success = False
        self._done = False
        self._inputs.clear()
        self._history.clear()
        if self._autopilot is not None:
            self._autopilot.driver = "policy"  # a new episode: the policy drives again

    def _restart(self) -> None:
        """The same scene from its start (what a recording starts from)."""
        obs, _ = self.env.reset(options={"snapshot": self._start})
        self._begin(obs)

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        """VR: a new random scene (or the stored scene again); AV: the snapshot again."""
        with self._lock:
            if self._recording.status == "recording":
                raise Conflict("stop the recording before a reset")
            self._new_episode(seed)
            state = self.state()
        self._notify(SessionEvent("reset", state, restarted=True))
        return state

    # -- state: thread-safe reads ----------------------------------------------------------
    def state(self) -> dict[str, Any]:
        with self._lock:
            position, rotation = self.env.tcp_pose()
            return {
                "episode": self._episode,
                "step": self._step,
                "reward": float(self._reward),
                "return": float(self._return),
                "collision": self._collision,
                "success": self._success,
                "done": self._done,
                "recording": self._recording.status,
                "recorded_steps": self._recording.recorded_steps,
                "last_episode_id": self._recording.last_episode_id,
                "autopilot": self.autopilot_state(),
                "tcp": {"position": position.tolist(), "wxyz": mat_to_quat(rotation).tolist()},
                "feedback": self._feedback.measure(
                    self.env,
                    step=self._step,
                    success=self._success,
                    collision=self._collision,
                    done=self._done,
                ).to_dict(),
            }

    @property
    def recording(self) -> RecordingStatus:
        return self._recording.status

    @property
    def start_snapshot(self):
        """The snapshot the current episode started from."""
        return self._start

    @property
    def claim_token(self) -> str | None:
        """The AV session's fault claim (None once resolved, lost or released)."""
        return self._claim.token

    @property
    def observation(self) -> np.ndarray:
        return self._obs

    @property
    def has_target(self) -> bool:
        """A TCP target is being servoed toward (not reached yet)."""
        with self._lock:
            return self._inputs.target is not None

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP's (position, rotation matrix) now, world frame."""
        with self._lock:
            return self.env.tcp_pose()

    def observation_and_replay_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(a copy of the observation, the env's replay state), read at one instant."""
        with self._lock:
            return self._obs.copy(), self.env.replay_state()

    def scene_geometry(self, cloud_url: str | None = None) -> dict[str, Any]:
        """The scene now as `server.core.geometry.scene_geometry` (bin, parts, TCP, ...)."""
        with self._lock:
            return geometry.scene_geometry(self.env, self.scene_snapshot, cloud_url)

    @property
    def gripper(self):
        """The gripper's spec (its mesh: `server.core.geometry.gripper_mesh`)."""
        return self.env.config.scene.gripper

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(event)`` (a `SessionEvent`) after every step and state change;
        returns an unsubscribe. Listeners run on the control thread (or the caller's): keep
        them short."""
        return self._listeners.add(listener)

    def _notify(self, event: SessionEvent) -> None:
        self._listeners.notify(event)

    # -- inputs --------------------------------------------------------------------------
    def submit_action(
        self,
        action,
        source: str,
        *,
        label: int = DEMO,
        t_client: float | None = None,
    ) -> Future:
        """Queue one env action (any source); the future resolves to the state after it."""
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (6,) or not np.isfinite(a).all():
            raise ValueError("an action is 6 finite numbers")
        label = self._input_label(source, label)
        inp = new_input(source, label, action=np.clip(a, -1, 1))
        inp.t_client = t_client
        return self._inputs.put_action(inp)

    def submit_key(self, key: str, source: str = "keyboard", *, label: int = DEMO) -> Future:
        """One key press of the keymap: one full-scale step on one axis."""
        return self.submit_action(key_action(key), source, label=label)

    def set_target(
        self,
        position,
        rotation,
        source: str,
        *,
        label: int = DEMO,
        t_client: float | None = None,
    ) -> Future:
        """Servo the TCP toward a pose (world frame, rotation matrix); replaces any target.

        TeleopError (422) for a target that is not finite, farther than
        `server.core.teleop.MAX_COORDINATE_M` or not a rotation: it never reaches the loop.
        """
        target = check_target(position, rotation)
        label = self._input_label(source, label)
        inp = new_input(source, label, t_client=t_client)
        inp.target = target
        return self._inputs.put_target(inp)

    def clear_target(self) -> None:
        with self._lock:
            self._inputs.drop_target()

    # -- the control loop ----------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while True:
            with self._cv:
                while not self._inputs.closed and not self._inputs and not self._policy_turn():
                    self._cv.wait(timeout=5.0)
                    self._claim.heartbeat()
                if self._inputs.closed:
                    return
                wait = self._last_step + period - time.perf_counter()
                if wait > 0:
                    self._cv.wait(timeout=wait)  # released while waiting; inputs keep coming
                    if self._inputs.closed:
                        return
                    if time.perf_counter() < self._last_step + period:
                        continue
            try:
                self._tick()
            except Exception:
                log.exception("session %s: control tick failed", self.id)

    def _tick(self) -> None:
        with self._lock:
            inputs = self._inputs
            inp = inputs.next()
            if inp is None and self._policy_turn():
                inp = self._policy_input()
            if inp is None:
                return
            if self._done:
                inp.resolve(self.state())
                if inp is inputs.target:
                    inputs.target = None
                return
            action = inp.action if inp.action is not None else servo_step(self.env, inp, self.id)
            if action is None:  # the target is reached (or dropped)
                inputs.drop_target()
                return
            self._last_step = time.perf_counter()
            latency = self._last_step - inp.t_in
            self._history.push(self._before_step())
            obs, reward, terminated, truncated, info = self.env.step(action)
            self._handoff.step(self.env, inp.source)
            self._step += 1
            self._reward = float(reward)
            self._return += float(reward)
            self._collision = info.get("collision")
            self._success = bool(info.get("is_success"))
            self._done = bool(terminated or truncated)
            pilot = self._autopilot
            self._recording.add_step(
                action,
                obs,
                reward,
                terminated,
                truncated,
                info,
                self.env.replay_state(),
                latency=latency,
                label=inp.label,
                source=inp.source,
                policy_version=(
                    pilot.version if inp.source == POLICY_SOURCE and pilot is not None else None
                ),
            )
            self._obs = obs
            stored = unsaved = None
            if self._done and self._recording.status == "recording":
                self._sync_fault()
                try:
                    stored = self._recording.store_recording(self._start)
                except StorageUnavailable as exc:  # the steps stay; the operator stops again
                    log.warning("session %s: %s", self.id, exc)
                    unsaved = str(exc)
            state = self.state()
            inp.resolve(state)
            if inp is inputs.target and self._done:
                inputs.target = None
        self._notify(SessionEvent("step", state, source=inp.source, t=inp.t_client))
        if stored:
            self._notify(SessionEvent("stored", state, detail=stored))
        if unsaved:
            self._notify(SessionEvent("recording", state, detail=unsaved))

    # -- recording (server.core.session_recording) ----------------------------------------
    def recording_command(self, action: str, device: str | None = None) -> dict[str, Any]:
        """``start``, ``stop``, ``accept`` or ``discard`` (docs/api.md); returns the state."""
        restarted = False
        with self._lock:
            lost = self._sync_fault()
            if action == "start":
                self._recording.check_can_start()
                self._restart()
                self._recording.start(self._obs, self.env.replay_state(), device)
                detail, restarted = "recording started", True
            elif action == "stop":
                detail = self._recording.stop_command(self._start)
            elif action in ("accept", "discard"):
                if action == "accept":
                    self._claim.check_accept()  # 409 after a take-over
                verdict: Literal["accept", "discard"] = (
                    "accept" if action == "accept" else "discard"
                )
                episode_id, status = self._recording.review(verdict, self.operator)
                detail = f"{episode_id} {status}"
            else:
                raise ValueError(f"unknown recording action {action!r}")
            state = self.state()
        if action in ("accept", "discard") and self._on_review is not None:
            self._on_review(episode_id, status)
        self._notify(SessionEvent("recording", state, detail=detail, restarted=restarted))
        if lost:
            self._notify(SessionEvent("recording", state, detail=self._claim.lost or ""))
        return state

    def reviewed_elsewhere(self, episode_id: str) -> None:
        """The last recording was accepted/rejected through the REST API: leave review."""
        with self._lock:
            if not self._recording.reviewed_elsewhere(episode_id):
                return
            state = self.state()
        self._notify(SessionEvent("recording", state, detail=f"{episode_id} reviewed"))

    def fault_lost(self, detail: str, taken_over_by: str | None = None) -> None:
        """The fault was taken over or discarded elsewhere: later demos do not count for it, an
        accept after a take-over is refused (409), and the tabs are told (``detail``)."""
        with self._lock:
            if not self._claim.lose(detail, taken_over_by):
                return
            self._recording.detach_fault()
            state = self.state()
        self._notify(SessionEvent("recording", state, detail=detail))

    def _sync_fault(self) -> bool:
        """Under the lock: a take-over the store knows of (maybe made by another process)."""
        if not self._claim.sync():
            return False
        self._recording.detach_fault()
        return True

    @property
    def fault_taken_over_by(self) -> str | None:
        """Who took this AV session's fault over (None: nobody)."""
        return self._claim.taken_over_by

    def toggle_recording(self, device: str | None = None) -> dict[str, Any]:
        """The R key and the XR trigger: start when not recording, stop when recording."""
        with self._lock:
            action = "stop" if self._recording.status == "recording" else "start"
        return self.recording_command(action, device)

    # -- end -----------------------------------------------------------------------------
    def close(self) -> None:
        with self._cv:
            if self._inputs.closed:
                return
            if self._recording.status == "recording":
                try:
                    self._recording.store_recording(self._start)
                except Exception:
                    log.exception("session %s: could not store the last recording", self.id)
            self._inputs.close()
            self._cv.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5)
        self._claim.release()
        self._notify(SessionEvent("closed", self.state()))
        self._listeners.clear()
