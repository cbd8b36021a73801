"""SQLite plumbing shared by the store: a connection per thread, explicit write transactions.

Python's sqlite3 connections must not be used from two threads at once, and Zenoh callbacks
arrive on threads we do not own, so each thread lazily opens its own connection. Writes go
through ``_tx()``: ``BEGIN IMMEDIATE`` takes the write lock before reading, which avoids the
deadlock of two readers both upgrading, and makes read-check-write sequences (claims,
duplicate checks) atomic across threads and processes.
"""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import urllib.parse
from collections.abc import Iterator
from pathlib import Path

from demos_store.errors import ReadOnlyStoreError


class Database:
    """Per-thread connections to one SQLite file in WAL mode (``read_only``: never written)."""

    def __init__(self, file: Path, *, durable: bool, read_only: bool = False) -> None:
        self._db_file, self._durable, self.read_only = file, durable, read_only
        self._local = threading.local()
        self._conns: list[sqlite3.Connection] = []
        self._conns_lock = threading.Lock()

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = (
                _connect_read_only(self._db_file)
                if self.read_only
                else sqlite3.connect(
                    self._db_file, timeout=30.0, isolation_level=None, check_same_thread=False
                )
            )
            conn.execute(f"PRAGMA synchronous={'FULL' if self._durable else 'NORMAL'}")
            conn.execute("PRAGMA foreign_keys=ON")
            self._local.conn = conn
            with self._conns_lock:
                self._conns.append(conn)
        return conn

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """A write transaction; IMMEDIATE takes the write lock up front (no upgrade deadlock)."""
        self.check_writable()
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    def check_writable(self) -> None:
        """ReadOnlyStoreError for a store opened read-only (before anything is written)."""
        if self.read_only:
            raise ReadOnlyStoreError(f"the store at {self._db_file.parent} is open read-only")

    def close(self) -> None:
        """Close the connections of every thread."""
        with self._conns_lock:
            for conn in self._conns:
                with contextlib.suppress(sqlite3.Error):
                    conn.close()
            self._conns.clear()
        self._local = threading.local()


def _connect_read_only(file: Path) -> sqlite3.Connection:
    """SQLite's read-only mode; where even that cannot run (a WAL database whose -shm file is
    missing in a folder nobody may write: a backup on read-only media), `immutable=1`, which
    is right exactly there: nobody can be changing that file."""
    uri = "file:" + urllib.parse.quote(str(file.resolve()))
    error: sqlite3.Error | None = None
    for query in ("?mode=ro", "?mode=ro&immutable=1"):
        conn = sqlite3.connect(
            uri + query, uri=True, timeout=30.0, isolation_level=None, check_same_thread=False
        )
        try:
            conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
            return conn
        except sqlite3.OperationalError as exc:
            conn.close()
            error = exc
    assert error is not None
    raise error
