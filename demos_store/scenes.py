"""Scene snapshots: opaque bytes from the twin (and later perception) plus JSON metadata.

The store does not parse a scene; it keeps the bytes exactly, with the same temp-file,
fsync, rename, commit sequence as episodes, and checks their SHA-256 on every read.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from typing import TYPE_CHECKING, Any

from demos_store import blobs
from demos_store.atomic import write_atomic
from demos_store.episode import ID_RE
from demos_store.errors import BlobError, ConflictError, NotFoundError

if TYPE_CHECKING:
    from demos_store.store import DemoStore

SCENE_SUFFIX = ".scene"


def put_scene(store: DemoStore, blob: bytes, meta: dict[str, Any], scene_id: str | None) -> str:
    scene_id = scene_id or uuid.uuid4().hex
    if not isinstance(scene_id, str) or not ID_RE.match(scene_id):
        raise ValueError(f"scene id {scene_id!r} is not valid (1-128 of A-Z a-z 0-9 _ -)")
    if not isinstance(blob, bytes | bytearray) or not isinstance(meta, dict):
        raise TypeError("put_scene takes bytes and a dict")
    try:
        meta_json = json.dumps(meta, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scene metadata is not plain JSON: {exc}") from exc
    sha = hashlib.sha256(blob).hexdigest()
    name = blobs.blob_name(scene_id, sha[:16], SCENE_SUFFIX)
    row = store._conn().execute("SELECT sha256 FROM scenes WHERE id = ?", (scene_id,)).fetchone()
    if row is not None and row[0] == sha:
        return scene_id
    if row is None:
        write_atomic(store.scenes_dir / name, bytes(blob), durable=store.durable)
    with store._tx() as conn:
        row = conn.execute("SELECT sha256 FROM scenes WHERE id = ?", (scene_id,)).fetchone()
        if row is not None and row[0] != sha:
            raise ConflictError(f"scene {scene_id} exists with different content: use a new id")
        if row is None:
            conn.execute(
                "INSERT INTO scenes VALUES (?,?,?,?,?,?,'ok')",
                (scene_id, store.clock(), meta_json, name, len(blob), sha),
            )
    return scene_id


def get_scene(store: DemoStore, scene_id: str) -> tuple[bytes, dict[str, Any]]:
    row = (
        store._conn()
        .execute("SELECT blob, sha256, meta FROM scenes WHERE id = ?", (scene_id,))
        .fetchone()
    )
    if row is None:
        raise NotFoundError(f"no scene {scene_id!r} in {store.path}")
    try:
        blob = blobs.read_file(store.scenes_dir / row[0])
    except FileNotFoundError as exc:
        raise BlobError(f"scene {scene_id}: blob file {row[0]} is missing") from exc
    if hashlib.sha256(blob).hexdigest() != row[1]:
        raise BlobError(f"scene {scene_id}: blob file does not match its checksum")
    return blob, json.loads(row[2])


def list_scenes(store: DemoStore) -> list[dict[str, Any]]:
    rows = store._conn().execute(
        "SELECT id, created_at, size, sha256, health, meta FROM scenes ORDER BY created_at, id"
    )
    keys = ("id", "created_at", "size", "sha256", "health")
    return [dict(zip(keys, r[:5], strict=True), meta=json.loads(r[5])) for r in rows]
