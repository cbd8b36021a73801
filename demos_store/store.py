"""DemoStore: episodes and scene snapshots in a data directory that survives crashes.

Layout: ``store.sqlite`` (WAL) holds metadata, ``episodes/`` and ``scenes/`` hold one blob
file each, ``orphans/`` holds quarantined blobs nobody referenced. A put writes the blob to a
temp file, fsyncs, renames, fsyncs the directory and only then commits the row, so a row
always points at a complete file. Opening the store repairs what an interrupted put left.

Thread-safe: one SQLite connection per thread, writes in ``BEGIN IMMEDIATE`` transactions,
so Zenoh callback threads and several processes can share one directory.
"""

from __future__ import annotations

import builtins  # `DemoStore.list` shadows `list` in the class body's annotations
import contextlib
import os
import secrets
import sqlite3
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from demos_store import blobs, faults, outbox, recovery, scenes
from demos_store.atomic import write_atomic
from demos_store.db import Database
from demos_store.episode import STATUSES, Episode, blob_checksum, check_envelope, decode, encode
from demos_store.errors import BlobError, ConflictError, InvalidTransitionError, NotFoundError
from demos_store.records import EPISODE_COLUMNS, EpisodeFilter, EpisodeRecord
from demos_store.schema import check_version, migrate

EPISODE_SUFFIX = ".ep"
_COLUMNS = ", ".join(f"e.{c}" for c in EPISODE_COLUMNS)
_SELECT = f"SELECT {_COLUMNS} FROM episodes e"
_SELECT_BLOB = f"SELECT {_COLUMNS}, e.blob FROM episodes e"


