"""Sessions opened for a tab close once no client has shown them for the grace period; a
recording in progress is stored as pending. Time is an injected clock: nothing sleeps."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.core.studio import Studio, StudioConfig
from tests.clock import Clock
from tests.server.conftest import ENV

UP = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


@pytest.fixture
def clock() -> Clock:
    return Clock(1000.0)


@pytest.fixture
def studio(tmp_path: Path, clock: Clock):
    config = StudioConfig(
        data_dir=tmp_path / "data", viser_port=None, env_options=ENV, token="t", tab_grace_s=60
    )
    s = Studio(config, clock=clock)
    yield s
    s.close()


def test_a_tab_session_closes_after_the_grace_and_keeps_its_recording(studio, clock):
    session = studio.create_session(mode="vr", operator="ana", close_with_tab=True)
    kept = studio.create_session(mode="vr", operator="ana")  # a script's: not watched
    detach = studio.tabs.attach(session.id)  # the tab connects
    session.recording_command("start")
    session.submit_action(UP, "keyboard").result(timeout=30)
    detach()  # the tab goes, mid-recording
    clock.now += 59
    assert studio.tabs.sweep() == [] and session.id in studio.sessions
    clock.now += 1
    assert studio.tabs.sweep() == [session.id]
    assert session.id not in studio.sessions and kept.id in studio.sessions
    (demo,) = studio.store.list(operator="ana")
    assert (demo.status, demo.n_steps) == ("pending", 1)


def test_a_reconnect_within_the_grace_keeps_the_session(studio, clock):
    session = studio.create_session(mode="vr", operator="ana", close_with_tab=True)
    first = studio.tabs.attach(session.id)
    second = studio.tabs.attach(session.id)  # a second tab on it
    first()
    first()  # a detach twice counts once
    clock.now += 600
    assert studio.tabs.sweep() == [] and studio.tabs.clients(session.id) == 1
    second()
    clock.now += 30
    reload = studio.tabs.attach(session.id)  # the page reloads within the grace
    clock.now += 600
    assert studio.tabs.sweep() == []
    reload()
    clock.now += 60
    assert studio.tabs.sweep() == [session.id]


def test_a_tab_that_never_comes_and_an_av_session_give_the_claim_back(studio, clock):
    from server.core.defaults import seed_defaults

    fault_id = seed_defaults(studio)["fault_id"]
    session = studio.create_session(
        mode="av", operator="ana", fault_id=fault_id, close_with_tab=True
    )
    assert studio.store.faults.get(fault_id).claimed_by == "ana"
    clock.now += 60  # a tab on a busy machine may take minutes to come: the session waits
    assert studio.tabs.sweep() == [] and studio.tabs.first_grace_s == 600
    clock.now += 540  # counted from its creation: no tab ever attached in 10 min
    assert studio.tabs.sweep() == [session.id]
    assert studio.store.faults.get(fault_id).status == "open"
    other = studio.create_session(mode="vr", operator="ana", close_with_tab=True)
    studio.close_session(other.id)  # closed by hand: the sweeper forgets it
    clock.now += 600
    assert studio.tabs.sweep() == []
