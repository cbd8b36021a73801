"""SQLite schema of the store and its migrations, tracked with ``PRAGMA user_version``.

Each migration is a list of statements that moves the database from version ``i`` to ``i+1``;
they run inside one transaction, so a crash mid-migration leaves the old version intact.
Append new migrations; never edit a released one.
"""

from __future__ import annotations

import sqlite3

from demos_store.errors import SchemaVersionError

_V1 = [
    """CREATE TABLE store_info (key TEXT PRIMARY KEY, value TEXT NOT NULL)""",
    """CREATE TABLE episodes (
        id TEXT PRIMARY KEY,
        seq INTEGER NOT NULL UNIQUE,
        mode TEXT NOT NULL,
        status TEXT NOT NULL,
        scene_id TEXT,
        fault_id TEXT,
        operator TEXT NOT NULL,
        input_device TEXT NOT NULL,
        policy_version TEXT,
        success INTEGER NOT NULL,
        return REAL NOT NULL,
        n_steps INTEGER NOT NULL,
        obs_dim INTEGER NOT NULL,
        act_dim INTEGER NOT NULL,
        duration REAL NOT NULL,
        created_at REAL NOT NULL,
        stored_at REAL NOT NULL,
        blob TEXT NOT NULL,
        size INTEGER NOT NULL,
        checksum TEXT NOT NULL,
        reviewer TEXT,
        reviewed_at REAL,
        review_note TEXT,
        source TEXT,
        source_seq INTEGER,
        health TEXT NOT NULL DEFAULT 'ok'
    )""",
    "CREATE INDEX episodes_status_mode ON episodes (status, mode, created_at)",
    "CREATE INDEX episodes_fault ON episodes (fault_id)",
    "CREATE INDEX episodes_created ON episodes (created_at)",
    """CREATE TABLE scenes (
        id TEXT PRIMARY KEY,
        created_at REAL NOT NULL,
        meta TEXT NOT NULL,
        blob TEXT NOT NULL,
        size INTEGER NOT NULL,
        sha256 TEXT NOT NULL,
        health TEXT NOT NULL DEFAULT 'ok'
    )""",
    """CREATE TABLE faults (
        id TEXT PRIMARY KEY,
        status TEXT NOT NULL,
        scene_id TEXT,
        policy_version TEXT,
        rollout_episode_id TEXT,
        required_demos INTEGER NOT NULL,
        created_at REAL NOT NULL,
        updated_at REAL NOT NULL,
        claimed_by TEXT,
        claim_token TEXT,
        claimed_at REAL,
        lease_expires REAL,
        resolved_at REAL,
        discard_reason TEXT,
        meta TEXT NOT NULL
    )""",
    "CREATE INDEX faults_status ON faults (status, created_at)",
    """CREATE TABLE fault_demos (
        fault_id TEXT NOT NULL REFERENCES faults (id) ON DELETE CASCADE,
        episode_id TEXT NOT NULL,
        attached_at REAL NOT NULL,
        PRIMARY KEY (fault_id, episode_id)
    )""",
    "CREATE INDEX fault_demos_episode ON fault_demos (episode_id)",
    """CREATE TABLE fault_claims (
        fault_id TEXT NOT NULL REFERENCES faults (id) ON DELETE CASCADE,
        operator TEXT NOT NULL,
        token TEXT NOT NULL UNIQUE,
        started_at REAL NOT NULL,
        last_seen REAL NOT NULL,
        ended_at REAL,
        outcome TEXT
    )""",
    "CREATE INDEX fault_claims_fault ON fault_claims (fault_id)",
    """CREATE TABLE sync_cursors (source TEXT PRIMARY KEY, seq INTEGER NOT NULL)""",
]

# v2: the outbox of accepted episodes not yet sent to a subscriber (demos_store.outbox)
_V2 = [
    """CREATE TABLE outbox (
        episode_id TEXT PRIMARY KEY,
        queued_at REAL NOT NULL,
        published_at REAL
    )""",
    "CREATE INDEX outbox_pending ON outbox (published_at, queued_at)",
    # a store from before the outbox: its own accepted episodes may never have gone out
    """INSERT OR IGNORE INTO outbox
       SELECT id, COALESCE(reviewed_at, stored_at), NULL FROM episodes
       WHERE status = 'accepted' AND source IS NULL""",
]

MIGRATIONS: list[list[str]] = [_V1, _V2]


def current_version() -> int:
    """The schema version this build writes."""
    return len(MIGRATIONS)


def check_version(conn: sqlite3.Connection) -> int:
    """A read-only open: refuse a database from the future; an older one is read as it is."""
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > current_version():
        raise SchemaVersionError(
            f"store schema version {version} is newer than this build's "
            f"{current_version()}: upgrade avstudio to open it"
        )
    return version


def migrate(conn: sqlite3.Connection) -> int:
    """Bring the database to the current version; refuse databases from the future."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > current_version():
            raise SchemaVersionError(
                f"store schema version {version} is newer than this build's "
                f"{current_version()}: upgrade avstudio to open it"
            )
        for target in range(version, current_version()):
            for statement in MIGRATIONS[target]:
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {target + 1}")
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return version