class DemoStore(Database):
    """The data directory, created unless ``create=False``.

    ``verify``: on open, 'quick' checks every blob's size, 'full' also its checksum, 'none'
    skips the check. ``durable=False`` drops the fsyncs (tests, scratch stores only).
    ``read_only=True`` opens an existing store without writing anything (a backup, a read-only
    mount): no repair, no migration, and every write raises `ReadOnlyStoreError`.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        verify: str = "quick",
        durable: bool = True,
        create: bool = True,
        clock: Callable[[], float] = time.time,
        read_only: bool = False,
    ) -> None:
        if verify not in ("none", "quick", "full"):
            raise ValueError("verify must be 'none', 'quick' or 'full'")
        self.path = Path(path)
        if (read_only or not create) and not (self.path / "store.sqlite").exists():
            raise NotFoundError(f"no store at {self.path} (wrong --data / AVSTUDIO_DATA?)")
        self.durable = durable
        self.clock = clock
        self.episodes_dir = self.path / "episodes"
        self.scenes_dir = self.path / "scenes"
        self.orphans_dir = self.path / "orphans"
        db_file = self.path / "store.sqlite"
        if not read_only:
            for d in (self.path, self.episodes_dir, self.scenes_dir, self.orphans_dir):
                d.mkdir(mode=0o700, parents=True, exist_ok=True)  # the operator's data only
            if not db_file.exists():  # SQLite gives its -wal and -shm files the database's mode
                os.close(os.open(db_file, os.O_WRONLY | os.O_CREAT, 0o600))
        Database.__init__(self, db_file, durable=durable, read_only=read_only)
        self._dir_lock = blobs.DirLock(self.path / ".lock", read_only=read_only)
        exclusive = not read_only and self._dir_lock.try_exclusive()
        if not exclusive:
            self._dir_lock.shared()
        conn = self._conn()
        if read_only:
            check_version(conn)
        else:
            conn.execute("PRAGMA journal_mode=WAL")
            migrate(conn)
            with self._tx() as c:
                c.execute("INSERT OR IGNORE INTO store_info VALUES ('uid', ?)", (uuid.uuid4().hex,))
                c.execute("INSERT OR IGNORE INTO store_info VALUES ('seq', '0')")
        self.uid: str = conn.execute("SELECT value FROM store_info WHERE key='uid'").fetchone()[0]
        self.recovery = recovery.recover(self, exclusive=exclusive, verify=verify)
        if exclusive:
            self._dir_lock.shared()
        self.faults = faults.FaultQueue(self)

    def _next_seq(self, conn: sqlite3.Connection) -> int:
        """The store's change counter: every put and review takes the next value (sync)."""
        row = conn.execute(
            "UPDATE store_info SET value = CAST(value AS INTEGER) + 1 WHERE key = 'seq' "
            "RETURNING CAST(value AS INTEGER)"
        ).fetchone()
        return int(row[0])

    def close(self) -> None:
        """Close every connection this store opened and drop the directory lock."""
        Database.close(self)
        self._dir_lock.close()

    def __enter__(self) -> DemoStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- episodes ---------------------------------------------------------------------------
    def put(self, episode: Episode, *, status: str | None = None) -> bool:
        """Store an episode durably; True if new, False if this exact episode was there already.

        Raises ConflictError when the id exists with different content.
        """
        blob = encode(episode)
        return self._store(episode, blob, status=status or episode.status)

    def ingest(
        self,
        blob: bytes,
        *,
        status: str | None = None,
        source: str | None = None,
        source_seq: int | None = None,
        reviewer: str | None = None,
    ) -> tuple[Episode, bool]:
        """Validate and store an encoded episode from elsewhere; (episode, newly stored).

        ``source``/``source_seq`` name the store it came from, so later reviews there can be
        applied here without overwriting newer ones.
        """
        episode = decode(blob)
        new = self._store(
            episode, bytes(blob), status=status or episode.status, source=source,
            source_seq=source_seq, reviewer=reviewer,
        )  # fmt: skip
        return episode, new

    def _store(
        self,
        ep: Episode,
        blob: bytes,
        *,
        status: str,
        source: str | None = None,
        source_seq: int | None = None,
        reviewer: str | None = None,
    ) -> bool:
        if status not in STATUSES:
            raise InvalidTransitionError(f"unknown status {status!r}")
        self.check_writable()  # before the blob file: a read-only store gets nothing
        if self._already_stored(ep, blob):
            return False
        assert ep.return_ is not None  # Episode.__post_init__ fills it from the rewards
        name = blobs.blob_name(ep.id, secrets.token_hex(8), EPISODE_SUFFIX)
        write_atomic(self.episodes_dir / name, blob, durable=self.durable)
        now = self.clock()
        with self._tx() as conn:
            if self._already_stored(ep, blob, conn=conn, ours=name):
                return False
            seq = self._next_seq(conn)
            reviewed_at = now if status != "pending" else None
            conn.execute(
                "INSERT INTO episodes VALUES "
                "(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,'ok')",
                (
                    ep.id, seq, ep.mode, status, ep.scene_id, ep.fault_id, ep.operator,
                    ep.input_device, ep.policy_version, int(ep.success), float(ep.return_),
                    ep.n_steps, ep.observations.shape[1], ep.actions.shape[1], ep.duration,
                    float(ep.created_at), now, name, len(blob), blob_checksum(blob), reviewer,
                    reviewed_at, None, source, source_seq,
                ),
            )  # fmt: skip
            faults.link_episode(conn, ep.id, ep.fault_id, ep.mode, now)
        return True

    def _already_stored(
        self, ep: Episode, blob: bytes, *, conn: sqlite3.Connection | None = None, ours: str = ""
    ) -> bool:
        """True if the id holds this episode (its status may differ: the row owns the status).

        Raises ConflictError if the id holds other content. ``ours`` is a blob file this call
        wrote and must remove if another writer's row won.
        """
        row = (
            (conn or self._conn())
            .execute("SELECT blob FROM episodes WHERE id = ?", (ep.id,))
            .fetchone()
        )
        if row is None:
            return False
        same = self._same_content(self.episodes_dir / row[0], blob, ep)
        if ours and ours != row[0]:
            with contextlib.suppress(OSError):
                (self.episodes_dir / ours).unlink()
        if same:
            return True
        raise ConflictError(
            f"episode {ep.id} exists with different content: give the new episode a new id"
        )

    @staticmethod
    def _same_content(path: Path, blob: bytes, ep: Episode) -> bool:
        try:
            stored = blobs.read_file(path)
            if stored == blob:
                return True
            episode = decode(stored)
        except (OSError, ValueError):
            return False
        episode.status = ep.status
        return episode == ep

    def info(self, episode_id: str) -> EpisodeRecord:
        """The metadata row of one episode."""
        row = self._conn().execute(f"{_SELECT} WHERE e.id = ?", (episode_id,)).fetchone()
        if row is None:
            raise NotFoundError(f"no episode {episode_id!r} in {self.path}")
        return EpisodeRecord.from_row(row)

    def has(self, episode_id: str) -> bool:
        row = self._conn().execute("SELECT 1 FROM episodes WHERE id = ?", (episode_id,))
        return row.fetchone() is not None

    def _read_blob(self, episode_id: str) -> tuple[bytes, EpisodeRecord]:
        row = self._conn().execute(f"{_SELECT_BLOB} WHERE e.id = ?", (episode_id,)).fetchone()
        if row is None:
            raise NotFoundError(f"no episode {episode_id!r} in {self.path}")
        record, path = EpisodeRecord.from_row(row[:-1]), self.episodes_dir / row[-1]
        try:
            blob = blobs.read_file(path)
        except FileNotFoundError as exc:
            raise BlobError(f"episode {episode_id}: blob file {path} is missing") from exc
        if len(blob) != record.size or blob_checksum(blob) != record.checksum:
            raise BlobError(f"episode {episode_id}: blob file {path} does not match its row")
        return blob, record

    def get_bytes(self, episode_id: str) -> bytes:
        """The stored blob, its content checked against the checksum recorded at commit."""
        blob, _ = self._read_blob(episode_id)
        try:
            check_envelope(blob)
        except ValueError as exc:
            raise BlobError(f"episode {episode_id}: stored blob is corrupt: {exc}") from exc
        return blob

    def get(self, episode_id: str) -> Episode:
        """Decode a stored episode; its status comes from the store row (reviews come later)."""
        blob, record = self._read_blob(episode_id)
        try:
            episode = decode(blob)
        except ValueError as exc:
            raise BlobError(f"episode {episode_id}: stored blob is corrupt: {exc}") from exc
        episode.status = record.status
        return episode

    def list(
        self,
        flt: EpisodeFilter | None = None,
        *,
        limit: int | None = None,
        offset: int = 0,
        newest_first: bool = False,
        **filters: Any,
    ) -> list[EpisodeRecord]:
        """Episodes matching a filter (or keyword filters), oldest first unless told otherwise."""
        flt = flt or EpisodeFilter(**filters)
        where, params = flt.where()
        order = "DESC" if newest_first else "ASC"
        sql = f"{_SELECT} WHERE {where} ORDER BY e.created_at {order}, e.id {order}"
        sql += " LIMIT ? OFFSET ?"
        rows = self._conn().execute(sql, [*params, -1 if limit is None else limit, offset])
        return [EpisodeRecord.from_row(r) for r in rows]

    def count(self, flt: EpisodeFilter | None = None, **filters: Any) -> int:
        where, params = (flt or EpisodeFilter(**filters)).where()
        return (
            self._conn()
            .execute(f"SELECT COUNT(*) FROM episodes e WHERE {where}", params)
            .fetchone()[0]
        )

    def set_status(
        self, episode_id: str, status: str, *, reviewer: str, note: str | None = None
    ) -> EpisodeRecord:
        """Review an episode: pending -> accepted | rejected (re-review allowed, never back)."""
        if status not in ("accepted", "rejected"):
            raise InvalidTransitionError(f"an episode can be accepted or rejected, not {status!r}")
        if not reviewer or not reviewer.strip():
            raise InvalidTransitionError("a review needs a reviewer name")
        with self._tx() as conn:
            if (
                conn.execute("SELECT 1 FROM episodes WHERE id = ?", (episode_id,)).fetchone()
                is None
            ):
                raise NotFoundError(f"no episode {episode_id!r} in {self.path}")
            now = self.clock()
            conn.execute(
                "UPDATE episodes SET status=?, reviewer=?, reviewed_at=?, review_note=?, seq=? "
                "WHERE id=?",
                (status, reviewer, now, note, self._next_seq(conn), episode_id),
            )
            faults.resolve_for_episode(conn, episode_id, now)
            outbox.enqueue(conn, episode_id, now)  # with the review: a kill cannot lose the put
        return self.info(episode_id)

    def accept(self, episode_id: str, *, reviewer: str, note: str | None = None) -> EpisodeRecord:
        return self.set_status(episode_id, "accepted", reviewer=reviewer, note=note)

    def reject(self, episode_id: str, *, reviewer: str, note: str | None = None) -> EpisodeRecord:
        return self.set_status(episode_id, "rejected", reviewer=reviewer, note=note)

    def apply_remote_status(
        self, episode_id: str, *, status: str, reviewer: str | None, source: str, source_seq: int
    ) -> bool:
        """Take a review from the store an episode came from, unless ours is as new."""
        if status not in STATUSES:
            return False
        with self._tx() as conn:
            row = conn.execute(
                "SELECT status, source, source_seq FROM episodes WHERE id = ?", (episode_id,)
            ).fetchone()
            if row is None or row[1] != source or (row[2] is not None and row[2] >= source_seq):
                return False
            now = self.clock()
            conn.execute(
                "UPDATE episodes SET status=?, reviewer=?, reviewed_at=?, source_seq=?, seq=? "
                "WHERE id=?",
                (status, reviewer, now, source_seq, self._next_seq(conn), episode_id),
            )
            faults.resolve_for_episode(conn, episode_id, now)
        return row[0] != status

    def delete(self, episode_id: str) -> None:
        """Remove an episode: the row first (it stops being visible), then its file."""
        with self._tx() as conn:
            row = conn.execute("SELECT blob FROM episodes WHERE id = ?", (episode_id,)).fetchone()
            if row is None:
                raise NotFoundError(f"no episode {episode_id!r} in {self.path}")
            conn.execute("DELETE FROM fault_demos WHERE episode_id = ?", (episode_id,))
            conn.execute("DELETE FROM episodes WHERE id = ?", (episode_id,))
        with contextlib.suppress(FileNotFoundError):
            (self.episodes_dir / row[0]).unlink()

    # -- sync support (stream.py) ------------------------------------------------------------
    def changes_after(self, seq: int, limit: int = 500) -> builtins.list[dict[str, Any]]:
        """Episodes put or reviewed after ``seq``, oldest change first: the catch-up index."""
        rows = self._conn().execute(
            "SELECT seq, id, mode, status, reviewer, checksum, size FROM episodes "
            "WHERE seq > ? ORDER BY seq LIMIT ?",
            (int(seq), int(limit)),
        )
        keys = ("seq", "id", "mode", "status", "reviewer", "checksum", "size")
        return [dict(zip(keys, r, strict=True)) for r in rows]

    def get_cursor(self, source: str) -> int:
        row = self._conn().execute("SELECT seq FROM sync_cursors WHERE source = ?", (source,))
        found = row.fetchone()
        return int(found[0]) if found else 0

    def set_cursor(self, source: str, seq: int) -> None:
        with self._tx() as conn:
            conn.execute(
                "INSERT INTO sync_cursors VALUES (?, ?) "
                "ON CONFLICT (source) DO UPDATE SET seq = MAX(seq, excluded.seq)",
                (source, int(seq)),
            )

    # -- scenes (opaque blobs, see scenes.py) -----------------------------------------------
    def put_scene(self, blob: bytes, meta: dict[str, Any], scene_id: str | None = None) -> str:
        """Store an opaque scene snapshot with JSON metadata; same id + same bytes is a no-op."""
        self.check_writable()
        return scenes.put_scene(self, blob, meta, scene_id)

    def get_scene(self, scene_id: str) -> tuple[bytes, dict[str, Any]]:
        """The scene bytes (checksum verified) and its metadata."""
        return scenes.get_scene(self, scene_id)

    def list_scenes(self) -> builtins.list[dict[str, Any]]:
        """Scene rows (id, created_at, size, sha256, health, meta), oldest first."""
        return scenes.list_scenes(self)

    def has_scene(self, scene_id: str) -> bool:
        row = self._conn().execute("SELECT 1 FROM scenes WHERE id = ?", (scene_id,))
        return row.fetchone() is not None

    # -- recovery ---------------------------------------------------------------------------
    def verify(self) -> blobs.RecoveryReport:
        """Re-read every blob and check it against its row (``avstudio demos check``)."""
        return recovery.recover(self, exclusive=False, verify="full")
