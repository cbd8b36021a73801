"""At-least-once delivery of accepted demos to a plain Zenoh subscriber (issue 17, item 7).

Real parts: the Python Zenoh router (`python -m server.bus_cli router`, what stands in for
`zenohd`) in its own process, killed with SIGKILL and started again on the same port; the
studio's side is a client session with a store and an `EpisodePublisher`; the subscriber is a
bare `session.declare_subscriber("avstudio/demos/**")` that knows nothing of outboxes or
catch-up.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from demos_store import DemoStore, decode
from demos_store import outbox as outbox_mod
from demos_store.bus import BusConfig, free_endpoint, open_session
from demos_store.stream import EpisodePublisher
from demos_store.synthetic import synthetic_episode
from tests.polling import scaled, wait_for

REPO = Path(__file__).resolve().parents[2]


class Router:
    """`python -m server.bus_cli router` on one endpoint; `kill()` and start again."""

    def __init__(self, endpoint: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.bus_cli", "router", "--listen", endpoint, "--no-auth"],
            stdout=subprocess.PIPE, text=True, cwd=REPO,
        )  # fmt: skip
        assert json.loads(self.proc.stdout.readline())["ready"]

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(scaled(10))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(scaled(10))


class PlainSubscriber:
    """Every sample on avstudio/demos/**: (episode id, the blob's own meta status)."""

    def __init__(self, endpoint: str) -> None:
        self.session = open_session(BusConfig(mode="client", connect=[endpoint]))
        self.seen: list[tuple[str, str]] = []
        self.blobs: list[bytes] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber("avstudio/demos/**", self._on)

    def _on(self, sample) -> None:
        blob = sample.payload.to_bytes()
        episode = decode(blob)
        with self._lock:
            self.seen.append((episode.id, episode.status))
            self.blobs.append(blob)

    def ids(self) -> set[str]:
        with self._lock:
            return {i for i, _ in self.seen}

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


def accept_new(store: DemoStore, publisher: EpisodePublisher | None, n: int, seed: int) -> list:
    """Record and accept `n` demos the way the studio does (store, accept, then publish)."""
    ids = []
    for i in range(n):
        episode = synthetic_episode(10, seed=seed + i)
        store.put(episode)
        store.accept(episode.id, reviewer="ann")
        if publisher is not None:
            publisher.publish_stored(episode.id)  # Studio.on_review
        ids.append(episode.id)
    return ids


@pytest.fixture
def bus(tmp_path):
    endpoint = free_endpoint()
    router = Router(endpoint)
    studio = open_session(BusConfig(mode="client", connect=[endpoint]))
    store = DemoStore(tmp_path / "studio", durable=False)
    subscriber = PlainSubscriber(endpoint)
    yield endpoint, router, studio, store, subscriber
    subscriber.close()
    store.close()
    studio.close()
    router.stop()


def test_a_plain_subscriber_gets_every_accepted_demo_across_a_router_outage(bus, tmp_path):
    endpoint, router, studio, store, subscriber = bus
    publisher = EpisodePublisher(studio, store)
    wait_for(lambda: publisher._delivery.matching, what="the subscriber, seen by the studio")
    before = accept_new(store, publisher, 3, seed=0)
    wait_for(lambda: subscriber.ids() >= set(before), what="the demos accepted while up")
    assert outbox_mod.pending(store) == []

    router.kill()
    wait_for(lambda: not publisher._delivery.matching, what="the studio to lose the bus")
    during = accept_new(store, publisher, 4, seed=10)  # puts to nobody
    assert set(outbox_mod.pending(store)) >= set(during)
    assert not subscriber.ids() & set(during)

    router = Router(endpoint)  # the same port: both clients reconnect by themselves
    try:
        wait_for(lambda: subscriber.ids() >= set(during), timeout=60, what="the outbox flush")
        wait_for(lambda: outbox_mod.pending(store) == [], what="the outbox to empty")
        assert {s for i, s in subscriber.seen} == {"accepted"}  # the blob's own meta says so

        # a receiving store takes what arrived (duplicates included) and the stored blobs
        # (meta `pending`) as the same seven episodes: no conflict, nothing twice
        with DemoStore(tmp_path / "receiver", durable=False) as receiver:
            for blob in [*subscriber.blobs, *(store.get_bytes(i) for i in before + during)]:
                receiver.ingest(blob)
            assert receiver.count() == 7 == receiver.count(status="accepted")
    finally:
        publisher.close()
        router.stop()


def test_an_accept_whose_put_never_happened_goes_out_when_the_publisher_starts(bus):
    """The studio died between the accept's commit and its put (here: no publisher at all at
    accept time); the next publisher on that store sends it."""
    _, _, studio, store, subscriber = bus
    lost = accept_new(store, None, 2, seed=20)
    assert set(outbox_mod.pending(store)) == set(lost)
    publisher = EpisodePublisher(studio, store)  # the studio's next start
    try:
        wait_for(lambda: subscriber.ids() >= set(lost), timeout=60, what="the start flush")
        assert dict(subscriber.seen)[lost[0]] == "accepted"
        wait_for(lambda: outbox_mod.pending(store) == [], what="the outbox to empty")
    finally:
        publisher.close()


def test_a_store_from_before_the_outbox_queues_its_accepted_demos(tmp_path):
    with DemoStore(tmp_path, durable=False) as store:
        ids = accept_new(store, None, 2, seed=30)
        store.put(synthetic_episode(5, seed=40))  # pending: not queued
    with sqlite3.connect(tmp_path / "store.sqlite") as db:  # back to schema v1
        db.execute("DROP TABLE outbox")
        db.execute("PRAGMA user_version = 1")
    with DemoStore(tmp_path, durable=False) as store:
        assert sorted(outbox_mod.pending(store)) == sorted(ids)
