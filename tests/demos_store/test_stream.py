"""Episodes over real Zenoh sessions on loopback (in one process; see test_stream_processes)."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from demos_store import DemoStore, credentials
from demos_store.bus import (
    BusConfig,
    check_prefix,
    episode_key,
    free_endpoint,
    open_session,
    resolve_bus,
)
from demos_store.credentials import Login
from demos_store.stream import EpisodePublisher, EpisodeSubscriber
from demos_store.synthetic import synthetic_episode

from .conftest import wait_for, wait_routed


@pytest.fixture
def stores(tmp_path: Path):
    with DemoStore(tmp_path / "server") as a, DemoStore(tmp_path / "trainer") as b:
        yield a, b


def test_live_round_trip_is_exact_and_idempotent(session_pair, stores) -> None:
    (sa, sb), (a, b) = session_pair, stores
    pub = EpisodePublisher(sa, a)
    sub = EpisodeSubscriber(sb, b, resync_s=None)
    assert wait_routed(sa, "avstudio/demos/av/x") and wait_routed(sa, "avstudio/demos/vr/x")
    eps = [synthetic_episode(30, seed=i, mode=("vr", "av")[i % 2]) for i in range(6)]
    for ep in eps:
        pub.publish(ep)
    assert wait_for(lambda: b.count() == 6)
    for ep in eps:
        assert b.get(ep.id) == ep
        assert b.get_bytes(ep.id) == a.get_bytes(ep.id)
        assert b.info(ep.id).source == a.uid
    pub.publish_stored(eps[0].id)  # the same episode again
    sub.drain()
    assert wait_for(lambda: sub.stats.duplicates >= 1)
    assert b.count() == 6 and sub.stats.ingested == 6
    sub.close()
    pub.close()


def test_catch_up_on_start_and_reviews(session_pair, stores) -> None:
    (sa, sb), (a, b) = session_pair, stores
    pub = EpisodePublisher(sa, a)
    early = [synthetic_episode(10, seed=i) for i in range(25)]
    for ep in early:
        pub.publish(ep)  # nobody listens yet: these puts are lost on the wire
    a.accept(early[0].id, reviewer="ann")
    sub = EpisodeSubscriber(sb, b, resync_s=None, page=10, batch=4)
    assert wait_for(lambda: b.count() == 25)  # caught up through the paged index
    sub.drain()
    assert b.info(early[0].id).status == "accepted"
    assert b.get_cursor(a.uid) == max(c["seq"] for c in a.changes_after(0))
    a.reject(early[1].id, reviewer="bob")
    pub.publish_review(early[1].id)  # live review
    assert wait_for(lambda: b.info(early[1].id).status == "rejected")
    a.accept(early[2].id, reviewer="cat")  # review nobody announced: found by the next sync
    assert sub.sync() == 0
    assert b.info(early[2].id).status == "accepted" and b.info(early[2].id).reviewer == "cat"
    assert sub.stats.ingested == 25 and sub.stats.errors == 0
    sub.close()
    pub.close()


def test_stale_review_does_not_override_a_newer_one(session_pair, stores) -> None:
    (sa, sb), (a, b) = session_pair, stores
    pub = EpisodePublisher(sa, a)
    sub = EpisodeSubscriber(sb, b, resync_s=0.2)
    ep = synthetic_episode(5)
    pub.publish(ep)
    assert wait_for(lambda: b.has(ep.id))
    old_seq = a.info(ep.id).seq
    a.accept(ep.id, reviewer="ann")
    sub.sync()
    assert not b.apply_remote_status(
        ep.id, status="rejected", reviewer="x", source=a.uid, source_seq=old_seq
    )
    assert b.info(ep.id).status == "accepted"
    sub.close()
    pub.close()


def test_storeless_publisher_and_bad_payloads(session_pair, stores) -> None:
    (sa, sb), (_, b) = session_pair, stores
    sub = EpisodeSubscriber(sb, b, resync_s=None)
    pub = EpisodePublisher(sa)  # live only, nothing to catch up from
    assert wait_routed(sa, "avstudio/demos/av/x")
    ep = synthetic_episode(5, mode="av")
    pub.publish(ep)
    assert wait_for(lambda: b.has(ep.id))
    sa.put(episode_key("avstudio", "av", "junk"), b"not an episode")
    pub.publish(synthetic_episode(5, seed=9, id=ep.id))  # same id, other content
    assert wait_for(lambda: sub.stats.conflicts == 1)
    assert sub.stats.invalid == 1 and b.get(ep.id) == ep
    sub.close()


def test_prefixes_isolate_studios(session_pair, stores) -> None:
    (sa, sb), (a, b) = session_pair, stores
    pub = EpisodePublisher(sa, a, prefix="lab1")
    sub = EpisodeSubscriber(sb, b, prefix="lab2", resync_s=None)
    pub.publish(synthetic_episode(5))
    sub.drain()
    assert sub.sync() == 0 and b.count() == 0
    sub.close()
    pub.close()


def test_bus_config(monkeypatch: pytest.MonkeyPatch) -> None:
    config = BusConfig(listen=["tcp/127.0.0.1:7447"]).to_json()
    assert config["scouting"] == {"multicast": {"enabled": False}}
    assert BusConfig().to_json()["listen"] == {"endpoints": ["tcp/127.0.0.1:0"]}
    monkeypatch.setenv("AVSTUDIO_ZENOH_CONNECT", "tcp/127.0.0.1:1,tcp/127.0.0.1:2")
    monkeypatch.setenv("AVSTUDIO_ZENOH_PREFIX", "site/a")
    monkeypatch.setenv("AVSTUDIO_ZENOH_MULTICAST", "1")
    env = BusConfig.from_env()
    assert env.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"] and env.prefix == "site/a"
    assert env.multicast is True
    assert isinstance(env.to_zenoh(), zenoh.Config)
    for bad in ("", "a/*", "a//b", "@x", "a/$b"):
        with pytest.raises(ValueError):
            check_prefix(bad)
    with pytest.raises(ValueError, match="mode"):
        BusConfig(mode="broker")


def test_resolve_bus_one_set_of_rules_for_every_command() -> None:
    env = {"AVSTUDIO_ZENOH_CONNECT": "tcp/r:7447", "AVSTUDIO_ZENOH_PREFIX": "site"}
    bus = resolve_bus(env=env)
    assert (bus.mode, bus.listen, bus.connect, bus.prefix) == ("client", [], ["tcp/r:7447"], "site")
    bus = resolve_bus(connect=["tcp/a:1,tcp/b:2"], listen=["tcp/127.0.0.1:9"], env=env)
    assert (bus.mode, bus.connect, bus.listen) == (
        "peer",
        ["tcp/a:1", "tcp/b:2"],
        ["tcp/127.0.0.1:9"],
    )
    studio = resolve_bus(default_listen=("tcp/127.0.0.1:7447",), env={})
    assert (studio.mode, studio.listen) == ("peer", ["tcp/127.0.0.1:7447"])
    assert resolve_bus(listen=["off"], env={}) is None
    assert resolve_bus(env={"AVSTUDIO_ZENOH_LISTEN": "off"}) is None
    assert resolve_bus(mode="peer", prefix="x", env=env).prefix == "x"  # flags over env
    with pytest.raises(ValueError, match="needs --zenoh-connect"):
        resolve_bus(mode="client", env={})
    with pytest.raises(ValueError, match="does not listen"):
        resolve_bus(mode="client", listen=["tcp/127.0.0.1:9"], connect=["tcp/r:1"], env={})
    with pytest.raises(ValueError, match="avstudio bus router"):
        resolve_bus(mode="router", env={})
    login = Login("trainer", "pw")
    with pytest.raises(ValueError, match="would admit anyone"):
        resolve_bus(mode="peer", login=login, env={})


def test_credentials_in_the_zenoh_config() -> None:
    login = Login("studio", "pw")
    listening = BusConfig(listen=["tcp/127.0.0.1:9"], login=login, dictionary_file="/d")
    config = listening.to_json()
    assert config["transport"]["auth"]["usrpwd"] == {
        "user": "studio", "password": "pw", "dictionary_file": "/d"
    }  # fmt: skip
    assert config["access_control"]["enabled"] is True and listening.authenticates
    client = BusConfig(mode="client", connect=["tcp/r:1"], login=login, dictionary_file="/d")
    assert client.to_json()["transport"]["auth"]["usrpwd"] == {"user": "studio", "password": "pw"}
    assert "access_control" not in client.to_json() and not client.authenticates
    assert "transport" not in BusConfig().to_json()


def test_live_and_catch_up_under_the_bus_access_control(tmp_path: Path, stores) -> None:
    """The studio's shape: it listens with its credentials' dictionary; the trainer's login
    gets demos live and through catch-up, a studio login's subscriber gets nothing."""
    (a, b), folder, endpoint = stores, tmp_path / "credentials", free_endpoint()
    credentials.make(folder)
    studio_login = credentials.load_login(credentials.login_file(folder, "studio"), "studio")
    trainer = credentials.load_trainer(folder / "trainer.json").login
    dictionary = str(credentials.dictionary_path(folder))
    sa = open_session(BusConfig(listen=[endpoint], login=studio_login, dictionary_file=dictionary))
    sb = open_session(BusConfig(mode="client", connect=[endpoint], login=trainer))
    sc = open_session(BusConfig(mode="client", connect=[endpoint], login=studio_login))
    pub = EpisodePublisher(sa, a)
    early = [synthetic_episode(10, seed=i) for i in range(3)]
    for ep in early:
        pub.publish(ep)  # before anyone listens: only catch-up can bring these
    with DemoStore(tmp_path / "other") as c:
        other = EpisodeSubscriber(sc, c, resync_s=None)
        sub = EpisodeSubscriber(sb, b, resync_s=None)
        assert wait_for(lambda: b.count() == 3)  # catch-up: index and blobs, for the trainer
        assert wait_routed(sa, "avstudio/demos/vr/x")
        late = synthetic_episode(12, seed=9)
        pub.publish(late)
        assert wait_for(lambda: b.has(late.id))  # live
        other.drain()
        assert other.sync(timeout=30) == 0 and c.count() == 0  # a studio login reads nothing
        other.close()
    sub.close()
    pub.close()
    for session in (sc, sb, sa):
        session.close()
