"""Zenoh between OS processes: round trip, a trainer outage, a publisher restart."""

from __future__ import annotations

from pathlib import Path

from demos_store import DemoStore
from demos_store.bus import BusConfig, open_session
from demos_store.stream import EpisodeSubscriber
from demos_store.synthetic import synthetic_episode

from .conftest import wait_for


def _stats(worker) -> dict:
    return worker.ask({"cmd": "stats"})


def test_round_trip_between_processes(tmp_path: Path, endpoint: str, workers) -> None:
    pub = workers("publisher", str(tmp_path / "server"), endpoint, "avstudio")
    assert pub.read()["ready"]
    session = open_session(BusConfig(connect=[endpoint]))
    with DemoStore(tmp_path / "trainer") as store:
        sub = EpisodeSubscriber(session, store, resync_s=0.3)
        ids = pub.ask({"cmd": "publish", "n": 5, "seed": 0, "steps": 300})["ids"]
        assert wait_for(lambda: store.count() == 5)
        for seed, episode_id in enumerate(ids):
            assert store.get(episode_id) == synthetic_episode(300, seed=seed, id=episode_id)
        sub.close()
    session.close()


def test_trainer_outage_loses_nothing(tmp_path: Path, endpoint: str, workers) -> None:
    server, trainer = str(tmp_path / "server"), str(tmp_path / "trainer")
    pub = workers("publisher", server, endpoint, "avstudio")
    assert pub.read()["ready"]
    sub = workers("subscriber", trainer, endpoint, "avstudio")
    assert sub.read()["ready"]
    pub.ask({"cmd": "publish", "n": 5, "seed": 0})
    assert wait_for(lambda: _stats(sub)["count"] == 5)
    sub.kill()  # the trainer crashes
    published = pub.ask({"cmd": "publish", "n": 100, "seed": 1000})["ids"]
    again = workers("subscriber", trainer, endpoint, "avstudio")
    assert again.read()["ready"]
    assert wait_for(lambda: _stats(again)["count"] == 105)
    stats = _stats(again)
    assert stats["ingested"] == 100  # each missed episode exactly once
    assert stats["invalid"] == stats["conflicts"] == stats["errors"] == 0
    again.stop()
    with DemoStore(trainer) as store:
        assert set(published) <= {r.id for r in store.list()} and store.count() == 105


def test_catch_up_survives_a_publisher_restart(tmp_path: Path, endpoint: str, workers) -> None:
    server, trainer = str(tmp_path / "server"), str(tmp_path / "trainer")
    first = workers("publisher", server, endpoint, "avstudio")
    source = first.read()["source"]
    ids = first.ask({"cmd": "publish", "n": 10, "seed": 0})["ids"]
    first.kill()  # an in-memory history cache would die here
    second = workers("publisher", server, endpoint, "avstudio")
    assert second.read()["source"] == source  # the store keeps its identity
    sub = workers("subscriber", trainer, endpoint, "avstudio")
    assert sub.read()["ready"]
    assert wait_for(lambda: _stats(sub)["count"] == 10)
    sub.stop()
    with DemoStore(trainer) as store:
        assert sorted(r.id for r in store.list()) == sorted(ids)
