"""Undo, re-record and trim a take before accepting it, on a real env, session and store."""

from __future__ import annotations

import numpy as np
import pytest

from server.core.episode_trim import EditError
from server.core.errors import Conflict
from tests.polling import scaled
from tests.server.conftest import make_studio
from twin.step_state import capture


def _action(i: int) -> np.ndarray:
    """Small moves that stay clear of the parts and walls (up, and a little sideways)."""
    return np.array(
        [0.3 * np.sin(i), 0.3 * np.cos(i), 0.2, 0.1 * np.sin(2 * i), 0.0, 0.1], np.float32
    )


@pytest.fixture
def studio(tmp_path):
    s = make_studio(tmp_path / "data")
    yield s
    s.close()


@pytest.fixture
def session(studio):
    return studio.create_session(mode="vr", operator="ana", input_device="api", seed=3)


def _steps(session, n: int, first: int = 0) -> list[dict]:
    """Apply n actions; what the session and its env were after each."""
    seen = []
    for i in range(first, first + n):
        state = session.submit_action(_action(i), "api").result(scaled(10))
        seen.append(
            {"state": state, "obs": session.observation.copy(), "env": capture(session.env)}
        )
    return seen


def test_undo_puts_the_twin_back_n_steps_and_drops_them(session, studio):
    session.recording_command("start")
    seen = _steps(session, 10)
    state = session.undo(4)
    back = seen[5]  # the state after 6 steps
    assert state["step"] == 6 and state["recorded_steps"] == 6
    assert state["tcp"] == back["state"]["tcp"] and state["return"] == back["state"]["return"]
    assert np.array_equal(session.observation, back["obs"])
    now = capture(session.env)
    assert now.position == back["env"].position and now.quaternion == back["env"].quaternion
    assert np.array_equal(now.mj_state, back["env"].mj_state) and now.step == 6

    redo = _steps(session, 2, first=6)  # the same actions again: the same states
    assert np.array_equal(redo[1]["obs"], seen[7]["obs"])
    session.recording_command("stop")
    episode = studio.store.get(session.state()["last_episode_id"])
    assert episode.n_steps == 8
    assert np.array_equal(episode.actions, np.array([_action(i) for i in range(8)]))
    assert np.array_equal(episode.observations[6], back["obs"])


def test_undo_refuses_what_it_cannot_do(session):
    with pytest.raises(Conflict, match="undo works while recording"):
        session.undo(1)
    session.recording_command("start")
    with pytest.raises(EditError, match="nothing to undo"):
        session.undo(1)
    _steps(session, 3)
    for bad in (0, 4, -1):
        with pytest.raises(EditError, match=r"can undo 1\.\.3 steps"):
            session.undo(bad)
    assert session.state()["recorded_steps"] == 3  # a refused undo changes nothing


def test_rerecord_restarts_the_take_from_the_episode_start(session, studio):
    session.recording_command("start")
    start_tcp = session.state()["tcp"]
    _steps(session, 5)
    state = session.rerecord()
    assert state["recording"] == "recording" and state["step"] == 0
    assert state["recorded_steps"] == 0 and state["tcp"] == start_tcp

    _steps(session, 3)
    session.recording_command("stop")
    first = session.state()["last_episode_id"]
    state = session.rerecord()  # in review: the stored take is rejected, a new one starts
    assert state["recording"] == "recording" and state["tcp"] == start_tcp
    record = studio.store.info(first)
    assert record.status == "rejected" and record.review_note == "re-recorded"
    session.recording_command("stop")  # nothing recorded: back to idle
    with pytest.raises(Conflict, match="nothing to re-record"):
        session.rerecord()


def test_trim_in_review_replaces_the_pending_take_by_its_steps(session, studio):
    session.recording_command("start")
    _steps(session, 10)
    session.recording_command("stop")
    old_id = session.state()["last_episode_id"]
    old = studio.store.get(old_id)
    for start, end in ((5, 5), (0, 11), (-1, 3), (7, 2)):
        with pytest.raises(EditError, match=r"0 <= start < end <= 10"):
            session.trim(start, end)
    state = session.trim(2, 7)
    new_id = state["last_episode_id"]
    assert new_id != old_id and state["recording"] == "review" and state["recorded_steps"] == 5
    assert not studio.store.has(old_id)
    episode = studio.store.get(new_id)
    assert episode.status == "pending" and episode.n_steps == 5
    assert np.array_equal(episode.actions, old.actions[2:7])
    assert np.array_equal(episode.observations, old.observations[2:8])
    assert episode.extra["trimmed"] == {"from": old_id, "start": 2, "end": 7, "steps": 10}
    assert not episode.success and not episode.terminations.any()
    session.recording_command("accept")
    assert studio.store.info(new_id).status == "accepted"
    with pytest.raises(Conflict, match="nothing to trim"):
        session.trim(0, 1)


def test_trim_while_recording_undoes_the_tail_and_drops_the_head(session, studio):
    session.recording_command("start")
    seen = _steps(session, 10)
    state = session.trim(3, 8)
    assert state["step"] == 8 and state["recorded_steps"] == 5
    assert state["tcp"] == seen[7]["state"]["tcp"]
    session.recording_command("stop")
    episode = studio.store.get(session.state()["last_episode_id"])
    assert episode.n_steps == 5
    assert np.array_equal(episode.actions, np.array([_action(i) for i in range(3, 8)]))
    assert np.array_equal(episode.observations[-1], seen[7]["obs"])
