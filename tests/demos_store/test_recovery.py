"""Opening a store repairs what an interrupted write left, and never hides damage."""

from __future__ import annotations

import os
from pathlib import Path

from demos_store import DemoStore, encode
from demos_store.atomic import write_atomic
from demos_store.blobs import blob_name
from demos_store.synthetic import synthetic_episode


def _dead_pid() -> int:
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)
    return pid


def test_dead_writers_temp_files_are_removed(tmp_path: Path) -> None:
    DemoStore(tmp_path).close()
    dead = tmp_path / "episodes" / f".x.abc.ep.{_dead_pid()}.0000.tmp"
    dead.write_bytes(b"half an episode")
    with DemoStore(tmp_path) as store:
        assert store.recovery.removed_tmp == [dead.name]
    assert not dead.exists()


def test_live_writers_temp_files_survive_a_shared_open(tmp_path: Path) -> None:
    with DemoStore(tmp_path) as first:
        live = first.episodes_dir / f".x.abc.ep.{os.getpid()}.0000.tmp"
        live.write_bytes(b"in progress")
        with DemoStore(tmp_path) as second:  # first holds the store: no exclusive recovery
            assert not second.recovery.exclusive
            assert second.recovery.removed_tmp == []
        assert live.exists()
    with DemoStore(tmp_path) as alone:
        assert alone.recovery.exclusive and alone.recovery.removed_tmp == [live.name]


def test_blob_renamed_but_never_committed_is_quarantined(tmp_path: Path) -> None:
    ep = synthetic_episode(10)
    blob = encode(ep)
    DemoStore(tmp_path).close()
    name = blob_name(ep.id, "0123456789abcdef", ".ep")
    write_atomic(tmp_path / "episodes" / name, blob)  # the crash came before the row commit
    with DemoStore(tmp_path) as store:
        assert store.recovery.quarantined == [name]
        assert not store.has(ep.id)
        assert (store.orphans_dir / name).read_bytes() == blob  # kept for a person to inspect
        assert list(store.episodes_dir.iterdir()) == []


def test_orphans_are_left_alone_while_another_process_may_be_writing(tmp_path: Path) -> None:
    with DemoStore(tmp_path) as first:
        (first.episodes_dir / "someone.0123456789abcdef.ep").write_bytes(b"x")
        with DemoStore(tmp_path) as second:
            assert second.recovery.quarantined == []


def test_missing_and_corrupt_blobs_are_reported_not_dropped(tmp_path: Path) -> None:
    eps = [synthetic_episode(10, seed=i) for i in range(3)]
    with DemoStore(tmp_path) as store:
        for ep in eps:
            store.put(ep)
        rows = store._conn().execute("SELECT id, blob FROM episodes").fetchall()
        paths = {episode_id: store.episodes_dir / name for episode_id, name in rows}
    paths[eps[0].id].unlink()
    paths[eps[1].id].write_bytes(paths[eps[1].id].read_bytes()[:-5])
    data = bytearray(paths[eps[2].id].read_bytes())
    data[200] ^= 1
    paths[eps[2].id].write_bytes(bytes(data))
    with DemoStore(tmp_path) as store:
        assert store.recovery.missing == [eps[0].id]
        assert store.recovery.corrupt == [eps[1].id]  # quick check: sizes only
        assert store.count() == 3  # rows stay: a person decides what to do
        assert store.info(eps[0].id).health == "missing"
        full = store.verify()
        assert sorted(full.corrupt) == sorted([eps[1].id, eps[2].id])
        assert store.info(eps[2].id).health == "corrupt"


def test_full_verify_on_open(tmp_path: Path) -> None:
    with DemoStore(tmp_path) as store:
        store.put(synthetic_episode(5))
        store.put_scene(b"scene", {})
    with DemoStore(tmp_path, verify="full") as store:
        assert store.recovery.clean
