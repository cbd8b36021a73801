"""The session's public surface: typed events and thread-safe reads, on a real env and store.

Observers decide by an event's `kind` and typed fields (`restarted`, `source`), never by its
`detail` text; readers on other threads use the accessors, never the session's lock.
"""

from __future__ import annotations

import threading
import typing

import numpy as np
import pytest

from server.core.session_events import EventKind, SessionEvent
from tests.polling import scaled
from tests.server.conftest import make_studio


@pytest.fixture
def session(tmp_path):
    studio = make_studio(tmp_path / "data")
    session = studio.create_session(mode="vr", operator="ana", input_device="api", seed=3)
    yield session
    studio.close()


class Events:
    """Every event a session sends; `wait(pred)` blocks until one matches."""

    def __init__(self, session) -> None:
        self.cv = threading.Condition()
        self.seen: list[SessionEvent] = []
        self.remove = session.add_listener(self._on)

    def _on(self, event: SessionEvent) -> None:
        with self.cv:
            self.seen.append(event)
            self.cv.notify_all()

    def wait(self, pred) -> SessionEvent:
        with self.cv:
            assert self.cv.wait_for(lambda: any(pred(e) for e in self.seen), scaled(20))
            return next(e for e in self.seen if pred(e))


def test_the_event_kinds_are_a_closed_set():
    assert set(typing.get_args(EventKind)) == {
        "step", "reset", "recording", "stored", "autopilot", "closed",
    }  # fmt: skip


def test_a_step_event_names_its_source_and_a_restart_says_so(session):
    events = Events(session)
    session.submit_key("I", "keyboard").result(scaled(10))
    step = events.wait(lambda e: e.kind == "step")
    assert step.source == "keyboard" and not step.restarted
    assert step.state["step"] == 1

    session.recording_command("start")
    started = events.wait(lambda e: e.kind == "recording")
    assert started.restarted and started.state["recording"] == "recording"
    assert started.state["step"] == 0  # a recording starts from the scene's start

    session.submit_key("I", "keyboard").result(scaled(10))
    session.recording_command("stop")
    stopped = events.wait(lambda e: e.kind == "recording" and e.state["recording"] == "review")
    assert not stopped.restarted

    session.recording_command("discard")
    session.reset()
    reset = events.wait(lambda e: e.kind == "reset")
    assert reset.restarted and reset.state["episode"] == started.state["episode"] + 1


def test_reads_from_another_thread_use_the_accessors(session):
    session.submit_key("U", "keyboard").result(scaled(10))
    position, rotation = session.tcp_pose()
    state = session.state()
    assert np.allclose(position, state["tcp"]["position"])
    assert rotation.shape == (3, 3)
    obs, replay = session.observation_and_replay_state()
    assert np.allclose(replay[:3], position)
    obs[:] = 0  # a copy: the session's own observation is untouched
    assert not np.allclose(session.observation, 0)
    geo = session.scene_geometry()
    assert np.allclose(geo["tcp"]["position"], position)
    assert not session.has_target
