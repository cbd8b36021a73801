"""The studio around the API: first start, the Zenoh bus, TLS, replay in viser, the CLI."""

from __future__ import annotations

import ssl
import threading

import pytest
import zenoh
from fastapi.testclient import TestClient

from demos_store import decode
from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.defaults import seed_defaults
from server.viser.app import ViserFrontend
from server.viser.protocol import ViserProtocolClient
from server.web.app import create_app
from server.web.tls import self_signed
from tests.polling import scaled, wait_for
from tests.server.conftest import make_studio
from twin.snapshot import Snapshot


def test_first_start_seeds_once_with_a_real_failed_grasp(studio):
    made = seed_defaults(studio)
    fault = studio.store.faults.get(made["fault_id"])
    assert fault.status == "open" and fault.meta["collision"] in ("part", "target", "wall", "floor")
    rollout = studio.store.get(made["rollout_episode_id"])
    assert rollout.mode == "rollout" and rollout.terminations[-1] and not rollout.success
    assert (rollout.labels == 0).all()  # robot steps
    assert studio.store.get_scene(made["scene_id"])[1]["name"] == "default VR scene"
    assert seed_defaults(studio) == {}  # never twice
    # the fault's AV scene is what the twin's camera saw, and it still fails the same way
    snapshot = Snapshot.from_bytes(studio.store.get_scene(fault.scene_id)[0])
    assert len(snapshot.arrays["cloud"]) > 10_000 and snapshot.meta["perception"]["estimates"]
    env = studio.make_env()
    snapshot.restore(env)
    for action in rollout.actions:
        *_, terminated, _, info = env.step(action)
    assert terminated and info["collision"] == fault.meta["collision"]
    env.close()


def test_first_start_leaves_a_used_store_alone(tmp_path):
    first = make_studio(tmp_path / "d")
    try:
        first.store.put_scene(b"x", {"source": "mine"})
        assert seed_defaults(first) == {}
        assert first.store.faults.list() == []
    finally:
        first.close()


def test_token_is_made_once_and_kept(tmp_path):
    s = make_studio(tmp_path / "d", token=None)
    token = s.token
    s.close()
    again = make_studio(tmp_path / "d", token=None)
    try:
        assert again.token == token and not again.token_is_new
        assert (tmp_path / "d" / "token").stat().st_mode & 0o077 == 0
    finally:
        again.close()


def test_accepted_demos_go_out_on_zenoh(studio):
    endpoint = free_endpoint()
    peer = open_session(BusConfig(listen=[endpoint]))
    listener = zenoh.open(
        zenoh.Config.from_json5(
            '{mode: "peer", listen: {endpoints: []}, scouting: {multicast: {enabled: false}}, '
            f'connect: {{endpoints: ["{endpoint}"]}}}}'
        )
    )
    got: list[zenoh.Sample] = []
    arrived = threading.Event()

    def on_sample(sample):
        got.append(sample)
        arrived.set()

    sub = listener.declare_subscriber("avstudio/demos/**", on_sample)
    try:
        studio.attach_bus(peer)
        session = studio.create_session(mode="vr", operator="ann")
        session.recording_command("start")
        session.submit_key("I").result(scaled(5))
        session.recording_command("stop")
        wait_for(lambda: list(peer.info.peers_zid()), 10, 0.02, "the listener's link")
        state = session.recording_command("accept")
        assert arrived.wait(scaled(10))
        sample = got[0]
        assert str(sample.key_expr) == f"avstudio/demos/vr/{state['last_episode_id']}"
        episode = decode(sample.payload.to_bytes())
        assert episode.operator == "ann" and len(episode.actions) == 1
    finally:
        sub.undeclare()
        studio.close()
        listener.close()
        peer.close()


def test_self_signed_certificate_loads(tmp_path):
    cert, key = self_signed(tmp_path / "tls", ["studio.lan"])
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.load_cert_chain(cert, key)
    assert self_signed(tmp_path / "tls") == (cert, key)  # kept, not remade
    assert b"BEGIN CERTIFICATE" in cert.read_bytes()


def test_replay_plays_a_demo_in_the_sessions_tab(studio):
    front = ViserFrontend(studio, host="127.0.0.1", port=0)
    try:
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            session = studio.create_session(mode="vr", operator="ann")
            session.recording_command("start")
            for key in "OOI":
                session.submit_key(key).result(scaled(5))
            episode_id = session.recording_command("stop")["last_episode_id"]
            # real-time playback (3 steps, 120 ms): at 10x the whole replay can fit in one of
            # viser's message flushes, where its moves are merged away before they are sent
            body = {"session_id": session.id, "speed": 1.0}
            refused = client.post(f"/api/demos/{episode_id}/replay", json=body, headers=auth)
            assert refused.status_code == 409  # no tab open on that session yet
            tab = ViserProtocolClient(
                front.port,
                search=f"?session={session.id}",
                headers=front.relay_headers,
                timeout=scaled(30),
            )
            try:
                tab.wait_for(lambda x: x["type"] == "TransformControlsMessage")
                mark = tab.mark()
                r = client.post(f"/api/demos/{episode_id}/replay", json=body, headers=auth)
                assert r.status_code == 202
                tab.wait_for(
                    lambda x: x["type"] == "SetPositionMessage" and x["name"] == "/replay/tcp",
                    start=mark,
                )
                gone = tab.wait_for(
                    lambda x: x["type"] == "RemoveSceneNodeMessage" and x["name"] == "/replay/tcp",
                    start=mark,
                )
                assert gone
                missing = client.post(
                    f"/api/demos/{episode_id}/replay", json={"session_id": "nope"}, headers=auth
                )
                assert missing.status_code == 404
            finally:
                tab.close()
    finally:
        studio.viser = None
        front.stop()


def test_serve_is_on_the_cli():
    from typer.testing import CliRunner

    from server.cli import app

    result = CliRunner().invoke(app, ["serve", "--help"])
    assert result.exit_code == 0
    for flag in ("--api-port", "--viser-port", "--data-dir", "--token", "--tls", "--cert"):
        assert flag in result.output


def test_closing_a_session_twice_is_not_found_and_studio_close_ends_every_session(tmp_path):
    """One behaviour: `close_session` of an unknown id is NotFound; `close()` ends them all."""
    from server.core.errors import NotFound

    studio = make_studio(tmp_path / "data")
    first = studio.create_session(mode="vr", operator="ann", seed=1)
    second = studio.create_session(mode="vr", operator="bob", seed=2)
    studio.close_session(first.id)
    with pytest.raises(NotFound, match=first.id):
        studio.close_session(first.id)
    studio.close()
    assert studio.sessions == {}
    assert second.id not in studio.sessions
