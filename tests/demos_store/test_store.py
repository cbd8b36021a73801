"""DemoStore on real SQLite files: put/get/list, reviews, scenes, threads, schema versions."""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest

from demos_store import (
    BlobError,
    ConflictError,
    DemoStore,
    EpisodeFilter,
    InvalidTransitionError,
    NotFoundError,
    SchemaVersionError,
    encode,
)
from demos_store.synthetic import synthetic_episode


def test_put_get_round_trip_and_layout(store: DemoStore, episode) -> None:
    assert store.put(episode) is True
    assert store.get(episode.id) == episode
    assert store.get_bytes(episode.id) == encode(episode)
    record = store.info(episode.id)
    assert (record.mode, record.status, record.n_steps, record.obs_dim) == ("vr", "pending", 40, 24)
    assert record.checksum == encode(episode)[-4:][::-1].hex()  # the blob's CRC-32 trailer
    files = [p.name for p in store.episodes_dir.iterdir()]
    assert len(files) == 1 and files[0].startswith(f"{episode.id}.") and files[0].endswith(".ep")
    journal = sqlite3.connect(store.path / "store.sqlite").execute("PRAGMA journal_mode")
    assert journal.fetchone()[0] == "wal"


def test_same_episode_twice_is_one_episode(store: DemoStore, episode) -> None:
    assert store.put(episode) is True
    assert store.put(episode) is False
    store.accept(episode.id, reviewer="ann")
    assert store.put(store.get(episode.id)) is False  # status differs, content is the same
    assert store.count() == 1


def test_same_id_other_content_is_a_conflict(store: DemoStore, episode) -> None:
    store.put(episode)
    other = synthetic_episode(40, seed=2, id=episode.id)
    with pytest.raises(ConflictError, match="different content"):
        store.put(other)
    assert store.get(episode.id) == episode
    assert len(list(store.episodes_dir.iterdir())) == 1


def test_list_filters(store: DemoStore) -> None:
    fault = store.faults.report(required_demos=5)
    specs = [
        dict(mode="vr", operator="ann"),
        dict(mode="vr", operator="bob"),
        dict(mode="av", operator="ann", fault_id=fault.id),
        dict(mode="rollout", operator="robot", policy_version="p1"),
    ]
    eps = [synthetic_episode(5, seed=i, created_at=1000.0 + i, **s) for i, s in enumerate(specs)]
    for ep in eps:
        store.put(ep)
    store.accept(eps[0].id, reviewer="r")
    store.reject(eps[1].id, reviewer="r")

    def ids(**kw) -> list[int]:
        return [next(i for i, e in enumerate(eps) if e.id == r.id) for r in store.list(**kw)]

    assert ids() == [0, 1, 2, 3]
    assert ids(mode="vr") == [0, 1]
    assert ids(status="accepted") == [0]
    assert ids(operator="ann") == [0, 2]
    assert ids(fault_id=fault.id) == [2]
    assert ids(has_fault=True) == [2] and ids(has_fault=False) == [0, 1, 3]
    assert ids(since=1001.0, until=1003.0) == [1, 2]
    assert ids(policy_version="p1") == [3]
    assert [r.id for r in store.list(limit=2, newest_first=True)] == [eps[3].id, eps[2].id]
    assert store.count(EpisodeFilter(mode="vr", status="rejected")) == 1
    with pytest.raises(ValueError, match="mode"):
        store.list(mode="sim")


def test_reviews(store: DemoStore, episode) -> None:
    store.put(episode)
    record = store.accept(episode.id, reviewer="ann", note="clean grasp")
    assert (record.status, record.reviewer, record.review_note) == (
        "accepted",
        "ann",
        "clean grasp",
    )
    assert store.get(episode.id).status == "accepted"
    assert store.reject(episode.id, reviewer="bob").status == "rejected"
    with pytest.raises(InvalidTransitionError, match="accepted or rejected"):
        store.set_status(episode.id, "pending", reviewer="bob")
    with pytest.raises(InvalidTransitionError, match="reviewer"):
        store.accept(episode.id, reviewer=" ")
    with pytest.raises(NotFoundError, match="no episode 'missing'"):
        store.accept("missing", reviewer="bob")


def test_put_with_initial_status(store: DemoStore, episode) -> None:
    store.put(episode, status="accepted")
    assert store.info(episode.id).status == "accepted"


