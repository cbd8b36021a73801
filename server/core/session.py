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
is tagged with its source, and :meth:`Session.add_listener` sees every step and state change.

**Autopilot and takeover** (`server.core.takeover`): with :meth:`Session.engage_autopilot` the
policy drives whenever the operator does not, one step per tick; the first operator input
takes over (intervention 1, the last ``PRE_WINDOW`` policy steps become pre-intervention
−10), :meth:`Session.hand_back` gives the wheel back. **Hand-off**: with a
`server.core.handoff.TcpTargetPublisher`, every step puts the TCP pose it reached on the robot key
(source ``policy`` for the policy's steps, ``operator`` for the rest).
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from demos_store import LABELS, ClaimError, DemoStore
from server.core.errors import Conflict
from server.core.recorder import Recorder
from server.core.storage import StorageUnavailable, storing
from server.core.takeover import (
    INTERVENTION,
    OFF,
    POLICY_SOURCE,
    PRE_INTERVENTION,
    ROBOT,
    Autopilot,
)
from server.core.teleop import TeleopError, check_target, key_action, servo_action
from twin.rotations import mat_to_quat

log = logging.getLogger("avstudio.session")
DEMO = LABELS["demo"]
LEASE_S = 300.0
Listener = Callable[[dict[str, Any]], None]


@dataclass
class _Input:
    source: str
    label: int
    t_in: float
    action: np.ndarray | None = None
    target: tuple[np.ndarray, np.ndarray] | None = None
    t_client: float | None = None
    futures: list[Future] = field(default_factory=list)


class Session:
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
        self.fault_id, self.claim_token = fault_id, claim_token
        self.rate_hz = float(rate_hz or 1.0 / env.control_dt)
        self.created_at = time.time()
        self._on_review = on_review
        self._lock = threading.RLock()
        self._cv = threading.Condition(self._lock)
        self._queue: collections.deque[_Input] = collections.deque()
        self._target: _Input | None = None
        self._listeners: list[Listener] = []
        self._closed = False
        self._recorder: Recorder | None = None
        self._recording_device: str | None = None
        self._recording = "idle"
        self._last_episode_id: str | None = None
        self._last_recorded = 0
        self._episode = 0
        self._last_step = 0.0
        self._lease_renewed = time.monotonic()
        self._autopilot: Autopilot | None = None
        self._handoff = handoff  # server.core.handoff.TcpTargetPublisher or None
        self._recorded_policy: str | None = None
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
        self._queue.clear()
        self._drop_target()
        if self._autopilot is not None:
            self._autopilot.driver = "policy"  # a new episode: the policy drives again

    def _restart(self) -> None:
        """The same scene from its start (what a recording starts from)."""
        obs, _ = self.env.reset(options={"snapshot": self._start})
        self._begin(obs)

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        """VR: a new random scene (or the stored scene again); AV: the snapshot again."""
        with self._lock:
            if self._recording == "recording":
                raise Conflict("stop the recording before a reset")
            self._new_episode(seed)
            state = self.state()
        self._notify("reset", state)
        return state

    # -- state ---------------------------------------------------------------------------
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
                "recording": self._recording,
                "recorded_steps": (
                    self._recorder.steps
                    if self._recorder
                    else self._last_recorded
                    if self._recording == "review"
                    else 0
                ),
                "last_episode_id": self._last_episode_id,
                "autopilot": self.autopilot_state(),
                "tcp": {"position": position.tolist(), "wxyz": mat_to_quat(rotation).tolist()},
            }

    @property
    def recording(self) -> str:
        return self._recording

    @property
    def start_snapshot(self):
        """The snapshot the current episode started from."""
        return self._start

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(event)`` after every step and state change; returns an unsubscribe.

        ``event`` = ``{"kind": "step"|"reset"|"recording"|"stored"|"notice", "state": {...},
        "source": str|None, "t": client time of the input applied or None, "detail": str}``.
        Listeners run on the control thread (or the caller's): keep them short.
        """
        with self._lock:
            self._listeners.append(listener)

        def remove() -> None:
            with self._lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return remove

    def _notify(self, kind: str, state: dict[str, Any], **extra: Any) -> None:
        event = {"kind": kind, "state": state, **extra}
        for listener in list(self._listeners):
            try:
                listener(event)
            except Exception:  # one broken observer must not stop the loop
                log.exception("session %s: listener failed", self.id)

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
        inp = _Input(source, label, time.perf_counter(), action=np.clip(a, -1, 1))
        inp.t_client = t_client
        return self._enqueue(inp)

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
        inp = _Input(source, label, time.perf_counter(), t_client=t_client)
        inp.target = target
        future: Future = Future()
        inp.futures.append(future)
        with self._cv:
            if self._closed:
                raise Conflict(f"session {self.id} is closed")
            if self._target is not None:  # a newer target takes the waiters of the old one
                inp.futures.extend(self._target.futures)
            self._target = inp
            self._cv.notify()
        return future

    # -- autopilot and takeover (server.core.takeover) ------------------------------------------
    @property
    def autopilot(self) -> Autopilot | None:
        return self._autopilot

    def autopilot_state(self) -> dict[str, Any]:
        pilot = self._autopilot
        return pilot.view() if pilot is not None else dict(OFF)

    def engage_autopilot(self, policy, window: int | None = None) -> dict[str, Any]:
        """Let `policy` (``act(obs)``) drive whenever the operator does not."""
        with self._cv:
            if self._closed:
                raise Conflict(f"session {self.id} is closed")
            policy.act(self._obs)  # a policy of another env fails here, not on the loop
            self._autopilot = Autopilot(policy) if window is None else Autopilot(policy, window)
            self._queue.clear()
            self._drop_target()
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
                self._queue.clear()
                self._drop_target()
                self._cv.notify()
            state = self.autopilot_state()
        self._notify_autopilot("handed back: the policy drives")
        return state

    def _notify_autopilot(self, detail: str) -> None:
        self._notify("autopilot", self.state(), autopilot=self.autopilot_state(), detail=detail)

    def _input_label(self, source: str, label: int) -> int:
        """An operator input while a policy drives takes over (see server.core.takeover)."""
        pilot = self._autopilot
        if pilot is None or source == POLICY_SOURCE:
            return label
        took_over = False
        with self._lock:
            if pilot.driver == "policy":
                pilot.driver = "operator"
                relabelled = 0
                if self._recorder is not None:
                    relabelled = self._recorder.relabel_tail(pilot.window, ROBOT, PRE_INTERVENTION)
                pilot.takeovers.append({"step": self._step, "pre_intervention": relabelled})
                took_over = True
        if took_over:
            self._notify_autopilot(f"operator took over ({source})")
        return INTERVENTION

    def _policy_turn(self) -> bool:
        pilot = self._autopilot
        return pilot is not None and pilot.driver == "policy" and not self._done

    def clear_target(self) -> None:
        with self._lock:
            self._drop_target()

    def _drop_target(self) -> None:
        if self._target is not None:
            state = None
            for future in self._target.futures:
                if not future.done():
                    state = state or self.state()
                    future.set_result(state)
            self._target = None

    def _enqueue(self, inp: _Input) -> Future:
        future: Future = Future()
        inp.futures.append(future)
        with self._cv:
            if self._closed:
                raise Conflict(f"session {self.id} is closed")
            if len(self._queue) >= 256:
                raise Conflict("too many queued inputs: the session steps at most 25 per second")
            self._queue.append(inp)
            self._cv.notify()
        return future

    # -- the control loop ----------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while True:
            with self._cv:
                while (
                    not self._closed
                    and not self._queue
                    and self._target is None
                    and not self._policy_turn()
                ):
                    self._cv.wait(timeout=5.0)
                    self._heartbeat()
                if self._closed:
                    return
                wait = self._last_step + period - time.perf_counter()
                if wait > 0:
                    self._cv.wait(timeout=wait)  # released while waiting; inputs keep coming
                    if self._closed:
                        return
                    if time.perf_counter() < self._last_step + period:
                        continue
            try:
                self._tick()
            except Exception:
                log.exception("session %s: control tick failed", self.id)

    def _heartbeat(self) -> None:
        """Keep an AV session's fault claim alive."""
        if self.claim_token is None or time.monotonic() - self._lease_renewed < LEASE_S / 3:
            return
        self._lease_renewed = time.monotonic()
        try:
            self.store.faults.renew(self.claim_token, lease_s=LEASE_S)
        except ClaimError:
            self.claim_token = None  # resolved or lost: nothing to renew

    def _tick(self) -> None:
        with self._lock:
            inp = self._queue.popleft() if self._queue else self._target
            if inp is None and self._policy_turn():
                inp = self._policy_input()
            if inp is None:
                return
            if self._done:
                self._resolve(inp, self.state())
                if inp is self._target:
                    self._target = None
                return
            if inp.action is not None:
                action = inp.action
            else:
                position, rotation = self.env.tcp_pose()
                try:
                    action = servo_action(
                        position,
                        rotation,
                        *inp.target,
                        self.env.config.max_translation,
                        self.env.config.max_rotation,
                    )
                except TeleopError:  # a target the servo cannot follow is dropped, not retried
                    log.warning("session %s: dropped a target it cannot servo to", self.id)
                    action = None
                if action is None:  # reached (or dropped)
                    self._drop_target()
                    return
            self._last_step = time.perf_counter()
            latency = self._last_step - inp.t_in
            obs, reward, terminated, truncated, info = self.env.step(action)
            self._hand_off(inp.source)
            self._step += 1
            self._reward = float(reward)
            self._return += float(reward)
            self._collision = info.get("collision")
            self._success = bool(info.get("is_success"))
            self._done = bool(terminated or truncated)
            if self._recorder is not None:
                self._recorder.add(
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
                )
                if inp.source == POLICY_SOURCE and self._autopilot is not None:
                    self._recorded_policy = self._autopilot.version
            self._obs = obs
            stored = unsaved = None
            if self._done and self._recording == "recording":
                try:
                    stored = self._stop_recording()
                except StorageUnavailable as exc:  # the steps stay; the operator stops again
                    log.warning("session %s: %s", self.id, exc)
                    unsaved = str(exc)
            state = self.state()
            self._resolve(inp, state)
            if inp is self._target and self._done:
                self._target = None
        self._notify("step", state, source=inp.source, t=inp.t_client)
        if stored:
            self._notify("stored", state, detail=stored)
        if unsaved:
            self._notify("recording", state, detail=unsaved)

    def _policy_input(self) -> _Input | None:
        """The autopilot's action for the current observation as an input (robot label)."""
        t_in = time.perf_counter()
        try:
            action = np.asarray(self._autopilot.act(self._obs), dtype=np.float32).reshape(6)
        except Exception as exc:
            log.exception("session %s: the policy failed to act", self.id)
            self._autopilot = None
            self._notify_autopilot(f"autopilot off: the policy failed ({exc})")
            return None
        return _Input(POLICY_SOURCE, ROBOT, t_in, action=np.clip(action, -1, 1))

    def _hand_off(self, source: str) -> None:
        """Put the TCP pose this step reached on the robot key (when hand-off is on)."""
        if self._handoff is None:
            return
        try:
            position, rotation = self.env.tcp_pose()
            who = "policy" if source == POLICY_SOURCE else "operator"
            self._handoff.publish_pose_matrix(position, rotation, source=who)
        except Exception:  # the robot link must never stop the control loop
            log.exception("session %s: hand-off publish failed", self.id)

    def _resolve(self, inp: _Input, state: dict[str, Any]) -> None:
        for future in inp.futures:
            if not future.done():
                future.set_result(state)
        inp.futures.clear()

    @property
    def observation(self) -> np.ndarray:
        return self._obs

    # -- recording -----------------------------------------------------------------------
    def recording_command(self, action: str, device: str | None = None) -> dict[str, Any]:
        """``start``, ``stop``, ``accept`` or ``discard`` (docs/api.md); returns the state."""
        detail = ""
        with self._lock:
            if action == "start":
                if self._recording == "recording":
                    raise Conflict("already recording: stop first")
                self._restart()
                self._recorder = Recorder(self._obs, self.env.replay_state())
                self._recorded_policy = None
                self._recording_device = device
                self._recording = "recording"
                detail = "recording started"
            elif action == "stop":
                if self._recording != "recording":
                    raise Conflict(f"not recording (recording state is {self._recording})")
                episode_id = self._stop_recording()
                detail = f"stored {episode_id} (pending)" if episode_id else "nothing recorded"
            elif action in ("accept", "discard"):
                if self._recording != "review" or self._last_episode_id is None:
                    raise Conflict(f"no recording to {action} (recording state {self._recording})")
                episode_id = self._last_episode_id
                # a refused write (507/503) leaves the session in review: accept again later
                with storing(f"{action} {episode_id}", keep="the recording is kept in review"):
                    if action == "accept":
                        self.store.accept(episode_id, reviewer=self.operator)
                        status = "accepted"
                    else:
                        self.store.reject(
                            episode_id, reviewer=self.operator, note="discarded by operator"
                        )
                        status = "rejected"
                self._recording = "idle"
                detail = f"{episode_id} {status}"
            else:
                raise ValueError(f"unknown recording action {action!r}")
            state = self.state()
        if action in ("accept", "discard") and self._on_review is not None:
            self._on_review(episode_id, status)
        self._notify("recording", state, detail=detail)
        return state

    def reviewed_elsewhere(self, episode_id: str) -> None:
        """The last recording was accepted/rejected through the REST API: leave review."""
        with self._lock:
            if self._recording == "review" and self._last_episode_id == episode_id:
                self._recording = "idle"
                state = self.state()
            else:
                return
        self._notify("recording", state, detail=f"{episode_id} reviewed")

    def toggle_recording(self, device: str | None = None) -> dict[str, Any]:
        """The R key and the XR trigger: start when not recording, stop when recording."""
        with self._lock:
            action = "stop" if self._recording == "recording" else "start"
        return self.recording_command(action, device)

    def _stop_recording(self) -> str | None:
        """Store the recording as pending (a crash loses nothing); None if it has no steps.

        A store that refuses the write (disk full, read-only, I/O error) raises
        StorageUnavailable (507/503) and changes nothing: the steps stay in the recorder, the
        session stays `recording`, and the next stop stores them under the same episode id.
        """
        recorder = self._recorder
        if recorder is None or recorder.steps == 0:
            self._recorder, self._recording = None, "idle"
            return None
        keep = f"the {recorder.steps} recorded steps are kept: stop again to store them"
        counts = recorder.sources()
        operator_counts = [(k, n) for k, n in counts.most_common() if k != POLICY_SOURCE]
        device = self._recording_device or (operator_counts or counts.most_common(1))[0][0]
        scene_id = self.scene_id
        if scene_id is None:  # a random VR scene: keep it, so the demo can be replayed
            blob = self._start.to_bytes()
            scene_id = "vr-" + hashlib.sha256(blob).hexdigest()[:24]
            meta = {"source": "twin", "mode": "vr", "target": int(self._start.target)}
            with storing("store the recording's scene", keep):
                self.store.put_scene(blob, meta, scene_id=scene_id)
        episode = recorder.episode(
            mode=self.mode,
            operator=self.operator,
            input_device=device,
            scene_id=scene_id,
            fault_id=self.fault_id,
            control_dt=self.env.control_dt,
            policy_version=self._recorded_policy,
            extra={"session_id": self.id, **recorder.takeover_extra()},
        )
        with storing("store the recording", keep):
            self.store.put(episode)
        self._recorder, self._last_recorded = None, recorder.steps
        self._last_episode_id = episode.id
        self._recording = "review"
        return episode.id

    # -- end -----------------------------------------------------------------------------
    def close(self) -> None:
        with self._cv:
            if self._closed:
                return
            self._closed = True
            if self._recording == "recording":
                try:
                    self._stop_recording()
                except Exception:
                    log.exception("session %s: could not store the last recording", self.id)
            for inp in [*self._queue, *([self._target] if self._target else [])]:
                for future in inp.futures:
                    if not future.done():
                        future.set_exception(Conflict(f"session {self.id} closed"))
            self._queue.clear()
            self._target = None
            self._cv.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5)
        if self.claim_token is not None:
            with contextlib.suppress(ClaimError):
                self.store.faults.release(self.claim_token)
            self.claim_token = None
        self._notify("closed", self.state())
        self._listeners.clear()
