"""Episodes over Zenoh: live puts plus a store-backed catch-up that survives any restart.

A put to nobody is lost and Zenoh's advanced publisher caches in memory only, so the
publisher's SQLite store is the history. Keys (``{p}`` is the prefix, default ``avstudio``):

* ``{p}/demos/{mode}/{id}``: the episode blob, reliable with blocking congestion control; the
  attachment is JSON ``{"source", "seq", "status", "reviewer"}``.
* ``{p}/reviews/{id}``: JSON review updates ``{"id", "source", "seq", "status", "reviewer"}``.
* ``{p}/@demos/{source}``: liveliness token of a publishing store (``source`` = its uid).
* ``{p}/@demos/{source}/index?after=N;limit=M``: queryable, JSON list of changes after seq N.
* ``{p}/@demos/{source}/episodes?ids=a,b``: queryable, one reply per stored blob.

Accepted episodes go out at least once: an accept queues the episode in the store's outbox
(`demos_store.outbox`) in the same transaction, and the publisher puts what is queued whenever a
subscriber matches ``{p}/demos/**`` (on start, on each review, when the bus comes back), with
the episode's real review status in the blob's own metadata.

The subscriber ingests live samples and, whenever a source's token appears (its own start,
the publisher's restart, a healed link) and every ``resync_s``, walks that source's index from
the cursor it keeps in its own store and fetches what it lacks. Ingestion is idempotent (the
store keys episodes by id), so live and catch-up may overlap freely.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

import zenoh

from demos_store import outbox
from demos_store.bus import DEFAULT_PREFIX, check_prefix, episode_key, review_key, source_key
from demos_store.episode import ID_RE, MODES, Episode, encode
from demos_store.errors import ConflictError, EpisodeFormatError
from demos_store.store import DemoStore

log = logging.getLogger(__name__)
ENCODING = zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema("avstudio-episode")


def _json(payload: Any) -> dict[str, Any]:
    try:
        value = json.loads(payload.to_bytes()) if payload is not None else {}
    except (ValueError, UnicodeDecodeError):
        return {}
    return value if isinstance(value, dict) else {}


class EpisodePublisher:
    """Puts finished episodes on the bus; with a store it also serves catch-up queries and
    delivers the store's outbox (see the module docstring; `flush()` does it now)."""

    def __init__(
        self,
        session: zenoh.Session,
        store: DemoStore | None = None,
        *,
        prefix: str = DEFAULT_PREFIX,
        requeue_s: float = 30.0,
    ) -> None:
        self.session, self.store, self.prefix = session, store, check_prefix(prefix)
        self.source = store.uid if store is not None else None
        self._entities: list[Any] = []
        self._delivery: outbox.Delivery | None = None
        if store is not None:
            base = source_key(prefix, store.uid)
            self._entities += [
                session.declare_queryable(f"{base}/index", self._on_index, complete=True),
                session.declare_queryable(f"{base}/episodes", self._on_episodes, complete=True),
                session.liveliness().declare_token(base),
            ]
            self._delivery = outbox.Delivery(self, requeue_s)  # flushes what is queued now

    def publish(self, episode: Episode) -> str:
        """Store (if we have a store) and put one episode; returns its key."""
        blob = encode(episode)  # once: the same bytes go to disk and on the wire
        if self.store is None:
            self._put(episode.mode, episode.id, blob, {"status": episode.status})
        else:
            self.store._store(episode, blob, status=episode.status)
            self._put(episode.mode, episode.id, blob, self._attachment(self.store.info(episode.id)))
        return episode_key(self.prefix, episode.mode, episode.id)

    def publish_stored(self, episode_id: str) -> None:
        """(Re)put an episode that is already in the store, with its current review; its
        outbox entry counts as delivered if a subscriber matched before and after the put."""
        assert self.store is not None and self._delivery is not None, "needs a store"
        matched = self._delivery.matching
        record = self.store.info(episode_id)
        blob = outbox.wire_blob(self.store, record)
        self._put(record.mode, episode_id, blob, self._attachment(record))
        if matched and self._delivery.matching:
            outbox.mark_published(self.store, episode_id)

    def flush(self) -> int:
        """Put every queued episode now, if a subscriber matches; returns how many."""
        assert self._delivery is not None, "flush needs a store"
        return self._delivery.flush()

    def publish_review(self, episode_id: str) -> None:
        """Tell subscribers about an accept/reject made in our store."""
        assert self.store is not None, "publish_review needs a store"
        message = {"id": episode_id, **self._attachment(self.store.info(episode_id))}
        self.session.put(
            review_key(self.prefix, episode_id), json.dumps(message).encode(),
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )  # fmt: skip

    def _attachment(self, record: Any) -> dict[str, Any]:
        return {
            "source": self.source,
            "seq": record.seq,
            "status": record.status,
            "reviewer": record.reviewer,
        }

    def _put(self, mode: str, episode_id: str, blob: bytes, attachment: dict[str, Any]) -> None:
        self.session.put(
            episode_key(self.prefix, mode, episode_id), blob, encoding=ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
            attachment=json.dumps(attachment).encode(),
        )  # fmt: skip

    def _on_index(self, query: zenoh.Query) -> None:
        assert self.store is not None
        try:
            after = int(query.parameters.get("after") or 0)
            limit = max(1, min(int(query.parameters.get("limit") or 500), 5000))
            changes = self.store.changes_after(after, limit)
        except Exception as exc:  # a bad query must not kill the Zenoh thread
            query.reply_err(f"bad index query: {exc}".encode())
            return
        query.reply(query.key_expr, json.dumps(changes).encode())

    def _on_episodes(self, query: zenoh.Query) -> None:
        assert self.store is not None
        ids = [i for i in (query.parameters.get("ids") or "").split(",") if ID_RE.match(i)]
        for episode_id in ids[:256]:
            try:
                record = self.store.info(episode_id)
                blob = self.store.get_bytes(episode_id)
            except Exception as exc:  # deleted or damaged meanwhile: skip it
                log.warning("catch-up: cannot serve episode %s: %s", episode_id, exc)
                continue
            att = json.dumps({"id": episode_id, **self._attachment(record)}).encode()
            query.reply(query.key_expr, blob, encoding=ENCODING, attachment=att)

    def close(self) -> None:
        if self._delivery is not None:
            self._delivery.close()
        for entity in self._entities:
            entity.undeclare()
        self._entities.clear()


