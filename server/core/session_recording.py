"""A session's recording: ``idle → recording → review → idle``, and the store writes it makes.

``start`` begins a `server.core.recorder.Recorder` at the scene's start; every env step is
added while recording; ``stop`` (or a finished episode) stores the episode as pending (and a
random VR scene with it, so the demo can be replayed); ``accept``/``discard`` review it. A store
that refuses a write raises `server.core.storage.StorageUnavailable` (507/503) and changes
nothing, so the operator can retry. Every method runs under the session's lock.
"""

from __future__ import annotations

import hashlib
from typing import Any, Literal

import numpy as np

from demos_store import DemoStore
from server.core.episode_trim import trim_episode, trim_pending
from server.core.errors import Conflict
from server.core.recorder import Recorder
from server.core.storage import storing
from server.core.takeover import POLICY_SOURCE

RecordingStatus = Literal["idle", "recording", "review"]


class Recording:
    """The recording state of one session (see the module docstring)."""

    def __init__(
        self,
        store: DemoStore,
        *,
        session_id: str,
        mode: str,
        operator: str,
        scene_id: str | None,
        fault_id: str | None,
        control_dt: float,
    ) -> None:
        self.store = store
        self._session_id, self._mode, self._operator = session_id, mode, operator
        self._scene_id, self._fault_id, self._control_dt = scene_id, fault_id, control_dt
        self.status: RecordingStatus = "idle"
        self.last_episode_id: str | None = None
        self._recorder: Recorder | None = None
        self._device: str | None = None
        self._last_recorded = 0
        self._policy_version: str | None = None
        self._head = 0  # steps a trim drops from the start of the recording in progress

    def detach_fault(self) -> None:
        """The fault is no longer this session's (taken over, discarded): later recordings
        are stored without it, so they do not count for it."""
        self._fault_id = None

    @property
    def recorded_steps(self) -> int:
        """Steps of the recording in progress, or of the one in review; else 0."""
        if self._recorder:
            return self._recorder.steps - self._head
        return self._last_recorded if self.status == "review" else 0

    @property
    def device(self) -> str | None:
        """The input device the recording was started with (None: from its steps)."""
        return self._device

    def check_can_start(self) -> None:
        if self.status == "recording":
            raise Conflict("already recording: stop first")

    def start(self, obs: np.ndarray, replay_state: np.ndarray, device: str | None) -> None:
        """Begin at `obs` (the session has just gone back to the scene's start)."""
        self.check_can_start()
        self._recorder = Recorder(obs, replay_state)
        self._policy_version = None
        self._head = 0
        self._device = device
        self.status = "recording"

    def add_step(self, *args: Any, policy_version: str | None, **kwargs: Any) -> None:
        """One env step (`Recorder.add`'s arguments); `policy_version` when a policy drove."""
        if self._recorder is None:
            return
        self._recorder.add(*args, **kwargs)
        if policy_version is not None:
            self._policy_version = policy_version

    def relabel_tail(self, window: int, old: int, new: int) -> int:
        """A takeover: the last `window` steps labelled `old` become `new`; how many did."""
        return self._recorder.relabel_tail(window, old, new) if self._recorder else 0

    # -- edits (server.core.recording_edit) ----------------------------------------------
    def undo(self, steps: int) -> None:
        """Drop the last `steps` steps of the recording in progress (the session checked)."""
        if self._recorder is not None:
            self._recorder.truncate(self._recorder.steps - steps)

    def drop_head(self, steps: int) -> None:
        """A trim while recording: the first `steps` (of those kept) go when it is stored."""
        self._head += steps

    def drop_take(self, reviewer: str) -> str:
        """Re-record: forget the recording in progress, or reject the stored one in review."""
        if self.status == "recording":
            dropped = self.recorded_steps
            self._recorder, self.status, self._head = None, "idle", 0
            return f"{dropped} steps dropped"
        episode_id = self.last_episode_id
        if self.status != "review" or episode_id is None:
            raise Conflict(f"no take to drop (recording state {self.status})")
        with storing(f"reject {episode_id}", keep="the recording is kept in review"):
            self.store.reject(episode_id, reviewer=reviewer, note="re-recorded")
        self.status = "idle"
        return f"{episode_id} rejected"

    def trim_stored(self, start: int, end: int) -> str:
        """Replace the pending take in review by its steps [start, end); the new episode id."""
        old = self.last_episode_id
        if self.status != "review" or old is None:
            raise Conflict(f"no stored take to trim (recording state {self.status})")
        if self.store.info(old).status != "pending":
            self.status = "idle"  # reviewed elsewhere meanwhile: nothing left to review here
        trimmed = trim_pending(self.store, old, start, end)
        self.last_episode_id, self._last_recorded = trimmed.id, trimmed.n_steps
        return trimmed.id

    def trimmed_elsewhere(self, old: str, new: str, steps: int) -> bool:
        """The take in review was trimmed through the demos API: review the new episode."""
        if self.status == "review" and self.last_episode_id == old:
            self.last_episode_id, self._last_recorded = new, steps
            return True
        return False

    def stop_command(self, start_snapshot) -> str:
        """The operator's stop: store the recording; the line that says what happened."""
        if self.status != "recording":
            raise Conflict(f"not recording (recording state is {self.status})")
        episode_id = self.store_recording(start_snapshot)
        return f"stored {episode_id} (pending)" if episode_id else "nothing recorded"

    def review(self, action: Literal["accept", "discard"], reviewer: str) -> tuple[str, str]:
        """Accept or discard the recording in review; returns (episode id, new status)."""
        if self.status != "review" or self.last_episode_id is None:
            raise Conflict(f"no recording to {action} (recording state {self.status})")
        episode_id = self.last_episode_id
        # a refused write (507/503) leaves the session in review: accept again later
        with storing(f"{action} {episode_id}", keep="the recording is kept in review"):
            if action == "accept":
                self.store.accept(episode_id, reviewer=reviewer)
                status = "accepted"
            else:
                self.store.reject(episode_id, reviewer=reviewer, note="discarded by operator")
                status = "rejected"
        self.status = "idle"
        return episode_id, status

    def reviewed_elsewhere(self, episode_id: str) -> bool:
        """The recording in review was reviewed through the REST API: leave review."""
        if self.status == "review" and self.last_episode_id == episode_id:
            self.status = "idle"
            return True
        return False

    def store_recording(self, start_snapshot) -> str | None:
        """Store the recording as pending (a crash loses nothing); None if it has no steps.

        A store that refuses the write (disk full, read-only, I/O error) raises
        StorageUnavailable (507/503) and changes nothing: the steps stay in the recorder, the
        session stays `recording`, and the next stop stores them under the same episode id.
        """
        recorder = self._recorder
        if recorder is None or self.recorded_steps == 0:
            self._recorder, self.status, self._head = None, "idle", 0
            return None
        keep = f"the {self.recorded_steps} recorded steps are kept: stop again to store them"
        counts = recorder.sources()
        operator_counts = [(k, n) for k, n in counts.most_common() if k != POLICY_SOURCE]
        device = self._device or (operator_counts or counts.most_common(1))[0][0]
        scene_id = self._scene_id
        if scene_id is None:  # a random VR scene: keep it, so the demo can be replayed
            blob = start_snapshot.to_bytes()
            scene_id = "vr-" + hashlib.sha256(blob).hexdigest()[:24]
            meta = {"source": "twin", "mode": "vr", "target": int(start_snapshot.target)}
            with storing("store the recording's scene", keep):
                self.store.put_scene(blob, meta, scene_id=scene_id)
        episode = recorder.episode(
            mode=self._mode,
            operator=self._operator,
            input_device=device,
            scene_id=scene_id,
            fault_id=self._fault_id,
            control_dt=self._control_dt,
            policy_version=self._policy_version,
            extra={"session_id": self._session_id, **recorder.takeover_extra()},
        )
        if self._head:  # a trim while recording: the first steps go, the id stays
            episode = trim_episode(episode, self._head, episode.n_steps, episode_id=episode.id)
        with storing("store the recording", keep):
            self.store.put(episode)
        self._recorder, self._last_recorded, self._head = None, episode.n_steps, 0
        self.last_episode_id = episode.id
        self.status = "review"
        return episode.id
