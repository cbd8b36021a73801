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
from collections.abc import Iterator
from pathlib import Path


class Database:
    """Per-thread connections to one SQLite file in WAL mode."""

    def __init__(self, file: Path, *, durable: bool) -> None:
        self._db_file, self._durable = file, durable
        self._local = threading.local()
        self._conns: list[sqlite3.Connection] = []
        self._conns_lock = threading.Lock()

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(
                self._db_file, timeout=30.0, isolation_level=None, check_same_thread=False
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
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    def close(self) -> None:
        """Close the connections of every thread."""
        with self._conns_lock:
            for conn in self._conns:
                with contextlib.suppress(sqlite3.Error):
                    conn.close()
            self._conns.clear()
        self._local = threading.local()