@dataclass
class SubscriberStats:
    """Counters since start; ``ingested`` counts first arrivals only."""

    ingested: int = 0
    duplicates: int = 0
    invalid: int = 0
    conflicts: int = 0
    reviews: int = 0
    syncs: int = 0
    errors: int = 0


class EpisodeSubscriber:
    """Ingests every episode of ``modes`` into ``store``, live and after downtime.

    All store writes happen on one worker thread, in arrival order; Zenoh threads only copy
    the payload and hand it over, so slow disks never stall the bus.
    """

    def __init__(
        self,
        session: zenoh.Session,
        store: DemoStore,
        *,
        prefix: str = DEFAULT_PREFIX,
        modes: tuple[str, ...] = MODES,
        resync_s: float | None = 10.0,
        page: int = 200,
        batch: int = 16,
        query_timeout_s: float = 10.0,
        on_ingest: Callable[[Episode], None] | None = None,
    ) -> None:
        self.session, self.store, self.prefix = session, store, check_prefix(prefix)
        self.modes, self.page, self.batch = modes, page, batch
        self.query_timeout_s, self.on_ingest = query_timeout_s, on_ingest
        self.stats = SubscriberStats()
        self.sources: set[str] = set()
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="demos-ingest")
        self._stop = threading.Event()
        self._entities: list[Any] = []
        for mode in modes:
            key = f"{self.prefix}/demos/{mode}/*"
            self._entities.append(session.declare_subscriber(key, self._on_sample))
        self._entities.append(
            session.declare_subscriber(f"{self.prefix}/reviews/*", self._on_review)
        )
        self._entities.append(
            session.liveliness().declare_subscriber(
                f"{self.prefix}/@demos/*", self._on_token, history=True
            )
        )
        self._timer = None
        if resync_s:
            self._timer = threading.Thread(target=self._resync_loop, args=(resync_s,), daemon=True)
            self._timer.start()

    # -- Zenoh callbacks: copy and hand over --------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        key, blob, att = str(sample.key_expr), sample.payload.to_bytes(), _json(sample.attachment)
        self._submit(self._ingest, blob, att, key)

    def _on_review(self, sample: zenoh.Sample) -> None:
        self._submit(self._review, _json(sample.payload))

    def _on_token(self, sample: zenoh.Sample) -> None:
        source = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT and ID_RE.match(source) and source != self.store.uid:
            self.sources.add(source)
            self._submit(self._sync_source, source)

    def _submit(self, fn: Callable[..., Any], *args: Any) -> Future | None:
        if self._stop.is_set():
            return None
        try:
            return self._worker.submit(self._guard, fn, *args)
        except RuntimeError:  # shut down meanwhile
            return None

    def _guard(self, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception:
            self.stats.errors += 1
            log.exception("demos subscriber: %s failed", getattr(fn, "__name__", fn))
            return 0

    # -- worker side ------------------------------------------------------------------------
    def _ingest(self, blob: bytes, att: dict[str, Any], key: str | None = None) -> int:
        source = att.get("source") if isinstance(att.get("source"), str) else None
        seq = att.get("seq") if isinstance(att.get("seq"), int) else None
        status = (
            att.get("status") if att.get("status") in ("pending", "accepted", "rejected") else None
        )
        reviewer = att.get("reviewer") if isinstance(att.get("reviewer"), str) else None
        try:
            episode, new = self.store.ingest(
                blob, status=status, source=source, source_seq=seq, reviewer=reviewer
            )
        except EpisodeFormatError as exc:
            self.stats.invalid += 1
            log.warning("demos subscriber: refused an episode on %s: %s", key, exc)
            return 0
        except ConflictError as exc:
            self.stats.conflicts += 1
            log.warning("demos subscriber: %s", exc)
            return 0
        if key is not None and key != episode_key(self.prefix, episode.mode, episode.id):
            log.warning(
                "demos subscriber: episode %s arrived on unexpected key %s", episode.id, key
            )
        if not new:
            self.stats.duplicates += 1
            if source and seq is not None and status:
                self.store.apply_remote_status(
                    episode.id, status=status, reviewer=reviewer, source=source, source_seq=seq
                )
            return 0
        self.stats.ingested += 1
        if self.on_ingest is not None:
            self.on_ingest(episode)
        return 1

    def _review(self, message: dict[str, Any]) -> None:
        episode_id, source, seq = message.get("id"), message.get("source"), message.get("seq")
        if not (isinstance(episode_id, str) and isinstance(source, str) and isinstance(seq, int)):
            return
        reviewer = message.get("reviewer") if isinstance(message.get("reviewer"), str) else None
        if self.store.apply_remote_status(
            episode_id, status=str(message.get("status")), reviewer=reviewer,
            source=source, source_seq=seq,
        ):  # fmt: skip
            self.stats.reviews += 1

    def _query(self, selector: str) -> list[zenoh.Sample]:
        """The samples of the answers that are not errors."""
        replies = self.session.get(
            selector, consolidation=zenoh.ConsolidationMode.NONE, timeout=self.query_timeout_s
        )
        return [r.ok for r in replies if r.ok is not None]

    def _sync_source(self, source: str) -> int:
        """Walk ``source``'s change index from our cursor; fetch and ingest what we lack."""
        self.stats.syncs += 1
        base, cursor, ingested = source_key(self.prefix, source), self.store.get_cursor(source), 0
        while not self._stop.is_set():
            replies = self._query(f"{base}/index?after={cursor};limit={self.page}")
            if not replies:
                break
            entries = json.loads(replies[0].payload.to_bytes())
            entries = [e for e in entries if isinstance(e, dict) and ID_RE.match(str(e.get("id")))]
            missing = [e["id"] for e in entries if not self.store.has(e["id"])]
            blobs = self._fetch(base, missing)
            complete = True
            for entry in entries:
                att = {**entry, "source": source}
                if entry["id"] in blobs:
                    ingested += self._ingest(blobs[entry["id"]], att)
                elif entry["id"] in missing:
                    complete = False  # not served (yet): retry from here next round
                    break
                else:
                    self._review({**att})
                cursor = int(entry["seq"])
            self.store.set_cursor(source, cursor)
            if not complete or len(entries) < self.page:
                break
        return ingested

    def _fetch(self, base: str, ids: list[str]) -> dict[str, bytes]:
        found: dict[str, bytes] = {}
        for start in range(0, len(ids), self.batch):
            chunk = ids[start : start + self.batch]
            for sample in self._query(f"{base}/episodes?ids={','.join(chunk)}"):
                episode_id = _json(sample.attachment).get("id")
                if episode_id in chunk:
                    found[episode_id] = sample.payload.to_bytes()
        return found

    def _sync_all(self) -> int:
        return sum(self._sync_source(s) for s in sorted(self.sources))

    def _resync_loop(self, period: float) -> None:
        while not self._stop.wait(period):
            self._submit(self._sync_all)

    def sync(self, timeout: float | None = 60.0) -> int:
        """Catch up with every live source now; returns the number of new episodes."""
        future = self._submit(self._sync_all)
        return int(future.result(timeout)) if future is not None else 0

    def drain(self, timeout: float | None = 60.0) -> None:
        """Wait until everything received so far has been written to the store."""
        future = self._submit(lambda: 0)
        if future is not None:
            future.result(timeout)

    def stats_dict(self) -> dict[str, int]:
        return asdict(self.stats)

    def close(self) -> None:
        self._stop.set()
        for entity in self._entities:
            entity.undeclare()
        self._entities.clear()
        self._worker.shutdown(wait=True, cancel_futures=True)
