"""What opening a store repairs after a crash, and the full integrity check.

An interrupted put can leave a temp file (the writer died before the rename) or a renamed blob
without a row (it died before the commit). Neither was ever visible. Temp files of dead
writers are deleted; unreferenced blobs are moved to ``orphans/`` (kept, not deleted, in case
a person wants them) but only while no other process has the store open, since a live writer
may be between its rename and its commit. Rows whose blob is missing or damaged are reported
and flagged in the ``health`` column; they are never silently dropped.
"""

from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path
from typing import TYPE_CHECKING

from demos_store import blobs
from demos_store.episode import blob_checksum, check_envelope

if TYPE_CHECKING:
    from demos_store.store import DemoStore


def recover(store: DemoStore, *, exclusive: bool, verify: str) -> blobs.RecoveryReport:
    """Clean up after interrupted writes; ``verify`` is 'none', 'quick' (sizes) or 'full'."""
    report = blobs.RecoveryReport(exclusive=exclusive)
    writable = not store.read_only  # a read-only store is only reported on, never repaired
    for directory in (store.episodes_dir, store.scenes_dir) if writable else ():
        for tmp in blobs.stale_tmp_files(directory, exclusive=exclusive):
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
                report.removed_tmp.append(tmp.name)
    conn = store._conn()
    for table, directory in (("episodes", store.episodes_dir), ("scenes", store.scenes_dir)):
        digest = "checksum" if table == "episodes" else "sha256"
        rows = conn.execute(f"SELECT id, blob, size, {digest}, health FROM {table}").fetchall()
        if exclusive:
            known = {r[1] for r in rows}
            for path in directory.iterdir():
                if not path.name.startswith(".") and path.name not in known:
                    path.replace(store.orphans_dir / path.name)
                    report.quarantined.append(path.name)
        if verify == "none":
            continue
        for item_id, name, size, expected, health in rows:
            state = blob_health(directory / name, size, expected, table, full=verify == "full")
            if state == "missing":
                report.missing.append(item_id)
            elif state == "corrupt":
                report.corrupt.append(item_id)
            if writable and state != health and (verify == "full" or state != "ok"):
                with store._tx() as c:
                    c.execute(f"UPDATE {table} SET health = ? WHERE id = ?", (state, item_id))
    return report


def blob_health(path: Path, size: int, digest: str, table: str, *, full: bool) -> str:
    """'ok', 'missing' or 'corrupt'; quick mode compares sizes, full mode re-checks checksums."""
    try:
        actual = path.stat().st_size
    except FileNotFoundError:
        return "missing"
    if actual != size:
        return "corrupt"
    if not full:
        return "ok"
    data = blobs.read_file(path)
    if table == "scenes":
        return "ok" if hashlib.sha256(data).hexdigest() == digest else "corrupt"
    try:
        check_envelope(data)
    except ValueError:
        return "corrupt"
    return "ok" if blob_checksum(data) == digest else "corrupt"