def test_delete(store: DemoStore, episode) -> None:
    store.put(episode)
    store.delete(episode.id)
    assert not store.has(episode.id)
    assert list(store.episodes_dir.iterdir()) == []
    with pytest.raises(NotFoundError):
        store.get(episode.id)
    with pytest.raises(NotFoundError):
        store.delete(episode.id)


def test_damaged_blob_is_reported_on_get(store: DemoStore, episode) -> None:
    store.put(episode)
    path = next(store.episodes_dir.iterdir())
    data = bytearray(path.read_bytes())
    data[100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(BlobError, match="corrupt"):
        store.get(episode.id)
    with pytest.raises(BlobError, match="corrupt"):
        store.get_bytes(episode.id)
    path.write_bytes(bytes(data[:-1]))
    with pytest.raises(BlobError, match="does not match its row"):
        store.get(episode.id)
    path.unlink()
    with pytest.raises(BlobError, match="missing"):
        store.get(episode.id)


def test_scenes_are_opaque_and_checked(store: DemoStore) -> None:
    blob = bytes(range(256)) * 100
    scene_id = store.put_scene(blob, {"parts": ["rod"] * 3, "bin": [0, 0, 0]})
    assert store.get_scene(scene_id) == (blob, {"bin": [0, 0, 0], "parts": ["rod"] * 3})
    assert store.put_scene(blob, {}, scene_id=scene_id) == scene_id  # idempotent
    with pytest.raises(ConflictError):
        store.put_scene(b"other", {}, scene_id=scene_id)
    assert [s["id"] for s in store.list_scenes()] == [scene_id]
    with pytest.raises(NotFoundError):
        store.get_scene("nope")
    with pytest.raises(ValueError, match="not valid"):
        store.put_scene(b"x", {}, scene_id="a/b")
    path = next(store.scenes_dir.iterdir())
    path.write_bytes(b"tampered" + path.read_bytes()[8:])
    with pytest.raises(BlobError, match="checksum"):
        store.get_scene(scene_id)


def test_threads_share_one_store(store: DemoStore) -> None:
    errors: list[BaseException] = []

    def work(offset: int) -> None:
        try:
            for i in range(10):
                ep = synthetic_episode(10, seed=offset * 100 + i)
                store.put(ep)
                store.accept(ep.id, reviewer=f"t{offset}")
                assert store.get(ep.id) == ep or store.get(ep.id).status == "accepted"
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert store.count(status="accepted") == 40
    seqs = [r.seq for r in store.list()]
    assert len(set(seqs)) == 40


def test_store_reopens_with_its_identity(tmp_path: Path, episode) -> None:
    with DemoStore(tmp_path) as first:
        first.put(episode)
        uid = first.uid
    with DemoStore(tmp_path) as again:
        assert again.uid == uid and again.get(episode.id) == episode
        assert again.recovery.clean


def test_newer_schema_is_refused(tmp_path: Path) -> None:
    DemoStore(tmp_path).close()
    conn = sqlite3.connect(tmp_path / "store.sqlite")
    conn.execute("PRAGMA user_version = 99")
    conn.close()
    with pytest.raises(SchemaVersionError, match="upgrade avstudio"):
        DemoStore(tmp_path)


def test_migrations_run_in_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from demos_store import schema

    DemoStore(tmp_path).close()
    extra = ["ALTER TABLE episodes ADD COLUMN note2 TEXT"]
    monkeypatch.setattr(schema, "MIGRATIONS", [*schema.MIGRATIONS, extra])
    with DemoStore(tmp_path) as store:
        version = store._conn().execute("PRAGMA user_version").fetchone()[0]
        columns = [r[1] for r in store._conn().execute("PRAGMA table_info(episodes)")]
    assert version == schema.current_version() == 3 and "note2" in columns


def test_changes_index_orders_puts_and_reviews(store: DemoStore) -> None:
    a, b = synthetic_episode(5, seed=1), synthetic_episode(5, seed=2)
    store.put(a)
    store.put(b)
    store.accept(a.id, reviewer="r")
    changes = store.changes_after(0)
    assert [c["id"] for c in changes] == [b.id, a.id]
    assert changes[-1]["status"] == "accepted"
    assert store.changes_after(changes[-1]["seq"]) == []
