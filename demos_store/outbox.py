"""The outbox: reviews of this store's episodes that no subscriber has been sent yet.

Live publishing used to be at most once: accept commits the row, then puts on Zenoh, and a
kill between the two, or a bus with nobody reachable, lost the put for any plain subscriber.
Now a review writes the episode's outbox entry in the same transaction as its status
(`enqueue`, called by `DemoStore.set_status`), and `demos_store.stream.EpisodePublisher` puts
every pending entry whenever a subscriber matches (on start, on an accept, when the bus comes
back): an accepted episode whole, with `accepted` in the blob's own metadata (`wire_blob`), a
rejected one as a review record. An entry is marked published only if a subscriber matched
before and after the put, and entries put in the last `requeue_s` before the last subscriber
went are pending again (a put in flight may have died with the link): delivery is at least
once, and receivers are idempotent (episodes are keyed by id). Table (`demos_store.schema`
v2): ``outbox (episode_id PRIMARY KEY, queued_at, published_at NULL = pending)``; migrating an
older store queues its own accepted episodes once.
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

from demos_store.episode import decode, encode
from demos_store.errors import NotFoundError

if TYPE_CHECKING:
    from demos_store.store import DemoStore
    from demos_store.stream import EpisodePublisher

log = logging.getLogger(__name__)

KEEP_PUBLISHED_S = 24 * 3600.0  # published entries older than this are dropped


def enqueue(conn: sqlite3.Connection, episode_id: str, now: float) -> None:
    """Queue an episode (again) inside the caller's write transaction."""
    conn.execute(
        "INSERT INTO outbox VALUES (?, ?, NULL) ON CONFLICT (episode_id) "
        "DO UPDATE SET queued_at = excluded.queued_at, published_at = NULL",
        (episode_id, now),
    )


def pending(store: DemoStore, limit: int = 1000) -> list[str]:
    """Queued episode ids, oldest first."""
    rows = store._conn().execute(
        "SELECT episode_id FROM outbox WHERE published_at IS NULL ORDER BY queued_at LIMIT ?",
        (limit,),
    )
    return [r[0] for r in rows]


def mark_published(store: DemoStore, episode_id: str) -> None:
    now = store.clock()
    with store._tx() as conn:
        conn.execute("UPDATE outbox SET published_at = ? WHERE episode_id = ?", (now, episode_id))
        conn.execute("DELETE FROM outbox WHERE published_at < ?", (now - KEEP_PUBLISHED_S,))


def requeue_since(store: DemoStore, since: float) -> int:
    """Entries published at or after `since` are pending again; returns how many."""
    with store._tx() as conn:
        cur = conn.execute(
            "UPDATE outbox SET published_at = NULL WHERE published_at >= ?", (since,)
        )
        return cur.rowcount


def wire_blob(store: DemoStore, record: Any) -> bytes:
    """The stored blob with its metadata's status set to the row's (the row owns the status,
    so a plain subscriber decoding an accepted demo reads `accepted`, not `pending`)."""
    blob = store.get_bytes(record.id)
    episode = decode(blob)
    if episode.status == record.status:
        return blob
    episode.status = record.status
    return encode(episode)


class Delivery:
    """A publisher's outbox sender: flushes on start, when a subscriber of ``{p}/demos/**``
    appears (Zenoh matching status: the bus is back) and on `flush_soon()`; when the last
    subscriber goes, entries put in the last `requeue_s` are queued again."""

    def __init__(self, publisher: EpisodePublisher, requeue_s: float = 30.0) -> None:
        assert publisher.store is not None
        self.publisher, self.store, self.requeue_s = publisher, publisher.store, requeue_s
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="demos-outbox")
        self._lock = threading.Lock()
        self._probe = publisher.session.declare_publisher(f"{publisher.prefix}/demos/**")
        self._listener = self._probe.declare_matching_listener(self._on_matching)
        self.flush_soon()  # what an earlier run accepted but never got out

    @property
    def matching(self) -> bool:
        """Whether any subscriber of ``{p}/demos/**`` is reachable now."""
        # zenoh 1.10's stub says `bool`; the runtime value is a MatchingStatus
        return bool(self._probe.matching_status.matching)  # type: ignore[attr-defined]

    def flush(self) -> int:
        """Put every queued episode while a subscriber matches; returns how many went out.
        Accepted ones go out whole, others (rejected after all) as a review record."""
        sent = 0
        with self._lock:
            for episode_id in pending(self.store):
                if not self.matching:
                    break
                try:
                    status = self.store.info(episode_id).status
                except NotFoundError:  # deleted meanwhile: nothing to deliver
                    mark_published(self.store, episode_id)
                    continue
                if status == "accepted":
                    self.publisher.publish_stored(episode_id)  # marks it when delivered
                else:
                    self.publisher.publish_review(episode_id)
                    mark_published(self.store, episode_id)
                sent += 1
        return sent

    def flush_soon(self) -> None:
        """`flush()` on the outbox thread (Zenoh callbacks and request threads call this)."""
        with contextlib.suppress(RuntimeError):  # closed meanwhile
            self._worker.submit(self._guarded, self.flush)

    def _guarded(self, fn: Any, *args: Any) -> None:
        try:
            fn(*args)
        except Exception:  # a store or bus error must not kill the outbox thread
            log.exception("demos outbox: %s failed (retried when the bus changes)", fn.__name__)

    def _on_matching(self, status: Any) -> None:
        if status.matching:
            self.flush_soon()
        else:  # puts in flight may have died with the link
            since = self.store.clock() - self.requeue_s
            with contextlib.suppress(RuntimeError):
                self._worker.submit(self._guarded, requeue_since, self.store, since)

    def close(self) -> None:
        self._worker.shutdown(wait=True, cancel_futures=True)
        self._listener.undeclare()
        self._probe.undeclare()
